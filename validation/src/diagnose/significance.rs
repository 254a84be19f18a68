//! Practical significance. ΔBIC says a candidate explains the data better
//! than chance; it does not say the change matters. Two integrators of the
//! same structure differ by a few hundredths of a percent, which a 0.1 %
//! stiffness change absorbs with overwhelming ΔBIC on 30 000 samples. A
//! verdict therefore also needs
//! - a change of physical size: each effect's [`Tolerance`] (a stiffness or
//!   mass factor beyond ±1 %, a delay beyond a tenth of a sample, …), and
//! - an error cut above the data's own noise-and-mismatch floor
//!   ([`noise_floor`]), estimated from the residual beyond the structure's
//!   band, where no structural effect acts.

use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use rths_analysis::{criteria::rms, spectral::welch};
use rths_models::{
    effects::{self, Effect, restoring},
    sample::Sample,
    structure::Mode,
};
use serde::Serialize;

use super::evaluator::{Channels, Evaluator};

/// Relative size a factor (stiffness, mass, gain) must change by.
pub const FACTOR_TOLERANCE: f64 = 0.01;
/// Fraction of a sample a delay or time constant must change by.
pub const DELAY_TOLERANCE_SAMPLES: f64 = 0.1;
/// Friction force, a fraction of the story's RMS shear.
pub const FRICTION_TOLERANCE: f64 = 0.01;
/// A sensor-side addition (backlash width, extra mode), a fraction of the
/// channel's RMS.
pub const SENSOR_TOLERANCE: f64 = 0.01;
/// A modal damping ratio, a fraction of the model's ratio of that mode.
pub const DAMPING_TOLERANCE: f64 = 0.10;

/// How large a fitted change is against the size that matters.
#[derive(Debug, Clone, Serialize)]
pub struct Tolerance {
    /// The change, in the unit `rule` names.
    pub size: f64,
    /// The smallest change of physical size.
    pub limit: f64,
    pub rule: String,
}

impl Tolerance {
    pub fn exceeded(&self) -> bool {
        self.size > self.limit
    }

    fn new(size: f64, limit: f64, rule: String) -> Self {
        Self {
            size: size.abs(),
            limit,
            rule,
        }
    }
}

