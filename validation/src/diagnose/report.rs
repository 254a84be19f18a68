//! What a diagnosis reports: the candidates, the localization of the
//! error, the subsystem replays and the verdict (the JSON of
//! `rths diagnose --json`).

use rths_models::{effects::Effect, sample::Sample};
use serde::Serialize;

use super::{restoring::DriftEvidence, significance::Tolerance};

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
    /// The change against the size that matters; a verdict needs it
    /// exceeded.
    pub tolerance: Tolerance,
    /// For a discovered story law: its story's residual force against the
    /// drift amplitude, before and after.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drift_evidence: Option<DriftEvidence>,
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
    /// The data's noise-and-mismatch floor [% criteria average]: a verdict
    /// must cut the error by more.
    pub noise_floor: f64,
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
