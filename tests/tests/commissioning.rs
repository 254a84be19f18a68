//! Commissioning a rig unlike the seed's: emulated actuators of 8–20 Hz,
//! ζ 0.6–1.0, with 0–3 steps of transport delay, driving the Spencer
//! damper. Compensators designed on Eq. 6.2c either track or are stopped
//! by their own guard, never by `[limits]`; designed on the rig's own
//! model they track within 3 %.

use std::path::{Path, PathBuf};

use rths_recording::table::read_csv;
use rths_tests::{beside_others, root, rths, tmp};

/// The emulated rigs: (natural frequency [Hz], damping ratio, delay
/// [steps at 5 kHz]).
const RIGS: [(f64, f64, u32); 6] = [
    (8.0, 1.0, 3),
    (8.0, 0.6, 0),
    (12.0, 0.8, 2),
    (14.0, 0.7, 0),
    (20.0, 0.6, 1),
    (20.0, 1.0, 3),
];

/// `base` (a shipped model file) with its actuator replaced by the rig
/// ωₙ²/(s² + 2ζωₙs + ωₙ²) and its delay, the `[tracking]` lines edited by
/// `edit` and `extra` added before `[sensors]`.
fn rig(
    dir: &Path,
    base: &str,
    (f, zeta, steps): (f64, f64, u32),
    edit: &dyn Fn(&str) -> String,
    extra: &str,
) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/models").join(base)).unwrap();
    let start = text.find("[actuator]\n").expect("an [actuator]");
    let end = start + text[start..].find("\n\n").expect("end of [actuator]");
    let w = 2.0 * std::f64::consts::PI * f;
    let actuator = format!(
        "[actuator]\nmodel = \"transfer-function\"\nnum = [{:?}]\nden = [1.0, {:?}, {:?}]\ndelay_s = {:?}",
        w * w,
        2.0 * zeta * w,
        w * w,
        f64::from(steps) / 5000.0
    );
    let text = format!("{}{actuator}{}", &text[..start], &text[end..])
        .replace(
            "\"../structures/",
            &format!("\"{}/", root().join("configs/structures").display()),
        )
        .replace("[sensors]", &format!("{extra}[sensors]"));
    let path = dir.join(format!("{base}-{f}-{zeta}-{steps}.toml"));
    std::fs::write(&path, edit(&text)).unwrap();
    path
}

/// A 10 s run of `model`: its exit code, stderr, stdout and the tracking
/// error RMS(xd − x1)/RMS(x1) of what it wrote (the partial table of a
/// stopped run).
fn run(model: &Path) -> (i32, String, String, f64) {
    let out = model.with_extension("csv");
    let o = rths(&[
        "simulate",
        "--model",
        model.to_str().unwrap(),
        "--duration",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    let table = if out.exists() {
        out
    } else {
        out.with_extension("csv.partial")
    };
    let t = read_csv(&std::fs::read_to_string(&table).unwrap(), "run").unwrap();
    let (x1, xd) = (t.column("x1").unwrap(), t.column("xd").unwrap());
    let e: f64 = x1.iter().zip(xd).map(|(a, b)| (a - b).powi(2)).sum();
    let r: f64 = x1.iter().map(|a| a * a).sum();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        (e / r).sqrt(),
    )
}

#[test]
fn compensators_designed_on_eq_6_2c_track_or_stop_themselves_never_the_limits() {
    let _host = beside_others();
    let dir = tmp("guard");
    let mut stopped = 0;
    for base in ["rths-sa-inverse.toml", "rths-sa-riac.toml"] {
        for r in RIGS {
            let model = rig(&dir, base, r, &|t| t.to_string(), "");
            let (code, err, _, tracking) = run(&model);
            println!(
                "{base} on {r:?}: exit {code}, tracking {:.1} %{}",
                100.0 * tracking,
                err.lines()
                    .next()
                    .map_or(String::new(), |l| format!(": {l}"))
            );
            assert!(!err.contains("interlock"), "{base} {r:?}: {err}");
            match code {
                0 => assert!(tracking <= 0.10, "{base} {r:?}: {tracking}"),
                3 => {
                    assert!(err.contains("tracking guard"), "{base} {r:?}: {err}");
                    stopped += 1;
                }
                _ => panic!("{base} {r:?}: exit {code}: {err}"),
            }
        }
    }
    // The slow rigs do drive these compensators away: the guard acted.
    assert!(stopped >= 3, "only {stopped} runs needed the guard");
}

#[test]
fn with_a_fallback_the_guard_hands_over_to_the_delay_polynomial_and_the_run_completes() {
    let _host = beside_others();
    let dir = tmp("fallback");
    let fallback = "[tracking.guard]\non_trip = \"fallback\"\n\n";
    let mut fell_back = 0;
    for base in ["rths-sa-inverse.toml", "rths-sa-riac.toml"] {
        for r in &RIGS[..2] {
            let model = rig(&dir, base, *r, &|t| t.to_string(), fallback);
            let (code, err, out, tracking) = run(&model);
            println!(
                "{base} on {r:?}: exit {code}, tracking {:.1} %",
                100.0 * tracking
            );
            assert_eq!(code, 0, "{base} {r:?}: {err}");
            if out.contains("fell back to the delay polynomial") {
                fell_back += 1;
                // The delay polynomial over Eq. 6.2c's delay leaves the
                // slow rig's lag: bounded, not a runaway.
                assert!(tracking < 0.6, "{base} {r:?}: {tracking}");
            }
        }
    }
    assert!(fell_back >= 2, "the guard fell back in {fell_back} runs");
}

#[test]
fn compensators_designed_on_the_rigs_own_model_track_within_3_percent() {
    let _host = beside_others();
    let dir = tmp("own-model");
    let own = |t: &str| {
        t.replace(
            "model = \"purdue-avg-eq-6.2c\"",
            "model = \"plant\"                ",
        )
        .replace("adapt = true", "adapt = false")
    };
    for base in ["rths-sa-inverse.toml", "rths-sa-riac.toml"] {
        for r in RIGS {
            let model = rig(&dir, base, r, &own, "");
            let (code, err, _, tracking) = run(&model);
            println!("{base} on {r:?}: tracking {:.2} %", 100.0 * tracking);
            assert_eq!(code, 0, "{base} {r:?}: {err}");
            assert!(tracking <= 0.03, "{base} {r:?}: {tracking}");
        }
    }
}
