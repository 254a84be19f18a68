//! The MR damper from measured data: its kinematics from a noisy LVDT
//! signal, the model driven by measured displacement and command, and the
//! whole Spencer model (Eq. 4.1–4.2) fitted to it, linear in the command
//! (α = α_a + α_b·u, c0, c1 likewise, Eq. 4.2a–c) with the current
//! driver's lag η inside the fit, from starts scaled to the device.

use rths_analysis::{criteria::rms, filter::Butterworth, spectral::welch};
use rths_models::{
    config::{ControllerSection, ModelFile},
    damper::{Damper, DamperModel, Kinematics, Spencer, SpencerParams},
};

use serde::Serialize;

use crate::{fit, measured::Measured};

/// Parameters the hysteresis fit adds: the whole Spencer set (α, c0, c1 at
/// 0 V and per volt, k0, k1, x0, β, γ, n, η; A is the scale of z, which α
/// absorbs).
pub const FITTED: usize = 13;

/// Start of the fit, after the voltage lag and the z build-up [s].
const SETTLE_S: f64 = 0.2;

/// Force NRMSE of `y` against `m` (a fraction).
pub(crate) fn nrmse(m: &[f64], y: &[f64]) -> f64 {
    let r: Vec<f64> = m.iter().zip(y).map(|(a, b)| a - b).collect();
    rms(&r) / rms(m).max(1e-300)
}

/// Contiguous runs of (nearly) constant command, at least 0.5 s long:
/// (level, start, end).
fn levels(cmd: &[f64], dt: f64) -> Vec<(f64, usize, usize)> {
    let min_len = (0.5 / dt) as usize;
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=cmd.len() {
        if i == cmd.len() || (cmd[i] - cmd[start]).abs() > 0.02 {
            if i - start >= min_len {
                out.push((cmd[start], start, i));
            }
            start = i;
        }
    }
    out
}

/// The force error of the fitted model over one constant-command level.
#[derive(Debug, Clone, Serialize)]
pub struct LevelError {
    /// The level's command [V or A].
    pub command: f64,
    pub samples: usize,
    /// Force NRMSE over the level (a fraction).
    pub nrmse: f64,
}

/// A full Spencer fit: the parameters, the force NRMSE over the record and
/// per constant-command level (none when the command varies throughout).
#[derive(Debug, Clone, Serialize)]
pub struct DamperFit {
    pub parameters: SpencerParams,
    pub nrmse: f64,
    pub levels: Vec<LevelError>,
}

/// The fitted coordinates θ: logarithms of the positive parameters, n and
/// x0/x_rms as they are. The order of [`SpencerParams`].
const ALPHA_A: usize = 0;
const ALPHA_B: usize = 1;
const C0B: usize = 3;
const C1B: usize = 5;
const X0: usize = 8;
/// A is held at its start: the Bouc–Wen law is invariant under
/// (α, A, β, γ) → (α/s, A·s, β·s^{1−n}, γ·s^{1−n}) with z → s·z, so A only
/// sets the scale of z, which α absorbs. Fitting it too would leave a flat
/// direction; holding it loses no force the model can make.
const A_SCALE: usize = 9;
const N_EXP: usize = 12;
const ETA: usize = 13;

fn to_theta(p: &SpencerParams, x_rms: f64) -> [f64; 14] {
    let l = |v: f64| v.max(1e-12).ln();
    [
        l(p.alpha_a),
        l(p.alpha_b),
        l(p.c0a),
        l(p.c0b),
        l(p.c1a),
        l(p.c1b),
        l(p.k0),
        l(p.k1),
        p.x0 / x_rms,
        l(p.a),
        l(p.beta),
        l(p.gamma),
        p.n,
        l(p.eta),
    ]
}

