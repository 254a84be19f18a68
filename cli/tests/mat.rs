//! MATLAB exports (issue 34): `rths simulate --out run.mat` and `rths log
//! export --format mat` read back by an independent reader (scipy's
//! `loadmat`) equal to the CSV of the same run, value for value; MAT-files
//! written by another writer (scipy's `savemat`, compressed as MATLAB's
//! `-v7`) read by `compare` and `diagnose` as the CSV is; bad files named,
//! exit 2.

mod common;

use std::{
    path::{Path, PathBuf},
    process::Command,
};

use common::{rths, run, s};

fn dir(name: &str) -> PathBuf {
    common::dir("mat", name)
}

/// Runs a Python script (numpy and scipy; `.ci/run` installs them) and
/// returns what it printed.
fn python(script: &str) -> String {
    let out = Command::new("python3")
        .args(["-c", script])
        .output()
        .expect("python3 (with numpy and scipy: .ci/run installs them)");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Checks with scipy that every CSV column is an N×1 double variable of the
/// MAT-file with the same values, bit for bit, and prints the metadata.
fn same_as_csv(mat: &Path, csv: &Path) -> String {
    python(&format!(
        r#"
import numpy as np, scipy.io as sio
m = sio.loadmat({mat:?})
c = np.genfromtxt({csv:?}, delimiter=",", names=True)
for n in c.dtype.names:
    v = m[n]
    assert v.shape == (len(c), 1), (n, v.shape)
    assert v.dtype == np.float64, (n, v.dtype)
    assert np.array_equal(v[:, 0], c[n]), n
meta = m["rths"][0, 0]
cols = str(meta["columns"][0])
assert cols.split(",") == list(c.dtype.names), cols
units = meta["units"][0, 0]
print("rows", len(c), "columns", len(c.dtype.names))
print("fs_hz", float(meta["fs_hz"][0, 0]))
print("units", ",".join(str(units[n][0]) for n in c.dtype.names))
"#,
        mat = s(mat),
        csv = s(csv)
    ))
}

#[test]
fn simulate_writes_a_mat_file_scipy_reads_as_the_csv() {
    let d = dir("simulate");
    let (mat, csv) = (d.join("run.mat"), d.join("run.csv"));
    let model = "configs/models/shake-table-sa.toml";
    rths(&[
        "simulate",
        "--model",
        model,
        "--duration",
        "5",
        "--out",
        s(&mat),
    ]);
    rths(&[
        "simulate",
        "--model",
        model,
        "--duration",
        "5",
        "--out",
        s(&csv),
    ]);
    let seen = same_as_csv(&mat, &csv);
    assert!(seen.contains("rows 25001"), "{seen}");
    assert!(seen.contains("fs_hz 5000.0"), "{seen}");
    // t, ag, x1…x3, v1…v3, a1…a3, fd, xd, v_cmd with their SI units.
    assert!(
        seen.contains("units s,m/s²,m,m,m,m/s,m/s,m/s,m/s²,m/s²,m/s²,N,m,V"),
        "{seen}"
    );
    // rths reads its own MAT-file as the CSV: the comparison is exact.
    let d2 = d.join("cmp.json");
    rths(&["compare", s(&mat), s(&csv), "--json", s(&d2)]);
    let cmp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&d2).unwrap()).unwrap();
    let floors = cmp["floors"].as_array().expect("criteria per floor");
    assert_eq!(floors.len(), 3, "{cmp}");
    assert!(
        floors.iter().all(|f| f["J1"].as_f64() == Some(0.0)),
        "{cmp}"
    );
    assert_eq!(cmp["error"].as_f64(), Some(0.0), "{cmp}");
}

