//! The virtual lab: a model (with its effects) run under a given excitation,
//! and seeded sensor noise, giving a measurement table. The same
//! code runs the model inside the diagnosis, so a synthesized record and its
//! diagnosis can differ only by what the data says.

use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use rths_models::{config::ModelFile, effects, sample::Sample, structure::Structure};
use rths_nodes::sim::Simulation;

use crate::Error;

/// Measurement-table columns a simulated run of `floors` floors fills:
/// t, ag, x1…xn, a1…an, fd, xd, v_cmd.
pub fn columns(floors: usize) -> Vec<String> {
    let mut c = vec!["t".to_string(), "ag".to_string()];
    c.extend((1..=floors).map(|i| format!("x{i}")));
    c.extend((1..=floors).map(|i| format!("a{i}")));
    c.extend(["fd", "xd", "v_cmd"].map(String::from));
    c
}

/// One table row in [`columns`] order.
pub fn row(s: &Sample) -> Vec<f64> {
    let mut r = vec![s.t, s.ag];
    r.extend_from_slice(&s.x);
    r.extend_from_slice(&s.a);
    r.extend([s.fd, s.xd, s.v_cmd]);
    r
}

/// The excitation held over each step: the mean of the linear interpolation
/// of the samples over [k, k+1], (ag[k] + ag[k+1])/2. A measured record is a
/// sampled continuous signal; holding ag[k] itself would delay the model by
/// half a sample (0.5 ms at 1 kHz), a bias the delay estimate would absorb.
pub fn held(ag: &[f64]) -> Vec<f64> {
    (0..ag.len())
        .map(|k| 0.5 * (ag[k] + ag.get(k + 1).copied().unwrap_or(ag[k])))
        .collect()
}

/// The model's run at `rate_hz` under the ground acceleration `ag` (samples,
/// held as [`held`]), before the measurement chain.
pub fn run_raw(
    model: &ModelFile,
    structure: &Structure,
    ag: &[f64],
    rate_hz: f64,
) -> Result<Vec<Sample>, Error> {
    let mut m = model.clone();
    m.run.rate_hz = rate_hz;
    let mut sim = Simulation::from_model(&m, structure, held(ag)).map_err(Error::from_build)?;
    let mut out = Vec::with_capacity(ag.len());
    for (k, &g) in ag.iter().enumerate() {
        let mut s = *sim
            .step()
            .map_err(|e| Error::Run(format!("{e} at step {k}")))?;
        s.ag = g;
        let finite = s.x.iter().chain(&s.v).chain(&s.a).all(|v| v.is_finite())
            && s.fd.is_finite()
            && s.xd.is_finite();
        if !finite {
            return Err(Error::Run(format!(
                "the model diverged at t = {:.4} s",
                k as f64 / rate_hz
            )));
        }
        out.push(s);
    }
    Ok(out)
}

/// The model's run as its sensors record it.
pub fn run(
    model: &ModelFile,
    structure: &Structure,
    ag: &[f64],
    rate_hz: f64,
) -> Result<Vec<Sample>, Error> {
    let mut s = run_raw(model, structure, ag, rate_hz)?;
    effects::apply_sensors(
        &effects::sensor_effects(&model.effects),
        1.0 / rate_hz,
        &mut s,
    )?;
    Ok(s)
}

