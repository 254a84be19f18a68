//! Discovery of a story law outside the library: the restoring-force
//! surface method (Masri and Caughey, 1979). With the floors' measured
//! absolute accelerations a, displacements x and velocities ẋ, the model's
//! M, C, K and the damper force, what the linear frame does not explain is
//! a generalized force
//!   g = M·a + C·ẋ + K·x + e₁·f_d,
//! which a story force F_s across each story s (−F_s on floor s, +F_s on
//! floor s − 1) maps onto floor by floor; solved top down, it gives each
//! story's residual force as a time series. A sparse set of terms in the
//! story's drift and drift velocity ([`restoring::TERMS`]) is then fitted
//! to it by forward stepwise least squares, each term kept only while it
//! lowers the BIC by more than the evidence threshold.

use nalgebra::{DMatrix, DVector};
use rths_models::effects::{
    self, Effect,
    restoring::{self, ForceTerm},
};
use serde::Serialize;

use super::{EVIDENCE_THRESHOLD, evaluator::Evaluator};
use crate::fit;

/// Gap half-widths tried, as fractions of the story's peak drift.
const GAP_FRACTIONS: [f64; 14] = [
    0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75,
];
/// The most terms a discovered law keeps.
const MAX_TERMS: usize = 3;
/// A step of the selection must explain this share of the story's
/// residual force energy.
const MIN_STEP_SHARE: f64 = 0.02;
/// A term's RMS force must be this share of the law's to stay.
const MIN_TERM_SHARE: f64 = 0.05;

/// The error against drift amplitude: the story's residual force RMS [N]
/// over the quarters of |drift|, before and after the discovered terms.
#[derive(Debug, Clone, Serialize)]
pub struct DriftEvidence {
    pub story: usize,
    /// Upper |drift| of each quarter [m].
    pub drift_m: Vec<f64>,
    pub residual_force_n: Vec<f64>,
    pub after_n: Vec<f64>,
}

/// One story's drift, drift velocity and residual force over the window.
struct StorySeries {
    d: Vec<f64>,
    v: Vec<f64>,
    f: Vec<f64>,
}

/// The residual story forces from the data; `None` without the floor
/// channels, with an appended DOF (its motion is not measured), or with a
/// damper whose force was not recorded.
fn story_series(ev: &Evaluator) -> Option<Vec<StorySeries>> {
    let s = effects::apply_structure(ev.structure, &ev.model.effects).ok()?;
    let n = ev.structure.dofs();
    if s.dofs() != n {
        return None;
    }
    let prep = |c: &str| -> Option<Vec<f64>> {
        let x = ev.data.get(c)?;
        Some(ev.filter.as_ref().map_or(x.to_vec(), |f| f.filtfilt(x)))
    };
    let mut x = Vec::new();
    let mut a = Vec::new();
    for f in 1..=n {
        x.push(prep(&format!("x{f}"))?);
        a.push(prep(&format!("a{f}"))?);
    }
    let fd = if ev.model.damper.model == "none" {
        None
    } else {
        Some(prep("fd")?)
    };
    let n = x[0].len();
    let dt = ev.dt;
    // Central differences of the low-passed displacements.
    let v: Vec<Vec<f64>> = x
        .iter()
        .map(|xs| {
            (0..n)
                .map(|k| {
                    let (i, j) = (k.saturating_sub(1), (k + 1).min(n - 1));
                    (xs[j] - xs[i]) / ((j - i).max(1) as f64 * dt)
                })
                .collect()
        })
        .collect();
    let w = ev.window.clone();
    let mut out: Vec<StorySeries> = (0..3)
        .map(|_| StorySeries {
            d: Vec::new(),
            v: Vec::new(),
            f: Vec::new(),
        })
        .collect();
    for k in w.start.max(1)..w.end.min(n - 1) {
        let mut g = [0.0; 3];
        for (i, gi) in g.iter_mut().enumerate() {
            for j in 0..3 {
                *gi += s.m[(i, j)] * a[j][k] + s.c[(i, j)] * v[j][k] + s.k[(i, j)] * x[j][k];
            }
        }
        if let Some(fd) = &fd {
            g[0] += fd[k];
        }
        // g_i = −F_i + F_{i+1}: top down.
        let f3 = -g[2];
        let f2 = f3 - g[1];
        let f1 = f2 - g[0];
        let (xk, vk) = ([x[0][k], x[1][k], x[2][k]], [v[0][k], v[1][k], v[2][k]]);
        for (st, fs) in [f1, f2, f3].into_iter().enumerate() {
            let (d, dv) = restoring::drift(st, &xk, &vk);
            out[st].d.push(d);
            out[st].v.push(dv);
            out[st].f.push(fs);
        }
    }
    Some(out)
}

