//! The MR damper from measured data: its kinematics from a noisy LVDT
//! signal, the model driven by measured displacement and command, and the
//! Spencer model (Eq. 4.1–4.2) fitted per command level, then made linear
//! in the command (α = α_a + α_b·u, c0, c1 likewise, Eq. 4.2a–c), the way
//! Spencer et al. identified it. The shape parameters (γ, β, A, n, k0, k1,
//! x0) start from the seed's Table 4.1 device, the same family of damper.

use rths_analysis::{criteria::rms, filter::Butterworth, spectral::welch};
use rths_models::{
    config::{ControllerSection, ModelFile},
    damper::{Damper, DamperModel, Kinematics, Spencer, SpencerParams},
};

use crate::{fit, measured::Measured};

/// Parameters the hysteresis fit adds (α, c0, c1, each at 0 V and per volt).
pub const FITTED: usize = 6;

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

/// Fits Spencer parameters to measured kinematics and force; returns them
/// and the force NRMSE of the fit over the fitted segments.
pub fn fit_spencer(
    kin: &[Kinematics],
    fd: &[f64],
    cmd: &[f64],
    dt: f64,
    eta: f64,
    filter: Option<&Butterworth>,
) -> (SpencerParams, f64) {
    let nominal = SpencerParams::hit_table_4_1();
    let fm = filter.map_or(fd.to_vec(), |f| f.filtfilt(fd));
    let settle = (SETTLE_S / dt) as usize;
    let segments = {
        let l = levels(cmd, dt);
        if l.is_empty() {
            vec![(
                cmd.iter().sum::<f64>() / cmd.len().max(1) as f64,
                0,
                cmd.len(),
            )]
        } else {
            l
        }
    };
    // (u, α, c0, c1) per level.
    let mut per_level = Vec::new();
    for &(u, a, b) in &segments {
        let run = |p: &[f64]| -> f64 {
            let params = SpencerParams {
                alpha_a: p[0].exp(),
                alpha_b: 0.0,
                c0a: p[1].exp(),
                c0b: 0.0,
                c1a: p[2].exp(),
                c1b: 0.0,
                eta,
                ..nominal
            };
            let Ok(mut s) = Spencer::new(params, 2, u) else {
                return f64::INFINITY;
            };
            // The internal dashpot displacement y relaxes with (c0 + c1)/k0
            // ≈ 2 s: start it at the piston's position, not at 0.
            s.state.y = kin[a].x;
            let mut d = DamperModel::Spencer(s);
            let f = damper_replay(&mut d, &kin[a..b], &cmd[a..b], dt);
            let from = settle.min((b - a) / 2);
            nrmse(&fm[a + from..b], &f[from..])
        };
        let start = [
            (nominal.alpha_a + nominal.alpha_b * u).ln(),
            (nominal.c0a + nominal.c0b * u).ln(),
            (nominal.c1a + nominal.c1b * u).ln(),
        ];
        let (p, _) = fit::nelder_mead(run, &start, &[0.3, 0.3, 0.3], 250);
        per_level.push((u, p[0].exp(), p[1].exp(), p[2].exp()));
    }
    // Linear in the command by least squares (a constant for one level).
    let line = |pick: fn(&(f64, f64, f64, f64)) -> f64| -> (f64, f64) {
        let n = per_level.len() as f64;
        let mu = per_level.iter().map(|l| l.0).sum::<f64>() / n;
        let mv = per_level.iter().map(pick).sum::<f64>() / n;
        let sxx: f64 = per_level.iter().map(|l| (l.0 - mu).powi(2)).sum();
        if sxx < 1e-9 {
            return (mv.max(0.0), 0.0);
        }
        let sxy: f64 = per_level.iter().map(|l| (l.0 - mu) * (pick(l) - mv)).sum();
        let b = sxy / sxx;
        let a = mv - b * mu;
        if a < 0.0 {
            (0.0, mv / mu.max(1e-9))
        } else {
            (a, b.max(0.0))
        }
    };
    let (alpha_a, alpha_b) = line(|l| l.1);
    let (c0a, c0b) = line(|l| l.2);
    let (c1a, c1b) = line(|l| l.3);
    let params = SpencerParams {
        alpha_a,
        alpha_b,
        c0a,
        c0b,
        c1a: c1a.max(1e-3),
        c1b,
        eta,
        ..nominal
    };
    let err = Spencer::new(params, 2, cmd.first().copied().unwrap_or(0.0))
        .map(|s| {
            let f = damper_replay(&mut DamperModel::Spencer(s), kin, cmd, dt);
            nrmse(&fm, &f)
        })
        .unwrap_or(f64::INFINITY);
    (params, err)
}

/// The damper displacement and velocity from a measured (noisy) LVDT
/// signal. Differentiating amplifies noise as f^1.5 over the kept band, so
/// the velocity comes from a zero-phase low-pass at five times the
/// displacement's dominant frequency (at least 10 Hz, at most `cutoff_hz`),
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
