//! The seed's Ch. 6 study (issue 5) through `rths study`: RTHS (numerical
//! structure + perturbed Purdue actuator + damper model, adaptive inverse
//! tracking) against the virtual shake table on El Centro for POFF, PON and
//! SA (Table 6.1's criteria); the same study without compensation shows the
//! degradation.

use std::{
    path::{Path, PathBuf},
    process::Command,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `rths study` → criteria average per case from table.md.
fn study(rths_model: &Path, out: &Path) -> Vec<(String, f64)> {
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args([
            "study",
            "--records",
            "elcentro",
            "--duration",
            "10",
            "--rths",
        ])
        .arg(rths_model)
        .arg("--out")
        .arg(out)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    table
        .lines()
        .filter(|l| l.starts_with("| elcentro"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[2].to_string(), cells[6].parse().unwrap())
        })
        .collect()
}

#[test]
fn rths_with_adaptive_tracking_reproduces_the_shake_table() {
    let dir = std::env::temp_dir().join(format!("rths-study-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = root().join("configs/models/rths-sa-inverse.toml");
    let compensated = study(&model, &dir.join("inverse"));
    // The same RTHS without compensation.
    let text = std::fs::read_to_string(&model).unwrap();
    let a = text.find("[tracking]").unwrap();
    let b = a + text[a..].find("\n[").unwrap();
    let structures = root().join("configs/structures").canonicalize().unwrap();
    let none = format!("{}[tracking]\nkind = \"none\"\n{}", &text[..a], &text[b..]).replace(
        "file = \"../structures/",
        &format!("file = \"{}/", structures.display()),
    );
    let none_model = dir.join("rths-none.toml");
    std::fs::write(&none_model, none).unwrap();
    let uncompensated = study(&none_model, &dir.join("none"));
    assert_eq!(compensated.len(), 3);
    for ((case, e), (_, n)) in compensated.iter().zip(&uncompensated) {
        eprintln!("{case}: adaptive inverse {e:.3} %, no compensation {n:.2} %");
        assert!(*e <= 5.0, "{case}: {e} %");
        assert!(*n > 5.0 * e, "{case}: no compensation {n} % vs {e} %");
    }
    let names: Vec<&str> = compensated.iter().map(|(c, _)| c.as_str()).collect();
    assert_eq!(names, ["POFF", "PON", "SA"]);
    assert!(dir.join("inverse/elcentro-SA/report/index.html").exists());
}

/// A run that trips an interlock is reported as aborted, never as a result,
/// and the study exits 3.
#[test]
fn an_aborted_case_is_not_a_result() {
    let dir = std::env::temp_dir().join(format!("rths-study-abort-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(root().join("configs/models/rths-sa-inverse.toml")).unwrap();
    let structures = root().join("configs/structures").canonicalize().unwrap();
    let tight = text
        .replace(
            "file = \"../structures/",
            &format!("file = \"{}/", structures.display()),
        )
        .replace("stroke_m = 0.075", "stroke_m = 0.001");
    assert!(tight.contains("stroke_m = 0.001"));
    let model = dir.join("rths-tight.toml");
    std::fs::write(&model, tight).unwrap();
    let out = dir.join("study");
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args([
            "study",
            "--records",
            "elcentro",
            "--duration",
            "5",
            "--rths",
        ])
        .arg(&model)
        .arg("--out")
        .arg(&out)
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    let rows: Vec<&str> = table
        .lines()
        .filter(|l| l.starts_with("| elcentro"))
        .collect();
    assert_eq!(rows.len(), 3, "{table}");
    assert!(
        rows.iter()
            .all(|r| r.contains("aborted: ") && r.contains("stroke")),
        "{table}"
    );
}
