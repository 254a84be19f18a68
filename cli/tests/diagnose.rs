//! The model validation loop end to end (issue 4 acceptance): for every
//! effect, data synthesized with the effect and 1 % sensor noise is
//! diagnosed from the nominal model; the true effect must rank first with its
//! parameter within 10 %, and the model with the fitted effect applied must
//! come within 1.5× of the noise-only error. Plus the null case, a
//! two-effect case fixed one effect at a time (history), damper-only data,
//! and data from a differently written generator (fractional delay, smooth
//! friction, a filter of another shape and order).

// The independent generator's 3×3 algebra reads best with indices.
#![allow(clippy::needless_range_loop)]

mod common;

use std::{
    path::{Path, PathBuf},
    process::{Command, Output},
};

use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rths(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run rths");
    assert!(
        out.status.success(),
        "rths {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    out
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rths-diag-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A copy of a shipped model in `dir` (structure path made absolute), with
/// `extra` TOML appended.
fn model_copy(base: &str, dir: &Path, name: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/models").join(base)).unwrap();
    let structures = root().join("configs/structures").canonicalize().unwrap();
    let text = text.replace(
        "file = \"../structures/",
        &format!("file = \"{}/", structures.display()),
    );
    let p = dir.join(name);
    std::fs::write(&p, format!("{text}\n{extra}\n")).unwrap();
    p
}

fn diagnose(data: &Path, model: &Path, extra: &[&str]) -> Value {
    let json = data.with_extension(format!(
        "{}.json",
        model.file_stem().unwrap().to_str().unwrap()
    ));
    let mut args = vec!["diagnose", s(data), "--model", s(model), "--json", s(&json)];
    args.extend_from_slice(extra);
    rths(&args);
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

/// Baseline error only (one cheap candidate searched).
fn error_of(data: &Path, model: &Path) -> f64 {
    diagnose(data, model, &["--only", "sensor_gain", "--no-history"])["baseline_error"]
        .as_f64()
        .unwrap()
}

fn synth(model: &Path, out: &Path, effect: &str, seed: u64) {
    let seed = seed.to_string();
    let mut args = vec![
        "synth",
        "--model",
        s(model),
        "--rate",
        "1000",
        "--duration",
        "10",
        "--noise",
        "0.01",
        "--seed",
        &seed,
        "--out",
        s(out),
    ];
    if !effect.is_empty() {
        args.extend_from_slice(&["--effect", effect]);
    }
    rths(&args);
}

/// `rths history DIR` with `extra`: the error of each model revision (1 on)
/// and the printed text.
fn history(d: &Path, extra: &[&str]) -> (Vec<f64>, String) {
    let mut args = vec!["history", s(d)];
    args.extend_from_slice(extra);
    let text = String::from_utf8_lossy(&rths(&args).stdout).to_string();
    let revs = text
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            let rev: usize = w.next()?.parse().ok()?;
            let err: f64 = w.next()?.parse().ok()?;
            (rev >= 1).then_some(err)
        })
        .collect();
    (revs, text)
}

/// The acceptance loop for one effect. `truth` is the effect as a model-file
/// table; `param` the key whose fitted value must be within 10 %.
fn check_effect(base: &str, spec: &str, truth: &str, param: &str, seed: u64) {
    let name = spec.split(':').next().unwrap();
    let d = dir(&format!("{name}-{seed}"));
    let nominal = model_copy(base, &d, "nominal.toml", "");
    let true_model = model_copy(base, &d, "true.toml", truth);
    let data = d.join("measured.csv");
    synth(&nominal, &data, spec, seed);
    let diag = diagnose(
        &data,
        &nominal,
        &["--apply", s(&d.join("applied.toml")), "--no-history"],
    );
    let first = &diag["candidates"][0];
    assert_eq!(
        diag["verdict"], name,
        "{name}: verdict {} (candidates {})",
        diag["verdict"], diag["candidates"]
    );
    assert_eq!(first["effect"], name);
    let truth_value: toml::Table = toml::from_str(truth).unwrap();
    let expected = truth_value["effects"][0][param]
        .as_float()
        .or_else(|| {
            truth_value["effects"][0][param]
                .as_integer()
                .map(|i| i as f64)
        })
        .unwrap();
    let got = first["params"][param].as_f64().unwrap();
    assert!(
        ((got - expected) / expected).abs() < 0.10,
        "{name}: {param} fitted {got}, true {expected}"
    );
    let noise_only = error_of(&data, &true_model);
    let after = error_of(&data, &d.join("applied.toml"));
    let before = diag["baseline_error"].as_f64().unwrap();
    assert!(
        after <= 1.5 * noise_only,
        "{name}: error {before:.3} % → {after:.3} % after --apply; noise-only {noise_only:.3} %"
    );
    assert!(!first["evidence"].as_str().unwrap().is_empty());
}

macro_rules! effect_test {
    ($test:ident, $base:expr, $spec:expr, $truth:expr, $param:expr, $seed:expr) => {
        #[test]
        fn $test() {
            check_effect($base, $spec, $truth, $param, $seed);
        }
    };
}

const POFF: &str = "shake-table-poff.toml";

// Any number of floors: the five-story shear building's story 4, in the
// time domain (its table has x1…x5 and a1…a5).
effect_test!(
    five_story_stiffness,
    "five-story.toml",
    "story_stiffness:story=4,factor=0.9",
    "[[effects]]\neffect = \"story_stiffness\"\nstory = 4\nfactor = 0.9",
    "factor",
    21
);
effect_test!(
    time_offset,
    POFF,
    "time_offset:seconds=0.0064",
    "[[effects]]\neffect = \"time_offset\"\nseconds = 0.0064",
    "seconds",
    11
);
effect_test!(
    sensor_backlash,
    POFF,
    "sensor_backlash:channel=x1,width=0.0003",
    "[[effects]]\neffect = \"sensor_backlash\"\nchannel = \"x1\"\nwidth = 0.0003",
    "width",
    12
);
effect_test!(
    sensor_highpass,
    POFF,
    "sensor_highpass:channels=a1+a2+a3,cutoff_hz=0.5,order=2",
    "[[effects]]\neffect = \"sensor_highpass\"\nchannels = [\"a1\", \"a2\", \"a3\"]\ncutoff_hz = 0.5\norder = 2",
    "cutoff_hz",
    13
);
effect_test!(
    sensor_gain,
    POFF,
    "sensor_gain:channel=a2,gain=0.93",
    "[[effects]]\neffect = \"sensor_gain\"\nchannel = \"a2\"\ngain = 0.93",
    "gain",
    14
);
effect_test!(
    story_stiffness,
    POFF,
    "story_stiffness:story=2,factor=0.9",
    "[[effects]]\neffect = \"story_stiffness\"\nstory = 2\nfactor = 0.9",
    "factor",
    15
);
effect_test!(
    floor_mass,
    POFF,
    "floor_mass:floor=3,factor=1.1",
    "[[effects]]\neffect = \"floor_mass\"\nfloor = 3\nfactor = 1.1",
    "factor",
    16
);
effect_test!(
    modal_damping,
    POFF,
    "modal_damping:mode=1,ratio=0.02",
    "[[effects]]\neffect = \"modal_damping\"\nmode = 1\nratio = 0.02",
    "ratio",
    17
);
effect_test!(
    friction,
    POFF,
    "friction:floor=1,force_N=30",
    "[[effects]]\neffect = \"friction\"\nfloor = 1\nforce_N = 30.0",
    "force_N",
    18
);
effect_test!(
    extra_mode,
    POFF,
    "extra_mode:frequency_hz=18,damping=0.015,floor=3,participation=0.3",
    "[[effects]]\neffect = \"extra_mode\"\nfrequency_hz = 18.0\ndamping = 0.015\nfloor = 3\nparticipation = 0.3",
    "frequency_hz",
    19
);
effect_test!(
    actuator_dynamics,
    POFF,
    "actuator_dynamics:delay_s=0.008,gain=0.97",
    "[[effects]]\neffect = \"actuator_dynamics\"\ndelay_s = 0.008\ngain = 0.97",
    "delay_s",
    20
);
// A constant 0 V command makes the voltage lag unobservable in POFF data:
// the semi-active model's command varies.
effect_test!(
    damper_voltage_lag,
    "shake-table-sa.toml",
    "damper_voltage_lag:eta=25",
    "[[effects]]\neffect = \"damper_voltage_lag\"\neta = 25.0",
    "eta",
    21
);

/// `damper_hysteresis` (viscous → Spencer) on shake-table data: the lab's
/// damper is the Spencer device of `shake-table-poff.toml`; the model under
/// diagnosis has the viscous damper of `damper-viscous.toml`.
#[test]
fn damper_hysteresis_on_shake_table_data() {
    let d = dir("hysteresis");
    let lab = model_copy(POFF, &d, "lab.toml", "");
    let viscous = model_copy("damper-viscous.toml", &d, "viscous.toml", "");
    let data = d.join("measured.csv");
    synth(&lab, &data, "", 51);
    let applied = d.join("applied.toml");
    let diag = diagnose(&data, &viscous, &["--apply", s(&applied), "--no-history"]);
    assert_eq!(
        diag["verdict"], "damper_hysteresis",
        "{}",
        diag["explanation"]
    );
    let p = &diag["candidates"][0]["params"]["parameters"];
    let f = |k: &str| p[k].as_f64().unwrap();
    // The Bouc–Wen force's amplitude α·z_max, z_max = (A/(β + γ))^(1/n),
    // is what the data fixes (α alone trades with the scale of z); at 0 V
    // only the 0-V coefficients are observable. Table 4.1's:
    let table = 2740.734 * (155.32f64 / (2.0 * 36332.07)).sqrt();
    let fitted = f("alpha_a") * (f("A") / (f("beta") + f("gamma"))).powf(1.0 / f("n"));
    assert!(
        (fitted / table - 1.0).abs() < 0.10,
        "α·z_max {fitted} vs {table} N"
    );
    let noise_only = error_of(&data, &lab);
    let after = error_of(&data, &applied);
    assert!(
        after <= 1.5 * noise_only,
        "{after} vs noise-only {noise_only}"
    );
}

/// The subsystem replays attribute the error: POFF data diagnosed with the
/// PON model (wrong command, right structure and damper) — both replays are
/// right and the command differs by 1.7 V.
#[test]
fn replays_point_at_the_command_when_the_controller_is_wrong() {
    let d = dir("wrong-controller");
    let poff = model_copy(POFF, &d, "poff.toml", "");
    let pon = model_copy("shake-table-pon.toml", &d, "pon.toml", "");
    let data = d.join("measured.csv");
    synth(&poff, &data, "", 61);
    let diag = diagnose(&data, &pon, &["--only", "sensor_gain", "--no-history"]);
    let a = &diag["attribution"];
    assert!(diag["baseline_error"].as_f64().unwrap() > 5.0);
    assert!(a["structure_error"].as_f64().unwrap() < 1.0, "{a}");
    assert!(a["damper_force_error"].as_f64().unwrap() < 2.0, "{a}");
    assert!(
        (a["command_error_v"].as_f64().unwrap() - 1.7).abs() < 0.01,
        "{a}"
    );
    let statement = a["statement"].as_str().unwrap();
    assert!(statement.contains("both subsystems are right") && statement.contains("1.700 V"));
}

#[test]
fn noise_only_data_gives_verdict_none() {
    let d = dir("null");
    let nominal = model_copy(POFF, &d, "nominal.toml", "");
    let data = d.join("measured.csv");
    synth(&nominal, &data, "", 4);
    let diag = diagnose(&data, &nominal, &["--no-history"]);
    assert_eq!(diag["verdict"], "none", "{}", diag["explanation"]);
    assert!(diag["baseline_error"].as_f64().unwrap() < 0.5);
}

#[test]
fn damper_only_data_from_the_viscous_model_finds_hysteresis() {
    let d = dir("damper");
    let lab = model_copy(POFF, &d, "lab.toml", "");
    let viscous = model_copy("damper-viscous.toml", &d, "viscous.toml", "");
    let data = d.join("damper.csv");
    rths(&[
        "synth",
        "--model",
        s(&lab),
        "--rate",
        "1000",
        "--damper-test",
        "--out",
        s(&data),
    ]);
    let diag = diagnose(&data, &viscous, &["--no-history"]);
    assert_eq!(diag["mode"], "damper");
    assert_eq!(
        diag["verdict"], "damper_hysteresis",
        "{}",
        diag["explanation"]
    );
    let before = diag["baseline_error"].as_f64().unwrap();
    let after = diag["candidates"][0]["error"].as_f64().unwrap();
    assert!(before > 15.0, "viscous force error {before} %");
    assert!(after < 5.0, "force NRMSE after fit {after} %");
    // A current-driven damper's data (i_cmd instead of v_cmd) works the same.
    let text = std::fs::read_to_string(&data)
        .unwrap()
        .replacen("v_cmd", "i_cmd", 1);
    let current = d.join("damper-current.csv");
    std::fs::write(&current, text).unwrap();
    let diag = diagnose(&current, &viscous, &["--no-history"]);
    assert_eq!(diag["verdict"], "damper_hysteresis");
    assert!(diag["candidates"][0]["error"].as_f64().unwrap() < 5.0);
}

/// Bad input exits 2 with a message naming the file, field or flag.
#[test]
fn bad_input_to_synth_and_diagnose_is_named() {
    let d = dir("bad");
    let nominal = model_copy(POFF, &d, "nominal.toml", "");
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_rths"))
            .args(args)
            .current_dir(root())
            .output()
            .unwrap()
    };
    let fails = |args: &[&str], needle: &str| {
        let o = run(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
        assert!(!err.contains("panicked"), "{err}");
    };
    let out = d.join("x.csv");
    fails(
        &[
            "synth",
            "--model",
            s(&nominal),
            "--effect",
            "wobble:x=1",
            "--out",
            s(&out),
        ],
        "wobble",
    );
    fails(
        &[
            "synth",
            "--model",
            s(&nominal),
            "--effect",
            "story_stiffness:story=7,factor=0.9",
            "--out",
            s(&out),
        ],
        "story",
    );
    fails(
        &[
            "synth",
            "--model",
            s(&nominal),
            "--effect",
            "modal_damping:mode=1,ratio=2",
            "--out",
            s(&out),
        ],
        "ratio",
    );
    fails(
        &[
            "synth",
            "--model",
            s(&nominal),
            "--noise=1.5",
            "--out",
            s(&out),
        ],
        "--noise",
    );
    let no_ag = d.join("no-ag.csv");
    std::fs::write(&no_ag, "t,x1\n0,0\n0.001,1e-3\n0.002,2e-3\n").unwrap();
    fails(
        &["diagnose", s(&no_ag), "--model", s(&nominal)],
        "no-ag.csv",
    );
    let nan = d.join("nan.csv");
    let mut text = String::from("t,ag,x1\n");
    for k in 0..200 {
        text.push_str(&format!(
            "{},{},{}\n",
            k as f64 / 1000.0,
            if k == 50 {
                "nan".to_string()
            } else {
                "0.1".into()
            },
            0.0
        ));
    }
    std::fs::write(&nan, text).unwrap();
    fails(&["diagnose", s(&nan), "--model", s(&nominal)], "nan.csv");
    let good = d.join("good.csv");
    synth(&nominal, &good, "", 3);
    fails(
        &[
            "diagnose",
            s(&good),
            "--model",
            s(&nominal),
            "--only",
            "wobble",
        ],
        "--only wobble",
    );
    let ledger = d.join("rths-history.jsonl");
    std::fs::write(&ledger, "{not json}\n").unwrap();
    fails(&["history", s(&d)], "rths-history.jsonl:1");
}

#[test]
fn two_effects_fixed_one_at_a_time_show_falling_error_in_history() {
    let d = dir("two");
    let rev1 = model_copy(POFF, &d, "rev1.toml", "");
    let data = d.join("measured.csv");
    rths(&[
        "synth",
        "--model",
        s(&rev1),
        "--rate",
        "1000",
        "--duration",
        "10",
        "--seed",
        "31",
        "--effect",
        "story_stiffness:story=1,factor=0.92",
        "--effect",
        "time_offset:seconds=0.005",
        "--out",
        s(&data),
    ]);
    let (rev2, rev3) = (d.join("rev2.toml"), d.join("rev3.toml"));
    let d1 = diagnose(&data, &rev1, &["--apply", s(&rev2)]);
    let d2 = diagnose(&data, &rev2, &["--apply", s(&rev3)]);
    let d3 = diagnose(&data, &rev3, &[]);
    let fixed = [
        d1["verdict"].as_str().unwrap(),
        d2["verdict"].as_str().unwrap(),
    ];
    assert!(
        fixed.contains(&"story_stiffness") && fixed.contains(&"time_offset"),
        "fixed {fixed:?}"
    );
    let errors: Vec<f64> = [&d1, &d2, &d3]
        .iter()
        .map(|d| d["baseline_error"].as_f64().unwrap())
        .collect();
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "{errors:?}");
    // The second fix refits the first with it: the last revision is at the
    // noise floor (the true model's error).
    let truth = model_copy(
        POFF,
        &d,
        "truth.toml",
        "[[effects]]\neffect = \"story_stiffness\"\nstory = 1\nfactor = 0.92\n\n\
         [[effects]]\neffect = \"time_offset\"\nseconds = 0.005",
    );
    let noise_only = error_of(&data, &truth);
    assert!(
        errors[2] <= 1.5 * noise_only,
        "{errors:?}, noise-only {noise_only}"
    );
    let (revs, text) = history(&d, &["--plot", s(&d.join("history.svg"))]);
    assert_eq!(revs.len(), 3, "{text}");
    assert!(revs[0] > revs[1] && revs[1] > revs[2], "{text}");
    let svg = std::fs::read_to_string(d.join("history.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.matches("<circle").count() >= 3);
}

// ---------------------------------------------------------------------------
// A differently written generator: the structure integrated by classical RK4
// at 5 kHz with the ground acceleration linearly interpolated inside each
// step (not the project's exact ZOH), effects written in other forms, then
// sampled at 1 kHz like a DAQ, with its own noise generator.

struct Frame {
    m_inv: [[f64; 3]; 3],
    c: [[f64; 3]; 3],
    k: [[f64; 3]; 3],
    m: [[f64; 3]; 3],
}

fn matrix(t: &toml::Table, key: &str, factor: f64) -> [[f64; 3]; 3] {
    let rows = t[key].as_array().unwrap();
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let v = |r: usize, c: usize| rows[r].as_array().unwrap()[c].as_float().unwrap();
            m[i][j] = 0.5 * (v(i, j) + v(j, i)) * factor; // symmetrized, as the file asks
        }
    }
    m
}

