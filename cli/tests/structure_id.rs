//! Structure identification end to end (seed Ch. 3): `rths update
//! structure` against the seed's Eq. 3.40, and `rths synth --hammer-test`
//! or a white-noise shake-table test of a known truth → `rths identify
//! structure` → the truth's modes, its FRFs (zeros included) and its El
//! Centro response recovered, MCK closer than CK, and `rths diagnose` of
//! the truth's shake-table data against the identified model finding
//! nothing missing.

use std::{
    path::{Path, PathBuf},
    process::Command,
};

use rths_models::{config::StructureFile, structure::Structure};
use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `rths args…` from the project root; must succeed; its output.
fn rths(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{args:?}: {out}");
    out
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rths-structure-id-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn structure(path: &Path) -> Structure {
    let text = std::fs::read_to_string(path).unwrap();
    StructureFile::from_toml(&text, p(path))
        .and_then(|f| f.structure(p(path)))
        .unwrap()
}

/// The truth: not the baseline. A non-diagonal mass, damping that is not
/// proportional (a dashpot at the first story), story stiffnesses +10 %,
/// −10 %, +5 % of the baseline's 611.1 kN/m.
const TRUTH: &str = r#"
name = "truth"
source = "identification test"
symmetrize = false
mass_unit = "kg"
damping_unit = "N*s/m"
stiffness_unit = "kN/m"
mass = [[410.0, 5.0, 0.0], [5.0, 350.0, 6.0], [0.0, 6.0, 340.0]]
damping = [[250.0, -40.0, 0.0], [-40.0, 90.0, -30.0], [0.0, -30.0, 60.0]]
stiffness = [[1222.2, -550.0, 0.0], [-550.0, 1191.7, -641.7], [0.0, -641.7, 641.7]]
"#;

/// `configs/models/uncontrolled.toml` with the structure `structure`.
fn model_with(dir: &Path, name: &str, structure: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/models/uncontrolled.toml"))
        .unwrap()
        .replace(
            "file = \"../structures/mck-eq-3.41.toml\"",
            &format!("file = {:?}", p(structure)),
        );
    let m = dir.join(name);
    std::fs::write(&m, text).unwrap();
    m
}

/// RMS over floors, hit floors and 0.5–20 Hz of the difference of
/// log-magnitudes [dB] between `a`'s and `b`'s force → acceleration FRFs:
/// peaks and zeros alike.
fn frf_error_db(a: &Structure, b: &Structure) -> f64 {
    let (mut sum, mut n) = (0.0, 0);
    for floor in 0..3 {
        let (sa, sb) = (
            a.state_space_with_force_at(floor).unwrap(),
            b.state_space_with_force_at(floor).unwrap(),
        );
        for k in 0..=780 {
            let f = 0.5 + k as f64 * 0.025;
            let (ha, hb) = (
                sa.frequency_response(f).unwrap(),
                sb.frequency_response(f).unwrap(),
            );
            for out in 0..3 {
                let (x, y) = (ha[(6 + out, 0)].norm(), hb[(6 + out, 0)].norm());
                sum += (20.0 * (x / y).log10()).powi(2);
                n += 1;
            }
        }
    }
    (sum / n as f64).sqrt()
}

/// The criteria average [%] of `model`'s El Centro response against the
/// truth's (`rths simulate` of each, `rths compare`).
fn el_centro_error(dir: &Path, truth_model: &Path, model: &Path, tag: &str) -> f64 {
    let (a, b, json) = (
        dir.join(format!("truth-{tag}.csv")),
        dir.join(format!("model-{tag}.csv")),
        dir.join(format!("compare-{tag}.json")),
    );
    rths(&["simulate", "--model", p(truth_model), "--out", p(&a)]);
    rths(&["simulate", "--model", p(model), "--out", p(&b)]);
    rths(&["compare", p(&a), p(&b), "--json", p(&json)]);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    v["error"].as_f64().unwrap()
}

/// Frequencies within 0.5 %, damping within 15 %, EMAC above 0.95.
fn assert_modes(json: &Path, truth: &Structure, f_tol: f64, zeta_tol: f64) {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let modes = v["modes"].as_array().unwrap();
    let true_modes = truth.modes().unwrap();
    assert_eq!(modes.len(), 3);
    for (m, t) in modes.iter().zip(&true_modes) {
        let (f, z, emac) = (
            m["frequency_hz"].as_f64().unwrap(),
            m["damping"].as_f64().unwrap(),
            m["emac"].as_f64().unwrap(),
        );
        println!(
            "identified {f:.4} Hz ζ {:.3} % EMAC {emac:.3}; truth {:.4} Hz ζ {:.3} %",
            z * 100.0,
            t.frequency_hz,
            t.damping_ratio * 100.0
        );
        assert!(
            (f - t.frequency_hz).abs() <= f_tol * t.frequency_hz,
            "{f} vs {}",
            t.frequency_hz
        );
        assert!(
            (z - t.damping_ratio).abs() <= zeta_tol * t.damping_ratio,
            "ζ {z} vs {}",
            t.damping_ratio
        );
        assert!(emac > 0.95, "EMAC {emac}");
    }
}

/// The seed oracle through the command: CK of the baseline with the
/// seed's ERA frequencies gives Eq. 3.40's stiffness within 1 %.
#[test]
fn update_structure_ck_of_the_baseline_gives_eq_3_40() {
    let dir = tmp("update");
    let out = dir.join("ck.toml");
    rths(&[
        "update",
        "structure",
        "--structure",
        "configs/structures/baseline-eq-3.39.toml",
        "--frequencies",
        "2.88,8.10,12.34",
        "--damping",
        "0.0057,0.0021,0.0015",
        "--method",
        "ck",
        "--out",
        p(&out),
    ]);
    let (ck, seed) = (structure(&out), Structure::ck_eq_3_40());
    for i in 0..3 {
        for j in 0..3 {
            if seed.k[(i, j)].abs() > 0.05 * seed.k[(i, i)] {
                let e = (ck.k[(i, j)] - seed.k[(i, j)]).abs() / seed.k[(i, j)].abs();
                assert!(
                    e < 0.01,
                    "K[{i}][{j}] {} vs {}",
                    ck.k[(i, j)],
                    seed.k[(i, j)]
                );
            }
        }
    }
    let f: Vec<f64> = ck.modes().unwrap().iter().map(|m| m.frequency_hz).collect();
    for (a, b) in f.iter().zip([2.88, 8.10, 12.34]) {
        assert!((a - b).abs() < 0.005, "{f:?}");
    }
}

#[test]
fn hammer_tests_of_a_known_truth_give_its_modes_frfs_and_response() {
    let dir = tmp("hammer");
    let truth_file = dir.join("truth.toml");
    std::fs::write(&truth_file, TRUTH).unwrap();
    let truth_model = model_with(&dir, "truth-model.toml", &truth_file);
    let data = dir.join("hammer.csv");
    rths(&[
        "synth",
        "--hammer-test",
        "--model",
        p(&truth_model),
        "--hits",
        "10",
        "--noise",
        "0.02",
        "--out",
        p(&data),
    ]);
    let (ck_file, mck_file, json) = (
        dir.join("ck.toml"),
        dir.join("mck.toml"),
        dir.join("id.json"),
    );
    for (method, out) in [("ck", &ck_file), ("mck", &mck_file)] {
        let text = rths(&[
            "identify",
            "structure",
            p(&data),
            "--structure",
            "configs/structures/baseline-eq-3.39.toml",
            "--method",
            method,
            "--out",
            p(out),
            "--json",
            p(&json),
            "--report",
            p(&dir.join("report")),
        ]);
        println!("{text}");
    }
    let truth = structure(&truth_file);
    assert_modes(&json, &truth, 0.005, 0.15);
    let (ck, mck) = (structure(&ck_file), structure(&mck_file));
    let baseline = Structure::baseline_eq_3_39();
    let (e_base, e_ck, e_mck) = (
        frf_error_db(&baseline, &truth),
        frf_error_db(&ck, &truth),
        frf_error_db(&mck, &truth),
    );
    println!(
        "FRF error against the truth, 0.5–20 Hz: baseline {e_base:.2} dB, CK {e_ck:.2} dB, MCK {e_mck:.2} dB"
    );
    assert!(e_mck < 0.5 * e_ck, "MCK {e_mck:.2} dB vs CK {e_ck:.2} dB");
    assert!(e_mck < 2.0, "MCK {e_mck:.2} dB");
    // The report has every FRF and the stabilization diagram.
    let html = std::fs::read_to_string(dir.join("report/index.html")).unwrap();
    for id in ["frf-3-3", "phase-3-3", "shapes", "stabilization"] {
        assert!(html.contains(&format!("id=\"{id}\"")), "no {id} plot");
    }
    assert!(
        html.contains("mode 1 frequency [Hz]"),
        "no modes on the card"
    );

    let mck_model = model_with(&dir, "mck-model.toml", &mck_file);
    let err = el_centro_error(&dir, &truth_model, &mck_model, "hammer");
    let base_model = model_with(
        &dir,
        "base-model.toml",
        &root().join("configs/structures/baseline-eq-3.39.toml"),
    );
    let err_base = el_centro_error(&dir, &truth_model, &base_model, "baseline");
    println!("El Centro against the truth: MCK {err:.2} %, baseline {err_base:.2} %");
    assert!(
        err <= 2.0,
        "MCK's El Centro response is {err:.2} % off the truth's"
    );

    // The validation loop: the truth's shake-table data against the
    // identified model leaves nothing to find.
    let shake = dir.join("shake.csv");
    rths(&[
        "synth",
        "--model",
        p(&truth_model),
        "--noise",
        "0.01",
        "--out",
        p(&shake),
    ]);
    let diag = dir.join("diagnose.json");
    rths(&[
        "diagnose",
        p(&shake),
        "--model",
        p(&mck_model),
        "--json",
        p(&diag),
        "--no-history",
    ]);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&diag).unwrap()).unwrap();
    println!("diagnose: {} — {}", v["verdict"], v["explanation"]);
    assert_eq!(v["verdict"], "none", "{}", v["explanation"]);
}

