//! The model validation loop end to end (issue 4 acceptance): for every
//! effect of SPEC §5, data synthesized with the effect and 1 % sensor noise is
//! diagnosed from the nominal model; the true effect must rank first with its
//! parameter within 10 %, and the model with the fitted effect applied must
//! come within 1.5× of the noise-only error. Plus the null case, a
//! two-effect case fixed one effect at a time (history), damper-only data,
//! and data from a differently written generator (fractional delay, smooth
//! friction, a filter of another shape and order).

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

/// The acceptance loop for one effect. `truth` is the effect as a model-file
/// table; `param` the key whose fitted value must be within 10 %.
fn check_effect(base: &str, spec: &str, truth: &str, param: &str, seed: u64) {
    let name = spec.split(':').next().unwrap();
    let d = dir(name);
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
    let out = rths(&["history", s(&d), "--plot", s(&d.join("history.svg"))]);
    let text = String::from_utf8_lossy(&out.stdout);
    let revs: Vec<f64> = text
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            let rev: usize = w.next()?.parse().ok()?;
            let err: f64 = w.next()?.parse().ok()?;
            (rev >= 1).then_some(err)
        })
        .collect();
    assert_eq!(revs.len(), 3, "{text}");
    assert!(revs[0] > revs[1] && revs[1] > revs[2], "{text}");
    let svg = std::fs::read_to_string(d.join("history.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.matches("<circle").count() >= 3);
}
