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
//! 3. Fit each candidate effect (SPEC §5) by least squares of the normalized
//!    residual after the seed's post-processing (zero-phase Butterworth,
//!    Sec. 5.2) and rank the candidates by a Bayesian information criterion,
//!    so an effect with more parameters must explain more.
//! 4. Verdict: the best candidate when its evidence beats the noise
//!    (ΔBIC > [`EVIDENCE_THRESHOLD`]), else `"none"`.

use std::collections::BTreeMap;

use rths_analysis::{
    criteria::{FloorCriteria, moving_normalized_rms_error, rms},
    filter::Butterworth,
    spectral::{phase_slope_delay, welch, xcorr_delay},
};
use rths_models::{
    config::{ControllerSection, ModelFile},
    damper::{Damper, DamperModel, Kinematics},
    effects::{self, Effect, Place},
    numerical::NumericalSubstructure,
    sim::{Sample, damper_from_model},
    structure::Structure,
};
use serde::Serialize;

use crate::{Error, damper_fit, fit, lab, measured::Measured};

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

/// A fitted candidate.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    pub effect: String,
    /// The fitted parameters (the model file's keys).
    pub params: serde_json::Value,
    /// Criteria-average error with this effect added [%].
    pub error: f64,
    /// Normalized mean-square residual (the fitted objective).
    pub objective: f64,
    /// Evidence over the nominal model, ΔBIC (higher is better).
    pub score: f64,
    /// Continuous parameters fitted.
    pub parameters: usize,
    pub evidence: String,
    #[serde(skip)]
    pub fitted: Effect,
}

/// The model's effects and the winner, refitted together.
#[derive(Debug, Clone, Serialize)]
pub struct Refined {
    /// Criteria-average error with all of them [%].
    pub error: f64,
    pub effects: Vec<serde_json::Value>,
    #[serde(skip)]
    pub fitted: Vec<Effect>,
}

/// Per-channel localization of the baseline error.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelReport {
    pub channel: String,
    /// RMS error over RMS measured [%].
    pub error_pct: f64,
    /// Worst `window_s`-long window [s] and its moving NRMSE [%] (J7/J8).
    pub worst_window_s: [f64; 2],
    pub worst_window_error_pct: f64,
    /// Measured behind model [ms] by cross-correlation.
    pub xcorr_delay_ms: f64,
    /// Measured behind model [ms] by the phase slope (coherent band).
    pub phase_delay_ms: Option<f64>,
    /// Least-squares gain measured/model.
    pub gain: f64,
    /// Lag-1 autocorrelation of the unfiltered residual (≈ 0: white noise).
    pub residual_lag1: f64,
    /// Peak of the residual PSD [Hz].
    pub residual_peak_hz: f64,
    /// Error [%] over the samples with the smallest / largest quarter of |measured|.
    pub small_amplitude_error_pct: f64,
    pub large_amplitude_error_pct: f64,
}

/// Share of the residual power in a frequency band.
#[derive(Debug, Clone, Serialize)]
pub struct Band {
    pub band: String,
    pub lo_hz: f64,
    pub hi_hz: f64,
    pub residual_fraction: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Localization {
    pub model_modes_hz: Vec<f64>,
    pub channels: Vec<ChannelReport>,
    pub bands: Vec<Band>,
    /// Floor error [%] over the slowest / fastest quarter of floor-1 speed.
    pub slow_error_pct: f64,
    pub fast_error_pct: f64,
}

/// Subsystem replays.
#[derive(Debug, Clone, Serialize)]
pub struct Attribution {
    /// Criteria-average error [%] of the structure driven by the measured
    /// damper force (needs `fd`).
    pub structure_error: Option<f64>,
    /// Force NRMSE [%] of the damper model driven by the measured
    /// displacement and command (needs `xd`, `fd`).
    pub damper_force_error: Option<f64>,
    /// RMS difference [V] between the model's damper command and the
    /// measured `v_cmd`.
    pub command_error_v: Option<f64>,
    pub statement: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    /// `structure` (floor channels) or `damper` (damper-only data).
    pub mode: String,
    /// Channels compared.
    pub channels: Vec<String>,
    pub baseline_error: f64,
    pub candidates: Vec<Candidate>,
    pub verdict: String,
    pub localization: Localization,
    pub attribution: Attribution,
    /// The diagnosis in sentences a person can check.
    pub explanation: Vec<String>,
    /// Model runs the search took.
    pub simulations: usize,
    /// When the model already had effects: all of them refitted jointly with
    /// the winner (an effect fitted alone absorbs part of one still missing).
    pub refined: Option<Refined>,
    /// The nominal model's recorded run (for plots).
    #[serde(skip)]
    pub nominal: Vec<Sample>,
    /// The run with the winning effect, when there is one.
    #[serde(skip)]
    pub best: Option<Vec<Sample>>,
}

impl Diagnosis {
    /// The winning candidate, if any.
    pub fn winner(&self) -> Option<&Candidate> {
        self.candidates.iter().find(|c| c.effect == self.verdict)
    }
}

/// Parameters of an effect as JSON (the model file's keys, without `effect`).
pub fn params_json(e: &Effect) -> serde_json::Value {
    let mut v = serde_json::to_value(e).unwrap_or(serde_json::Value::Null);
    if let Some(m) = v.as_object_mut() {
        m.remove("effect");
    }
    v
}

fn describe(e: &Effect) -> String {
    match e {
        Effect::TimeOffset { seconds } => format!("{:.2} ms", seconds * 1e3),
        Effect::SensorBacklash { channel, width } => format!("{channel}, width {width:.3e}"),
        Effect::SensorHighpass {
            channels,
            cutoff_hz,
            order,
        } => format!("{}, {cutoff_hz:.3} Hz, order {order}", channels.join("+")),
        Effect::SensorGain { channel, gain } => format!("{channel} × {gain:.4}"),
        Effect::StoryStiffness { story, factor } => format!("story {story} × {factor:.4}"),
        Effect::FloorMass { floor, factor } => format!("floor {floor} × {factor:.4}"),
        Effect::ModalDamping { mode, ratio } => format!("mode {mode} at {:.3} %", ratio * 100.0),
        Effect::Friction { floor, force_n, .. } => format!("floor {floor}, {force_n:.2} N"),
        Effect::ExtraMode {
            frequency_hz,
            damping,
            floor,
            participation,
        } => format!(
            "{frequency_hz:.2} Hz, ζ {:.2} %, floor {floor}, Γ {participation:.3}",
            damping * 100.0
        ),
        Effect::DamperHysteresis { .. } => "Spencer model fitted".into(),
        Effect::DamperVoltageLag { eta } => format!("η {eta:.1} 1/s"),
        Effect::ActuatorDynamics { delay_s, gain, .. } => {
            format!("{:.2} ms, gain {gain:.4}", delay_s * 1e3)
        }
    }
}

/// Filtered, windowed channels by name.
type Channels = BTreeMap<&'static str, Vec<f64>>;

/// The model and the data prepared for fast repeated comparison.
struct Evaluator<'a> {
    model: &'a ModelFile,
    structure: &'a Structure,
    data: &'a Measured,
    dt: f64,
    ag: Vec<f64>,
    compared: Vec<&'static str>,
    filter: Option<Butterworth>,
    window: std::ops::Range<usize>,
    /// Filtered, windowed measured channels and their variances.
    meas: BTreeMap<&'static str, (Vec<f64>, f64)>,
    /// The nominal run before the measurement chain.
    raw: Vec<Sample>,
    base_sensors: Vec<Effect>,
    band_fraction: f64,
    sims: std::sync::atomic::AtomicUsize,
}