fn from_theta(t: &[f64; 14], x_rms: f64) -> SpencerParams {
    SpencerParams {
        alpha_a: t[0].exp(),
        alpha_b: t[1].exp(),
        c0a: t[2].exp(),
        c0b: t[3].exp(),
        c1a: t[4].exp(),
        c1b: t[5].exp(),
        k0: t[6].exp(),
        k1: t[7].exp(),
        x0: t[8] * x_rms,
        a: t[9].exp(),
        beta: t[10].exp(),
        gamma: t[11].exp(),
        n: t[N_EXP],
        eta: t[ETA].exp(),
    }
}

/// The model's force on the record, from rest with y at the piston.
fn replay(p: SpencerParams, kin: &[Kinematics], cmd: &[f64], dt: f64) -> Option<Vec<f64>> {
    let mut s = Spencer::new(p, 2, cmd.first().copied().unwrap_or(0.0)).ok()?;
    // The internal dashpot displacement y relaxes with (c0 + c1)/k0, which
    // can be seconds: start it at the piston's position, not at 0.
    s.state.y = kin.first().map_or(0.0, |k| k.x);
    let f = damper_replay(&mut DamperModel::Spencer(s), kin, cmd, dt);
    f.iter().all(|v| v.is_finite()).then_some(f)
}