#[test]
fn a_run_log_exports_to_mat_as_to_csv() {
    let d = dir("export");
    rths(&[
        "launch",
        "launch/all-simulated.toml",
        "--mode",
        "lockstep",
        "--duration",
        "2",
        "--out",
        s(&d),
        "--run",
        "matexport",
        "--no-live",
    ]);
    let log = d.join("matexport.mcap");
    let (mat, csv) = (d.join("run.mat"), d.join("run.csv"));
    rths(&[
        "log",
        "export",
        s(&log),
        "--format",
        "mat",
        "--out",
        s(&mat),
    ]);
    rths(&["log", "export", s(&log), "--csv", "--out", s(&csv)]);
    let seen = same_as_csv(&mat, &csv);
    assert!(seen.contains("fs_hz 5000.0"), "{seen}");
    // A .mat name alone picks the format; standard output cannot take it.
    let by_name = d.join("by-name.mat");
    rths(&["log", "export", s(&log), "--out", s(&by_name)]);
    assert_eq!(
        std::fs::read(&by_name).unwrap(),
        std::fs::read(&mat).unwrap()
    );
    let out = run(&["log", "export", s(&log), "--format", "mat"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
}

#[test]
fn mat_files_of_another_writer_are_read_by_compare_and_diagnose() {
    let d = dir("scipy");
    let csv = d.join("measured.csv");
    let model = "configs/models/shake-table-sa.toml";
    rths(&[
        "simulate",
        "--model",
        model,
        "--duration",
        "8",
        "--out",
        s(&csv),
    ]);
    // A DAQ-like export: compressed (MATLAB's -v7), 1×N rows rather than
    // N×1 columns, single-precision channel added, a scalar and a string
    // beside the channels.
    let mat = d.join("measured.mat");
    python(&format!(
        r#"
import numpy as np, scipy.io as sio
c = np.genfromtxt({csv:?}, delimiter=",", names=True)
v = {{n: c[n].reshape(1, -1) for n in c.dtype.names}}
v["fs"] = 5000.0
v["operator"] = "lab A"
v["strain"] = c["x1"].astype(np.float32)
sio.savemat({mat:?}, v, do_compression=True, oned_as="row")
"#,
        csv = s(&csv),
        mat = s(&mat)
    ));
    let other = d.join("other.csv");
    let uncontrolled = "configs/models/uncontrolled.toml";
    rths(&[
        "simulate",
        "--model",
        uncontrolled,
        "--duration",
        "8",
        "--out",
        s(&other),
    ]);
    let (a, b) = (d.join("a.json"), d.join("b.json"));
    rths(&["compare", s(&csv), s(&other), "--json", s(&a)]);
    rths(&["compare", s(&mat), s(&other), "--json", s(&b)]);
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    assert!(read(&a)["error"].as_f64().unwrap() > 1.0, "{}", read(&a));
    assert_eq!(read(&a)["floors"], read(&b)["floors"]);
    assert_eq!(read(&a)["error"], read(&b)["error"]);
    let (da, db) = (d.join("da.json"), d.join("db.json"));
    rths(&[
        "diagnose",
        s(&csv),
        "--model",
        model,
        "--no-history",
        "--json",
        s(&da),
    ]);
    rths(&[
        "diagnose",
        s(&mat),
        "--model",
        model,
        "--no-history",
        "--json",
        s(&db),
    ]);
    assert_eq!(read(&da)["verdict"], read(&db)["verdict"]);
    assert_eq!(read(&da)["baseline_error"], read(&db)["baseline_error"]);
}

#[test]
fn bad_mat_files_are_named_and_exit_2() {
    let d = dir("bad");
    let mat = d.join("good.mat");
    rths(&[
        "simulate",
        "--model",
        "configs/models/uncontrolled.toml",
        "--duration",
        "1",
        "--out",
        s(&mat),
    ]);
    let bytes = std::fs::read(&mat).unwrap();
    let cut = d.join("cut.mat");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let v73 = d.join("v73.mat");
    let mut h = bytes[..128].to_vec();
    h[124..126].copy_from_slice(&0x0200u16.to_le_bytes());
    std::fs::write(&v73, h).unwrap();
    let matrix = d.join("matrix.mat");
    python(&format!(
        "import numpy as np, scipy.io as sio; sio.savemat({:?}, {{'t': np.arange(10.0), 'data': np.ones((10, 3))}})",
        s(&matrix)
    ));
    let nan = d.join("nan.mat");
    python(&format!(
        "import numpy as np, scipy.io as sio; x = np.zeros(10); x[4] = np.nan; sio.savemat({:?}, {{'t': np.arange(10.0) / 100, 'x1': x}})",
        s(&nan)
    ));
    for (file, says) in [
        (&cut, "not a readable MAT-file"),
        (&v73, "v7.3"),
        (&matrix, "variable data"),
        (&nan, "variable x1: row 5"),
    ] {
        let out = run(&["compare", s(file), s(&mat)]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", file.display());
        assert!(
            err.contains(s(file)) && err.contains(says) && !err.contains("panicked"),
            "{}: {err}",
            file.display()
        );
    }
}
