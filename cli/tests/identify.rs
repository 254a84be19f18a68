//! `rths identify actuator` end to end on `rths synth --actuator-test` data
//! (issue 5): each of the four actuator transfer functions (Eq. 6.1,
//! 6.2a–c) is recovered within 2 % in magnitude and 2° in phase over
//! 0–20 Hz from 30 s of band-limited white noise with 1 % measurement noise.

use std::{path::Path, process::Command};

use rths_models::actuator::by_name as actuator_by_name;

fn root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `rths args…` from the project root; must succeed; its stdout and stderr.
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

#[test]
fn identify_actuator_recovers_each_transfer_function() {
    let dir = std::env::temp_dir().join(format!("rths-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (i, name) in [
        "hit-eq-6.1",
        "purdue-off-eq-6.2a",
        "purdue-on-eq-6.2b",
        "purdue-avg-eq-6.2c",
    ]
    .iter()
    .enumerate()
    {
        let data = dir.join(format!("{name}.csv"));
        let json = dir.join(format!("{name}.json"));
        let seed = (10 + i).to_string();
        for args in [
            vec![
                "synth",
                "--actuator-test",
                name,
                "--seed",
                &seed,
                "--out",
                data.to_str().unwrap(),
            ],
            vec![
                "identify",
                "actuator",
                data.to_str().unwrap(),
                "--json",
                json.to_str().unwrap(),
            ],
        ] {
            rths(&args);
        }
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let truth = actuator_by_name(name).unwrap().unwrap();
        let fit = v["fit"].as_array().unwrap();
        assert_eq!(fit.len(), 20);
        for p in fit {
            let f = p["f_hz"].as_f64().unwrap();
            let t = truth.eval(f);
            let gain = p["gain"].as_f64().unwrap() / t.norm();
            let dphase = p["phase_deg"].as_f64().unwrap() - t.arg().to_degrees();
            let dphase = (dphase + 180.0).rem_euclid(360.0) - 180.0;
            assert!(
                (gain - 1.0).abs() < 0.02 && dphase.abs() < 2.0,
                "{name} at {f} Hz: gain ratio {gain}, phase error {dphase}°"
            );
        }
    }
}

/// A 5 kHz loop recorded at 1 kHz (every fifth sample kept): with the
/// loop's hold rate given, the hold divided out is the loop's 0.2 ms one
/// and the fit stays within 2 % and 2° over 1–20 Hz; dividing out a 1 kHz
/// hold instead credits the actuator with 0.4 ms of lead (2.9° at 20 Hz).
#[test]
fn identify_actuator_divides_out_the_loops_hold_not_the_datas() {
    let dir = std::env::temp_dir().join(format!("rths-identify-hold-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let name = "purdue-avg-eq-6.2c";
    let fast = dir.join("loop-5k.csv");
    let slow = dir.join("logged-1k.csv");
    rths(&[
        "synth",
        "--actuator-test",
        name,
        "--rate",
        "5000",
        "--noise",
        "0.01",
        "--seed",
        "31",
        "--out",
        fast.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&fast).unwrap();
    let mut lines = text.lines();
    let mut kept = format!("{}\n", lines.next().unwrap());
    for l in lines.step_by(5) {
        kept += l;
        kept.push('\n');
    }
    std::fs::write(&slow, kept).unwrap();
    let truth = actuator_by_name(name).unwrap().unwrap();
    // The largest phase error over 1–20 Hz with the hold at `hold`.
    let worst_phase = |hold: Option<&str>| {
        let json = dir.join(format!("fit-{}.json", hold.unwrap_or("data")));
        let mut args = vec!["identify", "actuator", slow.to_str().unwrap()];
        if let Some(h) = hold {
            args.extend(["--hold-rate", h]);
        }
        args.extend(["--json", json.to_str().unwrap()]);
        let out = rths(&args);
        assert!(out.contains("1000 Hz"), "{out}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let mut worst: f64 = 0.0;
        for p in v["fit"].as_array().unwrap() {
            let f = p["f_hz"].as_f64().unwrap();
            let t = truth.eval(f);
            let gain = p["gain"].as_f64().unwrap() / t.norm();
            let dphase = p["phase_deg"].as_f64().unwrap() - t.arg().to_degrees();
            let dphase = (dphase + 180.0).rem_euclid(360.0) - 180.0;
            assert!(
                (gain - 1.0).abs() < 0.02,
                "{hold:?} at {f} Hz: gain ratio {gain}"
            );
            worst = worst.max(dphase.abs());
        }
        worst
    };
    let right = worst_phase(Some("5000"));
    assert!(right < 2.0, "with the loop's hold: {right}° phase error");
    let wrong = worst_phase(None);
    assert!(
        wrong > 2.5,
        "the data-rate hold should show its 0.4 ms bias, got {wrong}°"
    );
}

// ---------------------------------------------------------------------------
// Full damper identification on data from Spencer devices far from HIT's,
// generated here by an independent integrator (forward Euler at 60 kHz,
// not the project's RK4), sampled at 3 kHz with its time column written to
// 7 decimals (rounded, as exported files are), 1 % noise on force and LVDT.

/// Spencer parameters in the model file's order and names.
#[derive(Clone, Copy)]
struct Device {
    alpha: (f64, f64),
    c0: (f64, f64),
    c1: (f64, f64),
    k0: f64,
    k1: f64,
    a: f64,
    beta: f64,
    gamma: f64,
    n: f64,
    eta: f64,
}

impl Device {
    fn hit() -> Self {
        Device {
            alpha: (2740.734, 10010.25),
            c0: (175.13, 1709.24),
            c1: (3353.68, 175.13),
            k0: 1940.41,
            k1: 1.58,
            a: 155.32,
            beta: 36332.07,
            gamma: 36332.07,
            n: 2.0,
            eta: 60.0,
        }
    }

    /// α, c0 and k0 scaled by `s`, A, β, γ by other factors.
    fn scaled(s: f64, a: f64, b: f64, g: f64) -> Self {
        let h = Self::hit();
        Device {
            alpha: (h.alpha.0 * s, h.alpha.1 * s),
            c0: (h.c0.0 * s, h.c0.1 * s),
            c1: (h.c1.0 * s, h.c1.1 * s),
            k0: h.k0 * s,
            k1: h.k1 * s,
            a: h.a * a,
            beta: h.beta * b,
            gamma: h.gamma * g,
            ..h
        }
    }

    fn toml(&self) -> String {
        format!(
            "[damper]\nmodel = \"spencer\"\n\n[damper.parameters]\nalpha_a = {}\nalpha_b = {}\nc0a = {}\nc0b = {}\nc1a = {}\nc1b = {}\nk0 = {}\nk1 = {}\ngamma = {}\nbeta = {}\nA = {}\nx0 = 0.0\nn = {}\neta = {}\n",
            self.alpha.0,
            self.alpha.1,
            self.c0.0,
            self.c0.1,
            self.c1.0,
            self.c1.1,
            self.k0,
            self.k1,
            self.gamma,
            self.beta,
            self.a,
            self.n,
            self.eta
        )
    }
}

/// xorshift64 uniform in [0, 1).
fn uniform(state: &mut u64) -> f64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// A damper test of `dev` at 3 kHz for `seconds`: displacement a sum of 40
/// random-phase sines between 0.2 and 20 Hz (`stroke_m` RMS), command
/// `command(t)`; writes t, xd, fd, v_cmd.
fn damper_test(
    path: &Path,
    dev: Device,
    seconds: f64,
    stroke_m: f64,
    command: &dyn Fn(f64, &mut u64) -> f64,
) {
    let mut rng: u64 = 0x853C_49E6_748F_EA9B;
    let sines: Vec<(f64, f64)> = (0..40)
        .map(|i| {
            let f = 0.2 * (100f64).powf(i as f64 / 39.0);
            (f, 2.0 * std::f64::consts::PI * uniform(&mut rng))
        })
        .collect();
    let amp = stroke_m * (2.0 / 40.0f64).sqrt();
    let x_at = |t: f64| -> (f64, f64) {
        sines.iter().fold((0.0, 0.0), |(x, v), (f, p)| {
            let w = 2.0 * std::f64::consts::PI * f;
            // Amplitude falling with frequency, like a shaker's stroke limit.
            let a = amp / (1.0 + f / 5.0);
            (x + a * (w * t + p).sin(), v + a * w * (w * t + p).cos())
        })
    };
    let sub = 20;
    let fs = 3000.0;
    let h = 1.0 / (fs * sub as f64);
    let (mut y, mut z, mut u) = (0.0, 0.0, 0.0);
    let mut text = String::from("t,xd,fd,v_cmd\n");
    let mut noise: u64 = 0x2545_F491_4F6C_DD1D;
    let mut gauss = move || {
        let (u1, u2) = (uniform(&mut noise).max(1e-300), uniform(&mut noise));
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    };
    let samples = (seconds * fs) as usize;
    let mut rows = Vec::with_capacity(samples);
    let mut cmd_state: u64 = 0x9E37_79B9_7F4A_7C15;
    for k in 0..samples {
        let t = k as f64 / fs;
        let v_cmd = command(t, &mut cmd_state);
        let (x, xv) = x_at(t);
        let coef = |p: (f64, f64)| p.0 + p.1 * u;
        let (alpha, c0, c1) = (coef(dev.alpha), coef(dev.c0), coef(dev.c1));
        let yd = (alpha * z + c0 * xv + dev.k0 * (x - y)) / (c0 + c1);
        let f = c1 * yd + dev.k1 * x;
        rows.push((t, x, f, v_cmd));
        for s in 0..sub {
            let (x, xv) = x_at(t + s as f64 * h);
            let coef = |p: (f64, f64)| p.0 + p.1 * u;
            let (alpha, c0, c1) = (coef(dev.alpha), coef(dev.c0), coef(dev.c1));
            let yd = (alpha * z + c0 * xv + dev.k0 * (x - y)) / (c0 + c1);
            let r = xv - yd;
            let za = z.abs();
            let zd = -dev.gamma * r.abs() * z * za.powf(dev.n - 1.0)
                - dev.beta * r * za.powf(dev.n)
                + dev.a * r;
            y += h * yd;
            z += h * zd;
            u += h * (-dev.eta * (u - v_cmd));
        }
    }
    let rms = |c: fn(&(f64, f64, f64, f64)) -> f64| {
        (rows.iter().map(|r| c(r).powi(2)).sum::<f64>() / rows.len() as f64).sqrt()
    };
    let (xr, fr) = (rms(|r| r.1), rms(|r| r.2));
    for (t, x, f, c) in rows {
        text.push_str(&format!(
            "{t:.7},{:e},{:e},{c}\n",
            x + 0.01 * xr * gauss(),
            f + 0.01 * fr * gauss()
        ));
    }
    std::fs::write(path, text).unwrap();
}

/// The damper-only diagnosis's force NRMSE [%] of `model` on `data`.
fn damper_error(data: &Path, model: &Path) -> f64 {
    let json = data.with_extension(format!(
        "{}.json",
        model.file_stem().unwrap().to_str().unwrap()
    ));
    rths(&[
        "diagnose",
        data.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--no-history",
        "--only",
        "damper_voltage_lag",
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    v["baseline_error"].as_f64().unwrap()
}

/// `--apply` of the diagnosis from the viscous model on `dev`'s test: the
/// fitted model's force NRMSE must be within 1.1× the true model's.
fn check_device(name: &str, dev: Device, stroke_m: f64, command: &dyn Fn(f64, &mut u64) -> f64) {
    let root = root();
    let dir = std::env::temp_dir().join(format!("rths-damper-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("test.csv");
    damper_test(&data, dev, 10.0, stroke_m, command);
    let base = std::fs::read_to_string(root.join("configs/models/damper-viscous.toml")).unwrap();
    let base = base.replace(
        "file = \"../structures/",
        &format!(
            "file = \"{}/",
            root.join("configs/structures")
                .canonicalize()
                .unwrap()
                .display()
        ),
    );
    let viscous = dir.join("viscous.toml");
    std::fs::write(&viscous, &base).unwrap();
    let head = &base[..base.find("[damper]").unwrap()];
    let tail = &base[base.find("[controller]").unwrap()..];
    let truth = dir.join("truth.toml");
    std::fs::write(&truth, format!("{head}{}\n{tail}", dev.toml())).unwrap();
    let applied = dir.join("applied.toml");
    let json = dir.join("diag.json");
    let out = rths(&[
        "diagnose",
        data.to_str().unwrap(),
        "--model",
        viscous.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--no-history",
        "--apply",
        applied.to_str().unwrap(),
    ]);
    assert!(out.contains("t is rounded"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["verdict"], "damper_hysteresis", "{out}");
    let (before, fitted, true_err) = (
        v["baseline_error"].as_f64().unwrap(),
        damper_error(&data, &applied),
        damper_error(&data, &truth),
    );
    eprintln!(
        "{name}: force NRMSE {before:.2} % (viscous) → {fitted:.2} % (fitted); true model {true_err:.2} %"
    );
    assert!(
        fitted <= 1.1 * true_err,
        "{name}: fitted {fitted:.2} % vs true {true_err:.2} %"
    );
}

fn levels_0_to_2v(t: f64, _: &mut u64) -> f64 {
    [0.0, 0.5, 1.0, 1.5, 2.0][((t / 2.0) as usize).min(4)]
}

#[test]
fn a_damper_ten_times_smaller_than_hits_is_identified_at_constant_levels() {
    check_device(
        "small",
        Device::scaled(0.1, 2.0, 5.0, 3.0),
        2e-3,
        &levels_0_to_2v,
    );
}

#[test]
fn a_damper_ten_times_larger_than_hits_is_identified_at_constant_levels() {
    check_device(
        "large",
        Device::scaled(10.0, 0.5, 0.2, 0.4),
        8e-3,
        &levels_0_to_2v,
    );
}

#[test]
fn a_damper_under_random_voltage_is_identified_with_its_lag() {
    // A new random level in 0–2.25 V every 50 ms, and a slower driver.
    let dev = Device {
        eta: 120.0,
        ..Device::scaled(1.0, 1.5, 0.5, 2.0)
    };
    let random = |t: f64, state: &mut u64| {
        // The same level over each 50-ms slot: the slot seeds its draw.
        let slot = (t / 0.05) as u64;
        let mut s = state.wrapping_add(slot.wrapping_mul(0x9E37_79B9_7F4A_7C15)) | 1;
        uniform(&mut s);
        2.25 * uniform(&mut s)
    };
    check_device("random-voltage", dev, 4e-3, &random);
}
