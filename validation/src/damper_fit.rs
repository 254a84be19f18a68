//! Damper-only data (`t, xd, fd` and `v_cmd` or `i_cmd`): the damper model driven by the
//! measured displacement, and the `damper_hysteresis` candidate — the Spencer
//! model (Eq. 4.1–4.2) fitted per command level, then made linear in the
//! command (α = α_a + α_b·u, c0, c1 likewise, Eq. 4.2a–c), the way Spencer
//! et al. identified it. The shape parameters (γ, β, A, n, k0, k1, x0) start
//! from the seed's Table 4.1 device, the same family of damper.

use rths_analysis::{criteria::rms, filter::Butterworth};
use rths_models::{
    config::{ControllerSection, ModelFile},
    damper::{DamperModel, Kinematics, Spencer, SpencerParams},
    effects::Effect,
    sim::damper_from_model,
};

use crate::{
    Error,
    diagnose::{
        Attribution, Candidate, Diagnosis, EVIDENCE_THRESHOLD, Localization, MIN_IMPROVEMENT,
        Options, channel_report, command_of, damper_replay, kinematics, params_json,
    },
    fit,
    measured::Measured,
};

/// Parameters the hysteresis fit adds (α, c0, c1, each at 0 V and per volt).
pub const FITTED: usize = 6;

/// Start of the fit, after the voltage lag and the z build-up [s].
const SETTLE_S: f64 = 0.2;

