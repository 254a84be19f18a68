//! The validation loop on measured FRFs (issue 33): FRFs from a generator
//! written here, independent of the model code (its own shear-frame
//! assembly, effects and complex Gaussian elimination), of a 3- and a
//! 5-story frame with one hidden effect each, with 1 % complex noise on
//! every line. `rths diagnose` must name the effect, and the model with
//! the fitted effect applied must come within 1.5× of the truth's own
//! error against the noisy data; the null case gives `none`. Plus the
//! formats: a+bj, UFF written by pyuff (an independent writer), and the
//! bad-input errors.

// The generator's algebra reads best with indices.
#![allow(clippy::needless_range_loop)]

mod common;

use std::{
    path::{Path, PathBuf},
    process::Command,
};

use common::{root, rths, run, s};
use serde_json::Value;

fn dir(name: &str) -> PathBuf {
    common::dir("frf", name)
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Complex numbers as (re, im).
type C = (f64, f64);

fn mul(a: C, b: C) -> C {
    (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0)
}

fn div(a: C, b: C) -> C {
    let d = b.0 * b.0 + b.1 * b.1;
    ((a.0 * b.0 + a.1 * b.1) / d, (a.1 * b.0 - a.0 * b.1) / d)
}

fn sub(a: C, b: C) -> C {
    (a.0 - b.0, a.1 - b.1)
}

/// Solves A x = b by Gaussian elimination with partial pivoting.
fn solve(mut a: Vec<Vec<C>>, mut b: Vec<C>) -> Vec<C> {
    let n = b.len();
    let norm = |z: C| z.0.hypot(z.1);
    for col in 0..n {
        let p = (col..n)
            .max_by(|&i, &j| norm(a[i][col]).total_cmp(&norm(a[j][col])))
            .unwrap();
        a.swap(col, p);
        b.swap(col, p);
        for row in col + 1..n {
            let f = div(a[row][col], a[col][col]);
            for k in col..n {
                a[row][k] = sub(a[row][k], mul(f, a[col][k]));
            }
            b[row] = sub(b[row], mul(f, b[col]));
        }
    }
    let mut x = vec![(0.0, 0.0); n];
    for row in (0..n).rev() {
        let mut acc = b[row];
        for k in row + 1..n {
            acc = sub(acc, mul(a[row][k], x[k]));
        }
        x[row] = div(acc, a[row][row]);
    }
    x
}

/// A shear frame: lumped floor masses [kg], story springs [N/m] (story 1
/// to the ground) and a damping matrix [N·s/m].
#[derive(Clone)]
struct Frame {
    m: Vec<f64>,
    k: Vec<f64>,
    c: Vec<Vec<f64>>,
}

/// What the generator hides in the frame or its sensors.
#[derive(Clone, Copy, Debug)]
enum Hidden {
    None,
    /// Story s (1-based) is `factor` times as stiff.
    Story(usize, f64),
    /// Floor i is `factor` times as heavy.
    Mass(usize, f64),
    /// A mass of `ratio` × floor i's on a spring of its own frequency
    /// [Hz] and damping ratio.
    Appendage(usize, f64, f64, f64),
    /// The frame on a base slab of `ratio` × floor 1's mass, on a spring
    /// of `stiffness` × story 1's, damping ratio ζ.
    Base(f64, f64, f64),
    /// Floor i's accelerometer reads `gain` × the truth.
    Gain(usize, f64),
}

/// Accelerance a_i / f_j of every floor i per force at floor `at`, at
/// each frequency, with the hidden effects.
fn accelerances(frame: &Frame, hidden: &[Hidden], f_hz: &[f64], at: usize) -> Vec<Vec<C>> {
    let n = frame.m.len();
    let (mut m, mut ks) = (frame.m.clone(), frame.k.clone());
    let mut extra: Vec<(usize, f64, f64, f64)> = Vec::new(); // (attached to, m, k, c)
    let mut base: Option<(f64, f64, f64)> = None;
    let mut gain = vec![1.0; n];
    for h in hidden {
        match *h {
            Hidden::None => {}
            Hidden::Story(st, f) => ks[st - 1] *= f,
            Hidden::Mass(i, f) => m[i - 1] *= f,
            Hidden::Appendage(i, r, f, z) => {
                let ma = r * frame.m[i - 1];
                let w = std::f64::consts::TAU * f;
                extra.push((i - 1, ma, ma * w * w, 2.0 * z * ma * w));
            }
            Hidden::Base(r, kr, z) => {
                let (mb, kb) = (r * frame.m[0], kr * frame.k[0]);
                base = Some((mb, kb, 2.0 * z * (kb * mb).sqrt()));
            }
            Hidden::Gain(i, g) => gain[i - 1] *= g,
        }
    }
    let dofs = n + extra.len() + usize::from(base.is_some());
    let mut out = vec![Vec::new(); n];
    for &f in f_hz {
        let w = std::f64::consts::TAU * f;
        let mut a = vec![vec![(0.0, 0.0); dofs]; dofs];
        let mut add = |i: usize, j: usize, k: f64, c: f64| {
            a[i][j].0 += k;
            a[i][j].1 += w * c;
        };
        for i in 0..n {
            for j in 0..n {
                add(i, j, 0.0, frame.c[i][j]);
            }
            add(i, i, -w * w * m[i], 0.0);
        }
        // Story springs: story s joins floor s − 1 (or the base, or the
        // ground) to floor s.
        for st in 0..n {
            add(st, st, ks[st], 0.0);
            if st > 0 {
                add(st - 1, st - 1, ks[st], 0.0);
                add(st - 1, st, -ks[st], 0.0);
                add(st, st - 1, -ks[st], 0.0);
            }
        }
        for (e, &(i, ma, ka, ca)) in extra.iter().enumerate() {
            let d = n + e;
            add(d, d, ka - w * w * ma, ca);
            add(i, i, ka, ca);
            add(i, d, -ka, -ca);
            add(d, i, -ka, -ca);
        }
        if let Some((mb, kb, cb)) = base {
            let b = dofs - 1;
            add(b, b, ks[0] + kb - w * w * mb, cb);
            add(0, b, -ks[0], 0.0);
            add(b, 0, -ks[0], 0.0);
        }
        let mut rhs = vec![(0.0, 0.0); dofs];
        rhs[at - 1] = (1.0, 0.0);
        let x = solve(a, rhs);
        for i in 0..n {
            let acc = mul((-w * w, 0.0), x[i]);
            out[i].push((acc.0 * gain[i], acc.1 * gain[i]));
        }
    }
    out
}

/// 1 % complex Gaussian noise on each value (xorshift + Box–Muller).
fn noisy(h: &[Vec<C>], seed: u64) -> Vec<Vec<C>> {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut normal = || {
        let (u1, u2) = (uniform().max(1e-300), uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let sigma = 0.01 / std::f64::consts::SQRT_2;
    h.iter()
        .map(|row| {
            row.iter()
                .map(|&z| {
                    let e = (1.0 + sigma * normal(), sigma * normal());
                    mul(z, e)
                })
                .collect()
        })
        .collect()
}

const DF: f64 = 0.05;

fn lines(f_max: f64) -> Vec<f64> {
    (1..=(f_max / DF).round() as usize)
        .map(|k| k as f64 * DF)
        .collect()
}

/// The table in numpy's a+bj form when `numpy`, else re/im pairs.
fn write_table(path: &Path, f: &[f64], h: &[Vec<C>], numpy: bool) {
    let mut t = String::from("f");
    for i in 0..h.len() {
        if numpy {
            t.push_str(&format!(",a{}/f1", i + 1));
        } else {
            t.push_str(&format!(",a{0}/f1.re,a{0}/f1.im", i + 1));
        }
    }
    t.push('\n');
    for (k, fk) in f.iter().enumerate() {
        t.push_str(&format!("{fk}"));
        for row in h {
            let (re, im) = row[k];
            if numpy {
                t.push_str(&format!(
                    ",({re:e}{}{im:e}j)",
                    if im < 0.0 { "" } else { "+" }
                ));
            } else {
                t.push_str(&format!(",{re:e},{im:e}"));
            }
        }
        t.push('\n');
    }
    std::fs::write(path, t).unwrap();
}

/// RMS log-magnitude difference [dB] of two sets on every line.
fn rms_db(a: &[Vec<C>], b: &[Vec<C>]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0;
    for (ra, rb) in a.iter().zip(b) {
        for (x, y) in ra.iter().zip(rb) {
            let e = 20.0 * (x.0.hypot(x.1) / y.0.hypot(y.1)).log10();
            sum += e * e;
            n += 1;
        }
    }
    (sum / n as f64).sqrt()
}

/// The seed's baseline frame (Eq. 3.39: M diagonal, K of three 611.1 kN/m
/// stories, C as printed), read from its structure file.
fn three_story() -> (Frame, PathBuf) {
    let path = root().join("configs/structures/baseline-eq-3.39.toml");
    let t: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let rows = |key: &str, factor: f64| -> Vec<Vec<f64>> {
        t[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_float().unwrap() * factor)
                    .collect()
            })
            .collect()
    };
    let (m, k) = (rows("mass", 1.0), rows("stiffness", 1e3));
    let frame = Frame {
        m: (0..3).map(|i| m[i][i]).collect(),
        k: vec![k[0][0] + k[0][1], -k[0][1], -k[1][2]],
        c: rows("damping", 1.0),
    };
    (frame, path)
}

/// A five-story frame of unequal floors and stories with Rayleigh damping
/// C = αM + βK, written as a structure file into `d`.
fn five_story(d: &Path) -> (Frame, PathBuf) {
    frame_file(
        d,
        vec![1200.0, 1100.0, 1000.0, 950.0, 800.0],
        vec![2.4e6, 2.2e6, 2.0e6, 1.8e6, 1.5e6],
    )
}

/// A frame of floor masses `m` [kg] and story springs `k` [N/m] with
/// Rayleigh damping C = αM + βK, written as a structure file into `d`.
fn frame_file(d: &Path, m: Vec<f64>, k: Vec<f64>) -> (Frame, PathBuf) {
    let n = m.len();
    let mut km = vec![vec![0.0; n]; n];
    for st in 0..n {
        km[st][st] += k[st];
        if st > 0 {
            km[st - 1][st - 1] += k[st];
            km[st - 1][st] -= k[st];
            km[st][st - 1] -= k[st];
        }
    }
    let (alpha, beta) = (0.25, 6e-4);
    let c: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| beta * km[i][j] + if i == j { alpha * m[i] } else { 0.0 })
                .collect()
        })
        .collect();
    let fmt = |rows: &[Vec<f64>]| {
        rows.iter()
            .map(|r| {
                format!(
                    "[{}]",
                    r.iter()
                        .map(|v| format!("{v:e}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mass: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| if i == j { m[i] } else { 0.0 }).collect())
        .collect();
    let path = d.join(format!("{n}-story.toml"));
    std::fs::write(
        &path,
        format!(
            "name = \"{n}-story test frame\"\nmass_unit = \"kg\"\nstiffness_unit = \"N/m\"\ndamping_unit = \"N*s/m\"\nmass = [{}]\nstiffness = [{}]\ndamping = [{}]\n",
            fmt(&mass),
            fmt(&km),
            fmt(&c)
        ),
    )
    .unwrap();
    (Frame { m, k, c }, path)
}

/// Diagnoses `hidden` on `frame` (structure file `model`) round by round
/// until the verdict is `none` (at most `rounds`), applying each verdict.
/// Returns the verdicts, the final model's error [dB] and the truth's.
fn rounds(
    name: &str,
    frame: &Frame,
    model: &Path,
    hidden: &[Hidden],
    f_max: f64,
    rounds: usize,
) -> (Vec<String>, f64, f64) {
    let d = dir(name);
    let f = lines(f_max);
    let clean = accelerances(frame, hidden, &f, 1);
    let measured = noisy(&clean, 7);
    let data = d.join("measured.csv");
    write_table(&data, &f, &measured, false);
    let truth = rms_db(&clean, &measured);
    // A copy, so that the history ledger goes beside it, not the shipped file.
    let mut current = d.join("round0.toml");
    std::fs::copy(model, &current).unwrap();
    let mut verdicts = Vec::new();
    for r in 1..=rounds {
        let (out, js) = (
            d.join(format!("round{r}.toml")),
            d.join(format!("round{r}.json")),
        );
        rths(&[
            "diagnose",
            s(&data),
            "--model",
            s(&current),
            "--apply",
            s(&out),
            "--json",
            s(&js),
        ]);
        let v = json(&js);
        let verdict = v["verdict"].as_str().unwrap().to_string();
        if verdict == "none" {
            break;
        }
        verdicts.push(verdict);
        current = out;
    }
    let js = d.join("final.json");
    rths(&["compare", s(&data), s(&current), "--json", s(&js)]);
    let after = json(&js)["band_rms_log_error_db"].as_f64().unwrap();
    eprintln!("{name}: verdicts {verdicts:?}; error after {after:.4} dB, truth's {truth:.4} dB");
    (verdicts, after, truth)
}

fn check(name: &str, frame: &Frame, model: &Path, hidden: Hidden, effect: &str, f_max: f64) {
    let (verdicts, after, truth) = rounds(name, frame, model, &[hidden], f_max, 2);
    assert_eq!(
        verdicts.first().map(String::as_str),
        Some(effect),
        "{name}: {verdicts:?}"
    );
    assert!(
        after <= 1.5 * truth,
        "{name}: {after} dB vs the truth's {truth} dB"
    );
}

#[test]
fn three_story_hidden_effects_are_named_and_fixed() {
    let (frame, model) = three_story();
    for (name, hidden, effect) in [
        ("3-story", Hidden::Story(2, 0.85), "story_stiffness"),
        ("3-mass", Hidden::Mass(3, 1.15), "floor_mass"),
        (
            "3-appendage",
            Hidden::Appendage(2, 0.05, 6.0, 0.03),
            "appendage",
        ),
        ("3-base", Hidden::Base(1.5, 6.0, 0.05), "base_flexibility"),
        ("3-gain", Hidden::Gain(2, 1.12), "sensor_gain"),
    ] {
        check(name, &frame, &model, hidden, effect, 25.0);
    }
}

#[test]
fn five_story_hidden_effects_are_named_and_fixed() {
    let d = dir("five");
    let (frame, model) = five_story(&d);
    for (name, hidden, effect) in [
        ("5-story", Hidden::Story(4, 0.8), "story_stiffness"),
        ("5-mass", Hidden::Mass(2, 1.2), "floor_mass"),
        (
            "5-appendage",
            Hidden::Appendage(5, 0.04, 7.5, 0.02),
            "appendage",
        ),
        ("5-base", Hidden::Base(2.0, 5.0, 0.05), "base_flexibility"),
        ("5-gain", Hidden::Gain(4, 0.9), "sensor_gain"),
    ] {
        check(name, &frame, &model, hidden, effect, 25.0);
    }
}

/// The ends of the range: a single story (a mass on its columns) and
/// eight.
#[test]
fn one_and_eight_story_frames_work_too() {
    let d = dir("one-eight");
    let (one, one_file) = frame_file(&d, vec![500.0], vec![1.0e6]);
    check(
        "1-story",
        &one,
        &one_file,
        Hidden::Mass(1, 1.1),
        "floor_mass",
        25.0,
    );
    let (eight, eight_file) = frame_file(
        &d,
        (0..8).map(|i| 1000.0 - 40.0 * i as f64).collect(),
        (0..8).map(|i| 4.0e6 - 2.5e5 * i as f64).collect(),
    );
    check(
        "8-story",
        &eight,
        &eight_file,
        Hidden::Story(6, 0.85),
        "story_stiffness",
        25.0,
    );
}

#[test]
fn two_effects_at_once_are_fixed_one_at_a_time_and_the_null_case_gives_none() {
    let d = dir("two");
    for (frame, model, size) in [(three_story().0, three_story().1, 3), {
        let (f, p) = five_story(&d);
        (f, p, 5)
    }] {
        let both = [Hidden::Story(1, 0.9), Hidden::Gain(size, 0.9)];
        let (verdicts, after, truth) =
            rounds(&format!("{size}-two"), &frame, &model, &both, 25.0, 3);
        let mut sorted = verdicts.clone();
        sorted.sort();
        assert_eq!(
            sorted,
            ["sensor_gain", "story_stiffness"],
            "{size} stories: {verdicts:?}"
        );
        assert!(after <= 1.5 * truth, "{size} stories: {after} vs {truth}");
        let (verdicts, after, truth) = rounds(
            &format!("{size}-null"),
            &frame,
            &model,
            &[Hidden::None],
            25.0,
            1,
        );
        assert!(verdicts.is_empty(), "{size} stories: {verdicts:?}");
        assert!(after <= 1.5 * truth, "{size} stories: {after} vs {truth}");
    }
}

/// The modes `compare` reports of the baseline's own FRFs are its
/// eigenvalues', the error 0 dB; the a+bj form reads as re/im does.
#[test]
fn compare_reports_the_modes_and_both_complex_forms_agree() {
    let d = dir("compare");
    let (frame, model) = three_story();
    let f = lines(20.0);
    let h = accelerances(&frame, &[Hidden::None], &f, 1);
    let (a, b) = (d.join("reim.csv"), d.join("numpy.csv"));
    write_table(&a, &f, &h, false);
    write_table(&b, &f, &h, true);
    let mut out = Vec::new();
    for p in [&a, &b] {
        let js = p.with_extension("json");
        rths(&[
            "compare",
            s(p),
            s(&model),
            "--json",
            s(&js),
            "--report",
            s(&d.join("report")),
        ]);
        out.push(json(&js));
    }
    assert_eq!(
        out[0]["band_rms_log_error_db"],
        out[1]["band_rms_log_error_db"]
    );
    assert!(out[0]["band_rms_log_error_db"].as_f64().unwrap() < 1e-6);
    let modes = out[0]["modes"].as_array().unwrap();
    assert_eq!(modes.len(), 3, "{modes:?}");
    for m in modes {
        let (meas, model) = (
            m["measured_hz"].as_f64().unwrap(),
            m["model_hz"].as_f64().unwrap(),
        );
        assert!((meas / model - 1.0).abs() < 1e-3, "{m}");
        let (zm, zo) = (
            m["measured_damping"].as_f64().unwrap(),
            m["model_damping"].as_f64().unwrap(),
        );
        assert!((zm / zo - 1.0).abs() < 0.03, "{m}");
    }
    let html = std::fs::read_to_string(d.join("report/index.html")).unwrap();
    assert!(
        html.contains("band RMS log-magnitude error [dB]"),
        "no card"
    );
    assert_eq!(
        html.matches("<figure class=\"fig\"").count(),
        6,
        "magnitude and phase of 3 pairs"
    );
}

/// A UFF written by pyuff (ASCII and binary) reads as the same FRFs: the
/// comparison with the model equals the table's.
#[test]
fn uff_files_written_by_pyuff_read_as_the_table() {
    let d = dir("uff");
    let (frame, model) = three_story();
    let f = lines(20.0);
    let h = noisy(&accelerances(&frame, &[Hidden::Story(3, 0.9)], &f, 1), 3);
    let table = d.join("measured.csv");
    write_table(&table, &f, &h, false);
    let script = format!(
        r#"
import numpy as np, pyuff, sys
t = np.loadtxt({table:?}, delimiter=",", skiprows=1)
f = t[:, 0]
for binary, name in [(0, "ascii.uff"), (1, "binary.uff")]:
    u = pyuff.UFF({dir:?} + "/" + name)
    sets = []
    for i in range(3):
        h = t[:, 1 + 2 * i] + 1j * t[:, 2 + 2 * i]
        sets.append(pyuff.prepare_58(
            binary=binary, func_type=4, rsp_node=i + 1, rsp_dir=1, ref_node=1, ref_dir=1,
            ord_data_type=6, num_pts=len(f), abscissa_spacing=1, abscissa_min=f[0],
            abscissa_inc=f[1] - f[0], abscissa_spec_data_type=18, ordinate_spec_data_type=12,
            orddenom_spec_data_type=13, ordinate_axis_units_lab="m/s^2",
            orddenom_axis_units_lab="N", data=h, x=f, id1="rths test"))
    u.write_sets(sets, mode="add")  # "overwrite" loses binary records (pyuff 2.5)
"#,
        table = s(&table),
        dir = s(&d)
    );
    let py = Command::new("python3")
        .args(["-c", &script])
        .output()
        .expect("python3");
    assert!(
        py.status.success(),
        "pyuff (pip install pyuff numpy): {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let error = |p: &Path| {
        let js = p.with_extension("json");
        rths(&["compare", s(p), s(&model), "--json", s(&js)]);
        json(&js)["band_rms_log_error_db"].as_f64().unwrap()
    };
    let e = error(&table);
    assert!(e > 0.5, "a 10 % softer story 3 shows: {e} dB");
    for name in ["ascii.uff", "binary.uff"] {
        let u = error(&d.join(name));
        assert!(
            (u - e).abs() < 1e-4 * e,
            "{name}: {u} dB vs the table's {e} dB"
        );
    }
}

#[test]
fn bad_frf_files_are_named_and_exit_2() {
    let d = dir("bad");
    let (frame, model) = three_story();
    let f = lines(10.0);
    let h = accelerances(&frame, &[Hidden::None], &f, 1);
    let good = d.join("good.csv");
    write_table(&good, &f, &h, false);
    let text = std::fs::read_to_string(&good).unwrap();
    let mut lines_of: Vec<String> = text.lines().map(str::to_string).collect();
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "missing-im",
            text.replace(",a2/f1.im", ",x"),
            &["a2/f1", "imaginary"],
        ),
        (
            "non-monotonic",
            {
                lines_of.swap(5, 6);
                let t = lines_of.join("\n");
                lines_of.swap(5, 6);
                t
            },
            &["not increasing", "line 6"],
        ),
        (
            "nan",
            {
                let mut l = lines_of.clone();
                let cells: Vec<&str> = l[10].split(',').collect();
                let row = format!("{},NaN,{}", cells[0], cells[2..].join(","));
                l[10] = row;
                l.join("\n")
            },
            &["a1/f1", "not a finite"],
        ),
        ("unit", format!("# unit: furlong/N\n{text}"), &["furlong"]),
    ];
    for (name, content, expect) in cases {
        let p = d.join(format!("{name}.csv"));
        std::fs::write(&p, content).unwrap();
        let out = run(&["compare", s(&p), s(&model)]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(&format!("{name}.csv")), "{name}: {err}");
        for e in expect {
            assert!(err.contains(e), "{name}: {err} lacks {e:?}");
        }
    }
    // A pair naming a floor the structure lacks.
    let p = d.join("floor.csv");
    std::fs::write(&p, text.replace("a3/f1", "a4/f1")).unwrap();
    let out = run(&["diagnose", s(&p), "--model", s(&model)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("floor 4") && err.contains("1…3"), "{err}");
}

/// `identify structure` from measured FRFs: ERA through the impulse
/// responses of a full 3 × 3 grid (every floor's acceleration per a force
/// at every floor) of a frame whose story 2 is 15 % softer than the
/// baseline's; the identified modes are the frame's.
#[test]
fn identify_structure_from_measured_frfs() {
    let d = dir("identify");
    let (frame, _) = three_story();
    let hidden = [Hidden::Story(2, 0.85)];
    let f: Vec<f64> = (1..=1600).map(|k| k as f64 * 0.025).collect();
    let mut header = String::from("f");
    let mut columns: Vec<Vec<C>> = Vec::new();
    for j in 1..=3 {
        let h = noisy(&accelerances(&frame, &hidden, &f, j), j as u64);
        for (i, row) in h.into_iter().enumerate() {
            header.push_str(&format!(",a{0}/f{j}.re,a{0}/f{j}.im", i + 1));
            columns.push(row);
        }
    }
    let mut t = format!("{header}\n");
    for (k, fk) in f.iter().enumerate() {
        t.push_str(&format!("{fk}"));
        for c in &columns {
            t.push_str(&format!(",{:e},{:e}", c[k].0, c[k].1));
        }
        t.push('\n');
    }
    let data = d.join("grid.csv");
    std::fs::write(&data, t).unwrap();
    let out = d.join("id.json");
    rths(&[
        "identify",
        "structure",
        s(&data),
        "--structure",
        "configs/structures/baseline-eq-3.39.toml",
        "--out",
        s(&d.join("identified.toml")),
        "--json",
        s(&out),
    ]);
    // The truth's modes: the peaks of its own driving-point accelerance
    // on a fine grid (frequency) are within 0.1 % of the identified.
    let fine: Vec<f64> = (1..=40_000).map(|k| k as f64 * 0.0005).collect();
    let h = accelerances(&frame, &hidden, &fine, 1);
    let mag: Vec<f64> = h[0].iter().map(|z| z.0.hypot(z.1)).collect();
    let peaks: Vec<f64> = (1..mag.len() - 1)
        .filter(|&k| mag[k] > mag[k - 1] && mag[k] > mag[k + 1])
        .map(|k| fine[k])
        .collect();
    let v = json(&out);
    let modes = v["modes"].as_array().unwrap();
    assert_eq!(modes.len(), 3, "{modes:?}");
    for (m, p) in modes.iter().zip(&peaks) {
        let f_id = m["frequency_hz"].as_f64().unwrap();
        assert!(
            (f_id / p - 1.0).abs() < 1e-3,
            "identified {f_id} Hz, the truth's peak {p} Hz"
        );
    }
}

/// The loop as a lab meets it: a model from the drawings
/// (`drawings-sec-3.6.1.toml`: ideal fixed-fixed columns, 0.5 % damping)
/// against a frame that differs from them everywhere (semi-rigid joints:
/// every story off by −8 to +7 %, floor 1 3 % heavier, Rayleigh damping of
/// 0.9–1.6 %). Round by round, `diagnose --apply` brings each measured
/// mode within 1 % of the model's and the band's error down at least 2×.
#[test]
fn a_model_from_the_drawings_is_updated_to_the_measured_modes() {
    let d = dir("drawings");
    let drawings = root().join("configs/structures/drawings-sec-3.6.1.toml");
    let m = vec![400.1 * 1.03, 355.3, 355.3];
    let k: Vec<f64> = [0.92, 1.07, 0.95].iter().map(|f| f * 611.1e3).collect();
    let mut km = vec![vec![0.0; 3]; 3];
    for st in 0..3 {
        km[st][st] += k[st];
        if st > 0 {
            km[st - 1][st - 1] += k[st];
            km[st - 1][st] -= k[st];
            km[st][st - 1] -= k[st];
        }
    }
    let (alpha, beta) = (0.5, 1.6e-4);
    let c: Vec<Vec<f64>> = (0..3)
        .map(|i| {
            (0..3)
                .map(|j| beta * km[i][j] + if i == j { alpha * m[i] } else { 0.0 })
                .collect()
        })
        .collect();
    let frame = Frame { m, k, c };
    let f = lines(20.0);
    let measured = noisy(&accelerances(&frame, &[Hidden::None], &f, 1), 11);
    let data = d.join("measured.csv");
    write_table(&data, &f, &measured, false);
    let model = d.join("drawings.toml");
    std::fs::copy(&drawings, &model).unwrap();
    let compare = |m: &Path, tag: &str| -> Value {
        let js = d.join(format!("{tag}.json"));
        rths(&["compare", s(&data), s(m), "--json", s(&js)]);
        json(&js)
    };
    let before = compare(&model, "before");
    let mut current = model.clone();
    let mut verdicts = Vec::new();
    for r in 1..=4 {
        let (out, js) = (
            d.join(format!("round{r}.toml")),
            d.join(format!("round{r}.json")),
        );
        rths(&[
            "diagnose",
            s(&data),
            "--model",
            s(&current),
            "--apply",
            s(&out),
            "--json",
            s(&js),
        ]);
        let v = json(&js)["verdict"].as_str().unwrap().to_string();
        if v == "none" {
            break;
        }
        verdicts.push(v);
        current = out;
    }
    let after = compare(&current, "after");
    let (e0, e1) = (
        before["band_rms_log_error_db"].as_f64().unwrap(),
        after["band_rms_log_error_db"].as_f64().unwrap(),
    );
    eprintln!("drawings: verdicts {verdicts:?}; {e0:.3} dB → {e1:.3} dB");
    assert!(e1 <= e0 / 2.0, "{e0} dB → {e1} dB ({verdicts:?})");
    let modes = after["modes"].as_array().unwrap();
    assert_eq!(modes.len(), 3, "{modes:?}");
    for md in modes {
        let (meas, model) = (
            md["measured_hz"].as_f64().unwrap(),
            md["model_hz"].as_f64().unwrap(),
        );
        assert!((model / meas - 1.0).abs() < 0.01, "{md}");
    }
    // The history shows the error falling, in dB, revision by revision.
    let h = rths(&["history", s(&d)]);
    assert!(h.contains("error [dB]"), "{h}");
    let errors: Vec<f64> = h
        .lines()
        .skip_while(|l| !l.contains("error [dB]"))
        .skip(1)
        .filter_map(|l| l.split_whitespace().nth(1)?.parse().ok())
        .collect();
    assert!(errors.len() >= 3, "{h}");
    assert!(errors.windows(2).all(|w| w[1] < w[0]), "{errors:?}\n{h}");
}