fn inverse(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let (i1, i2) = ((j + 1) % 3, (j + 2) % 3);
            let (j1, j2) = ((i + 1) % 3, (i + 2) % 3);
            r[i][j] = (a[i1][j1] * a[i2][j2] - a[i1][j2] * a[i2][j1]) / det;
        }
    }
    r
}

fn frame() -> Frame {
    let t: toml::Table = toml::from_str(
        &std::fs::read_to_string(root().join("configs/structures/mck-eq-3.41.toml")).unwrap(),
    )
    .unwrap();
    let m = matrix(&t, "mass", 1.0);
    Frame {
        m_inv: inverse(&m),
        c: matrix(&t, "damping", 1.0),
        k: matrix(&t, "stiffness", 1e3),
        m,
    }
}

/// What the independent generator hides in the structure.
#[derive(Clone, Copy)]
enum Hidden {
    None,
    /// F = −Fc·(2/π)·atan(v/v0) at a floor (floor, Fc [N], v0 [m/s]).
    Friction(usize, f64, f64),
    /// A mass of `ratio` × the floor's mass on a spring of its own
    /// frequency [Hz] and damping ratio, hung on a floor (its own DOF).
    Appendage(usize, f64, f64, f64),
    /// A story spring beside the linear frame on story s (1-based; drift
    /// d = x_s − x_{s−1}), F acting −F on floor s and +F on floor s−1:
    /// `Cubic(s, k3)`: F = k3·d³; `Gap(s, k, g)`: F = k·(|d| − g)·sgn d
    /// beyond ±g.
    Cubic(usize, f64),
    Gap(usize, f64, f64),
}

