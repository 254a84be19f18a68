//! The seed's Ch. 6 study in miniature (issue 5): RTHS (numerical structure +
//! perturbed Purdue actuator + damper model, adaptive inverse tracking)
//! against the virtual shake table (the full in-process model) on El Centro,
//! for POFF, PON and SA, compared with `rths compare` (Table 6.1's criteria);
//! the same without compensation shows the degradation.

use std::{
    path::{Path, PathBuf},
    process::Command,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rths(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The RTHS model with the shake-table model's controller and `tracking`.
fn variant(dir: &Path, name: &str, controller: &str, tracking: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/models/rths-sa-inverse.toml")).unwrap();
    let structures = root().join("configs/structures").canonicalize().unwrap();
    let text = text.replace(
        "file = \"../structures/",
        &format!("file = \"{}/", structures.display()),
    );
    let head = text.split("[controller]").next().unwrap();
    let tail = text.split("[controller]").nth(1).unwrap();
    let tail = &tail[tail.find("\n[").unwrap()..];
    let text = format!("{head}{controller}\n{tail}");
    let a = text.find("[tracking]").unwrap();
    let b = a + text[a..].find("\n[").unwrap();
    let text = format!("{}{tracking}\n{}", &text[..a], &text[b..]);
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn criteria_average(reference: &Path, candidate: &Path) -> f64 {
    let json = candidate.with_extension("json");
    rths(&[
        "compare",
        reference.to_str().unwrap(),
        candidate.to_str().unwrap(),
        "--window",
        "2,5",
        "--json",
        json.to_str().unwrap(),
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    v["error"].as_f64().unwrap()
}

#[test]
fn rths_with_adaptive_tracking_reproduces_the_shake_table() {
    let dir = std::env::temp_dir().join(format!("rths-study-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sa = "[controller]\nkind = \"clipped-optimal\"\nv_max_V = 1.7\nq_accel = 23000.0\nr_force = 1.0\nprocess_noise = 1.0\naccel_noise = 0.02\ndisplacement_noise = 5.5556e-8";
    let inverse = "[tracking]\nkind = \"inverse\"\nmodel = \"purdue-avg-eq-6.2c\"\nadapt = true";
    let none = "[tracking]\nkind = \"none\"";
    let mut table = String::new();
    for (case, table_model, controller) in [
        (
            "POFF",
            "shake-table-poff",
            "[controller]\nkind = \"passive\"\nvoltage_V = 0.0",
        ),
        (
            "PON",
            "shake-table-pon",
            "[controller]\nkind = \"passive\"\nvoltage_V = 1.7",
        ),
        ("SA", "shake-table-sa", sa),
    ] {
        let reference = dir.join(format!("{table_model}.csv"));
        let model = format!("configs/models/{table_model}.toml");
        rths(&[
            "simulate",
            "--model",
            &model,
            "--duration",
            "10",
            "--out",
            reference.to_str().unwrap(),
        ]);
        let mut errors = Vec::new();
        for (label, tracking) in [("inverse", inverse), ("none", none)] {
            let m = variant(&dir, &format!("{case}-{label}.toml"), controller, tracking);
            let out = dir.join(format!("{case}-{label}.csv"));
            rths(&[
                "simulate",
                "--model",
                m.to_str().unwrap(),
                "--duration",
                "10",
                "--out",
                out.to_str().unwrap(),
            ]);
            errors.push(criteria_average(&reference, &out));
        }
        table.push_str(&format!(
            "{case}: adaptive inverse {:.3} %, no compensation {:.2} %\n",
            errors[0], errors[1]
        ));
        assert!(errors[0] <= 5.0, "{case}: {errors:?}");
        assert!(errors[1] > 5.0 * errors[0], "{case}: {errors:?}");
    }
    eprintln!("{table}");
}
