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

/// A temp folder for test `tag` and the text of a shipped model with its
/// structure reference made absolute.
fn shipped_model(name: &str, tag: &str) -> (PathBuf, String) {
    let dir = std::env::temp_dir().join(format!("rths-study-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let structures = root().join("configs/structures").canonicalize().unwrap();
    let text = std::fs::read_to_string(root().join(format!("configs/models/{name}.toml")))
        .unwrap()
        .replace(
            "file = \"../structures/",
            &format!("file = \"{}/", structures.display()),
        );
    (dir, text)
}

/// A model file's text with its `[tracking]` table replaced by `kind = "none"`.
fn without_tracking(text: &str) -> String {
    let a = text.find("[tracking]").unwrap();
    let b = a + text[a..].find("\n[").unwrap();
    format!("{}[tracking]\nkind = \"none\"\n{}", &text[..a], &text[b..])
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
    let (_, text) = shipped_model("rths-sa-inverse", "none");
    let none_model = dir.join("rths-none.toml");
    std::fs::write(&none_model, without_tracking(&text)).unwrap();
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

/// The RIAC class on the same perturbed actuator (designed on Eq. 6.2c,
/// driving ±20 % Eq. 6.2b): within 5 % of the shake table, and well below
/// its feed-forward alone, the fixed inverse, which the feedback corrects.
#[test]
fn rths_with_riac_tracking_reproduces_the_shake_table() {
    let (dir, text) = shipped_model("rths-sa-riac", "riac");
    let riac = study(
        &root().join("configs/models/rths-sa-riac.toml"),
        &dir.join("riac"),
    );
    let fixed_model = dir.join("rths-fixed-inverse.toml");
    let fixed_text = text.replace("kind = \"riac\"", "kind = \"inverse\"");
    assert_ne!(fixed_text, text);
    std::fs::write(&fixed_model, fixed_text).unwrap();
    let fixed = study(&fixed_model, &dir.join("fixed"));
    assert_eq!(riac.len(), 3);
    for ((case, e), (_, f)) in riac.iter().zip(&fixed) {
        eprintln!("{case}: RIAC {e:.3} %, fixed inverse alone {f:.3} %");
        assert!(*e <= 5.0, "{case}: {e} %");
        assert!(*f > 3.0 * e, "{case}: fixed inverse {f} % vs RIAC {e} %");
    }
}

/// A run that trips an interlock is reported as aborted, never as a result,
/// and the study exits 3.
#[test]
fn an_aborted_case_is_not_a_result() {
    let (dir, text) = shipped_model("rths-sa-inverse", "abort");
    let tight = text.replace("stroke_m = 0.075", "stroke_m = 0.001");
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

/// RTHS without compensation and 20 ms of extra actuator delay: the delayed
/// damper force feeds energy back into the structure, so the response keeps
/// growing after the strong motion has passed (x1's envelope over 10–12 s
/// exceeds the one over 5–7 s) until the velocity interlock stops the run
/// (exit 3). The rows before the trip are kept, but only as `.partial`: the
/// run is never presented as a result.
#[test]
fn an_uncompensated_delay_goes_unstable_and_is_aborted() {
    let (dir, text) = shipped_model("rths-sa", "unstable");
    let unstable =
        without_tracking(&text) + "\n[[effects]]\neffect = \"actuator_dynamics\"\ndelay_s = 0.02\n";
    let model = dir.join("rths-uncompensated-delay.toml");
    std::fs::write(&model, unstable).unwrap();
    let out = dir.join("run.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(["simulate", "--duration", "30", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(&out)
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("interlock") && err.contains("limits.velocity_m_s"),
        "{err}"
    );
    assert!(
        !out.exists(),
        "an aborted run must not leave {}",
        out.display()
    );
    let partial = std::fs::read_to_string(dir.join("run.csv.partial")).unwrap();
    let mut lines = partial.lines();
    let names: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (ti, xi) = (
        names.iter().position(|n| *n == "t").unwrap(),
        names.iter().position(|n| *n == "x1").unwrap(),
    );
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|c| c.parse().unwrap()).collect();
            (v[ti], v[xi])
        })
        .collect();
    let envelope = |a: f64, b: f64| {
        rows.iter()
            .filter(|(t, _)| (a..b).contains(t))
            .fold(0.0f64, |m, (_, x)| m.max(x.abs()))
    };
    let (early, late) = (envelope(5.0, 7.0), envelope(10.0, 12.0));
    println!(
        "x1 envelope: 5–7 s {:.2} mm, 10–12 s {:.2} mm",
        1e3 * early,
        1e3 * late
    );
    assert!(late > 1.5 * early, "no growth: {early} → {late}");
}

/// `launch/all-simulated.toml` with free ports, in `dir`.
fn launch_with_free_ports(dir: &Path) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join("launch/all-simulated.toml")).unwrap();
    for port in 47400..=47406 {
        let free = rths_tests::free_port();
        text = text.replace(&format!("127.0.0.1:{port}"), &format!("127.0.0.1:{free}"));
    }
    let p = dir.join("launch.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The rows of a study table (record, case, floors, average).
fn rows(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("table.md"))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("| elcentro"))
        .map(str::to_string)
        .collect()
}

/// The Ch. 6 study with every RTHS case run as a lockstep node graph over
/// Zenoh (six processes, the MCAP exported and compared) gives the same
/// table as the in-process study: lockstep is the in-process run.
#[test]
fn the_study_over_the_lockstep_graph_equals_the_in_process_study() {
    let (dir, _) = shipped_model("rths-sa-inverse", "graph");
    let launch = launch_with_free_ports(&dir);
    let study = |out: &Path, graph: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_rths"));
        c.args([
            "study",
            "--records",
            "elcentro",
            "--duration",
            "3",
            "--window",
            "1,3",
        ])
        .args(["--rths", "configs/models/rths-sa-inverse.toml", "--out"])
        .arg(out)
        .current_dir(root());
        if graph {
            c.arg("--graph").arg(&launch);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        rows(out)
    };
    let (in_process, graph) = (
        study(&dir.join("in-process"), false),
        study(&dir.join("graph"), true),
    );
    println!("{}\n{}", in_process.join("\n"), graph.join("\n"));
    assert_eq!(in_process.len(), 3);
    assert_eq!(in_process, graph);
    let log = dir.join("graph/elcentro-SA/graph/study-elcentro-SA.mcap");
    assert!(log.exists(), "no run log at {}", log.display());
}
