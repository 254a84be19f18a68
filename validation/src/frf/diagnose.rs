//! `rths diagnose` on measured FRFs: which effect is the model missing?
//!
//! The objective is the band's RMS log-magnitude error [dB] of the model's
//! FRFs against the measured ones, every line and pair alike. Each
//! candidate effect is fitted by scans and Nelder–Mead on it:
//! story stiffness (each story, and all stories together), floor mass
//! (each floor), modal damping (each mode, and all together), an
//! appendage on each floor, the sensors' mass on the instrumented floors,
//! a flexible base, and a sensor's gain (each response channel). The
//! verdict follows the time-domain rules: ΔBIC above
//! [`EVIDENCE_THRESHOLD`], a cut of at least [`MIN_IMPROVEMENT`], a change
//! of physical size, and a model error removed above the data's own
//! noise floor ([`noise_floor_db`]); otherwise `none`.

use rths_models::{
    effects::{self, Effect, Kind},
    structure::Structure,
};
use serde::Serialize;

use super::{
    FrfSet,
    compare::{FrfComparison, compare},
    model_of, rms_log_error_db,
};
use crate::{
    Error,
    diagnose::{
        EVIDENCE_THRESHOLD, MIN_IMPROVEMENT, appendage_of, base_of,
        significance::{self, model_error_cut},
    },
    fit,
};

/// Relative change a factor (stiffness, mass, gain) must make to matter.
const FACTOR_TOLERANCE: f64 = 0.01;
/// Relative change of a modal damping ratio that matters.
const DAMPING_TOLERANCE: f64 = 0.10;

/// What the FRF diagnosis proposes: one effect, or one family fitted
/// together (every story's stiffness).
#[derive(Debug, Clone, Serialize)]
pub struct FrfCandidate {
    pub effect: String,
    /// The fitted parameters, as the model file spells them: one
    /// effect's table, or for a family fitted together (every story's
    /// stiffness) each key's values in a list, `{"story": [1, 2, 3],
    /// "factor": [0.93, 1.06, 0.95]}`.
    pub params: serde_json::Value,
    /// Band RMS log-magnitude error with it [dB].
    pub error: f64,
    /// ΔBIC over the nominal model.
    pub score: f64,
    pub parameters: usize,
    /// The change's size against the size that matters.
    pub size: f64,
    pub limit: f64,
    pub evidence: String,
    #[serde(skip)]
    pub fitted: Vec<Effect>,
}

/// The diagnosis of a model against a measured FRF set.
#[derive(Debug, Clone, Serialize)]
pub struct FrfDiagnosis {
    pub mode: String,
    /// Band RMS log-magnitude error of the nominal model [dB].
    pub baseline_error: f64,
    /// The error an exact model would show against this data [dB].
    pub noise_floor: f64,
    pub candidates: Vec<FrfCandidate>,
    pub verdict: String,
    pub explanation: Vec<String>,
    pub nominal: FrfComparison,
    /// The comparison with the verdict's effects added.
    pub best: Option<FrfComparison>,
}

/// The noise floor [dB] of measured FRFs, from the data alone: the
/// line-to-line scatter of each pair's log-magnitude, 1.4826 × the median
/// |second difference| / √6 (white noise e has Var(Δ²e) = 6σ²; the median
/// ignores the few lines where a resonance bends the curve), combined over
/// pairs as an RMS.
pub fn noise_floor_db(set: &FrfSet, band: &[usize]) -> f64 {
    let mut total = 0.0;
    for p in &set.pairs {
        let db: Vec<f64> = band.iter().map(|&k| 20.0 * p.h[k].norm().log10()).collect();
        let mut d: Vec<f64> = db
            .windows(3)
            .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
            .filter(|v| v.is_finite())
            .collect();
        if d.is_empty() {
            continue;
        }
        d.sort_by(f64::total_cmp);
        let sigma = 1.4826 * d[d.len() / 2] / 6f64.sqrt();
        total += sigma * sigma;
    }
    (total / set.pairs.len().max(1) as f64).sqrt()
}

/// The model against the data: the objective of a list of added effects.
struct Fit<'a> {
    set: &'a FrfSet,
    structure: &'a Structure,
    base: &'a [Effect],
    band: Vec<usize>,
}