impl<'a> Evaluator<'a> {
    fn prepare(&self, x: &[f64]) -> Vec<f64> {
        let y = match &self.filter {
            Some(f) => f.filtfilt(x),
            None => x.to_vec(),
        };
        y[self.window.clone()].to_vec()
    }

    fn simulate(&self, extra: &[Effect]) -> Option<Vec<Sample>> {
        self.sims.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut m = self.model.clone();
        m.effects.extend(extra.iter().cloned());
        lab::run_raw(&m, self.structure, &self.ag, self.data.fs_hz).ok()
    }

    /// The recorded run with `extra` effects added (re-simulating only when
    /// one of them acts on the structure or the plant).
    fn sensed(&self, extra: &[Effect]) -> Option<Vec<Sample>> {
        let mut s = if extra.iter().any(|e| e.place() != Place::Sensors) {
            self.simulate(extra)?
        } else {
            self.raw.clone()
        };
        let mut chain = self.base_sensors.clone();
        chain.extend(effects::sensor_effects(extra));
        effects::apply_sensors(&chain, self.dt, &mut s).ok()?;
        Some(s)
    }

    fn model_channels(&self, s: &[Sample]) -> Channels {
        self.compared
            .iter()
            .map(|&c| (c, self.prepare(&effects::column(s, c).unwrap_or_default())))
            .collect()
    }

    fn objective_of(&self, y: &Channels) -> f64 {
        let mut total = 0.0;
        for (c, (m, var)) in &self.meas {
            let Some(y) = y.get(c) else { continue };
            let sse: f64 = m.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum();
            total += sse / (m.len() as f64 * var.max(1e-300));
        }
        total / self.meas.len().max(1) as f64
    }

    fn objective(&self, s: &[Sample]) -> f64 {
        self.objective_of(&self.model_channels(s))
    }

    fn eval(&self, extra: &[Effect]) -> f64 {
        self.sensed(extra)
            .map_or(f64::INFINITY, |s| self.objective(&s))
    }

    /// Criteria average (J1–J6 per floor, Table 3.1, averaged over floors) [%].
    fn criteria_of(&self, y: &Channels) -> f64 {
        let mut floors = Vec::new();
        for f in 1..=3 {
            let pair = |name: String| -> Option<(&[f64], &[f64])> {
                let key = self.compared.iter().find(|c| **c == name)?;
                Some((y.get(key)?.as_slice(), self.meas.get(key)?.0.as_slice()))
            };
            let (d, a) = (pair(format!("x{f}")), pair(format!("a{f}")));
            if d.is_none() && a.is_none() {
                continue;
            }
            let avg = FloorCriteria::new(d, a).average();
            if avg.is_finite() {
                floors.push(avg);
            }
        }
        100.0 * floors.iter().sum::<f64>() / floors.len().max(1) as f64
    }

    /// Independent samples in the window: the low-pass keeps a fraction
    /// 2·fc/fs of the band.
    fn effective_samples(&self) -> f64 {
        self.window.len() as f64 * self.band_fraction
    }

    /// ΔBIC of an objective with `k` parameters over the nominal `j0`.
    fn score(&self, j0: f64, j: f64, k: usize) -> f64 {
        let n = self.effective_samples();
        n * (j0 / j).ln() - k as f64 * n.ln()
    }
}

/// Median of finite values.
fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// RMS error over RMS reference on the samples `idx`.
fn subset_error(m: &[f64], y: &[f64], idx: &[usize]) -> f64 {
    let (mut e, mut r) = (0.0, 0.0);
    for &i in idx {
        e += (m[i] - y[i]).powi(2);
        r += m[i] * m[i];
    }
    if r > 0.0 {
        100.0 * (e / r).sqrt()
    } else {
        f64::NAN
    }
}

