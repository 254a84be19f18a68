//! `rths diagnose`: which physical effect is the model missing?
//!
//! 1. Run the model under the record's measured ground acceleration at the
//!    record's rate, and replay its subsystems where the data allows (the
//!    structure driven by the measured damper force, the damper model driven
//!    by the measured displacement), so the error is attributed to the
//!    subsystem that causes it.
//! 2. Localize the error: per channel, worst time window, frequency bands
//!    around the model's modes, delay by cross-correlation and by the slope
//!    of the cross-spectrum phase, amplitude and velocity bins, residual
//!    whiteness.
//! 3. Fit each candidate effect by least squares of the normalized
//!    residual after the seed's post-processing (zero-phase Butterworth,
//!    Sec. 5.2) and rank the candidates by a Bayesian information criterion,
//!    so an effect with more parameters must explain more.
//! 4. Verdict: the best candidate when its evidence beats the noise
//!    (ΔBIC > [`EVIDENCE_THRESHOLD`]) and it matters: a change of physical
//!    size and an error cut above the data's noise floor
//!    ([`significance`]); else `"none"`.
//!
//! The modules follow those steps: [`evaluator`] (the model against the
//! data), [`localize`], [`attribute`] (the subsystem replays),
//! [`candidates`] (the fits), [`significance`], [`refine`], [`explain`] (the sentences),
//! [`report`] (what it returns); [`damper`] diagnoses damper-only data.

mod attribute;
mod candidates;
mod damper;
mod evaluator;
mod explain;
mod localize;
mod refine;
pub mod report;
pub mod restoring;
pub mod significance;

use rths_analysis::filter::Butterworth;
use rths_models::{
    config::ModelFile,
    effects::{self, Effect, Kind},
    structure::Structure,
};

pub use report::{
    Attribution, Band, Candidate, ChannelReport, Diagnosis, Localization, Refined, params_json,
};

use crate::{Error, measured::Measured};
use candidates::*;
pub(crate) use candidates::{appendage_of, base_of};
use evaluator::Evaluator;

/// ΔBIC a candidate needs over the nominal model to be the verdict (Kass &
/// Raftery: > 10 is very strong evidence).
pub const EVIDENCE_THRESHOLD: f64 = 10.0;

/// Relative cut of the criteria-average error a verdict also needs. Noise
/// on the measured excitation drives the model with a coloured error that a
/// tiny parameter change can partly absorb, so ΔBIC alone over-trusts
/// noise-level gains (seen: 4.6 % gains from 1 % input noise).
pub const MIN_IMPROVEMENT: f64 = 0.10;

/// Post-processing and search settings.
#[derive(Debug, Clone)]
pub struct Options {
    /// Zero-phase low-pass applied to data and model before comparing
    /// (Sec. 5.2: 50 Hz, 5th order); `None` compares raw signals.
    pub lowpass: Option<(usize, f64)>,
    /// Time window [s] of the comparison; the whole record when `None`.
    pub window_s: Option<(f64, f64)>,
    /// Restrict the candidates to these effect names (all when empty).
    pub only: Vec<String>,
}

impl Options {
    /// The zero-phase low-pass at `fs` Hz; `None` when filtering is off or
    /// the cutoff is at or above Nyquist (nothing to remove).
    pub fn filter(&self, fs: f64) -> Result<Option<Butterworth>, Error> {
        match self.lowpass {
            Some((order, fc)) if fc < fs / 2.0 => Butterworth::low_pass(order, fc, fs)
                .map(Some)
                .map_err(|e| Error::Data(format!("low-pass filter: {e}"))),
            _ => Ok(None),
        }
    }

    /// Fraction of the band the low-pass keeps, 2·fc/fs (1 unfiltered).
    pub fn band_fraction(&self, fs: f64) -> f64 {
        self.lowpass.map_or(1.0, |(_, fc)| (2.0 * fc / fs).min(1.0))
    }
}