impl Fit<'_> {
    fn error(&self, extra: &[Effect]) -> f64 {
        let all: Vec<Effect> = self.base.iter().chain(extra).cloned().collect();
        match model_of(self.structure, &all, self.set) {
            Ok(m) => rms_log_error_db(self.set, &m, &self.band),
            Err(_) => f64::INFINITY,
        }
    }

    /// ΔBIC of error `e` with `k` parameters over `e0`: every line of every
    /// pair a sample.
    fn score(&self, e0: f64, e: f64, k: usize) -> f64 {
        let n = (self.band.len() * self.set.pairs.len()) as f64;
        n * (e0 * e0 / (e * e)).ln() - k as f64 * n.ln()
    }

    /// Floors with a response sensor.
    fn instrumented(&self) -> Vec<usize> {
        let mut f: Vec<usize> = self.set.pairs.iter().map(|p| p.floor).collect();
        f.sort_unstable();
        f.dedup();
        f
    }
}

/// One search's result: the effects and their parameter count.
type Found = (Vec<Effect>, usize);

fn one(e: Effect, k: usize) -> Found {
    (vec![e], k)
}

/// A factor per story or floor (`make(i, factor)`), each alone by a scan
/// and golden section; and, when `joint`, all of them together by
/// Nelder–Mead on their logarithms from the nominal, with a restart.
fn factors(
    fit: &Fit,
    n: usize,
    range: (f64, f64),
    make: &(dyn Fn(usize, f64) -> Effect + Sync),
    joint: bool,
) -> Vec<Found> {
    let singles: Vec<(f64, f64)> = (1..=n)
        .map(|i| fit::scan_then_golden(|x| fit.error(&[make(i, x)]), range.0, range.1, 41, 24))
        .collect();
    let mut out: Vec<Found> = singles
        .iter()
        .enumerate()
        .map(|(i, (x, _))| one(make(i + 1, *x), 1))
        .collect();
    if joint && n > 1 {
        let all = |x: &[f64]| -> Vec<Effect> {
            x.iter()
                .enumerate()
                .map(|(i, v)| make(i + 1, v.exp()))
                .collect()
        };
        let x0: Vec<f64> = vec![0.0; n];
        let (x, _) = fit::nelder_mead(|x| fit.error(&all(x)), &x0, &vec![0.1; n], 150 * n);
        let (x, _) = fit::nelder_mead(|x| fit.error(&all(x)), &x, &vec![0.02; n], 100 * n);
        out.push((all(&x), n));
    }
    out
}

fn modal_damping(fit: &Fit, modes: usize) -> Vec<Found> {
    let make = |i: usize, lr: f64| Effect::ModalDamping {
        mode: i,
        ratio: lr.exp(),
    };
    let mut out: Vec<Found> = (1..=modes)
        .map(|i| {
            let (lr, _) = fit::scan_then_golden(
                |lr| fit.error(&[make(i, lr)]),
                1e-4f64.ln(),
                0.2f64.ln(),
                25,
                24,
            );
            one(make(i, lr), 1)
        })
        .collect();
    if modes > 1 {
        let x0: Vec<f64> = out
            .iter()
            .map(|(e, _)| match e[0] {
                Effect::ModalDamping { ratio, .. } => ratio.ln(),
                _ => 0.0,
            })
            .collect();
        let all = |x: &[f64]| -> Vec<Effect> {
            x.iter().enumerate().map(|(i, v)| make(i + 1, *v)).collect()
        };
        let (x, _) = fit::nelder_mead(|x| fit.error(&all(x)), &x0, &vec![0.2; modes], 150 * modes);
        out.push((all(&x), modes));
    }
    out
}

/// An oscillator on `floor`: its frequency scanned over the band at a
/// light and a heavy mass, then mass, frequency and damping together.
fn appendage(fit: &Fit, floor: usize) -> Found {
    let (lo, hi) = (
        fit.set.f_hz[fit.band[0]],
        fit.set.f_hz[fit.band[fit.band.len() - 1]],
    );
    let make = |p: &[f64]| appendage_of(floor, p);
    let (x, _) = fit::multistart(
        |p| fit.error(&[make(p)]),
        &fit::Multistart {
            starts: &[0.02f64.ln(), 0.1f64.ln()],
            scan: (lo.max(0.1).ln(), hi.ln(), 64),
            p2: 0.02f64.ln(),
            steps: [0.7, 0.03, 0.7],
            iters: 160,
            restart: [0.0; 3],
            restart_iters: 0,
        },
    );
    one(make(&x), 3)
}