/// Floor displacements and absolute accelerations at 5 kHz under `ag`
/// (5 kHz samples, linear between them), with a `hidden` effect.
fn independent_run(ag: &[f64], hidden: Hidden) -> Vec<[f64; 6]> {
    let f = frame();
    let h = 1.0 / 5000.0;
    // The appendage's DOF is the 4th state; unused otherwise.
    let accel = |q: &[f64; 4], v: &[f64; 4], g: f64| -> [f64; 4] {
        let mut force = [0.0; 3];
        for i in 0..3 {
            for j in 0..3 {
                force[i] -= f.c[i][j] * v[j] + f.k[i][j] * q[j] + f.m[i][j] * g;
            }
        }
        let mut a4 = 0.0;
        match hidden {
            Hidden::None => {}
            Hidden::Friction(floor, fc, v0) => {
                force[floor - 1] -= fc * 2.0 / std::f64::consts::PI * (v[floor - 1] / v0).atan();
            }
            Hidden::Appendage(floor, ratio, f_hz, zeta) => {
                let i = floor - 1;
                let ma = ratio * f.m[i][i];
                let w = 2.0 * std::f64::consts::PI * f_hz;
                let pull = ma * w * w * (q[3] - q[i]) + 2.0 * zeta * ma * w * (v[3] - v[i]);
                force[i] += pull;
                a4 = -pull / ma - g;
            }
            Hidden::Cubic(story, _) | Hidden::Gap(story, _, _) => {
                let s = story - 1;
                let d = if s == 0 { q[0] } else { q[s] - q[s - 1] };
                let fs = match hidden {
                    Hidden::Cubic(_, k3) => k3 * d.powi(3),
                    Hidden::Gap(_, k, g) if d.abs() > g => k * (d.abs() - g) * d.signum(),
                    _ => 0.0,
                };
                force[s] -= fs;
                if s > 0 {
                    force[s - 1] += fs;
                }
            }
        }
        let mut a = [0.0, 0.0, 0.0, a4];
        for i in 0..3 {
            for j in 0..3 {
                a[i] += f.m_inv[i][j] * force[j];
            }
        }
        a
    };
    let (mut q, mut v) = ([0.0; 4], [0.0; 4]);
    let mut out = Vec::with_capacity(ag.len());
    let add = |a: &[f64; 4], b: &[f64; 4], s: f64| {
        [
            a[0] + s * b[0],
            a[1] + s * b[1],
            a[2] + s * b[2],
            a[3] + s * b[3],
        ]
    };
    for n in 0..ag.len() {
        let g0 = ag[n];
        let g1 = ag.get(n + 1).copied().unwrap_or(g0);
        let a0 = accel(&q, &v, g0);
        out.push([q[0], q[1], q[2], a0[0] + g0, a0[1] + g0, a0[2] + g0]);
        let gm = 0.5 * (g0 + g1);
        let (k1q, k1v) = (v, a0);
        let (q2, v2) = (add(&q, &k1q, h / 2.0), add(&v, &k1v, h / 2.0));
        let (k2q, k2v) = (v2, accel(&q2, &v2, gm));
        let (q3, v3) = (add(&q, &k2q, h / 2.0), add(&v, &k2v, h / 2.0));
        let (k3q, k3v) = (v3, accel(&q3, &v3, gm));
        let (q4, v4) = (add(&q, &k3q, h), add(&v, &k3v, h));
        let (k4q, k4v) = (v4, accel(&q4, &v4, g1));
        for i in 0..4 {
            q[i] += h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
            v[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
        }
    }
    out
}

/// El Centro at 50 %, 10 s at 5 kHz (the bundled record, through the loader).
fn ground_5khz(d: &Path) -> Vec<f64> {
    let p = d.join("ground.csv");
    rths(&[
        "synth",
        "--model",
        "configs/models/uncontrolled.toml",
        "--rate",
        "5000",
        "--duration",
        "10",
        "--noise",
        "0",
        "--out",
        s(&p),
    ]);
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let j = header.iter().position(|h| *h == "ag").unwrap();
    lines
        .map(|l| l.split(',').nth(j).unwrap().parse().unwrap())
        .collect()
}

/// Writes every 5th sample (a 1 kHz DAQ) as a measurement table, with 1 %
/// Gaussian noise (xorshift + Box–Muller) when `noisy`.
fn write_daq(path: &Path, ag: &[f64], resp: &[[f64; 6]], noisy: bool) {
    let picks: Vec<usize> = (0..ag.len()).step_by(5).collect();
    let mut cols: Vec<Vec<f64>> = vec![picks.iter().map(|&i| ag[i]).collect()];
    for c in 0..6 {
        cols.push(picks.iter().map(|&i| resp[i][c]).collect());
    }
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    if noisy {
        for col in cols.iter_mut() {
            let rms = (col.iter().map(|v| v * v).sum::<f64>() / col.len() as f64).sqrt();
            for v in col.iter_mut() {
                let (u1, u2) = (uniform().max(1e-300), uniform());
                *v +=
                    0.01 * rms * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
            }
        }
    }
    let mut text = String::from("t,ag,x1,x2,x3,a1,a2,a3\n");
    for (r, _) in picks.iter().enumerate() {
        let row: Vec<String> = cols.iter().map(|c| format!("{:e}", c[r])).collect();
        text.push_str(&format!("{},{}\n", r as f64 / 1000.0, row.join(",")));
    }
    std::fs::write(path, text).unwrap();
}

/// Criteria-average error [%] between two tables (`rths compare --json`).
fn compare(a: &Path, b: &Path) -> f64 {
    let json = a.with_extension("compare.json");
    rths(&["compare", s(a), s(b), "--json", s(&json)]);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    v["error"].as_f64().unwrap()
}

/// Diagnoses independent data from the uncontrolled model: the true effect
/// must rank first and the applied fit cut the error at least fivefold. (The
/// effect's form differs from the model's, so the fit cannot reach the noise
/// floor — the clean vs noisy data of the generator — in general; the
/// printed numbers show how close it gets.)
fn check_independent(name: &str, resp: Vec<[f64; 6]>, ag: &[f64], d: &Path) -> Value {
    let (clean, data) = (d.join("clean.csv"), d.join("measured.csv"));
    write_daq(&clean, ag, &resp, false);
    write_daq(&data, ag, &resp, true);
    let nominal = model_copy("uncontrolled.toml", d, "nominal.toml", "");
    let applied = d.join("applied.toml");
    let diag = diagnose(&data, &nominal, &["--apply", s(&applied), "--no-history"]);
    assert_eq!(diag["verdict"], name, "{}", diag["explanation"]);
    let floor = compare(&clean, &data);
    let before = diag["baseline_error"].as_f64().unwrap();
    let after = error_of(&data, &applied);
    eprintln!("{name}: {before:.3} % → {after:.3} %; noise floor {floor:.3} %");
    assert!(
        after < before / 5.0 && after > 0.5 * floor,
        "{name}: {before:.3} % → {after:.3} %; noise floor {floor:.3} %"
    );
    diag["candidates"][0]["params"].clone()
}

#[test]
fn independent_fractional_delay_is_found() {
    // 27 samples at 5 kHz: 5.4 ms, a fractional 5.4 samples at 1 kHz.
    let d = dir("ind-delay");
    let ag = ground_5khz(&d);
    let r = independent_run(&ag, Hidden::None);
    let delayed: Vec<[f64; 6]> = (0..r.len())
        .map(|i| if i >= 27 { r[i - 27] } else { [0.0; 6] })
        .collect();
    let p = check_independent("time_offset", delayed, &ag, &d);
    let got = p["seconds"].as_f64().unwrap();
    assert!((got - 0.0054).abs() < 0.03 * 0.0054, "delay {got}");
}

#[test]
fn independent_smooth_friction_is_found() {
    // Friction of 40 N on floor 2 with an arctangent law, v0 = 2 mm/s.
    let d = dir("ind-friction");
    let ag = ground_5khz(&d);
    let r = independent_run(&ag, Hidden::Friction(2, 40.0, 2e-3));
    let p = check_independent("friction", r, &ag, &d);
    assert_eq!(p["floor"], 2);
    let f = p["force_N"].as_f64().unwrap();
    assert!((f - 40.0).abs() < 0.15 * 40.0, "friction {f} N");
}

#[test]
fn independent_high_pass_of_another_shape_is_found() {
    // Accelerometers AC-coupled by two identical RC stages (τ for 0.4 Hz),
    // backward Euler at 5 kHz: a critically damped 2nd-order high-pass, not
    // a Butterworth.
    let d = dir("ind-filter");
    let ag = ground_5khz(&d);
    let mut r = independent_run(&ag, Hidden::None);
    let h = 1.0 / 5000.0;
    let tau = 1.0 / (2.0 * std::f64::consts::PI * 0.4);
    let alpha = tau / (tau + h);
    for c in 3..6 {
        for _stage in 0..2 {
            let (mut y, mut x_prev) = (0.0, 0.0);
            for row in r.iter_mut() {
                let x = row[c];
                y = alpha * (y + x - x_prev);
                x_prev = x;
                row[c] = y;
            }
        }
    }
    let p = check_independent("sensor_highpass", r, &ag, &d);
    let channels: Vec<&str> = p["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert_eq!(channels, ["a1", "a2", "a3"]);
}

/// Headless Chromium's DOM after the page's scripts ran.
fn rendered_dom(page: &Path) -> String {
    String::from_utf8_lossy(&common::chromium(&["--dump-dom"], page).stdout).into_owned()
}

fn check_report(dir: &Path, min_plots: usize) {
    let page = dir.join("index.html");
    let html = std::fs::read_to_string(&page).unwrap();
    let figures = html.matches("<figure class=\"fig\"").count();
    assert!(
        figures >= min_plots,
        "{figures} plots in {}",
        page.display()
    );
    let dom = rendered_dom(&page);
    let status = format!("plots drawn: {figures} of {figures}");
    assert!(
        dom.contains(&status),
        "{}: expected '{status}' in the rendered page",
        page.display()
    );
    assert_eq!(dom.matches("data-drawn=\"1\"").count(), figures);
}

#[test]
fn reports_render_and_every_plot_loads_in_chromium() {
    let d = dir("report");
    let nominal = model_copy(POFF, &d, "nominal.toml", "");
    let data = d.join("measured.csv");
    synth(&nominal, &data, "time_offset:seconds=0.006", 41);
    let rep = d.join("diagnose-report");
    rths(&[
        "diagnose",
        s(&data),
        "--model",
        s(&nominal),
        "--report",
        s(&rep),
        "--no-history",
    ]);
    // 6 floor channels × 6 plots each.
    check_report(&rep, 36);
    let html = std::fs::read_to_string(rep.join("index.html")).unwrap();
    assert!(
        html.contains("Verdict: <b>time_offset</b>"),
        "no verdict on the card"
    );
    // compare: the same data against the model's own run, with damper loops.
    let model_run = d.join("model.csv");
    rths(&[
        "synth",
        "--model",
        s(&nominal),
        "--rate",
        "1000",
        "--duration",
        "10",
        "--noise",
        "0",
        "--out",
        s(&model_run),
    ]);
    let rep = d.join("compare-report");
    rths(&["compare", s(&data), s(&model_run), "--report", s(&rep)]);
    check_report(&rep, 6 * 5 + 2);
}

// ---------------------------------------------------------------------------
// Acceptance on the independent generator (issue 21): per case the right
// verdict (or none), the parameters within 10 % and the error after
// --apply within 1.5× the noise floor (the clean vs noisy data).

/// Diagnoses independent data in up to `rounds` rounds, each applying its
/// verdict to the model the next one starts from, until a verdict is none.
/// Returns the verdicts, each round's diagnosis, and the final model's
/// error against the noise floor (after, floor).
fn rounds_on(
    name: &str,
    resp: &[[f64; 6]],
    ag: &[f64],
    d: &Path,
    rounds: usize,
) -> (Vec<String>, Vec<Value>, f64, f64) {
    let (clean, data) = (d.join("clean.csv"), d.join("measured.csv"));
    write_daq(&clean, ag, resp, false);
    write_daq(&data, ag, resp, true);
    let floor = compare(&clean, &data);
    let mut model = model_copy("uncontrolled.toml", d, "round0.toml", "");
    let (mut verdicts, mut diags) = (Vec::new(), Vec::new());
    for r in 1..=rounds {
        let next = d.join(format!("round{r}.toml"));
        let diag = diagnose(&data, &model, &["--apply", s(&next)]);
        let v = diag["verdict"].as_str().unwrap().to_string();
        diags.push(diag);
        if v == "none" {
            break;
        }
        verdicts.push(v);
        model = next;
    }
    let after = error_of(&data, &model);
    let before = diags[0]["baseline_error"].as_f64().unwrap();
    eprintln!(
        "{name}: verdicts {verdicts:?}; error {before:.3} % → {after:.3} %; noise floor {floor:.3} % (diagnosis's estimate {:.3} %)",
        diags[0]["noise_floor"].as_f64().unwrap()
    );
    (verdicts, diags, after, floor)
}

/// The effect `name`'s parameters in the last model of a run of rounds.
fn applied_params(d: &Path, rounds: usize, name: &str) -> toml::Table {
    let text = std::fs::read_to_string(d.join(format!("round{rounds}.toml"))).unwrap();
    let t: toml::Table = toml::from_str(&text).unwrap();
    t["effects"]
        .as_array()
        .unwrap()
        .iter()
        .rev()
        .find(|e| e["effect"].as_str() == Some(name))
        .unwrap_or_else(|| panic!("no {name} in {text}"))
        .as_table()
        .unwrap()
        .clone()
}

fn within(p: &toml::Table, key: &str, truth: f64, tol: f64) {
    let got = p[key]
        .as_float()
        .or(p[key].as_integer().map(|i| i as f64))
        .unwrap();
    assert!(
        ((got - truth) / truth).abs() <= tol,
        "{key}: fitted {got}, true {truth}"
    );
}

#[test]
fn independent_data_without_a_hidden_effect_gives_none() {
    let d = dir("ind-null");
    let ag = ground_5khz(&d);
    let r = independent_run(&ag, Hidden::None);
    let (verdicts, diags, after, floor) = rounds_on("null", &r, &ag, &d, 1);
    assert!(verdicts.is_empty(), "{}", diags[0]["explanation"]);
    let best = &diags[0]["candidates"][0];
    assert!(best["tolerance"]["limit"].as_f64().is_some());
    assert!(after <= 1.5 * floor, "{after} vs floor {floor}");
}

#[test]
fn independent_appendage_is_told_from_floor_mass() {
    // 8 % of floor 3's mass at 3.2 Hz, ζ 2 %: near the first mode, so a
    // heavier floor 3 fits much of it.
    let d = dir("ind-appendage");
    let ag = ground_5khz(&d);
    let r = independent_run(&ag, Hidden::Appendage(3, 0.08, 3.2, 0.02));
    let (verdicts, _, after, floor) = rounds_on("appendage", &r, &ag, &d, 3);
    assert_eq!(
        verdicts.last().map(String::as_str),
        Some("appendage"),
        "{verdicts:?}"
    );
    let p = applied_params(&d, verdicts.len(), "appendage");
    assert_eq!(p["floor"].as_integer(), Some(3));
    within(&p, "mass_ratio", 0.08, 0.10);
    within(&p, "frequency_hz", 3.2, 0.10);
    within(&p, "damping", 0.02, 0.10);
    assert!(after <= 1.5 * floor, "{after} vs floor {floor}");
}

#[test]
fn independent_appendage_above_the_highest_mode_is_named_appendage() {
    // 5 % of floor 3's mass at 18 Hz, ζ 2 %: 1.46× the highest mode
    // (12.3 Hz), where a heavier floor explains part of it.
    let d = dir("ind-appendage-high");
    let ag = ground_5khz(&d);
    let r = independent_run(&ag, Hidden::Appendage(3, 0.05, 18.0, 0.02));
    let (verdicts, _, after, floor) = rounds_on("appendage-high", &r, &ag, &d, 2);
    assert_eq!(
        verdicts.first().map(String::as_str),
        Some("appendage"),
        "{verdicts:?}"
    );
    let p = applied_params(&d, verdicts.len(), "appendage");
    assert_eq!(p["floor"].as_integer(), Some(3));
    within(&p, "frequency_hz", 18.0, 0.05);
    within(&p, "mass_ratio", 0.05, 0.2);
    assert!(after <= 1.5 * floor, "{after} vs floor {floor}");
}

/// Story 1's peak drift in the linear run and its story stiffness
/// K[0][0] + K[0][1] (the frame's first story, from the file).
fn story1(ag: &[f64]) -> (f64, f64) {
    let r = independent_run(ag, Hidden::None);
    let peak = r.iter().fold(0.0f64, |m, x| m.max(x[0].abs()));
    let f = frame();
    (peak, f.k[0][0] + f.k[0][1])
}

/// A hidden story law found as `story_restoring_force` with `term` on
/// story 1, its coefficient within 10 % of `truth`.
fn check_story_law(name: &str, hidden: Hidden, term: &str, truth: f64) {
    let d = dir(name);
    let ag = ground_5khz(&d);
    let r = independent_run(&ag, hidden);
    let (verdicts, diags, after, floor) = rounds_on(name, &r, &ag, &d, 2);
    assert_eq!(
        verdicts.first().map(String::as_str),
        Some("story_restoring_force"),
        "{}",
        diags[0]["explanation"]
    );
    let p = applied_params(&d, verdicts.len(), "story_restoring_force");
    assert_eq!(p["story"].as_integer(), Some(1), "{p}");
    let terms = p["terms"].as_array().unwrap();
    let t = terms
        .iter()
        .find(|t| t["term"].as_str() == Some(term))
        .unwrap_or_else(|| panic!("no {term} in {p}"));
    eprintln!(
        "{name}: story 1 {term}: true {truth:.4e}, fitted {}",
        t["coefficient"]
    );
    within(t.as_table().unwrap(), "coefficient", truth, 0.10);
    assert!(
        diags[0]["candidates"][0]["drift_evidence"]["after_n"].is_array(),
        "{}",
        diags[0]["candidates"][0]
    );
    assert!(after <= 1.5 * floor, "{after} vs floor {floor}");
}

#[test]
fn independent_hardening_cubic_story_is_discovered() {
    // +20 % of the story's linear force at the peak drift.
    let (peak, k1) = story1(&ground_5khz(&dir("ind-hardening-peak")));
    let k3 = 0.2 * k1 / (peak * peak);
    check_story_law("ind-hardening", Hidden::Cubic(1, k3), "d3", k3);
}

#[test]
fn independent_softening_cubic_story_is_discovered() {
    let (peak, k1) = story1(&ground_5khz(&dir("ind-softening-peak")));
    let k3 = -0.12 * k1 / (peak * peak);
    check_story_law("ind-softening", Hidden::Cubic(1, k3), "d3", k3);
}

#[test]
fn independent_gap_story_is_discovered() {
    // A spring of 30 % of the story's stiffness engaging beyond 40 % of
    // the peak drift.
    let (peak, k1) = story1(&ground_5khz(&dir("ind-gap-peak")));
    check_story_law(
        "ind-gap",
        Hidden::Gap(1, 0.3 * k1, 0.4 * peak),
        "gap",
        0.3 * k1,
    );
}

#[test]
fn independent_appendage_and_clock_offset_are_found_in_two_rounds() {
    // A structural effect (an appendage on floor 2) and a sensor-side one
    // (the responses 4 ms behind the table: 20 samples at 5 kHz), hidden
    // together; each round fixes one, and the history shows the fall.
    let d = dir("ind-two");
    let ag = ground_5khz(&d);
    let r = independent_run(&ag, Hidden::Appendage(2, 0.06, 6.0, 0.03));
    let delayed: Vec<[f64; 6]> = (0..r.len())
        .map(|i| if i >= 20 { r[i - 20] } else { [0.0; 6] })
        .collect();
    let (verdicts, diags, after, floor) = rounds_on("two", &delayed, &ag, &d, 3);
    assert!(
        verdicts.len() == 2
            && verdicts.contains(&"appendage".to_string())
            && verdicts.contains(&"time_offset".to_string()),
        "{verdicts:?}"
    );
    let p = applied_params(&d, 2, "appendage");
    assert_eq!(p["floor"].as_integer(), Some(2));
    within(&p, "mass_ratio", 0.06, 0.10);
    within(&p, "frequency_hz", 6.0, 0.10);
    let t = applied_params(&d, 2, "time_offset");
    within(&t, "seconds", 0.004, 0.10);
    assert!(after <= 1.5 * floor, "{after} vs floor {floor}");
    let errors: Vec<f64> = diags
        .iter()
        .map(|d| d["baseline_error"].as_f64().unwrap())
        .collect();
    let (revs, text) = history(&d, &[]);
    assert_eq!(revs.len(), 3, "{text}");
    assert!(
        revs[0] > revs[1] && revs[1] > revs[2],
        "{text} ({errors:?})"
    );
}