/// A white-noise shake-table test of the truth (300 s): the
/// ground-to-floor FRFs by Welch give the modes, looser in damping, whose
/// FRF the Hann window's leakage widens.
#[test]
fn a_white_noise_shake_table_test_of_a_known_truth_gives_its_modes() {
    let dir = tmp("base");
    let truth_file = dir.join("truth.toml");
    std::fs::write(&truth_file, TRUTH).unwrap();
    let truth_model = model_with(&dir, "truth-model.toml", &truth_file);
    // White noise, uniform, 300 s sampled at 200 Hz (flat to 100 Hz; the
    // model's rate interpolates it).
    let record = dir.join("white.csv");
    let mut text = String::from("t,a\n");
    let mut state: u64 = 7;
    for i in 0..60_000 {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let u = (state >> 11) as f64 / (1u64 << 53) as f64;
        text.push_str(&format!("{},{}\n", i as f64 / 200.0, (u - 0.5) * 0.2));
    }
    std::fs::write(&record, text).unwrap();
    let shake_model = dir.join("white-noise-model.toml");
    let m = std::fs::read_to_string(&truth_model)
        .unwrap()
        .replace(
            "record = \"elcentro\"",
            &format!("record = {:?}\nunits = \"m/s^2\"", p(&record)),
        )
        .replace("scale = 0.5", "scale = 1.0");
    std::fs::write(&shake_model, m).unwrap();
    let data = dir.join("base.csv");
    rths(&[
        "synth",
        "--model",
        p(&shake_model),
        "--noise",
        "0.02",
        "--out",
        p(&data),
    ]);
    let (mck_file, json) = (dir.join("mck.toml"), dir.join("id.json"));
    let text = rths(&[
        "identify",
        "structure",
        p(&data),
        "--structure",
        "configs/structures/baseline-eq-3.39.toml",
        "--out",
        p(&mck_file),
        "--json",
        p(&json),
    ]);
    println!("{text}");
    let truth = structure(&truth_file);
    assert_modes(&json, &truth, 0.005, 0.5);
    let e_mck = frf_error_db(&structure(&mck_file), &truth);
    println!("FRF error against the truth, 0.5–20 Hz: MCK {e_mck:.2} dB");
    assert!(e_mck < 3.0, "MCK {e_mck:.2} dB");
}