/// Indices of the smallest and largest quarter of `key`.
fn quartiles(key: &[f64]) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..key.len()).collect();
    idx.sort_by(|a, b| key[*a].total_cmp(&key[*b]));
    let q = key.len() / 4;
    (idx[..q].to_vec(), idx[key.len() - q..].to_vec())
}

fn lag1(r: &[f64]) -> f64 {
    let mean = r.iter().sum::<f64>() / r.len().max(1) as f64;
    let d: Vec<f64> = r.iter().map(|v| v - mean).collect();
    let den = dot(&d, &d);
    if den > 0.0 {
        dot(&d[1..], &d[..d.len() - 1]) / den
    } else {
        0.0
    }
}

impl<'a> Evaluator<'a> {
    fn new(
        model: &'a ModelFile,
        structure: &'a Structure,
        data: &'a Measured,
        opts: &Options,
        compared: Vec<&'static str>,
    ) -> Result<Self, Error> {
        let fs = data.fs_hz;
        let n = data.len();
        let ag = data
            .get("ag")
            .map(<[f64]>::to_vec)
            .unwrap_or_else(|| vec![0.0; n]);
        let window = match opts.window_s {
            None => 0..n,
            Some((a, b)) => {
                let i0 = ((a * fs).round().max(0.0) as usize).min(n);
                let i1 = ((b * fs).round().max(0.0) as usize + 1).min(n);
                if i1 < i0 + 64 {
                    return Err(Error::Data(format!(
                        "window {a}–{b} s holds fewer than 64 samples of {}",
                        data.source
                    )));
                }
                i0..i1
            }
        };
        let filter = opts.filter(fs)?;
        let band_fraction = opts.band_fraction(fs);
        let raw = lab::run_raw(model, structure, &ag, fs)?;
        let mut ev = Self {
            model,
            structure,
            data,
            dt: 1.0 / fs,
            ag,
            compared,
            filter,
            window,
            meas: BTreeMap::new(),
            raw,
            base_sensors: effects::sensor_effects(&model.effects),
            band_fraction,
            sims: std::sync::atomic::AtomicUsize::new(1),
        };
        for &c in &ev.compared.clone() {
            let m = ev.prepare(data.get(c).unwrap_or_default());
            let var = rms(&m).powi(2);
            if var <= 0.0 {
                return Err(Error::Data(format!(
                    "{}: channel {c} is constant in the compared window",
                    data.source
                )));
            }
            ev.meas.insert(c, (m, var));
        }
        Ok(ev)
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
        return damper_fit::diagnose_damper(model, data, opts);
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
    let modes: Vec<f64> = effects::apply_structure(structure, &model.effects)?
        .modes()?
        .iter()
        .map(|m| m.frequency_hz)
        .collect();
    let loc = localize(&ev, &nominal, &y0, &modes);
    let attribution = attribute(&ev, model, structure, &nominal, e0);

    let wanted = |name: &str| opts.only.is_empty() || opts.only.iter().any(|o| o == name);
    type Search<'s> = Box<dyn Fn() -> Option<(Effect, usize)> + Send + Sync + 's>;
    let mut searches: Vec<(&str, Search)> = Vec::new();
    let ev_ref = &ev;
    let loc_ref = &loc;
    let y0_ref = &y0;
    if wanted("time_offset") {
        searches.push((
            "time_offset",
            Box::new(move || Some(fit_time_offset(ev_ref, loc_ref))),
        ));
    }
    if wanted("sensor_gain") {
        searches.push(("sensor_gain", Box::new(move || fit_gain(ev_ref, y0_ref))));
    }
    if wanted("sensor_backlash") {
        searches.push(("sensor_backlash", Box::new(move || fit_backlash(ev_ref))));
    }
    if wanted("sensor_highpass") {
        searches.push(("sensor_highpass", Box::new(move || fit_highpass(ev_ref))));
    }
    if wanted("extra_mode") {
        searches.push((
            "extra_mode",
            Box::new(move || fit_extra_mode(ev_ref, y0_ref)),
        ));
    }
    for name in ["story_stiffness", "floor_mass", "modal_damping", "friction"] {
        if wanted(name) {
            searches.push((name, Box::new(move || fit_structural(ev_ref, name))));
        }
    }
    let has_damper = model.damper.model != "none";
    let varying_command = !matches!(model.controller, ControllerSection::Passive { .. });
    if has_damper && varying_command && wanted("damper_voltage_lag") {
        searches.push((
            "damper_voltage_lag",
            Box::new(move || fit_voltage_lag(ev_ref)),
        ));
    }
    if has_damper && wanted("actuator_dynamics") {
        searches.push(("actuator_dynamics", Box::new(move || fit_actuator(ev_ref))));
    }
    if model.damper.model == "viscous" && wanted("damper_hysteresis") {
        searches.push((
            "damper_hysteresis",
            Box::new(move || fit_hysteresis_structural(ev_ref)),
        ));
    }
    // The candidates are independent: search them on all cores.
    let found: Vec<(Effect, usize)> = std::thread::scope(|scope| {
        let workers = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .max(1);
        let chunks: Vec<Vec<&(&str, Search)>> = (0..workers)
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
        candidates.push(Candidate {
            effect: effect.name().to_string(),
            params: params_json(&effect),
            error,
            objective: j,
            score,
            parameters: k,
            evidence: evidence(&effect, &loc, &attribution, e0, error, &modes),
            fitted: effect,
        });
    }
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let verdict = candidates
        .first()
        .filter(|c| c.score > EVIDENCE_THRESHOLD && c.error < (1.0 - MIN_IMPROVEMENT) * e0)
        .map_or("none".to_string(), |c| c.effect.clone());

    let refined = candidates
        .iter()
        .find(|c| c.effect == verdict)
        .and_then(|c| refine(model, structure, data, opts, &floors, &c.fitted, c.error));
    let candidates_best = candidates
        .iter()
        .find(|c| c.effect == verdict)
        .and_then(|c| ev.sensed(std::slice::from_ref(&c.fitted)));
    let mut explanation = summary(&ev, &loc, &attribution, e0);
    match candidates.first() {
        Some(c) if verdict != "none" => explanation.push(format!(
            "Verdict: {} ({}). Adding it cuts the criteria-average error from {e0:.2} % to {:.2} % (ΔBIC {:.0}). {}",
            c.effect,
            describe(&c.fitted),
            c.error,
            c.score,
            c.evidence
        )),
        Some(c) => explanation.push(format!(
            "Verdict: none. No effect explains the residual beyond noise: the best, {} ({}), moves the error from {e0:.2} % to {:.2} % with ΔBIC {:.1} (needs ΔBIC > {EVIDENCE_THRESHOLD} and a {:.0} % cut).",
            c.effect,
            describe(&c.fitted),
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
            r.fitted.iter().map(|e| format!("{} {}", e.name(), describe(e))).collect::<Vec<_>>().join("; ")
        ));
    }
    Ok(Diagnosis {
        mode: "structure".into(),
        channels: floors.iter().map(|c| c.to_string()).collect(),
        baseline_error: e0,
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

/// Refits the model's own effects together with `winner` (Nelder–Mead on
/// all continuous parameters, each scaled by its value); returns them when
/// that beats `winner_error` [%].
fn refine(
    model: &ModelFile,
    structure: &Structure,
    data: &Measured,
    opts: &Options,
    compared: &[&'static str],
    winner: &Effect,
    winner_error: f64,
) -> Option<Refined> {
    let mut list = model.effects.clone();
    if list.iter().all(|e| e.continuous().is_empty()) {
        return None;
    }
    list.push(winner.clone());
    let mut bare = model.clone();
    bare.effects.clear();
    let ev = Evaluator::new(&bare, structure, data, opts, compared.to_vec()).ok()?;
    let x0: Vec<f64> = list.iter().flat_map(|e| e.continuous()).collect();
    let scale: Vec<f64> = x0.iter().map(|v| v.abs().max(1e-6)).collect();
    let rebuild = |p: &[f64]| -> Option<Vec<Effect>> {
        let mut i = 0;
        list.iter()
            .map(|e| {
                let n = e.continuous().len();
                let v: Vec<f64> = (i..i + n).map(|j| p[j] * scale[j]).collect();
                i += n;
                let e = e.with_continuous(&v);
                e.validate("refine").ok().map(|_| e)
            })
            .collect()
    };
    let start = vec![1.0; x0.len()];
    let (p, _) = fit::nelder_mead(
        |p| rebuild(p).map_or(f64::INFINITY, |l| ev.eval(&l)),
        &start,
        &vec![0.05; x0.len()],
        40 * x0.len(),
    );
    let fitted = rebuild(&p)?;
    let y = ev.model_channels(&ev.sensed(&fitted)?);
    let error = ev.criteria_of(&y);
    (error < winner_error).then(|| Refined {
        error,
        effects: fitted
            .iter()
            .map(|e| serde_json::json!({"effect": e.name(), "params": params_json(e)}))
            .collect(),
        fitted,
    })
}

fn localize(ev: &Evaluator, nominal: &[Sample], y0: &Channels, modes: &[f64]) -> Localization {
    let fs = ev.data.fs_hz;
    let top = ev
        .filter
        .as_ref()
        .map_or(fs / 2.0, |_| (ev.band_fraction * fs / 2.0).min(fs / 2.0));
    let mut channels = Vec::new();
    let mut band_power: Vec<(String, f64, f64, f64)> = Vec::new();
    let mut bands: Vec<(String, f64, f64)> = vec![("below 1 Hz".into(), 0.0, 1.0)];
    for (i, f) in modes.iter().enumerate() {
        bands.push((
            format!("mode {} ({f:.2} Hz ± 15 %)", i + 1),
            0.85 * f,
            1.15 * f,
        ));
    }
    let above = modes.last().copied().unwrap_or(10.0) * 1.15;
    bands.push((format!("above the modes (> {above:.1} Hz)"), above, top));
    for b in &bands {
        band_power.push((b.0.clone(), b.1, b.2, 0.0));
    }
    let mut total_power = 0.0;
    for (&c, (m, var)) in &ev.meas {
        let y = &y0[c];
        let raw_m = &ev.data.get(c).unwrap_or_default()[ev.window.clone()];
        let raw_y = effects::column(nominal, c).unwrap_or_default();
        let raw_r: Vec<f64> = raw_m
            .iter()
            .zip(&raw_y[ev.window.clone()])
            .map(|(a, b)| a - b)
            .collect();
        let t0 = ev.window.start as f64 / fs;
        let (report, rs) = channel_report(c, m, y, &raw_r, fs, t0, top);
        let df = rs.f.get(1).copied().unwrap_or(1.0);
        for k in 0..rs.f.len() {
            let p = rs.pxx[k] * df / var;
            if rs.f[k] > top {
                continue;
            }
            total_power += p;
            for b in band_power.iter_mut() {
                if rs.f[k] >= b.1 && rs.f[k] < b.2 {
                    b.3 += p;
                }
            }
        }
        channels.push(report);
    }
    // Floor error against floor-1 speed (friction and damper effects live
    // at low / high velocity).
    let v1: Vec<f64> = nominal[ev.window.clone()]
        .iter()
        .map(|s| s.v[0].abs())
        .collect();
    let (slow, fast) = quartiles(&v1);
    let bin = |idx: &[usize]| {
        let v: Vec<f64> = ev
            .meas
            .iter()
            .map(|(c, (m, _))| subset_error(m, &y0[c], idx))
            .filter(|v| v.is_finite())
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    Localization {
        model_modes_hz: modes.to_vec(),
        channels,
        bands: band_power
            .into_iter()
            .map(|(band, lo, hi, p)| Band {
                band,
                lo_hz: lo,
                hi_hz: hi,
                residual_fraction: if total_power > 0.0 {
                    p / total_power
                } else {
                    0.0
                },
            })
            .collect(),
        slow_error_pct: bin(&slow),
        fast_error_pct: bin(&fast),
    }
}

/// Localization of one channel: measured `m` against model `y` (filtered,
/// windowed from `t0`), `raw_r` the unfiltered residual. Also returns the
/// residual's spectrum.
pub(crate) fn channel_report(
    name: &str,
    m: &[f64],
    y: &[f64],
    raw_r: &[f64],
    fs: f64,
    t0: f64,
    top: f64,
) -> (ChannelReport, rths_analysis::spectral::Spectra) {
    let seg = 4096.min(m.len() / 4).max(64);
    let tau = (fs.round() as usize).max(1);
    let r: Vec<f64> = m.iter().zip(y).map(|(a, b)| a - b).collect();
    let err = 100.0 * rms(&r) / rms(m).max(1e-300);
    let moving = moving_normalized_rms_error(y, m, tau);
    let (wi, wv) = moving
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .fold((0, 0.0), |b, (i, v)| if *v > b.1 { (i, *v) } else { b });
    let w_start = t0 + wi.saturating_sub(tau / 2) as f64 / fs;
    let spec = welch(y, m, fs, seg);
    let rs = welch(&r, &r, fs, seg);
    let (peak_i, _) = rs
        .pxx
        .iter()
        .enumerate()
        .filter(|(k, _)| rs.f[*k] >= 0.2 && rs.f[*k] <= top)
        .fold((0, -1.0), |b, (k, v)| if *v > b.1 { (k, *v) } else { b });
    let abs_m: Vec<f64> = m.iter().map(|v| v.abs()).collect();
    let (small, large) = quartiles(&abs_m);
    let report = ChannelReport {
        channel: name.to_string(),
        error_pct: err,
        worst_window_s: [w_start, w_start + tau as f64 / fs],
        worst_window_error_pct: 100.0 * wv,
        xcorr_delay_ms: 1e3 * xcorr_delay(y, m, fs, 0.1),
        phase_delay_ms: phase_slope_delay(&spec, (0.5, top.min(20.0))).map(|d| 1e3 * d),
        gain: dot(m, y) / dot(y, y).max(1e-300),
        residual_lag1: lag1(raw_r),
        residual_peak_hz: rs.f[peak_i],
        small_amplitude_error_pct: subset_error(m, y, &small),
        large_amplitude_error_pct: subset_error(m, y, &large),
    };
    (report, rs)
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

fn attribute(
    ev: &Evaluator,
    model: &ModelFile,
    structure: &Structure,
    nominal: &[Sample],
    e0: f64,
) -> Attribution {
    let data = ev.data;
    let dt = ev.dt;
    let mut structure_error = None;
    if let Some(fd) = data.get("fd")
        && let Ok(s) = effects::apply_structure(structure, &model.effects)
        && let Ok(num) = NumericalSubstructure::new(&s, dt)
        && let Ok(mut num) = num.with_friction(&s, &model.effects)
    {
        let mut samples: Vec<Sample> = fd
            .iter()
            .zip(&ev.ag)
            .map(|(&f, &g)| {
                let r = num.respond(f, g);
                Sample {
                    ag: g,
                    x: r.x,
                    v: r.v,
                    a: r.a,
                    fd: f,
                    ..Sample::default()
                }
            })
            .collect();
        if effects::apply_sensors(&ev.base_sensors, dt, &mut samples).is_ok() {
            structure_error = Some(ev.criteria_of(&ev.model_channels(&samples)));
        }
    }
    let mut damper_force_error = None;
    if let (Some(xd), Some(fd), Some(cmd)) =
        (data.get("xd"), data.get("fd"), command_of(model, data))
        && let Ok(Some(mut d)) = damper_from_model(model, cmd[0])
    {
        let kin = kinematics(
            xd,
            data.fs_hz,
            ev.filter
                .as_ref()
                .map(|_| ev.band_fraction * data.fs_hz / 2.0),
        );
        let f = damper_replay(&mut d, &kin, &cmd, dt);
        let (m, y) = (ev.prepare(fd), ev.prepare(&f));
        damper_force_error = Some(
            100.0 * rms(&m.iter().zip(&y).map(|(a, b)| a - b).collect::<Vec<_>>())
                / rms(&m).max(1e-300),
        );
    }
    // The model's damper command against the measured one.
    // (Root mean square, not about the mean: a constant offset counts.)
    let command_error = ev.data.get("v_cmd").map(|m| {
        let sq: f64 = m
            .iter()
            .zip(nominal)
            .map(|(a, s)| (s.v_cmd - a).powi(2))
            .sum();
        (sq / m.len().max(1) as f64).sqrt()
    });
    let mut statement = match (structure_error, damper_force_error) {
        (Some(s), Some(d)) if s.max(d) < 0.5 * e0 => format!(
            "Replays: the structure driven by the measured damper force is off by only {s:.2} % and the damper model driven by the measured displacement and command by only {d:.2} % in force, against {e0:.2} % for the coupled model: both subsystems are right, the error is in what couples them (the damper command or the actuator path)."
        ),
        (Some(s), Some(d)) => format!(
            "Replays: the structure driven by the measured damper force is off by {s:.2} %; the damper model driven by the measured displacement is off by {d:.2} % in force — the error is mainly in the {}.",
            if d > s {
                "damper (physical side)"
            } else {
                "structure or the sensors (numerical side)"
            }
        ),
        (Some(s), None) => {
            format!("Replay: the structure driven by the measured damper force is off by {s:.2} %.")
        }
        (None, Some(d)) => format!(
            "Replay: the damper model driven by the measured displacement is off by {d:.2} % in force."
        ),
        (None, None) => "No subsystem replay: the data has neither fd nor xd.".into(),
    };
    if let Some(c) = command_error
        && c > 0.05
    {
        statement.push_str(&format!(
            " The model's damper command differs from the measured v_cmd by {c:.3} V RMS: check the controller (kind, voltage, gains) before any effect."
        ));
    }
    Attribution {
        structure_error,
        damper_force_error,
        command_error_v: command_error,
        statement,
    }
}

fn summary(ev: &Evaluator, loc: &Localization, attr: &Attribution, e0: f64) -> Vec<String> {
    let mut out = vec![format!(
        "The model reproduces {} ({} samples at {:.0} Hz) with a criteria-average error of {e0:.2} %.",
        ev.compared.join(", "),
        ev.window.len(),
        ev.data.fs_hz
    )];
    if let Some(worst) = loc
        .channels
        .iter()
        .max_by(|a, b| a.error_pct.total_cmp(&b.error_pct))
    {
        out.push(format!(
            "Largest error in {} ({:.2} % RMS); its worst 1-s window is {:.1}–{:.1} s ({:.2} %).",
            worst.channel,
            worst.error_pct,
            worst.worst_window_s[0],
            worst.worst_window_s[1],
            worst.worst_window_error_pct
        ));
    }
    if let Some(b) = loc
        .bands
        .iter()
        .max_by(|a, b| a.residual_fraction.total_cmp(&b.residual_fraction))
    {
        out.push(format!(
            "{:.0} % of the residual power lies {}.",
            100.0 * b.residual_fraction,
            if b.band.starts_with("mode") {
                format!("near {}", b.band)
            } else {
                b.band.clone()
            }
        ));
    }
    let delays: Vec<f64> = loc.channels.iter().map(|c| c.xcorr_delay_ms).collect();
    let phase: Vec<f64> = loc
        .channels
        .iter()
        .filter_map(|c| c.phase_delay_ms)
        .collect();
    out.push(format!(
        "Measured responses lag the model by {:.2} ms (cross-correlation, median over channels); the residual phase slope gives {:.2} ms.",
        median(delays),
        median(phase)
    ));
    let white = median(loc.channels.iter().map(|c| c.residual_lag1).collect());
    out.push(format!(
        "The unfiltered residual's lag-1 autocorrelation is {white:.2} ({}).",
        if white.abs() < 0.2 {
            "close to white: mostly sensor noise"
        } else {
            "not white: a systematic model error"
        }
    ));
    out.push(format!(
        "Floor error at low floor-1 speed {:.2} %, at high speed {:.2} %.",
        loc.slow_error_pct, loc.fast_error_pct
    ));
    out.push(attr.statement.clone());
    out
}

fn evidence(
    e: &Effect,
    loc: &Localization,
    attr: &Attribution,
    e0: f64,
    e1: f64,
    modes: &[f64],
) -> String {
    let ch = |name: &str| loc.channels.iter().find(|c| c.channel == name);
    let cut = format!("adding it cuts the error from {e0:.2} % to {e1:.2} %");
    match e {
        Effect::TimeOffset { seconds } => {
            let x: Vec<f64> = loc.channels.iter().map(|c| c.xcorr_delay_ms).collect();
            let p: Vec<f64> = loc
                .channels
                .iter()
                .filter_map(|c| c.phase_delay_ms)
                .collect();
            format!(
                "every channel lags by the same time: cross-correlation {:.2} ms, residual phase falls linearly with frequency, slope {:.2} ms; fitted {:.2} ms; {cut}",
                median(x),
                median(p),
                seconds * 1e3
            )
        }
        Effect::SensorGain { channel, gain } => {
            let c = ch(channel);
            format!(
                "{channel} is {:.4}× the model by least squares while its error is {:.2} % (others median {:.2} %); {cut}",
                c.map_or(*gain, |c| c.gain),
                c.map_or(f64::NAN, |c| c.error_pct),
                median(
                    loc.channels
                        .iter()
                        .filter(|c| c.channel != *channel)
                        .map(|c| c.error_pct)
                        .collect()
                )
            )
        }
        Effect::SensorBacklash { channel, width } => {
            let c = ch(channel);
            format!(
                "{channel}'s error is {:.2} % over its smallest quarter of amplitudes and {:.2} % over the largest: a sensor that sticks; play {:.3} mm; {cut}",
                c.map_or(f64::NAN, |c| c.small_amplitude_error_pct),
                c.map_or(f64::NAN, |c| c.large_amplitude_error_pct),
                width * 1e3
            )
        }
        Effect::SensorHighpass {
            channels,
            cutoff_hz,
            order,
        } => {
            let low = loc.bands.first().map_or(0.0, |b| b.residual_fraction);
            format!(
                "{:.0} % of the residual power lies below 1 Hz, where the structure has no mode: {} read as through an order-{order} high-pass at {cutoff_hz:.3} Hz; {cut}",
                100.0 * low,
                channels.join(", ")
            )
        }
        Effect::StoryStiffness { .. } | Effect::FloorMass { .. } | Effect::ModalDamping { .. } => {
            let near: Vec<String> = loc
                .bands
                .iter()
                .filter(|b| b.band.starts_with("mode"))
                .map(|b| format!("{:.0} %", 100.0 * b.residual_fraction))
                .collect();
            format!(
                "the residual concentrates at the modes (residual power near modes {}: {}); {}; {cut}",
                modes
                    .iter()
                    .map(|f| format!("{f:.2}"))
                    .collect::<Vec<_>>()
                    .join("/"),
                near.join(" / "),
                describe(e)
            )
        }
        Effect::Friction { .. } => format!(
            "the floor error is {:.2} % at low floor-1 speed and {:.2} % at high speed: a force that does not scale with velocity; {}; {cut}",
            loc.slow_error_pct,
            loc.fast_error_pct,
            describe(e)
        ),
        Effect::ExtraMode {
            frequency_hz,
            floor,
            ..
        } => format!(
            "the residual PSD of floor {floor} peaks at {:.2} Hz, away from the model's modes ({} Hz); an added mode at {frequency_hz:.2} Hz; {cut}",
            ch(&format!("a{floor}"))
                .or(ch(&format!("x{floor}")))
                .map_or(f64::NAN, |c| c.residual_peak_hz),
            modes
                .iter()
                .map(|f| format!("{f:.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Effect::DamperVoltageLag { eta } => format!(
            "{} the current driver's lag rate η {eta:.1} 1/s; {cut}",
            attr.damper_force_error.map_or(String::new(), |d| format!(
                "the damper replay is off by {d:.2} % in force;"
            ))
        ),
        Effect::ActuatorDynamics { delay_s, gain, .. } => format!(
            "{} the damper moves {:.2} ms late with gain {gain:.4}; {cut}",
            attr.damper_force_error.map_or(String::new(), |d| format!(
                "the damper replay is off by {d:.2} % in force;"
            )),
            delay_s * 1e3
        ),
        Effect::DamperHysteresis { .. } => format!(
            "{} a Spencer (Bouc–Wen) damper fitted per command level; {cut}",
            attr.damper_force_error.map_or(String::new(), |d| format!(
                "the viscous damper model is off by {d:.2} % in force;"
            ))
        ),
    }
}

fn fit_time_offset(ev: &Evaluator, loc: &Localization) -> (Effect, usize) {
    let tau0 = 1e-3 * median(loc.channels.iter().map(|c| c.xcorr_delay_ms).collect());
    let f = |tau: f64| ev.eval(&[Effect::TimeOffset { seconds: tau }]);
    let (tau, _) = fit::scan_then_golden(f, tau0 - 3.0 * ev.dt, tau0 + 3.0 * ev.dt, 13, 25);
    (Effect::TimeOffset { seconds: tau }, 1)
}

/// `y0`: the nominal model's prepared channels.
fn fit_gain(ev: &Evaluator, y0: &Channels) -> Option<(Effect, usize)> {
    ev.compared
        .iter()
        .map(|&c| {
            let (m, _) = &ev.meas[c];
            let y = &y0[c];
            let g = dot(m, y) / dot(y, y).max(1e-300);
            let e = Effect::SensorGain {
                channel: c.to_string(),
                gain: g.max(1e-6),
            };
            (ev.eval(std::slice::from_ref(&e)), e)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 1))
}

fn fit_backlash(ev: &Evaluator) -> Option<(Effect, usize)> {
    ev.compared
        .iter()
        .filter(|c| c.starts_with('x'))
        .map(|&c| {
            let hi = 0.5 * ev.meas[c].1.sqrt();
            let f = |w: f64| {
                ev.eval(&[Effect::SensorBacklash {
                    channel: c.into(),
                    width: w.max(0.0),
                }])
            };
            let (w, j) = fit::scan_then_golden(f, 0.0, hi, 11, 20);
            (
                j,
                Effect::SensorBacklash {
                    channel: c.into(),
                    width: w.max(0.0),
                },
            )
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 1))
}

fn fit_highpass(ev: &Evaluator) -> Option<(Effect, usize)> {
    let of = |prefix: char| -> Vec<String> {
        ev.compared
            .iter()
            .filter(|c| c.starts_with(prefix))
            .map(|c| c.to_string())
            .collect()
    };
    let mut groups: Vec<Vec<String>> = vec![of('a'), of('x')];
    groups.extend(ev.compared.iter().map(|c| vec![c.to_string()]));
    groups.retain(|g| !g.is_empty());
    groups.dedup();
    let nyq = ev.data.fs_hz / 2.0;
    let search = |channels: &Vec<String>, order: usize| {
        let make = |lf: f64| Effect::SensorHighpass {
            channels: channels.clone(),
            cutoff_hz: lf.exp().min(0.45 * nyq),
            order,
        };
        let (lf, j) =
            fit::scan_then_golden(|lf| ev.eval(&[make(lf)]), 0.01f64.ln(), 5f64.ln(), 12, 18);
        (j, make(lf))
    };
    let (_, best) = groups
        .iter()
        .map(|g| search(g, 2))
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    let Effect::SensorHighpass { channels, .. } = &best else {
        return None;
    };
    (1..=4)
        .map(|o| search(channels, o))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 2))
}

fn fit_structural(ev: &Evaluator, name: &str) -> Option<(Effect, usize)> {
    let make = |i: usize, p: f64| -> Effect {
        match name {
            "story_stiffness" => Effect::StoryStiffness {
                story: i,
                factor: p,
            },
            "floor_mass" => Effect::FloorMass {
                floor: i,
                factor: p,
            },
            "modal_damping" => Effect::ModalDamping {
                mode: i,
                ratio: p.exp(),
            },
            _ => Effect::Friction {
                floor: i,
                force_n: p.max(0.0),
                smoothing_m_s: 1e-3,
            },
        }
    };
    let (_, best) = (1..=3)
        .map(|i| {
            let (lo, hi, grid) = match name {
                "story_stiffness" => (0.6, 1.4, 41),
                "floor_mass" => (0.7, 1.4, 36),
                "modal_damping" => (3e-4f64.ln(), 0.1f64.ln(), 12),
                _ => {
                    let m = ev.structure.m[(i - 1, i - 1)];
                    let a = ev
                        .meas
                        .get(["a1", "a2", "a3"][i - 1])
                        .map_or(3.0, |(_, v)| v.sqrt());
                    (0.0, 0.2 * m * a, 11)
                }
            };
            let (p, j) = fit::scan_then_golden(|p| ev.eval(&[make(i, p)]), lo, hi, grid, 14);
            (j, make(i, p))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    // Friction: refine the force with the smoothing velocity (the law's
    // shape near zero velocity differs between real joints).
    if let Effect::Friction { floor, force_n, .. } = best {
        let dt = ev.dt;
        let m = ev.structure.m[(floor - 1, floor - 1)];
        // Stable explicit update needs v_s > dt·F/m.
        let make2 = |p: &[f64]| {
            let f = p[0].max(0.0);
            Effect::Friction {
                floor,
                force_n: f,
                smoothing_m_s: p[1].exp().max(1.5 * dt * f / m),
            }
        };
        let (x, _) = fit::nelder_mead(
            |p| ev.eval(&[make2(p)]),
            &[force_n, 1e-3f64.ln()],
            &[0.1 * force_n.max(1.0), 0.7],
            30,
        );
        return Some((make2(&x), 2));
    }
    Some((best, 1))
}

/// `y0`: the nominal model's prepared channels.
fn fit_extra_mode(ev: &Evaluator, y0: &Channels) -> Option<(Effect, usize)> {
    let fs = ev.data.fs_hz;
    let top = ev.band_fraction * fs / 2.0;
    (1..=3)
        .filter_map(|floor| {
            let names: Vec<&'static str> = [["x1", "a1"], ["x2", "a2"], ["x3", "a3"]][floor - 1]
                .iter()
                .copied()
                .filter(|c| ev.meas.contains_key(c))
                .collect();
            let key = *names.last()?;
            let (m, _) = &ev.meas[key];
            let r: Vec<f64> = m.iter().zip(&y0[key]).map(|(a, b)| a - b).collect();
            let spec = welch(&r, &r, fs, 4096.min(r.len() / 4).max(64));
            let (k, _) = spec
                .pxx
                .iter()
                .enumerate()
                .filter(|(k, _)| spec.f[*k] > 0.5 && spec.f[*k] < 0.9 * top)
                .fold((1, -1.0), |b, (k, v)| if *v > b.1 { (k, *v) } else { b });
            let f0 = spec.f[k];
            // Γ by least squares over the floor's channels for given (f, ζ).
            let fit_gamma = |f: f64, z: f64| -> (f64, f64) {
                let (q, qdd) = effects::extra_mode_response(&ev.ag, f, z, 1.0, ev.dt);
                let (mut num, mut den) = (0.0, 0.0);
                let mut parts = Vec::new();
                for &c in &names {
                    let t = ev.prepare(if c.starts_with('x') { &q } else { &qdd });
                    let (m, var) = &ev.meas[c];
                    let r: Vec<f64> = m.iter().zip(&y0[c]).map(|(a, b)| a - b).collect();
                    let w = 1.0 / (m.len() as f64 * var);
                    num += w * dot(&t, &r);
                    den += w * dot(&t, &t);
                    parts.push((t, r, w));
                }
                let g = if den > 0.0 { num / den } else { 0.0 };
                let sse: f64 = parts
                    .iter()
                    .map(|(t, r, w)| {
                        w * r
                            .iter()
                            .zip(t)
                            .map(|(a, b)| (a - g * b).powi(2))
                            .sum::<f64>()
                    })
                    .sum();
                (g, sse)
            };
            let (x, _) = fit::nelder_mead(
                |p| fit_gamma(p[0].exp(), p[1].exp().min(0.5)).1,
                &[f0.ln(), 0.02f64.ln()],
                &[0.03, 0.5],
                80,
            );
            let (f, z) = (x[0].exp(), x[1].exp().min(0.5));
            let (g, _) = fit_gamma(f, z);
            let e = Effect::ExtraMode {
                frequency_hz: f,
                damping: z,
                floor,
                participation: g,
            };
            Some((ev.eval(std::slice::from_ref(&e)), e))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 3))
}

fn fit_voltage_lag(ev: &Evaluator) -> Option<(Effect, usize)> {
    let make = |l: f64| Effect::DamperVoltageLag { eta: l.exp() };
    let (l, _) = fit::scan_then_golden(|l| ev.eval(&[make(l)]), 3f64.ln(), 1000f64.ln(), 12, 16);
    Some((make(l), 1))
}

fn fit_actuator(ev: &Evaluator) -> Option<(Effect, usize)> {
    let make = |d: f64, g: f64| Effect::ActuatorDynamics {
        delay_s: d.max(0.0),
        gain: g.max(1e-3),
        transfer_function: None,
    };
    let (d0, _) = fit::scan_then_golden(|d| ev.eval(&[make(d, 1.0)]), 0.0, 0.05, 11, 6);
    let (x, _) = fit::nelder_mead(
        |p| ev.eval(&[make(p[0], p[1])]),
        &[d0, 1.0],
        &[2.0 * ev.dt, 0.03],
        30,
    );
    Some((make(x[0], x[1]), 2))
}

fn fit_hysteresis_structural(ev: &Evaluator) -> Option<(Effect, usize)> {
    let data = ev.data;
    let (xd, fd) = (data.get("xd")?, data.get("fd")?);
    let cmd = command_of(ev.model, data)?;
    let kin = kinematics(
        xd,
        data.fs_hz,
        ev.filter
            .as_ref()
            .map(|_| ev.band_fraction * data.fs_hz / 2.0),
    );
    let eta = ev.model.damper.viscous.map_or(60.0, |v| v.eta);
    let (p, _) = damper_fit::fit_spencer(&kin, fd, &cmd, ev.dt, eta, ev.filter.as_ref());
    Some((
        Effect::DamperHysteresis { parameters: p },
        damper_fit::FITTED,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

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
