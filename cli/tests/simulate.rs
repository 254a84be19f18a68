//! `rths simulate` end to end: the seed's pure-simulation study on El Centro,
//! the CSV/MCAP round trip, and bad input (exit 2 naming file and field).

use std::{
    path::{Path, PathBuf},
    process::{Command, Output},
};

use rths_models::{
    config::{ModelFile, StructureFile},
    ground_motion,
    sim::{Sample, Simulation},
};
use rths_recording::table::{Table, read_csv, read_mcap};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rths(args: &[&str]) -> Output {
    rths_env(args, &[])
}

fn rths_env(args: &[&str], env: &[(&str, &Path)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rths"));
    c.args(args).current_dir(root());
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run rths")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rths-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn simulate(model: &str, out: &Path, extra: &[&str]) -> Table {
    let model = format!("configs/models/{model}.toml");
    let out_s = out.to_str().unwrap();
    let mut args = vec!["simulate", "--model", &model, "--out", out_s];
    args.extend_from_slice(extra);
    let o = rths(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(out).unwrap();
    if out_s.ends_with(".mcap") {
        read_mcap(&bytes, None, out_s).unwrap()
    } else {
        read_csv(std::str::from_utf8(&bytes).unwrap(), out_s).unwrap()
    }
}

fn peak(t: &Table, c: &str) -> f64 {
    t.column(c).unwrap().iter().fold(0.0, |m, v| m.max(v.abs()))
}

#[test]
fn el_centro_50_percent_study_orders_the_control_cases() {
    let mut peaks = Vec::new();
    for m in [
        "uncontrolled",
        "shake-table-poff",
        "shake-table-pon",
        "shake-table-sa",
    ] {
        let t = simulate(m, &tmp(&format!("{m}.csv")), &[]);
        assert_eq!(t.names, Sample::COLUMNS);
        // The whole bundled record (31.18 s) at 5 kHz.
        assert_eq!(t.rows(), 155_901);
        // The run is driven by El Centro at 50 %: PGA 0.5 · 0.3188 g (after
        // resampling and baseline correction, within 2 %).
        let pga = peak(&t, "ag") / ground_motion::G;
        assert!((pga - 0.1594).abs() < 0.02 * 0.1594, "PGA {pga} g");
        println!(
            "{m}: peak x1 {:.3} mm, x3 {:.3} mm, a3 {:.3} m/s², fd {:.1} N",
            peak(&t, "x1") * 1e3,
            peak(&t, "x3") * 1e3,
            peak(&t, "a3"),
            peak(&t, "fd")
        );
        peaks.push((peak(&t, "x1"), peak(&t, "a3"), peak(&t, "fd")));
    }
    let [unc, poff, pon, sa] = [peaks[0], peaks[1], peaks[2], peaks[3]];
    assert!(
        pon.0 < poff.0 && poff.0 < unc.0,
        "peak x1: PON {} POFF {} UNC {}",
        pon.0,
        poff.0,
        unc.0
    );
    assert!(sa.1 < unc.1, "peak a3: SA {} UNC {}", sa.1, unc.1);
    assert_eq!(unc.2, 0.0);
    // Damper force stays in the range the Spencer model gives at these
    // velocities (Table 4.1 damper: ~140 N at 0 V, ~330 N at 1.7 V for 5 mm/2.9 Hz).
    assert!(poff.2 > 50.0 && poff.2 < 300.0 && pon.2 > poff.2 && pon.2 < 800.0);
}

/// The same run in process, through the library.
fn in_process(model: &str, seconds: f64) -> Vec<[f64; 14]> {
    let dir = root().join("configs/models");
    let file = ModelFile::from_toml(
        &std::fs::read_to_string(dir.join(format!("{model}.toml"))).unwrap(),
        model,
    )
    .unwrap();
    let sfile = dir.join(&file.structure.file);
    let s = StructureFile::from_toml(&std::fs::read_to_string(&sfile).unwrap(), "s")
        .unwrap()
        .structure("s")
        .unwrap();
    let rec = ground_motion::elcentro()
        .scaled(0.5)
        .unwrap()
        .resampled(5000.0)
        .unwrap()
        .baseline_corrected();
    let mut sim = Simulation::from_model(&file, &s).unwrap();
    let n = (seconds * 5000.0).round() as usize + 1;
    rec.accel[..n]
        .iter()
        .map(|&a| sim.step(a).unwrap().values())
        .collect()
}

#[test]
fn csv_and_mcap_read_back_to_the_same_numbers() {
    let want = in_process("shake-table-sa", 8.0);
    for ext in ["csv", "mcap"] {
        let t = simulate(
            "shake-table-sa",
            &tmp(&format!("rt.{ext}")),
            &["--duration", "8"],
        );
        assert_eq!(t.rows(), want.len(), "{ext}");
        for (i, row) in want.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert_eq!(
                    t.columns[j][i].to_bits(),
                    v.to_bits(),
                    "{ext} row {i} column {}",
                    t.names[j]
                );
            }
        }
    }
}