/// The seed records one run per contact point (Sec. 3.2): a file of hits
/// at floor 1, one at floor 2, one at floor 3. The three files combine
/// into one multi-reference FRF set and identify as the same hits in one
/// file do (to 0.01 % in frequency and damping); a file of another rate is
/// refused, naming it.
#[test]
fn hammer_runs_one_file_per_contact_point_identify_as_one_file() {
    let dir = tmp("per-floor");
    let truth_file = dir.join("truth.toml");
    std::fs::write(&truth_file, TRUTH).unwrap();
    let truth_model = model_with(&dir, "truth-model.toml", &truth_file);
    let (rate, hits, spacing) = (1000usize, 3usize, 16usize);
    let all = dir.join("all.csv");
    rths(&[
        "synth",
        "--hammer-test",
        "--model",
        p(&truth_model),
        "--rate",
        &rate.to_string(),
        "--hits",
        &hits.to_string(),
        "--hit-spacing",
        &spacing.to_string(),
        "--noise",
        "0.02",
        "--out",
        p(&all),
    ]);
    // The hits of floor j are rows lead + (j·hits + h)·per_hit: floor j's
    // file holds the second before its first hit up to the next floor's.
    let text = std::fs::read_to_string(&all).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let rows: Vec<&str> = lines.collect();
    let (lead, per_hit) = (rate, spacing * rate);
    let mut files = Vec::new();
    for j in 0..3 {
        let start = j * hits * per_hit;
        let end = (start + lead + hits * per_hit).min(rows.len());
        let f = dir.join(format!("floor{}.csv", j + 1));
        std::fs::write(&f, format!("{header}\n{}\n", rows[start..end].join("\n"))).unwrap();
        files.push(f);
    }
    let identify = |data: &[&Path], tag: &str| -> Value {
        let json = dir.join(format!("{tag}.json"));
        let mut args = vec!["identify", "structure"];
        args.extend(data.iter().map(|d| p(d)));
        let out = dir.join(format!("{tag}.toml"));
        args.extend([
            "--structure",
            "configs/structures/baseline-eq-3.39.toml",
            "--out",
            p(&out),
            "--json",
            p(&json),
        ]);
        rths(&args);
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    };
    let one = identify(&[&all], "one");
    // The same test as a DAQ's MATLAB export (scipy's savemat, compressed
    // as MATLAB's -v7): the same modes, value for value.
    let mat = dir.join("all.mat");
    let script = format!(
        "import numpy as np, scipy.io as sio; c = np.genfromtxt({:?}, delimiter=',', names=True); \
         sio.savemat({:?}, {{n: c[n] for n in c.dtype.names}}, do_compression=True)",
        p(&all),
        p(&mat)
    );
    let o = std::process::Command::new("python3")
        .args(["-c", &script])
        .output()
        .expect("python3 with numpy and scipy (.ci/run installs them)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let from_mat = identify(&[&mat], "mat");
    assert_eq!(from_mat["modes"], one["modes"], "the MAT-file's modes");
    let three = identify(
        &files.iter().map(PathBuf::as_path).collect::<Vec<_>>(),
        "three",
    );
    assert_modes(
        &dir.join("three.json"),
        &structure(&truth_file),
        0.005,
        0.15,
    );
    for (a, b) in one["modes"]
        .as_array()
        .unwrap()
        .iter()
        .zip(three["modes"].as_array().unwrap())
    {
        for key in ["frequency_hz", "damping"] {
            let (x, y) = (a[key].as_f64().unwrap(), b[key].as_f64().unwrap());
            assert!(
                (x / y - 1.0).abs() < 1e-4,
                "{key}: one file {x}, three files {y}"
            );
        }
    }
    // Another rate is a real mismatch.
    let slow = dir.join("slow.csv");
    let resampled: Vec<String> = std::fs::read_to_string(&files[2])
        .unwrap()
        .lines()
        .enumerate()
        .filter(|(i, _)| *i == 0 || i % 2 == 1)
        .map(|(_, l)| l.to_string())
        .collect();
    std::fs::write(&slow, resampled.join("\n")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(["identify", "structure", p(&files[0]), p(&slow)])
        .args(["--structure", "configs/structures/baseline-eq-3.39.toml"])
        .args(["--out", p(&dir.join("bad.toml"))])
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("hammer test 2") && err.contains("Hz"), "{err}");
}