fn sensor_mass(fit: &Fit) -> Found {
    let floors = fit.instrumented();
    let lightest = fit.structure.lightest_floor(&floors);
    let make = |m: f64| Effect::SensorMass {
        floors: floors.clone(),
        mass_kg: m.max(0.0),
    };
    let (m, _) = fit::scan_then_golden(|m| fit.error(&[make(m)]), 0.0, lightest / 3.0, 41, 24);
    one(make(m), 1)
}

fn base_flexibility(fit: &Fit) -> Found {
    let make = base_of;
    let (x, _) = fit::multistart(
        |p| fit.error(&[make(p)]),
        &fit::Multistart {
            starts: &[0.5f64.ln(), 2.0f64.ln()],
            scan: (0.3f64.ln(), 1000f64.ln(), 40),
            p2: 0.05f64.ln(),
            steps: [0.5, 0.3, 0.7],
            iters: 220,
            restart: [0.0; 3],
            restart_iters: 0,
        },
    );
    one(make(&x), 3)
}

/// A response channel's gain: the one that removes that channel's mean
/// log-magnitude error, refined by golden section.
fn sensor_gain(fit: &Fit, model: &[Vec<super::C64>], channel: &str) -> Found {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (p, m) in fit.set.pairs.iter().zip(model) {
        if p.channel() != channel {
            continue;
        }
        for &k in &fit.band {
            let e = super::db_ratio(p.h[k], m[k]);
            if e.is_finite() {
                sum += e;
                n += 1;
            }
        }
    }
    let g0 = 10f64.powf(sum / n.max(1) as f64 / 20.0);
    let make = |lg: f64| Effect::SensorGain {
        channel: channel.to_string(),
        gain: lg.exp(),
    };
    let (lg, _) = fit::scan_then_golden(
        |lg| fit.error(&[make(lg)]),
        g0.ln() - 0.05,
        g0.ln() + 0.05,
        11,
        24,
    );
    one(make(lg), 1)
}

/// The size of a fitted change against the size that matters (both in
/// the rule's unit): the largest factor change, the largest relative
/// damping change, an added mass against its floor's.
fn size_of(found: &[Effect], nominal: &Structure, nominal_damping: &[f64]) -> (f64, f64) {
    let mut size: f64 = 0.0;
    let mut limit = FACTOR_TOLERANCE;
    for e in found {
        match e {
            Effect::StoryStiffness { factor, .. } | Effect::FloorMass { factor, .. } => {
                size = size.max((factor - 1.0).abs());
            }
            Effect::SensorGain { gain, .. } => size = size.max((gain - 1.0).abs()),
            Effect::ModalDamping { mode, ratio } => {
                let z0 = nominal_damping.get(mode - 1).copied().unwrap_or(*ratio);
                size = size.max((ratio / z0.max(1e-9) - 1.0).abs());
                limit = DAMPING_TOLERANCE;
            }
            Effect::Appendage { mass_ratio, .. } => size = size.max(*mass_ratio),
            Effect::SensorMass { floors, mass_kg } => {
                let m = nominal.lightest_floor(floors);
                size = size.max(mass_kg / m);
            }
            Effect::BaseFlexibility {
                stiffness_ratio, ..
            } => size = size.max(1.0 / stiffness_ratio),
            _ => {}
        }
    }
    (size, limit)
}

/// One effect's parameters, or a family's as lists per key.
fn merged_params(found: &[Effect]) -> serde_json::Value {
    let tables: Vec<serde_json::Value> = found.iter().map(crate::diagnose::params_json).collect();
    if let [one] = tables.as_slice() {
        return one.clone();
    }
    let mut merged = serde_json::Map::new();
    for t in &tables {
        for (k, v) in t.as_object().into_iter().flatten() {
            let slot = merged
                .entry(k.clone())
                .or_insert_with(|| serde_json::Value::Array(Vec::new()));
            if let Some(list) = slot.as_array_mut() {
                list.push(v.clone());
            }
        }
    }
    serde_json::Value::Object(merged)
}