/// Adds white Gaussian noise of `fraction` × each channel's RMS to the
/// sensor channels (all of [`columns`] but `t` and the command `v_cmd`,
/// which is known exactly).
pub fn add_noise(samples: &mut [Sample], fraction: f64, seed: u64) {
    if fraction <= 0.0 || samples.is_empty() {
        return;
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let n = samples.len() as f64;
    let sensed = columns(samples[0].floors());
    for name in sensed[1..sensed.len() - 1].iter().map(String::as_str) {
        let rms = if name == "ag" {
            (samples.iter().map(|s| s.ag * s.ag).sum::<f64>() / n).sqrt()
        } else {
            let c = effects::column(samples, name).unwrap_or_default();
            (c.iter().map(|v| v * v).sum::<f64>() / n).sqrt()
        };
        let std = fraction * rms;
        for s in samples.iter_mut() {
            let e: f64 = StandardNormal.sample(&mut rng);
            let v = if name == "ag" {
                &mut s.ag
            } else if let Some(v) = s.channel_mut(name) {
                v
            } else {
                continue;
            };
            *v += std * e;
        }
    }
}

/// A displacement-controlled damper test (damper-only data, Sec. 4.2.2): for
/// each command level in `levels_v`, `segment_s` seconds of a three-sine
/// displacement (1.0 Hz 4 mm, 2.5 Hz 2 mm, 4.1 Hz 1 mm; ramped in over the
/// first second and out over the last) at `rate_hz`,
/// applied to the model's damper (with its damper effects). Fills `t`,
/// `xd`, `fd` and `v_cmd`.
pub fn damper_test(
    model: &ModelFile,
    rate_hz: f64,
    levels_v: &[f64],
    segment_s: f64,
) -> Result<Vec<Sample>, Error> {
    use rths_models::damper::{Damper, Kinematics};
    let dt = 1.0 / rate_hz;
    let per = (segment_s * rate_hz).round() as usize;
    let u0 = levels_v.first().copied().unwrap_or(0.0);
    let mut damper = rths_models::assembly::damper_from_model(model, u0)?
        .ok_or_else(|| Error::Data("the model has no damper (damper.model = \"none\")".into()))?;
    let sines = [(1.0, 4e-3), (2.5, 2e-3), (4.1, 1e-3)];
    // 1-s cosine ramps in and out, as a test rig runs: no step in velocity.
    let total = (per * levels_v.len()) as f64 * dt;
    let kin = |t: f64| {
        let (mut x, mut v) = (0.0, 0.0);
        for (f, a) in sines {
            let w = 2.0 * std::f64::consts::PI * f;
            x += a * (w * t).sin();
            v += a * w * (w * t).cos();
        }
        let pi = std::f64::consts::PI;
        let left = total - dt - t;
        let (r, dr) = if t < 1.0 {
            (0.5 * (1.0 - (pi * t).cos()), 0.5 * pi * (pi * t).sin())
        } else if left < 1.0 {
            (
                0.5 * (1.0 - (pi * left).cos()),
                -0.5 * pi * (pi * left).sin(),
            )
        } else {
            (1.0, 0.0)
        };
        Kinematics {
            x: r * x,
            v: r * v + dr * x,
        }
    };
    let mut out = Vec::with_capacity(per * levels_v.len());
    let mut prev: Option<(Kinematics, f64)> = None;
    for (k, u) in levels_v
        .iter()
        .flat_map(|u| std::iter::repeat_n(*u, per))
        .enumerate()
    {
        let t = k as f64 * dt;
        let now = kin(t);
        if let Some((p, pu)) = prev {
            damper.advance(p, now, pu, dt);
        }
        let fd = damper.force(now);
        if !fd.is_finite() {
            return Err(Error::Run(format!(
                "the damper model diverged at t = {t:.4} s"
            )));
        }
        out.push(Sample {
            t,
            fd,
            xd: now.x,
            v_cmd: u,
            ..Sample::default()
        });
        prev = Some((now, u));
    }
    Ok(out)
}

/// An open-loop actuator test (Sec. 6.1.1): a band-limited white-noise
/// displacement command (8th-order Butterworth at `band_hz`, RMS `rms_m`,
/// seeded) held over each sample and applied to the transfer function `tf`;
/// returns (command, displacement) at `rate_hz` for `duration_s`.
pub fn actuator_test(
    tf: &rths_models::actuator::TransferFunction,
    rate_hz: f64,
    duration_s: f64,
    band_hz: f64,
    rms_m: f64,
    seed: u64,
) -> Result<(Vec<f64>, Vec<f64>), Error> {
    let n = (duration_s * rate_hz).round() as usize + 1;
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let white: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
    let lp = rths_analysis::filter::Butterworth::low_pass(8, band_hz, rate_hz)
        .map_err(|e| Error::Data(format!("band: {e}")))?;
    let mut cmd = lp.filter(&white);
    let r = (cmd.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    for v in cmd.iter_mut() {
        *v *= rms_m / r.max(1e-300);
    }
    let ss = tf.state_space()?.padded(4)?;
    let d: rths_models::state_space::Discrete<4, 1, 1> = ss.discretize(1.0 / rate_hz)?;
    let mut x = nalgebra::SVector::<f64, 4>::zeros();
    let y = cmd
        .iter()
        .map(|&c| {
            let u = nalgebra::Vector1::new(c);
            let out = d.output(&x, &u)[0];
            x = d.advance(&x, &u);
            out
        })
        .collect();
    Ok((cmd, y))
}
