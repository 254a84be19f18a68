//! `rths compare`: Table 3.1 criteria between two runs.

use std::{
    path::{Path, PathBuf},
    process::Command,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rths(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

fn tmp(name: &str) -> String {
    let d = std::env::temp_dir().join(format!("rths-compare-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name).display().to_string()
}

fn simulate(model: &str, out: &str) {
    let o = rths(&[
        "simulate",
        "--model",
        &format!("configs/models/{model}.toml"),
        "--duration",
        "8",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn error(reference: &str, candidate: &str) -> f64 {
    let json = tmp("c.json");
    let o = rths(&[
        "compare", reference, candidate, "--window", "2,5", "--json", &json,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["floors"].as_array().unwrap().len(), 3);
    v["error"].as_f64().unwrap()
}

#[test]
fn criteria_order_the_model_differences() {
    let (poff, pon, sa, rsa) = (
        tmp("poff.csv"),
        tmp("pon.mcap"),
        tmp("sa.csv"),
        tmp("rths-sa.mcap"),
    );
    simulate("shake-table-poff", &poff);
    simulate("shake-table-pon", &pon);
    simulate("shake-table-sa", &sa);
    simulate("rths-sa", &rsa);
    // A run against itself: every criterion is zero.
    assert_eq!(error(&sa, &sa), 0.0);
    // The RTHS model (actuator + compensation + sensor noise) stays close to
    // the virtual shake table; passive-off vs passive-on differ a lot.
    let rths_vs_table = error(&sa, &rsa);
    let poff_vs_pon = error(&pon, &poff);
    println!("SA: RTHS vs shake table {rths_vs_table:.2} %; POFF vs PON {poff_vs_pon:.2} %");
    assert!(rths_vs_table > 0.0 && rths_vs_table < 5.0);
    assert!(poff_vs_pon > 4.0 * rths_vs_table);
}
