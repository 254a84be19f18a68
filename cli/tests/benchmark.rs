//! `rths benchmark` on the four cases of the RTHS benchmark control problem
//! (Silva et al. 2020): the sample PI + lead controller on the nominal
//! plant reproduces the paper's Table 3, and rths's inverse of the nominal
//! plant with PI feedback tracks to the sensor-noise floor, on the nominal
//! plant and on perturbed ones.

mod common;

use std::{path::PathBuf, process::Command};

use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `rths benchmark` of case `case` with `extra` arguments; its JSON.
fn benchmark(case: u32, extra: &[&str]) -> Value {
    let json = std::env::temp_dir().join(format!(
        "rths-benchmark-{}-{case}-{}.json",
        std::process::id(),
        extra.len()
    ));
    let model = format!("configs/benchmark/case-{case}.toml");
    let mut args = vec!["benchmark", "--model", &model, "--json"];
    let json_s = json.display().to_string();
    args.push(&json_s);
    args.extend_from_slice(extra);
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(&args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

const KEYS: [&str; 9] = ["J1_ms", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9"];

fn values(v: &Value) -> [f64; 9] {
    KEYS.map(|k| v[k].as_f64().unwrap_or_else(|| panic!("no {k} in {v}")))
}

/// Table 3 of the benchmark paper: the sample controller, nominal plant,
/// El Centro at 40 %.
const TABLE_3: [[f64; 9]; 4] = [
    [4.6, 10.4, 11.5, 36.1, 19.0, 32.3, 32.4, 14.8, 14.8],
    [4.6, 9.8, 11.1, 33.1, 17.1, 30.5, 30.5, 15.3, 15.2],
    [4.6, 9.1, 10.2, 49.9, 36.7, 49.8, 49.8, 35.5, 35.6],
    [4.6, 10.5, 11.3, 72.6, 35.2, 68.5, 68.7, 33.4, 33.3],
];

#[test]
fn the_sample_controller_reproduces_the_papers_table_3() {
    for (i, paper) in TABLE_3.iter().enumerate() {
        let got = values(&benchmark(i as u32 + 1, &[]));
        assert!(
            (got[0] - paper[0]).abs() <= 0.2,
            "case {}: J1 {} vs {}",
            i + 1,
            got[0],
            paper[0]
        );
        for j in 1..9 {
            assert!(
                (got[j] - paper[j]).abs() <= 0.6,
                "case {}: {} {:.2} vs the paper's {}",
                i + 1,
                KEYS[j],
                got[j],
                paper[j]
            );
        }
    }
}

#[test]
fn the_inverse_with_feedback_tracks_to_the_noise_floor_on_nominal_and_perturbed_plants() {
    let inverse = root().join("configs/benchmark/inverse.toml");
    let inverse = inverse.to_str().unwrap();
    for case in 1..=4 {
        let sample = values(&benchmark(case, &[]));
        let v = benchmark(
            case,
            &["--tracking", inverse, "--trials", "20", "--seed", "1"],
        );
        let got = values(&v);
        let floor = v["J2_noise_floor"].as_f64().unwrap();
        // J2 cannot fall below the LVDT noise (std 1.6e-5 m against the
        // desired displacement's): it must be within 0.2 points of it.
        assert!(
            got[1] >= floor - 0.05 && got[1] <= floor + 0.2,
            "case {case}: J2 {} vs floor {floor}",
            got[1]
        );
        assert!(got[0] <= 0.5, "case {case}: J1 {} ms", got[0]);
        for j in 3..9 {
            assert!(got[j] <= 8.0, "case {case}: {} {:.2}", KEYS[j], got[j]);
            assert!(
                got[j] < sample[j] / 4.0,
                "case {case}: {} not far below the sample's",
                KEYS[j]
            );
        }
        let trials = v["trials"].as_array().unwrap();
        assert_eq!(trials.len(), 20);
        for t in trials {
            assert_eq!(t["status"], "ok", "case {case}: {t}");
            // The plants differ: the drawn k_e is not the nominal.
            assert_ne!(t["plant"]["k_e"].as_f64(), Some(1.19e6));
        }
        let worst = values(&v["trials_worst"]);
        assert!(
            worst[0] <= 1.0 && worst[1] <= floor + 1.5,
            "case {case}: worst {worst:?}"
        );
        for j in 3..9 {
            assert!(
                worst[j] <= 10.0,
                "case {case}: worst {} {:.2}",
                KEYS[j],
                worst[j]
            );
        }
    }
}

/// The benchmark's report: J1–J9 of the nominal run on the card, as the
/// JSON has them, and the tracking, synchronization and floor plots drawn
/// in headless Chromium.
#[test]
fn the_benchmark_report_has_its_criteria_and_tracking_plots() {
    let dir = std::env::temp_dir().join(format!("rths-benchmark-{}-report", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let d = dir.display().to_string();
    let v = values(&benchmark(1, &["--report", &d]));
    let page = dir.join("index.html");
    let html = std::fs::read_to_string(&page).unwrap();
    for id in [
        "tracking",
        "synchronization",
        "tracking-error",
        "floor-1",
        "floor-2",
        "floor-3",
    ] {
        assert!(html.contains(&format!("id=\"{id}\"")), "no {id} plot");
    }
    // J2 on the card is the JSON's, to the card's two decimals.
    assert!(html.contains("<td>J2 [%]</td>"), "no J2 row");
    assert!(
        html.contains(&format!("<td>{:.2}</td>", v[1])),
        "J2 {:.2} not on the card",
        v[1]
    );
    assert!(html.contains("<td>J1 [ms]</td>"));
    let o = common::chromium(&["--dump-dom"], &page);
    let dom = String::from_utf8_lossy(&o.stdout);
    assert!(
        dom.contains("plots drawn: 6 of 6"),
        "the plots were not drawn"
    );
}