/// Fits the whole Spencer model (Eq. 4.1–4.2) to measured kinematics,
/// force and command by bounded Levenberg–Marquardt on the low-passed force
/// residual, with α, c0 and c1 linear in the command (Eq. 4.2a–c) and the
/// current driver's η (Eq. 4.2d) inside the fit, so that it works on
/// constant levels and on a command that varies all the time alike.
///
/// Device size does not matter: scaling α, c0, c1, k0 and k1 together
/// scales the force exactly (ẏ is unchanged), so every start is scaled to
/// the measured force by least squares first. Starts: the seed's device
/// (Table 4.1) with A × {0.3, 1, 3} and β = γ × {0.01 … 100} (the
/// hysteresis loop's yield displacement), the best two refined. Parameters
/// the data cannot inform stay fixed: the per-volt slopes under a single
/// level, η under a constant command. `eta` is η's start [1/s].
pub fn fit_spencer(
    kin: &[Kinematics],
    fd: &[f64],
    cmd: &[f64],
    dt: f64,
    eta: f64,
    filter: Option<&Butterworth>,
) -> DamperFit {
    let hit = SpencerParams {
        eta,
        ..SpencerParams::hit_table_4_1()
    };
    let low = |f: Vec<f64>| match filter {
        Some(flt) => flt.filtfilt(&f),
        None => f,
    };
    let fm = low(fd.to_vec());
    let settle = ((SETTLE_S / dt) as usize).min(fm.len() / 4);
    let scale_m = rms(&fm[settle..]).max(1e-300);
    let x_rms = rms(&kin.iter().map(|k| k.x).collect::<Vec<_>>()).max(1e-9);
    let (cmin, cmax) = cmd
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    let varies = cmax - cmin > 0.02;
    // The per-volt slopes need several commands; a level at 0 V still
    // informs the 0-V coefficients only.
    let slopes = varies;
    let residual = |p: SpencerParams| -> Option<Vec<f64>> {
        let f = low(replay(p, kin, cmd, dt)?);
        Some(
            fm[settle..]
                .iter()
                .zip(&f[settle..])
                .map(|(m, y)| (y - m) / scale_m)
                .collect(),
        )
    };
    // Screened starts, each at its least-squares force scale.
    let mut starts: Vec<(f64, SpencerParams)> = Vec::new();
    for ma in [0.3, 1.0, 3.0] {
        for mb in [0.01, 0.1, 1.0, 10.0, 100.0] {
            let mut p = SpencerParams {
                a: hit.a * ma,
                beta: hit.beta * mb,
                gamma: hit.gamma * mb,
                ..hit
            };
            if !slopes {
                // The level's coefficients as the 0-V ones.
                let u = cmin;
                p.alpha_a += p.alpha_b * u;
                p.c0a += p.c0b * u;
                p.c1a += p.c1b * u;
                (p.alpha_b, p.c0b, p.c1b) = (0.0, 0.0, 0.0);
            }
            let Some(f) = replay(p, kin, cmd, dt).map(low) else {
                continue;
            };
            let (num, den) = (fm[settle..].iter().zip(&f[settle..]))
                .fold((0.0, 0.0), |(n, d), (m, y)| (n + m * y, d + y * y));
            let s = num / den.max(1e-300);
            if !(s.is_finite() && s > 0.0) {
                continue;
            }
            p.scale_force(s);
            let err: f64 = (fm[settle..].iter().zip(&f[settle..]))
                .map(|(m, y)| (s * y - m).powi(2))
                .sum();
            starts.push((err, p));
        }
    }
    starts.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Free coordinates: all but the slopes without several commands and η
    // without a varying one.
    let free: Vec<usize> = (0..14)
        .filter(|&i| i != A_SCALE)
        .filter(|&i| slopes || ![ALPHA_B, C0B, C1B].contains(&i))
        .filter(|&i| varies || i != ETA)
        .collect();
    let mut best: Option<(f64, SpencerParams)> = None;
    for (_, p0) in starts.iter().take(2) {
        let t0 = to_theta(p0, x_rms);
        let full = |x: &[f64]| {
            let mut t = t0;
            for (k, &i) in free.iter().enumerate() {
                t[i] = x[k];
            }
            from_theta(&t, x_rms)
        };
        let x0: Vec<f64> = free.iter().map(|&i| t0[i]).collect();
        // A factor of 10⁴ either way for the log-parameters; n in [1, 4];
        // x0 within ±2 RMS strokes; slopes may fall to ~0.
        let bound = |i: usize, sign: f64| match i {
            N_EXP => 2.5 + 1.5 * sign,
            X0 => 2.0 * sign,
            ALPHA_B | C0B | C1B if sign < 0.0 => t0[ALPHA_A] - 30.0,
            _ => t0[i] + sign * 10f64.powi(4).ln(),
        };
        let lo: Vec<f64> = free.iter().map(|&i| bound(i, -1.0)).collect();
        let hi: Vec<f64> = free.iter().map(|&i| bound(i, 1.0)).collect();
        let (x, c) = fit::levenberg_marquardt(|x| residual(full(x)), &x0, &lo, &hi, 40);
        if best.as_ref().is_none_or(|b| c < b.0) {
            best = Some((c, full(&x)));
        }
    }
    let params = best.map_or(hit, |b| b.1);
    let f = replay(params, kin, cmd, dt).map(low).unwrap_or_default();
    let nrmse_of = |a: usize, b: usize| {
        if f.len() < b {
            return f64::INFINITY;
        }
        nrmse(&fm[a..b], &f[a..b])
    };
    DamperFit {
        parameters: params,
        nrmse: nrmse_of(settle, fm.len()),
        levels: levels(cmd, dt)
            .into_iter()
            .map(|(u, a, b)| LevelError {
                command: u,
                samples: b - a,
                nrmse: nrmse_of(a.max(settle), b),
            })
            .collect(),
    }
}