fn fails_with(args: &[&str], code: i32, needles: &[&str]) {
    fails_with_env(args, &[], code, needles)
}

fn fails_with_env(args: &[&str], env: &[(&str, &Path)], code: i32, needles: &[&str]) {
    let o = rths_env(args, env);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "args {args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "args {args:?}: {err:?} lacks {n:?}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

/// Writes a variant of a shipped model into a temp dir beside copies of the
/// structure files, so relative references still resolve.
fn variant(name: &str, base: &str, edit: impl Fn(String) -> String) -> String {
    let dir = tmp(&format!("variant-{name}/models"));
    std::fs::create_dir_all(&dir).unwrap();
    let sdir = dir.join("../structures");
    std::fs::create_dir_all(&sdir).unwrap();
    let f = "mck-eq-3.41.toml";
    std::fs::copy(root().join("configs/structures").join(f), sdir.join(f)).unwrap();
    let text = std::fs::read_to_string(root().join(format!("configs/models/{base}.toml"))).unwrap();
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, edit(text)).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn bad_input_exits_2_naming_file_and_field() {
    // Missing field.
    let m = variant("missing", "shake-table-poff", |t| {
        t.replace("rate_hz = 5000.0", "")
    });
    fails_with(
        &["simulate", "--model", &m],
        2,
        &["missing.toml", "rate_hz"],
    );
    // Wrong unit in a structure file.
    let m = variant("unit", "shake-table-poff", |t| t);
    let sfile = Path::new(&m)
        .parent()
        .unwrap()
        .join("../structures/mck-eq-3.41.toml");
    let s = std::fs::read_to_string(&sfile)
        .unwrap()
        .replace("\"kN/m\"", "\"furlong\"");
    std::fs::write(&sfile, s).unwrap();
    fails_with(
        &["simulate", "--model", &m],
        2,
        &["mck-eq-3.41.toml", "stiffness_unit", "furlong"],
    );
    // NaN in a record.
    let rec = tmp("nan.csv");
    std::fs::write(&rec, "t,a\n0,0\n0.01,0.1\n0.02,nan\n").unwrap();
    let poff = "configs/models/shake-table-poff.toml";
    fails_with(
        &[
            "simulate",
            "--model",
            poff,
            "--record",
            rec.to_str().unwrap(),
            "--units",
            "g",
        ],
        2,
        &["nan.csv:4", "non-finite"],
    );
    // A two-column record without its unit, and with an unknown unit.
    fails_with(
        &[
            "simulate",
            "--model",
            poff,
            "--record",
            rec.to_str().unwrap(),
        ],
        2,
        &["ground_motion.units"],
    );
    fails_with(
        &[
            "simulate",
            "--model",
            poff,
            "--record",
            rec.to_str().unwrap(),
            "--units",
            "ft/s^2",
        ],
        2,
        &["ground_motion.units", "ft/s^2"],
    );
    // Unknown record name.
    fails_with(
        &["simulate", "--model", poff, "--record", "northridge"],
        2,
        &["ground_motion.record", "northridge"],
    );
    // A seed record the user must download names what to get and where.
    let empty = tmp("empty-records");
    fails_with_env(
        &["simulate", "--model", poff, "--record", "kobe"],
        &[("RTHS_RECORDS", &empty)],
        2,
        &["RSN 1119", "Takarazuka", "kobe.AT2"],
    );
    fails_with(
        &["simulate", "--model", poff, "--record", "morgan-hill"],
        2,
        &["RSN 459", "Gilroy Array #6"],
    );
    // Unknown output format; nothing is written.
    fails_with(
        &[
            "simulate",
            "--model",
            poff,
            "--out",
            tmp("x.txt").to_str().unwrap(),
        ],
        2,
        &["--out", ".csv or .mcap"],
    );
    // A model file that does not exist.
    fails_with(
        &["simulate", "--model", "configs/models/nope.toml"],
        2,
        &["nope.toml", "cannot read"],
    );
    // Malformed TOML.
    let m = variant("malformed", "shake-table-poff", |t| {
        t.replace("[run]", "[run")
    });
    fails_with(&["simulate", "--model", &m], 2, &["malformed.toml", "line"]);
    // Non-physical values.
    let m = variant("rate", "shake-table-poff", |t| {
        t.replace("rate_hz = 5000.0", "rate_hz = -5.0")
    });
    fails_with(
        &["simulate", "--model", &m],
        2,
        &["rate.toml", "run.rate_hz"],
    );
}

#[test]
fn at2_record_file_runs() {
    let o = rths(&[
        "simulate",
        "--model",
        "configs/models/shake-table-poff.toml",
        "--record",
        "configs/records/RSN6_IMPVALL.I_I-ELC180-hor1.AT2",
        "--scale",
        "0.5",
        "--duration",
        "5",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("25001 steps"));
}
