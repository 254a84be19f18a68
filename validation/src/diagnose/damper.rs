//! Diagnosis of damper-only data (`t, xd, fd` and `v_cmd` or `i_cmd`): the
//! model's damper driven by the measured displacement and command against
//! the measured force, and the damper candidates.

use rths_models::{
    assembly::damper_from_model,
    config::{ControllerSection, ModelFile},
    damper::{DamperModel, Kinematics},
    effects::Effect,
    sample::Sample,
};

use super::{
    EVIDENCE_THRESHOLD, MIN_IMPROVEMENT, Options,
    localize::channel_report,
    report::{Attribution, Candidate, Diagnosis, Localization, params_json},
    significance,
};
use crate::{
    Error,
    damper_fit::{FITTED, command_of, damper_replay, fit_spencer, kinematics, nrmse},
    fit,
    measured::Measured,
};

/// Damper-test rows (t, xd, fd, v_cmd) of a replay, for plots.
fn as_samples(kin: &[Kinematics], f: &[f64], cmd: &[f64]) -> Vec<Sample> {
    kin.iter()
        .zip(f)
        .zip(cmd)
        .map(|((k, f), u)| Sample {
            xd: k.x,
            fd: *f,
            v_cmd: *u,
            ..Default::default()
        })
        .collect()
}

/// Diagnosis of damper-only data: the force of the model's damper driven by
/// the measured displacement and command against the measured force.
pub(super) fn diagnose_damper(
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
        let p = fit_spencer(&kin, fd, &cmd, dt, eta, filter.as_ref()).parameters;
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
            let tolerance = match &e {
                Effect::DamperVoltageLag { eta: l } => significance::lag(*l, eta, dt),
                _ => significance::new_law(),
            };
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
                tolerance,
                drift_evidence: None,
                fitted: e,
            }
        })
        .collect();
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let floor = force_floor(&raw_r, xd, fs, band_fraction, &fm, filter.as_ref());
    let verdict = candidates
        .first()
        .filter(|c| {
            c.score > EVIDENCE_THRESHOLD
                && c.error < (1.0 - MIN_IMPROVEMENT) * 100.0 * e0
                && c.tolerance.exceeded()
                && significance::model_error_cut(100.0 * e0, c.error, floor) > floor
        })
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
        noise_floor: floor,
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

/// The force's noise floor [% NRMSE]: white noise at the residual's level
/// beyond the motion's band (from twice the frequency below which 99 % of
/// the displacement's power lies up to 90 % of the compared band), filtered
/// like the data. 0 when that band is empty.
fn force_floor(
    residual: &[f64],
    xd: &[f64],
    fs: f64,
    band_fraction: f64,
    fm: &[f64],
    filter: Option<&rths_analysis::filter::Butterworth>,
) -> f64 {
    let f99 =
        rths_analysis::spectral::welch(xd, xd, fs, 1024.min(xd.len() / 4).max(64)).band_edge(0.99);
    let (lo, hi) = (2.0 * f99, 0.9 * band_fraction * fs / 2.0);
    if hi.partial_cmp(&(1.2 * lo)) != Some(std::cmp::Ordering::Greater) {
        return 0.0;
    }
    let mut rng = significance::floor_rng();
    let Some(noise) = significance::white_like(residual, fs, lo, hi, fm.len(), &mut rng) else {
        return 0.0;
    };
    let n = match filter {
        Some(f) => f.filtfilt(&noise),
        None => noise,
    };
    let noisy: Vec<f64> = fm.iter().zip(&n).map(|(a, b)| a + b).collect();
    100.0 * nrmse(fm, &noisy)
}
