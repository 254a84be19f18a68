//! `rths identify actuator` end to end on `rths synth --actuator-test` data
//! (issue 5): each of the four actuator transfer functions (Eq. 6.1,
//! 6.2a–c) is recovered within 2 % in magnitude and 2° in phase over
//! 0–20 Hz from 30 s of band-limited white noise with 1 % measurement noise.

use std::{path::Path, process::Command};

use rths_models::actuator::by_name as actuator_by_name;

#[test]
fn identify_actuator_recovers_each_transfer_function() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("rths-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (i, name) in [
        "hit-eq-6.1",
        "purdue-off-eq-6.2a",
        "purdue-on-eq-6.2b",
        "purdue-avg-eq-6.2c",
    ]
    .iter()
    .enumerate()
    {
        let data = dir.join(format!("{name}.csv"));
        let json = dir.join(format!("{name}.json"));
        let seed = (10 + i).to_string();
        for args in [
            vec![
                "synth",
                "--actuator-test",
                name,
                "--seed",
                &seed,
                "--out",
                data.to_str().unwrap(),
            ],
            vec![
                "identify",
                "actuator",
                data.to_str().unwrap(),
                "--json",
                json.to_str().unwrap(),
            ],
        ] {
            let o = Command::new(env!("CARGO_BIN_EXE_rths"))
                .args(&args)
                .current_dir(&root)
                .output()
                .unwrap();
            assert!(
                o.status.success(),
                "{args:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let truth = actuator_by_name(name).unwrap().unwrap();
        let fit = v["fit"].as_array().unwrap();
        assert_eq!(fit.len(), 20);
        for p in fit {
            let f = p["f_hz"].as_f64().unwrap();
            let t = truth.eval(f);
            let gain = p["gain"].as_f64().unwrap() / t.norm();
            let dphase = p["phase_deg"].as_f64().unwrap() - t.arg().to_degrees();
            let dphase = (dphase + 180.0).rem_euclid(360.0) - 180.0;
            assert!(
                (gain - 1.0).abs() < 0.02 && dphase.abs() < 2.0,
                "{name} at {f} Hz: gain ratio {gain}, phase error {dphase}°"
            );
        }
    }
}

/// A 5 kHz loop recorded at 1 kHz (every fifth sample kept): with the
/// loop's hold rate given, the hold divided out is the loop's 0.2 ms one
/// and the fit stays within 2 % and 2° over 1–20 Hz; dividing out a 1 kHz
/// hold instead credits the actuator with 0.4 ms of lead (2.9° at 20 Hz).
#[test]
fn identify_actuator_divides_out_the_loops_hold_not_the_datas() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("rths-identify-hold-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let name = "purdue-avg-eq-6.2c";
    let fast = dir.join("loop-5k.csv");
    let slow = dir.join("logged-1k.csv");
    let rths = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_rths"))
            .args(args)
            .current_dir(&root)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    rths(&[
        "synth",
        "--actuator-test",
        name,
        "--rate",
        "5000",
        "--noise",
        "0.01",
        "--seed",
        "31",
        "--out",
        fast.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&fast).unwrap();
    let mut lines = text.lines();
    let mut kept = format!("{}\n", lines.next().unwrap());
    for l in lines.step_by(5) {
        kept += l;
        kept.push('\n');
    }
    std::fs::write(&slow, kept).unwrap();
    let truth = actuator_by_name(name).unwrap().unwrap();
    // The largest phase error over 1–20 Hz with the hold at `hold`.
    let worst_phase = |hold: Option<&str>| {
        let json = dir.join(format!("fit-{}.json", hold.unwrap_or("data")));
        let mut args = vec!["identify", "actuator", slow.to_str().unwrap()];
        if let Some(h) = hold {
            args.extend(["--hold-rate", h]);
        }
        args.extend(["--json", json.to_str().unwrap()]);
        let out = rths(&args);
        assert!(out.contains("1000 Hz"), "{out}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let mut worst: f64 = 0.0;
        for p in v["fit"].as_array().unwrap() {
            let f = p["f_hz"].as_f64().unwrap();
            let t = truth.eval(f);
            let gain = p["gain"].as_f64().unwrap() / t.norm();
            let dphase = p["phase_deg"].as_f64().unwrap() - t.arg().to_degrees();
            let dphase = (dphase + 180.0).rem_euclid(360.0) - 180.0;
            assert!(
                (gain - 1.0).abs() < 0.02,
                "{hold:?} at {f} Hz: gain ratio {gain}"
            );
            worst = worst.max(dphase.abs());
        }
        worst
    };
    let right = worst_phase(Some("5000"));
    assert!(right < 2.0, "with the loop's hold: {right}° phase error");
    let wrong = worst_phase(None);
    assert!(
        wrong > 2.5,
        "the data-rate hold should show its 0.4 ms bias, got {wrong}°"
    );
}
