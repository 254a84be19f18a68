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