/// The damper displacement and velocity from a measured (noisy) LVDT
/// signal. Differentiating amplifies noise as f^1.5 over the kept band, so
/// the velocity comes from a zero-phase low-pass above the motion's band —
/// five times the displacement's dominant frequency or twice the frequency
/// below which 99 % of its power lies, whichever is higher (a broadband
/// random test needs the latter), at least 10 Hz, at most `cutoff_hz` —
/// then central differences.
pub fn kinematics(x: &[f64], fs: f64, cutoff_hz: Option<f64>) -> Vec<Kinematics> {
    let dt = 1.0 / fs;
    let spec = welch(x, x, fs, 8192.min(x.len() / 2).max(64));
    let (k, _) = spec
        .pxx
        .iter()
        .enumerate()
        .skip(1)
        .fold((1, -1.0), |b, (k, v)| if *v > b.1 { (k, *v) } else { b });
    let fc = (5.0 * spec.f[k])
        .max(2.0 * spec.band_edge(0.99))
        .max(10.0)
        .min(cutoff_hz.unwrap_or(f64::INFINITY));
    let xf = match Butterworth::low_pass(4, fc, fs) {
        Ok(f) if fc < 0.45 * fs => f.filtfilt(x),
        _ => x.to_vec(),
    };
    let n = xf.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            Kinematics {
                x: xf[i],
                v: (xf[b] - xf[a]) / ((b - a).max(1) as f64 * dt),
            }
        })
        .collect()
}

/// The model's damper driven by measured kinematics and command: the force.
pub fn damper_replay(
    damper: &mut DamperModel,
    kin: &[Kinematics],
    command: &[f64],
    dt: f64,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(kin.len());
    for i in 0..kin.len() {
        if i > 0 {
            damper.advance(kin[i - 1], kin[i], command[i - 1], dt);
        }
        out.push(damper.force(kin[i]));
    }
    out
}

/// The command the damper saw: measured `v_cmd` [V], else `i_cmd` [A] (a
/// current-driven damper: the Spencer parameters are then linear in the
/// current), else the model's constant voltage.
pub fn command_of(model: &ModelFile, data: &Measured) -> Option<Vec<f64>> {
    match (data.get("v_cmd").or(data.get("i_cmd")), &model.controller) {
        (Some(v), _) => Some(v.to_vec()),
        (None, ControllerSection::Passive { voltage_v }) => Some(vec![*voltage_v; data.len()]),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use rths_models::assembly::damper_from_model;

    use super::*;
    use crate::lab;

    #[test]
    fn kinematics_of_a_smooth_displacement_are_accurate() {
        let fs = 1000.0;
        let x: Vec<f64> = (0..16000)
            .map(|k| {
                let t = k as f64 / fs;
                4e-3 * (2.0 * std::f64::consts::PI * t).sin()
                    + 1e-3 * (2.0 * std::f64::consts::PI * 4.1 * t).sin()
            })
            .collect();
        let kin = kinematics(&x, fs, Some(50.0));
        for k in [2000usize, 8000, 12000] {
            let t = k as f64 / fs;
            let w1 = 2.0 * std::f64::consts::PI;
            let w2 = w1 * 4.1;
            let v = 4e-3 * w1 * (w1 * t).cos() + 1e-3 * w2 * (w2 * t).cos();
            assert!(
                (kin[k].v - v).abs() < 1e-3 * 0.05,
                "{k}: {} vs {v}",
                kin[k].v
            );
            assert!((kin[k].x - x[k]).abs() < 1e-6);
        }
    }

    #[test]
    fn damper_replay_of_the_true_model_reproduces_a_damper_test() {
        let text = include_str!("../../configs/models/shake-table-poff.toml");
        let model = ModelFile::from_toml(text, "poff").unwrap();
        let fs = 1000.0;
        let s = lab::damper_test(&model, fs, &[0.0, 1.0], 4.0).unwrap();
        let xd: Vec<f64> = s.iter().map(|s| s.xd).collect();
        let fd: Vec<f64> = s.iter().map(|s| s.fd).collect();
        let cmd: Vec<f64> = s.iter().map(|s| s.v_cmd).collect();
        let kin = kinematics(&xd, fs, Some(50.0));
        let mut d = damper_from_model(&model, 0.0).unwrap().unwrap();
        let f = damper_replay(&mut d, &kin, &cmd, 1.0 / fs);
        let e = rms(&fd.iter().zip(&f).map(|(a, b)| a - b).collect::<Vec<_>>()) / rms(&fd);
        assert!(e < 0.005, "replay error {e}");
    }
}