/// The tolerance of `effect` against the nominal model (`modes`: its modes;
/// `nominal`: its run).
pub(super) fn tolerance(
    ev: &Evaluator,
    effect: &Effect,
    modes: &[Mode],
    nominal: &[Sample],
) -> Tolerance {
    let dt = ev.dt;
    let factor = |f: f64, what: &str| {
        Tolerance::new(
            f - 1.0,
            FACTOR_TOLERANCE,
            format!("|{what} − 1| above {FACTOR_TOLERANCE}"),
        )
    };
    let delay_limit = DELAY_TOLERANCE_SAMPLES * dt;
    let rms_of = |c: &str| ev.meas.get(c).map_or(0.0, |(_, var)| var.sqrt());
    match effect {
        Effect::TimeOffset { seconds } => Tolerance::new(
            *seconds,
            delay_limit,
            format!(
                "|delay| above a tenth of a sample ({:.3} ms)",
                1e3 * delay_limit
            ),
        ),
        Effect::SensorGain { gain, .. } => factor(*gain, "gain"),
        Effect::StoryStiffness { factor: f, .. } => factor(*f, "stiffness factor"),
        Effect::FloorMass { factor: f, .. } => factor(*f, "mass factor"),
        Effect::ModalDamping { mode, ratio } => {
            let z0 = modes.get(mode - 1).map_or(0.0, |m| m.damping_ratio);
            Tolerance::new(
                ratio - z0,
                (DAMPING_TOLERANCE * z0).max(1e-4),
                format!(
                    "|ζ − ζ₀| above {:.0} % of the model's ζ₀ = {z0:.5}",
                    100.0 * DAMPING_TOLERANCE
                ),
            )
        }
        Effect::Friction { floor, force_n, .. } => {
            let shear = rms_story_shear(ev, nominal, *floor);
            Tolerance::new(
                *force_n,
                FRICTION_TOLERANCE * shear,
                format!(
                    "force above {:.0} % of story {floor}'s RMS shear ({shear:.1} N) [N]",
                    100.0 * FRICTION_TOLERANCE
                ),
            )
        }
        Effect::StoryRestoringForce { story, terms } => {
            // The law's force against the story's linear one over the run.
            let ks = effects::story_stiffnesses(&ev.structure.k)[story - 1];
            let (mut law, mut linear) = (0.0, 0.0);
            for s in nominal {
                let (d, v) = restoring::drift(story - 1, &s.x, &s.v);
                law += restoring::story_force(terms, d, v).powi(2);
                linear += (ks * d).powi(2);
            }
            Tolerance::new(
                (law / linear.max(1e-300)).sqrt(),
                FACTOR_TOLERANCE,
                format!(
                    "the law's RMS force above {FACTOR_TOLERANCE} of story {story}'s linear force"
                ),
            )
        }
        Effect::SensorMass { floors, mass_kg } => {
            let m = ev.structure.lightest_floor(floors);
            Tolerance::new(
                *mass_kg / m,
                FACTOR_TOLERANCE,
                format!("mass above {FACTOR_TOLERANCE} of the lightest instrumented floor's"),
            )
        }
        Effect::BaseFlexibility {
            stiffness_ratio, ..
        } => Tolerance::new(
            1.0 / stiffness_ratio,
            FACTOR_TOLERANCE,
            format!("base compliance above {FACTOR_TOLERANCE} of story 1's"),
        ),
        Effect::Appendage { mass_ratio, .. } => Tolerance::new(
            *mass_ratio,
            FACTOR_TOLERANCE,
            format!("mass ratio above {FACTOR_TOLERANCE} of the floor's mass"),
        ),
        Effect::SensorBacklash { channel, width } => Tolerance::new(
            *width,
            SENSOR_TOLERANCE * rms_of(channel),
            format!(
                "width above {:.0} % of {channel}'s RMS",
                100.0 * SENSOR_TOLERANCE
            ),
        ),
        // What the filter does to the signals it acts on, the record's low
        // frequencies included (a ground motion's drift lives there).
        Effect::SensorHighpass { .. } => Tolerance::new(
            sensor_change(ev, effect, nominal),
            SENSOR_TOLERANCE,
            format!(
                "the change to its channels' RMS above {:.0} %",
                100.0 * SENSOR_TOLERANCE
            ),
        ),
        Effect::ExtraMode {
            frequency_hz,
            damping,
            floor,
            participation,
        } => {
            let (_, qdd) =
                effects::extra_mode_response(&ev.ag, *frequency_hz, *damping, *participation, dt);
            let seen = rms(&ev.prepare(&qdd));
            let a = rms_of(&format!("a{floor}"));
            Tolerance::new(
                if a > 0.0 { seen / a } else { 1.0 },
                SENSOR_TOLERANCE,
                format!(
                    "the mode's RMS above {:.0} % of a{floor}'s",
                    100.0 * SENSOR_TOLERANCE
                ),
            )
        }
        Effect::DamperVoltageLag { eta } => lag(*eta, nominal_eta(ev), dt),
        Effect::ActuatorDynamics { delay_s, gain, .. } => {
            // The larger of the two changes, each in units of its tolerance.
            let size = (delay_s / delay_limit)
                .abs()
                .max((gain - 1.0).abs() / FACTOR_TOLERANCE);
            Tolerance::new(
                size,
                1.0,
                format!(
                    "max(|delay| / {:.3} ms, |gain − 1| / {FACTOR_TOLERANCE}) above 1",
                    1e3 * delay_limit
                ),
            )
        }
        Effect::DamperHysteresis { .. } => new_law(),
    }
}

/// A damper current driver's lag rate `eta` against the model's `eta0`:
/// its time constant must move by a tenth of a sample (`dt` [s]).
pub(super) fn lag(eta: f64, eta0: f64, dt: f64) -> Tolerance {
    let limit = DELAY_TOLERANCE_SAMPLES * dt;
    Tolerance::new(
        1.0 / eta - 1.0 / eta0,
        limit,
        format!(
            "time constant 1/η changed by more than a tenth of a sample ({:.3} ms) from the model's {:.2} ms [s]",
            1e3 * limit,
            1e3 / eta0
        ),
    )
}

/// A change of the damper law's form, not of a parameter: always of
/// physical size.
pub(super) fn new_law() -> Tolerance {
    Tolerance::new(
        1.0,
        0.0,
        "a new damper law (always of physical size)".into(),
    )
}

/// The largest change a measurement-chain effect makes to one of the
/// compared channels of the nominal run, post-processed, over the
/// channel's RMS.
fn sensor_change(ev: &Evaluator, effect: &Effect, nominal: &[Sample]) -> f64 {
    let mut after = nominal.to_vec();
    if effects::apply_sensors(std::slice::from_ref(effect), ev.dt, &mut after).is_err() {
        return f64::INFINITY;
    }
    ev.compared
        .iter()
        .filter_map(|&c| {
            let (a, b) = (effects::column(nominal, c)?, effects::column(&after, c)?);
            let d: Vec<f64> = a.iter().zip(&b).map(|(x, y)| y - x).collect();
            let base = rms(&ev.prepare(&a));
            (base > 0.0).then(|| rms(&ev.prepare(&d)) / base)
        })
        .fold(0.0, f64::max)
}

/// RMS shear of story `story`: the inertia of the floors above it,
/// Σ_{j ≥ story} m_jj·a_j, over the nominal run.
fn rms_story_shear(ev: &Evaluator, nominal: &[Sample], story: usize) -> f64 {
    let m = &ev.structure.m;
    let shear: Vec<f64> = nominal
        .iter()
        .map(|s| (story - 1..3).map(|j| m[(j, j)] * s.a[j]).sum::<f64>())
        .collect();
    rms(&shear)
}