fn describe(found: &[Effect]) -> String {
    found
        .iter()
        .map(|e| format!("{} {}", e.name(), crate::diagnose::params_json(e)))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Runs the FRF diagnosis of `set` against `structure` with the model's
/// `effects`, over the lines of `band` [Hz]; `only` restricts the
/// candidates by effect name.
pub fn diagnose(
    set: &FrfSet,
    structure: &Structure,
    effects_list: &[Effect],
    band: (f64, f64),
    only: &[String],
) -> Result<FrfDiagnosis, Error> {
    let nominal = compare(set, structure, effects_list, band)?;
    let fit = Fit {
        set,
        structure,
        base: effects_list,
        band: set.band(band),
    };
    let e0 = nominal.band_rms_log_error_db;
    let floor = noise_floor_db(set, &fit.band);
    let frame = effects::apply_structure(structure, effects_list)?;
    let nominal_damping: Vec<f64> = frame.modes()?.iter().map(|m| m.damping_ratio).collect();
    let n = structure.dofs();
    let wanted = |k: Kind| only.is_empty() || only.iter().any(|o| o == k.name());
    let story = |i: usize, f: f64| Effect::StoryStiffness {
        story: i,
        factor: f,
    };
    let mass = |i: usize, f: f64| Effect::FloorMass {
        floor: i,
        factor: f,
    };
    let mut channels: Vec<String> = set.pairs.iter().map(|p| p.channel()).collect();
    channels.sort();
    channels.dedup();
    // The searches are independent: run them on all cores.
    type Job<'a> = Box<dyn Fn() -> Vec<Found> + Send + Sync + 'a>;
    let fit_ref = &fit;
    let nominal_model = &nominal.model;
    let mut jobs: Vec<(Kind, Job)> = Vec::new();
    if wanted(Kind::StoryStiffness) {
        jobs.push((
            Kind::StoryStiffness,
            Box::new(move || factors(fit_ref, n, (0.3, 2.0), &story, true)),
        ));
    }
    if wanted(Kind::FloorMass) {
        jobs.push((
            Kind::FloorMass,
            Box::new(move || factors(fit_ref, n, (0.5, 2.0), &mass, false)),
        ));
    }
    if wanted(Kind::ModalDamping) {
        let modes = nominal_damping.len().min(n);
        jobs.push((
            Kind::ModalDamping,
            Box::new(move || modal_damping(fit_ref, modes)),
        ));
    }
    if wanted(Kind::Appendage) {
        for floor in 1..=n {
            jobs.push((
                Kind::Appendage,
                Box::new(move || vec![appendage(fit_ref, floor)]),
            ));
        }
    }
    // On one instrumented floor the sensors' mass is that floor's mass.
    if wanted(Kind::SensorMass) && fit.instrumented().len() > 1 {
        jobs.push((
            Kind::SensorMass,
            Box::new(move || vec![sensor_mass(fit_ref)]),
        ));
    }
    if wanted(Kind::BaseFlexibility) {
        jobs.push((
            Kind::BaseFlexibility,
            Box::new(move || vec![base_flexibility(fit_ref)]),
        ));
    }
    if wanted(Kind::SensorGain) {
        for c in &channels {
            jobs.push((
                Kind::SensorGain,
                Box::new(move || vec![sensor_gain(fit_ref, nominal_model, c)]),
            ));
        }
    }
    let found: Vec<Found> = std::thread::scope(|scope| {
        let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
        let chunks: Vec<Vec<&(Kind, Job)>> = (0..workers)
            .map(|w| jobs.iter().skip(w).step_by(workers).collect())
            .collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|c| scope.spawn(move || c.iter().flat_map(|(_, j)| j()).collect::<Vec<_>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    drop(jobs);
    let mut candidates: Vec<FrfCandidate> = found
        .into_iter()
        .filter_map(|(fitted, k)| {
            let error = fit.error(&fitted);
            if !error.is_finite() {
                return None;
            }
            let (size, limit) = size_of(&fitted, &frame, &nominal_damping);
            Some(FrfCandidate {
                effect: fitted[0].name().to_string(),
                params: merged_params(&fitted),
                error,
                score: fit.score(e0, error, k),
                parameters: k,
                size,
                limit,
                evidence: format!(
                    "{} moves the band's RMS log-magnitude error from {e0:.3} dB to {error:.3} dB",
                    describe(&fitted)
                ),
                fitted,
            })
        })
        .collect();
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let qualifies = |c: &FrfCandidate| {
        c.score > EVIDENCE_THRESHOLD
            && c.error < (1.0 - MIN_IMPROVEMENT) * e0
            && c.size > c.limit
            && model_error_cut(e0, c.error, floor) > floor
    };
    let winner = candidates.iter().position(qualifies).map(|best| {
        significance::parsimonious(
            &candidates,
            best,
            |c| c.parameters,
            |c| c.error,
            qualifies,
            floor,
        )
    });
    // One candidate per effect: the verdict's own, else the best-scoring.
    let chosen = winner.map(|w| candidates[w].clone());
    let mut seen = std::collections::BTreeSet::new();
    if let Some(c) = &chosen {
        seen.insert(c.effect.clone());
    }
    candidates.retain(|c| seen.insert(c.effect.clone()));
    if let Some(c) = &chosen {
        candidates.insert(0, c.clone());
    }
    let winner = chosen.as_ref();
    let verdict = winner.map_or("none".to_string(), |c| c.effect.clone());
    let best = match winner {
        Some(c) => {
            let all: Vec<Effect> = effects_list.iter().chain(&c.fitted).cloned().collect();
            Some(compare(set, structure, &all, band)?)
        }
        None => None,
    };
    let mut explanation = vec![format!(
        "The model reproduces {} FRFs ({}) on {} lines over {:.2}–{:.2} Hz with an RMS log-magnitude error of {e0:.3} dB; the data's own scatter is {floor:.3} dB.",
        set.pairs.len(),
        set.pairs
            .iter()
            .map(|p| p.name())
            .collect::<Vec<_>>()
            .join(", "),
        fit.band.len(),
        band.0,
        band.1
    )];
    if let Some((name, e)) = nominal.pairs.iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
        explanation.push(format!("The worst pair is {name} ({e:.3} dB)."));
    }
    for m in &nominal.modes {
        if let (Some(f), Some(z)) = (m.model_hz, m.model_damping) {
            explanation.push(format!(
                "Mode at {:.3} Hz (ζ {:.2} %): the model has {f:.3} Hz ({:+.2} %), ζ {:.2} %, and a peak of {:.3} of the measured at {}.",
                m.measured_hz,
                100.0 * m.measured_damping,
                100.0 * (f / m.measured_hz - 1.0),
                100.0 * z,
                m.model_peak / m.measured_peak.max(1e-300),
                m.pair
            ));
        }
    }
    explanation.push(match (winner, candidates.first()) {
        (Some(c), _) => format!(
            "Verdict: {} ({}): it cuts the error from {e0:.3} dB to {:.3} dB (ΔBIC {:.0}).",
            c.effect,
            describe(&c.fitted),
            c.error,
            c.score
        ),
        (None, Some(c)) => format!(
            "Verdict: none. The best candidate, {} ({}), moves the error from {e0:.3} dB to {:.3} dB (ΔBIC {:.1}): it needs ΔBIC > {EVIDENCE_THRESHOLD}, a {:.0} % cut, a change above {:.3} (it has {:.4}) and a model error removed above the {floor:.3} dB scatter (it removes {:.3} dB).",
            c.effect,
            describe(&c.fitted),
            c.error,
            c.score,
            100.0 * MIN_IMPROVEMENT,
            c.limit,
            c.size,
            model_error_cut(e0, c.error, floor)
        ),
        (None, None) => "Verdict: none. No candidate could be fitted.".into(),
    });
    Ok(FrfDiagnosis {
        mode: "frf".into(),
        baseline_error: e0,
        noise_floor: floor,
        candidates,
        verdict,
        explanation,
        nominal,
        best,
    })
}
