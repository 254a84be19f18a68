//! `rths simulate` end to end: the seed's pure-simulation study on El Centro,
//! the CSV/MCAP round trip (bad input is in `bad_input.rs`).

use std::{
    path::{Path, PathBuf},
    process::{Command, Output},
};

use rths_models::{
    config::{ModelFile, StructureFile},
    ground_motion,
    sample::Sample,
};
use rths_nodes::sim::Simulation;
use rths_recording::table::{Table, read_csv, read_mcap};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rths(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run rths")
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
        assert_eq!(t.names, Sample::columns(3, 1));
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
fn in_process(model: &str, seconds: f64) -> Vec<Vec<f64>> {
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
    let n = (seconds * 5000.0).round() as usize + 1;
    let mut sim = Simulation::from_model(&file, &s, rec.accel[..n].to_vec()).unwrap();
    (0..n).map(|_| sim.step().unwrap().values()).collect()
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

/// A structure of another size through the same path: the five-story shear
/// building's table has its five floors (as CSV and as MCAP), its free
/// vibration after the record rings at the first natural frequency
/// (2·√(k/m)·sin(π/22)/2π = 2.026 Hz) with the 2 % modal damping the file
/// gives, and `rths compare` judges every floor.
#[test]
fn a_five_story_structure_runs_reads_back_and_compares_on_five_floors() {
    let t = simulate("five-story", &tmp("five.csv"), &[]);
    assert_eq!(t.names, Sample::columns(5, 1));
    let m = simulate("five-story", &tmp("five.mcap"), &[]);
    assert_eq!(m.names, t.names);
    assert_eq!(m.column("x5"), t.column("x5"));
    // Free vibration: the record ends at 31.18 s, then 10 s of zeros.
    let (time, x5) = (t.column("t").unwrap(), t.column("x5").unwrap());
    let free: Vec<(f64, f64)> = time
        .iter()
        .zip(x5)
        .filter(|(s, _)| **s > 33.0)
        .map(|(s, x)| (*s, *x))
        .collect();
    let ups: Vec<f64> = free
        .windows(2)
        .filter(|w| w[0].1 < 0.0 && w[1].1 >= 0.0)
        .map(|w| w[0].0 + (w[1].0 - w[0].0) * (-w[0].1) / (w[1].1 - w[0].1))
        .collect();
    let f = (ups.len() - 1) as f64 / (ups[ups.len() - 1] - ups[0]);
    let f1 = 2.0 * (2e6f64 / 1000.0).sqrt() * (std::f64::consts::PI / 22.0).sin()
        / (2.0 * std::f64::consts::PI);
    // The damped frequency is f1·√(1 − ζ²): 0.02 % below.
    assert!(
        (f - f1).abs() < 0.005 * f1,
        "free vibration at {f} Hz, f1 = {f1} Hz"
    );
    // Successive positive peaks decay by exp(−2πζ/√(1 − ζ²)) for ζ = 2 %.
    let peaks: Vec<f64> = ups
        .windows(2)
        .map(|w| {
            free.iter()
                .filter(|(s, _)| *s > w[0] && *s < w[1])
                .fold(0.0f64, |p, (_, x)| p.max(*x))
        })
        .collect();
    let n = peaks.len() - 1;
    let zeta = (peaks[0] / peaks[n]).ln() / n as f64 / (2.0 * std::f64::consts::PI);
    assert!((zeta - 0.02).abs() < 0.002, "ζ from the decay {zeta}");
    // Every floor compared: a 10 % stiffer building differs on each.
    let stiffer = tmp("stiffer-5.toml");
    let text = std::fs::read_to_string(root().join("configs/structures/shear-5-story.toml"))
        .unwrap()
        .replace("2.0e6", "2.2e6")
        .replace("4.0e6", "4.4e6");
    std::fs::write(&stiffer, text).unwrap();
    let model = tmp("five-stiffer.toml");
    let mtext = std::fs::read_to_string(root().join("configs/models/five-story.toml"))
        .unwrap()
        .replace(
            "file = \"../structures/shear-5-story.toml\"",
            &format!("file = {:?}", stiffer.display().to_string()),
        );
    std::fs::write(&model, mtext).unwrap();
    let (a, b) = (tmp("five-stiffer.csv"), tmp("five.csv"));
    let o = rths(&[
        "simulate",
        "--model",
        model.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = rths(&["compare", b.to_str().unwrap(), a.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains("floor 5"), "{out}");
    let j1: Vec<f64> = out
        .lines()
        .find(|l| l.starts_with("J1"))
        .unwrap()
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    assert_eq!(j1.len(), 5, "{out}");
    assert!(j1.iter().all(|v| *v > 5.0), "J1 per floor {j1:?}");
}

/// `configs/models/rths-sa.toml` in `dir` as `name`, its structure path
/// made absolute and its `[actuator]` table replaced by `actuator`.
fn with_actuator(name: &str, actuator: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/models/rths-sa.toml")).unwrap();
    let structures = root().join("configs/structures");
    let named = "[actuator]\nmodel = \"purdue-avg-eq-6.2c\"";
    let start = text.find(named).expect("rths-sa.toml's actuator");
    let end = start + text[start..].find("\n\n").expect("end of [actuator]");
    let text = format!("{}{actuator}{}", &text[..start], &text[end..])
        .replace("\"../structures/", &format!("\"{}/", structures.display()));
    let path = tmp(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// RMS of xd − x1 (the damper follows floor 1) over RMS of x1.
fn tracking_error(t: &Table) -> f64 {
    let (x1, xd) = (t.column("x1").unwrap(), t.column("xd").unwrap());
    let rms = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0usize), |(s, n), e| (s + e * e, n + 1));
        (s / n as f64).sqrt()
    };
    rms(&mut x1.iter().zip(xd).map(|(a, b)| b - a)) / rms(&mut x1.iter().copied())
}

/// A lab's own actuator as `model = "transfer-function"` with the
/// coefficients of Eq. 6.2c runs exactly as the named model; a transport
/// delay of 4 ms after it (beyond the 16 ms the polynomial compensator
/// leads by) lets the damper lag its floor: the tracking error grows.
#[test]
fn an_actuator_given_as_a_transfer_function_runs_as_the_named_one() {
    let tf = rths_models::actuator::TransferFunction::purdue_avg_eq_6_2c();
    let inline = |delay_s: f64| {
        format!(
            "[actuator]\nmodel = \"transfer-function\"\nnum = {:?}\nden = {:?}\ndelay_s = {delay_s:?}",
            tf.num, tf.den
        )
    };
    let run = |model: &Path, out: &str| {
        let out = tmp(out);
        let o = rths(&[
            "simulate",
            "--model",
            model.to_str().unwrap(),
            "--duration",
            "6",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        read_csv(&std::fs::read_to_string(&out).unwrap(), "run").unwrap()
    };
    let named = run(
        &with_actuator(
            "tf-named.toml",
            "[actuator]\nmodel = \"purdue-avg-eq-6.2c\"",
        ),
        "tf-named.csv",
    );
    let own = run(&with_actuator("tf-own.toml", &inline(0.0)), "tf-own.csv");
    assert_eq!(own.names, named.names);
    for c in &named.names {
        assert_eq!(own.column(c), named.column(c), "{c}");
    }
    let late = run(
        &with_actuator("tf-late.toml", &inline(0.004)),
        "tf-late.csv",
    );
    let (e0, e4) = (tracking_error(&named), tracking_error(&late));
    println!(
        "tracking error: {:.2} % without the delay, {:.2} % with 4 ms",
        100.0 * e0,
        100.0 * e4
    );
    assert!(e4 > 2.0 * e0 && e4 > 0.01, "{e0} → {e4}");
}

/// The clipped-optimal controller with its H2/LQG design on five floors
/// (`five-story-sa.toml`): it runs, and it lowers the frame's RMS
/// response below the same damper held at 0 V.
#[test]
fn clipped_optimal_control_on_five_floors_beats_passive_off() {
    let text = std::fs::read_to_string(root().join("configs/models/five-story-sa.toml")).unwrap();
    let start = text.find("[controller]").unwrap();
    let poff = format!(
        "{}[controller]\nkind = \"passive\"\nvoltage_V = 0.0\n",
        &text[..start]
    );
    let poff = poff.replace(
        "\"../structures/",
        &format!("\"{}/", root().join("configs/structures").display()),
    );
    let poff_file = tmp("five-story-poff.toml");
    std::fs::write(&poff_file, poff).unwrap();
    let sa = simulate("five-story-sa", &tmp("five-sa.csv"), &[]);
    let out = tmp("five-poff.csv");
    let o = rths(&[
        "simulate",
        "--model",
        poff_file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let off = read_csv(&std::fs::read_to_string(&out).unwrap(), "poff").unwrap();
    let rms = |t: &Table, c: &str| {
        let v = t.column(c).unwrap();
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    };
    for c in ["x1", "x5", "a5"] {
        let (a, b) = (rms(&sa, c), rms(&off, c));
        println!("{c}: RMS {a:.5} clipped-optimal, {b:.5} passive-off");
        assert!(a < 0.99 * b, "{c}: {a} vs {b}");
    }
}