impl Default for Options {
    fn default() -> Self {
        Self {
            lowpass: Some((5, 50.0)),
            window_s: None,
            only: Vec::new(),
        }
    }
}

/// Runs the whole diagnosis of `data` against `model`.
pub fn diagnose(
    model: &ModelFile,
    structure: &Structure,
    data: &Measured,
    opts: &Options,
) -> Result<Diagnosis, Error> {
    let floors = data.floor_channels();
    if floors.is_empty() {
        return damper::diagnose_damper(model, data, opts);
    }
    if data.get("ag").is_none() {
        return Err(Error::Data(format!(
            "{}: no ground acceleration column \"ag\": the model cannot be driven by the measured excitation",
            data.source
        )));
    }
    let ev = Evaluator::new(model, structure, data, opts, floors.clone())?;
    let nominal = ev
        .sensed(&[])
        .ok_or_else(|| Error::Run("the nominal model cannot be run".into()))?;
    let y0 = ev.model_channels(&nominal);
    let j0 = ev.objective_of(&y0);
    let e0 = ev.criteria_of(&y0);
    let all_modes = effects::apply_structure(structure, &model.effects)?.modes()?;
    let modes: Vec<f64> = all_modes.iter().map(|m| m.frequency_hz).collect();
    let loc = localize::localize(&ev, &nominal, &y0, &modes);
    let attribution = attribute::attribute(&ev, model, structure, &nominal, e0);
    let floor = significance::noise_floor(&ev, &nominal, &modes);

    let wanted = |k: Kind| opts.only.is_empty() || opts.only.iter().any(|o| o == k.name());
    let scope = Scope {
        ev: &ev,
        loc: &loc,
        y0: &y0,
        modes: &modes,
    };
    let searches: Vec<(Kind, Task)> = SEARCHES
        .iter()
        .filter(|s| wanted(s.kind))
        .flat_map(|s| (s.tasks)(&scope).into_iter().map(move |t| (s.kind, t)))
        .collect();
    // The candidates are independent: search them on all cores.
    let found: Vec<(Effect, usize)> = std::thread::scope(|scope| {
        let workers = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .max(1);
        let chunks: Vec<Vec<&(Kind, Task)>> = (0..workers)
            .map(|w| searches.iter().skip(w).step_by(workers).collect())
            .collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                scope.spawn(move || chunk.iter().filter_map(|(_, f)| f()).collect::<Vec<_>>())
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    drop(searches);

    let mut candidates: Vec<Candidate> = Vec::new();
    for (effect, k) in found {
        let Some(s) = ev.sensed(std::slice::from_ref(&effect)) else {
            continue;
        };
        let y = ev.model_channels(&s);
        let j = ev.objective_of(&y);
        let error = ev.criteria_of(&y);
        let score = ev.score(j0, j, k);
        let tolerance = significance::tolerance(&ev, &effect, &all_modes, &nominal);
        let drift = restoring::drift_evidence(&ev, &effect);
        let mut evidence = explain::evidence(&effect, &loc, &attribution, e0, error, &modes);
        if let Some(d) = &drift {
            evidence.push_str(&explain::drift(d));
        }
        candidates.push(Candidate {
            effect: effect.name().to_string(),
            params: params_json(&effect),
            error,
            objective: j,
            score,
            parameters: k,
            evidence,
            drift_evidence: drift,
            tolerance,
            fitted: effect,
        });
    }
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    // One candidate per effect: the best of a search split by floor.
    let mut seen = std::collections::BTreeSet::new();
    candidates.retain(|c| seen.insert(c.effect.clone()));
    let convincing =
        |c: &Candidate| c.score > EVIDENCE_THRESHOLD && c.error < (1.0 - MIN_IMPROVEMENT) * e0;
    let matters = |c: &Candidate| {
        c.tolerance.exceeded() && significance::model_error_cut(e0, c.error, floor) > floor
    };
    let qualifies = |c: &&Candidate| convincing(c) && matters(c);
    // A discovered story law is the verdict only where the library's best
    // falls short of it by more than the noise floor: the library's names
    // are what a lab can act on (friction is a sign_v law, too).
    // The best qualifying library candidate, or a simpler one it does not
    // beat by more than the noise floor.
    let library = candidates
        .iter()
        .position(|c| c.fitted.kind() != Kind::StoryRestoringForce && qualifies(&c))
        .map(|best| {
            significance::parsimonious(
                &candidates,
                best,
                |c| c.parameters,
                |c| c.error,
                |c| c.fitted.kind() != Kind::StoryRestoringForce && qualifies(&c),
                floor,
            )
        })
        .map(|i| &candidates[i]);
    let discovered = candidates
        .iter()
        .find(|c| c.fitted.kind() == Kind::StoryRestoringForce)
        .filter(qualifies);
    let verdict = match (library, discovered) {
        (Some(l), Some(d)) if d.error < l.error - floor => d.effect.clone(),
        (Some(l), _) => l.effect.clone(),
        (None, Some(d)) => d.effect.clone(),
        (None, None) => "none".to_string(),
    };

    let refined = candidates
        .iter()
        .find(|c| c.effect == verdict)
        .and_then(|c| refine::refine(model, structure, data, opts, &floors, &c.fitted, c.error));
    let candidates_best = candidates
        .iter()
        .find(|c| c.effect == verdict)
        .and_then(|c| ev.sensed(std::slice::from_ref(&c.fitted)));
    let mut explanation = explain::summary(&ev, &loc, &attribution, e0);
    let shown = candidates
        .iter()
        .find(|c| c.effect == verdict)
        .or(candidates.first());
    match shown {
        Some(c) if verdict != "none" => explanation.push(format!(
            "Verdict: {} ({}). Adding it cuts the criteria-average error from {e0:.2} % to {:.2} % (ΔBIC {:.0}). {}",
            c.effect,
            explain::describe(&c.fitted),
            c.error,
            c.score,
            c.evidence
        )),
        Some(c) if convincing(c) => explanation.push(format!(
            "Verdict: none. The best candidate, {} ({}), is within tolerance: it moves the error from {e0:.2} % to {:.2} % (ΔBIC {:.0}), but {}.",
            c.effect,
            explain::describe(&c.fitted),
            c.error,
            c.score,
            if c.tolerance.exceeded() {
                format!("the model error it removes, {:.3} % (the errors less the floor in quadrature), is not above the data's noise floor of {floor:.3} %", significance::model_error_cut(e0, c.error, floor))
            } else {
                format!("its change, {:.4}, is below the {:.4} of physical size ({})", c.tolerance.size, c.tolerance.limit, c.tolerance.rule)
            }
        )),
        Some(c) => explanation.push(format!(
            "Verdict: none. No effect explains the residual beyond noise: the best, {} ({}), moves the error from {e0:.2} % to {:.2} % with ΔBIC {:.1} (needs ΔBIC > {EVIDENCE_THRESHOLD} and a {:.0} % cut).",
            c.effect,
            explain::describe(&c.fitted),
            c.error,
            c.score,
            100.0 * MIN_IMPROVEMENT
        )),
        None => explanation.push("Verdict: none. No candidate could be fitted.".into()),
    }
    if let Some(r) = &refined {
        explanation.push(format!(
            "Refitting the model's own effects together with {verdict} lowers the error further to {:.2} % ({}).",
            r.error,
            r.fitted.iter().map(|e| format!("{} {}", e.name(), explain::describe(e))).collect::<Vec<_>>().join("; ")
        ));
    }
    Ok(Diagnosis {
        mode: "structure".into(),
        channels: floors.iter().map(|c| c.to_string()).collect(),
        baseline_error: e0,
        noise_floor: floor,
        candidates,
        verdict,
        localization: loc,
        attribution,
        explanation,
        simulations: ev.sims.load(std::sync::atomic::Ordering::Relaxed),
        refined,
        best: candidates_best,
        nominal,
    })
}