fn nrmse(m: &[f64], y: &[f64]) -> f64 {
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

/// Damper-test rows (t, xd, fd, v_cmd) of a replay, for plots.
fn as_samples(kin: &[Kinematics], f: &[f64], cmd: &[f64]) -> Vec<rths_models::sim::Sample> {
    kin.iter()
        .zip(f)
        .zip(cmd)
        .map(|((k, f), u)| rths_models::sim::Sample {
            xd: k.x,
            fd: *f,
            v_cmd: *u,
            ..Default::default()
        })
        .collect()
}

/// Diagnosis of damper-only data: the force of the model's damper driven by
/// the measured displacement and command against the measured force.
pub fn diagnose_damper(
    model: &ModelFile,
    data: &Measured,
    opts: &Options,
) -> Result<Diagnosis, Error> {
    let (Some(xd), Some(fd)) = (data.get("xd"), data.get("fd")) else {
        return Err(Error::Data(format!(
            "{}: neither floor channels (x1..x3, a1..a3) nor damper channels (xd and fd): nothing to diagnose",
            data.source
        )));
    };
    let cmd = command_of(model, data).ok_or_else(|| {
        Error::Data(format!(
            "{}: damper-only data needs a command column, v_cmd or i_cmd (the model's controller is not passive)",
            data.source
        ))
    })?;
    let fs = data.fs_hz;
    let dt = 1.0 / fs;
    let filter = opts.filter(fs)?;
    let band_fraction = opts.band_fraction(fs);
    let n_eff = data.len() as f64 * band_fraction;
    let kin = kinematics(xd, fs, opts.lowpass.map(|(_, fc)| fc));
    let fm = filter.as_ref().map_or(fd.to_vec(), |f| f.filtfilt(fd));
    let u0 = cmd[0];
    let mut damper = damper_from_model(model, u0)?.ok_or_else(|| {
        Error::Data(format!(
            "{}: the model has no damper (damper.model = \"none\")",
            data.source
        ))
    })?;
    let f0 = damper_replay(&mut damper, &kin, &cmd, dt);
    let f0f = filter.as_ref().map_or(f0.clone(), |f| f.filtfilt(&f0));
    let e0 = nrmse(&fm, &f0f);
    let raw_r: Vec<f64> = fd.iter().zip(&f0).map(|(a, b)| a - b).collect();
    let (report, _) = channel_report("fd", &fm, &f0f, &raw_r, fs, 0.0, band_fraction * fs / 2.0);

    let force_error = |m: &ModelFile| -> f64 {
        match damper_from_model(m, u0) {
            Ok(Some(mut d)) => {
                let f = damper_replay(&mut d, &kin, &cmd, dt);
                let f = filter.as_ref().map_or(f.clone(), |flt| flt.filtfilt(&f));
                nrmse(&fm, &f)
            }
            _ => f64::INFINITY,
        }
    };
    let with = |e: &Effect| {
        let mut m = model.clone();
        m.effects.push(e.clone());
        m
    };
    let mut found: Vec<(Effect, usize)> = Vec::new();
    let wanted = |name: &str| opts.only.is_empty() || opts.only.iter().any(|o| o == name);
    let eta = match &damper {
        DamperModel::Spencer(s) => s.params.eta,
        DamperModel::Viscous(v) => v.params.eta,
    };
    if wanted("damper_hysteresis") && !matches!(damper, DamperModel::Spencer(_)) {
        let (p, _) = fit_spencer(&kin, fd, &cmd, dt, eta, filter.as_ref());
        found.push((Effect::DamperHysteresis { parameters: p }, FITTED));
    }
    let varies = cmd.iter().any(|v| (v - u0).abs() > 1e-6)
        || !matches!(model.controller, ControllerSection::Passive { .. });
    if wanted("damper_voltage_lag") && varies {
        let make = |l: f64| Effect::DamperVoltageLag { eta: l.exp() };
        let (l, _) = fit::scan_then_golden(
            |l| force_error(&with(&make(l))),
            3f64.ln(),
            1000f64.ln(),
            12,
            16,
        );
        found.push((make(l), 1));
    }
    let mut candidates: Vec<Candidate> = found
        .into_iter()
        .map(|(e, k)| {
            let err = force_error(&with(&e));
            let score = n_eff * (e0 * e0 / (err * err)).ln() - k as f64 * n_eff.ln();
            Candidate {
                effect: e.name().to_string(),
                params: params_json(&e),
                error: 100.0 * err,
                objective: err * err,
                score,
                parameters: k,
                evidence: format!(
                    "the {} damper model driven by the measured displacement is off by {:.2} % in force (error {:.2} % at small |force|, {:.2} % at large); {} cuts it to {:.2} %",
                    model.damper.model,
                    100.0 * e0,
                    report.small_amplitude_error_pct,
                    report.large_amplitude_error_pct,
                    e.name(),
                    100.0 * err
                ),
                fitted: e,
            }
        })
        .collect();
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let verdict = candidates
        .first()
        .filter(|c| c.score > EVIDENCE_THRESHOLD && c.error < (1.0 - MIN_IMPROVEMENT) * 100.0 * e0)
        .map_or("none".to_string(), |c| c.effect.clone());
    let best = candidates
        .iter()
        .find(|c| c.effect == verdict)
        .and_then(|c| {
            let mut d = damper_from_model(&with(&c.fitted), u0).ok()??;
            Some(as_samples(
                &kin,
                &damper_replay(&mut d, &kin, &cmd, dt),
                &cmd,
            ))
        });
    let statement = format!(
        "Damper-only data: the model's {} damper driven by the measured displacement and command is off by {:.2} % in force.",
        model.damper.model,
        100.0 * e0
    );
    let mut explanation = vec![statement.clone()];
    if let Some(c) = candidates.first() {
        explanation.push(if verdict == "none" {
            format!(
                "Verdict: none; the best, {}, reaches {:.2} % (ΔBIC {:.1}).",
                c.effect, c.error, c.score
            )
        } else {
            format!("Verdict: {}. {}.", c.effect, c.evidence)
        });
    }
    Ok(Diagnosis {
        mode: "damper".into(),
        channels: vec!["fd".into()],
        baseline_error: 100.0 * e0,
        candidates,
        verdict,
        localization: Localization {
            model_modes_hz: Vec::new(),
            channels: vec![report],
            bands: Vec::new(),
            slow_error_pct: f64::NAN,
            fast_error_pct: f64::NAN,
        },
        attribution: Attribution {
            structure_error: None,
            damper_force_error: Some(100.0 * e0),
            command_error_v: None,
            statement,
        },
        explanation,
        simulations: 0,
        refined: None,
        nominal: as_samples(&kin, &f0, &cmd),
        best,
    })
}