/// Least squares of `f` on the columns `phi`: coefficients and SSE.
fn least_squares(phi: &[Vec<f64>], f: &[f64]) -> Option<(Vec<f64>, f64)> {
    let (n, k) = (f.len(), phi.len());
    let a = DMatrix::from_fn(n, k, |r, c| phi[c][r]);
    let b = DVector::from_column_slice(f);
    let c = a.clone().svd(true, true).solve(&b, 1e-12).ok()?;
    let sse = (&a * &c - &b).norm_squared();
    Some((c.iter().copied().collect(), sse))
}

/// A term to try: name and gap half-width.
fn library(peak: f64) -> Vec<(&'static str, f64)> {
    let mut t: Vec<(&'static str, f64)> = restoring::TERMS
        .iter()
        .filter(|n| **n != "gap")
        .map(|n| (*n, 0.0))
        .collect();
    t.extend(GAP_FRACTIONS.iter().map(|g| ("gap", g * peak)));
    t
}

/// Forward stepwise selection on one story: (terms, BIC gain, k).
fn select(series: &StorySeries, n_eff: f64) -> Option<(Vec<ForceTerm>, f64, usize)> {
    let n = series.f.len() as f64;
    let peak = series.d.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    let column = |(name, g): (&str, f64)| -> Vec<f64> {
        (series.d.iter().zip(&series.v))
            .map(|(d, v)| restoring::shape(name, g, *d, *v))
            .collect()
    };
    let sse0: f64 = series.f.iter().map(|f| f * f).sum();
    let bic = |sse: f64, k: usize| n_eff * (sse / n).ln() + k as f64 * n_eff.ln();
    let (mut chosen, mut cols): (Vec<(&str, f64)>, Vec<Vec<f64>>) = (Vec::new(), Vec::new());
    let (mut best_bic, mut best_sse, mut params) = (bic(sse0, 0), sse0, 0);
    let mut coefs = Vec::new();
    while chosen.len() < MAX_TERMS {
        let step = library(peak)
            .into_iter()
            .filter(|(name, _)| chosen.iter().all(|(c, _)| c != name))
            .filter_map(|t| {
                let mut trial = cols.clone();
                trial.push(column(t));
                let (c, sse) = least_squares(&trial, &series.f)?;
                let k = params + 1 + usize::from(t.0 == "gap");
                Some((bic(sse, k), sse, t, c, k))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let Some((b, sse, t, c, k)) = step else { break };
        // Evidence, and a share of the story's residual force of its own:
        // collinear shapes (gap, |d|·d, d³) otherwise trade small parts of
        // the estimation error between them.
        if best_bic - b <= EVIDENCE_THRESHOLD || best_sse - sse < MIN_STEP_SHARE * sse0 {
            break;
        }
        (best_bic, best_sse, params) = (b, sse, k);
        cols.push(column(t));
        chosen.push(t);
        coefs = c;
    }
    if chosen.is_empty() {
        return None;
    }
    let terms = chosen
        .iter()
        .zip(&coefs)
        .map(|((name, g), c)| ForceTerm {
            term: name.to_string(),
            coefficient: *c,
            gap_m: (*name == "gap").then_some(*g),
        })
        .collect();
    Some((terms, bic(sse0, 0) - bic(best_sse, params), params))
}

/// The discovered story law, refined through the model (Nelder–Mead on the
/// coefficients, each scaled by its least-squares value).
pub(super) fn fit_restoring_force(ev: &Evaluator) -> Option<(Effect, usize)> {
    let series = story_series(ev)?;
    let n_eff = ev.effective_samples();
    let (story, (terms, _, _)) = series
        .iter()
        .enumerate()
        .filter_map(|(s, ser)| Some((s + 1, select(ser, n_eff)?)))
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    let refined = refine(ev, story, &terms);
    // Terms the refit made negligible go, and the rest is refitted.
    let kept = prune(&series[story - 1], &refined);
    let law = if kept.len() < refined.len() {
        refine(ev, story, &kept)
    } else {
        refined
    };
    let k = law.len() + law.iter().filter(|t| t.gap_m.is_some()).count();
    Some((Effect::StoryRestoringForce { story, terms: law }, k))
}

/// Nelder–Mead through the model on scales of the coefficients, then of
/// the gap widths (the grid's width is only the nearest of a few).
fn refine(ev: &Evaluator, story: usize, terms: &[ForceTerm]) -> Vec<ForceTerm> {
    let make = |p: &[f64]| -> Vec<ForceTerm> {
        let mut g = terms.len();
        terms
            .iter()
            .zip(p)
            .map(|(t, s)| ForceTerm {
                coefficient: t.coefficient * s,
                gap_m: t.gap_m.map(|w| {
                    g += 1;
                    w * p[g - 1].abs()
                }),
                ..t.clone()
            })
            .collect()
    };
    let effect = |p: &[f64]| Effect::StoryRestoringForce {
        story,
        terms: make(p),
    };
    let n = terms.len() + terms.iter().filter(|t| t.gap_m.is_some()).count();
    let (x, _) = fit::nelder_mead(
        |p| ev.eval(&[effect(p)]),
        &vec![1.0; n],
        &vec![0.1; n],
        20 * n,
    );
    make(&x)
}

/// The terms whose RMS force over the record is at least
/// [`MIN_TERM_SHARE`] of the law's: a few newtons that the BIC admits on
/// thousands of samples, or two terms that cancel, are not physics.
fn prune(series: &StorySeries, terms: &[ForceTerm]) -> Vec<ForceTerm> {
    let n = series.d.len().max(1) as f64;
    let rms = |f: &dyn Fn(f64, f64) -> f64| {
        let s: f64 = (series.d.iter().zip(&series.v))
            .map(|(d, v)| f(*d, *v).powi(2))
            .sum();
        (s / n).sqrt()
    };
    let total = rms(&|d, v| restoring::story_force(terms, d, v));
    terms
        .iter()
        .filter(|t| rms(&|d, v| t.coefficient * t.shape(d, v)) >= MIN_TERM_SHARE * total)
        .cloned()
        .collect()
}

/// The residual story force against |drift| before and after `effect`.
pub(super) fn drift_evidence(ev: &Evaluator, effect: &Effect) -> Option<DriftEvidence> {
    let Effect::StoryRestoringForce { story, terms } = effect else {
        return None;
    };
    let series = story_series(ev)?;
    let s = &series[story - 1];
    let mut order: Vec<usize> = (0..s.d.len()).collect();
    order.sort_by(|a, b| s.d[*a].abs().total_cmp(&s.d[*b].abs()));
    let q = order.len() / 4;
    let rms = |idx: &[usize], after: bool| -> f64 {
        let sum: f64 = idx
            .iter()
            .map(|&i| {
                let r = s.f[i]
                    - if after {
                        restoring::story_force(terms, s.d[i], s.v[i])
                    } else {
                        0.0
                    };
                r * r
            })
            .sum();
        (sum / idx.len().max(1) as f64).sqrt()
    };
    let quarters: Vec<&[usize]> = (0..4)
        .map(|i| &order[i * q..if i == 3 { order.len() } else { (i + 1) * q }])
        .collect();
    Some(DriftEvidence {
        story: *story,
        drift_m: quarters
            .iter()
            .map(|idx| idx.last().map_or(0.0, |&i| s.d[i].abs()))
            .collect(),
        residual_force_n: quarters.iter().map(|idx| rms(idx, false)).collect(),
        after_n: quarters.iter().map(|idx| rms(idx, true)).collect(),
    })
}