fn nominal_eta(ev: &Evaluator) -> f64 {
    let d = &ev.model.damper;
    d.parameters
        .map(|p| p.eta)
        .or(d.viscous.map(|v| v.eta))
        .unwrap_or(60.0)
}

/// The model error a candidate removes: errors and the noise floor add
/// roughly in quadrature (e² ≈ floor² + model²), so the cut is
/// √(e0² − floor²) − √(e² − floor²), each root taken at 0 below the floor.
pub fn model_error_cut(e0: f64, e: f64, floor: f64) -> f64 {
    let model = |x: f64| (x * x - floor * floor).max(0.0).sqrt();
    model(e0) - model(e)
}

/// Parsimony among qualifying candidates (`ok`), best first: from `best`,
/// a candidate with fewer parameters takes its place while the better one
/// removes no more model error than the data's `floor` beyond it (a
/// flexible base can stand in for a softer story 1, with two parameters
/// more to soak up part of a second effect). Returns the index chosen.
pub fn parsimonious<T>(
    candidates: &[T],
    best: usize,
    parameters: impl Fn(&T) -> usize,
    error: impl Fn(&T) -> f64,
    ok: impl Fn(&T) -> bool,
    floor: f64,
) -> usize {
    let mut w = best;
    while let Some(s) = candidates.iter().position(|c| {
        ok(c)
            && parameters(c) < parameters(&candidates[w])
            && model_error_cut(error(c), error(&candidates[w]), floor) <= floor
    }) {
        w = s;
    }
    w
}

/// Lowest frequency [Hz] of the band the floor is read from, as a multiple
/// of the model's highest mode: well above every structural resonance.
const FLOOR_BAND_START: f64 = 2.0;

/// The noise-and-mismatch floor [% criteria average]: the error a perfect
/// model would still show against this data. Each channel's residual
/// (measured − nominal model, unfiltered) has a PSD level beyond the
/// structure's band, from 2× its highest mode up to 90 % of the compared
/// band, that no structural effect can change; white noise of that level
/// over the whole band, post-processed like the data and added to the
/// measurement, gives the criteria average of a model that is right up to
/// that noise. 0 when the band beyond the modes is empty.
pub(super) fn noise_floor(ev: &Evaluator, nominal: &[Sample], modes_hz: &[f64]) -> f64 {
    let fs = ev.data.fs_hz;
    let lo = FLOOR_BAND_START * modes_hz.iter().copied().fold(0.0, f64::max);
    let hi = 0.9 * ev.band_fraction * fs / 2.0;
    if hi.partial_cmp(&(1.2 * lo)) != Some(std::cmp::Ordering::Greater) {
        return 0.0;
    }
    let mut rng = floor_rng();
    let mut y: Channels = Channels::new();
    for &c in &ev.compared {
        let (Some(meas), Some(model), Some((m, _))) =
            (ev.data.get(c), effects::column(nominal, c), ev.meas.get(c))
        else {
            continue;
        };
        let w = ev.window.clone();
        let r: Vec<f64> = (meas[w.clone()].iter().zip(&model[w]))
            .map(|(a, b)| a - b)
            .collect();
        let Some(noise) = white_like(&r, fs, lo, hi, meas.len(), &mut rng) else {
            continue;
        };
        let n = ev.prepare(&noise);
        y.insert(c, m.iter().zip(&n).map(|(a, b)| a + b).collect());
    }
    if y.is_empty() {
        return 0.0;
    }
    ev.criteria_of(&y)
}

/// `n` samples of white noise at the median PSD level of residual `r`
/// over [lo, hi] Hz (one-sided level N: variance N·fs/2); `None` when the
/// band holds no bin.
pub(super) fn white_like(
    r: &[f64],
    fs: f64,
    lo: f64,
    hi: f64,
    n: usize,
    rng: &mut Pcg64Mcg,
) -> Option<Vec<f64>> {
    let s = welch(r, r, fs, 1024.min(r.len() / 4).max(64));
    let mut band: Vec<f64> = (s.f.iter().zip(&s.pxx))
        .filter(|(f, _)| **f >= lo && **f <= hi)
        .map(|(_, p)| *p)
        .collect();
    if band.is_empty() {
        return None;
    }
    band.sort_by(f64::total_cmp);
    let sigma = (band[band.len() / 2] * fs / 2.0).sqrt();
    Some(
        (0..n)
            .map(|_| {
                let z: f64 = StandardNormal.sample(rng);
                sigma * z
            })
            .collect(),
    )
}

/// A seeded generator, so a diagnosis gives the same floor on every run.
pub(super) fn floor_rng() -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(0x2545_F491_4F6C_DD1D)
}
