//! A model against measured FRFs: per mode, the measured frequency,
//! damping and peak against the model's; per pair and overall, the RMS
//! log-magnitude error over a band.

use rths_models::{effects::Effect, structure::Structure};
use serde::Serialize;

use super::{C64, FrfSet, model_of, modes, rms_log_error_db};
use crate::Error;

/// One measured mode and the model's nearest.
#[derive(Debug, Clone, Serialize)]
pub struct ModePair {
    pub measured_hz: f64,
    pub model_hz: Option<f64>,
    pub measured_damping: f64,
    pub model_damping: Option<f64>,
    /// The largest measured |H| at the mode, its pair, and the model's
    /// largest |H| of that pair within ±5 % of the measured frequency (SI).
    pub pair: String,
    pub measured_peak: f64,
    pub model_peak: f64,
}

/// The comparison of a model with a measured set over a band.
#[derive(Debug, Clone, Serialize)]
pub struct FrfComparison {
    pub band_hz: (f64, f64),
    pub lines: usize,
    pub band_rms_log_error_db: f64,
    /// Each pair's RMS log-magnitude error [dB], in the set's order.
    pub pairs: Vec<(String, f64)>,
    pub modes: Vec<ModePair>,
    /// The model's FRFs on the set's lines (for plots).
    #[serde(skip)]
    pub model: Vec<Vec<C64>>,
}

/// The band [lo, hi] Hz, by default the set's lines above 0 Hz.
pub fn band_of(set: &FrfSet, band: Option<(f64, f64)>) -> Result<(f64, f64), Error> {
    let first = set.f_hz.iter().copied().find(|f| *f > 0.0).unwrap_or(0.0);
    let last = set.f_hz.last().copied().unwrap_or(0.0);
    let (lo, hi) = band.unwrap_or((first, last));
    let lines = set.band((lo, hi)).len();
    if !(lo.is_finite() && hi.is_finite() && hi > lo) || lines < 8 {
        return Err(Error::Data(format!(
            "{}: the band {lo}–{hi} Hz holds {lines} of the lines ({first}–{last} Hz); it needs at least 8",
            set.source
        )));
    }
    Ok((lo, hi))
}

/// Pairs each measured mode with the nearest model mode not yet taken,
/// closest pairs first.
fn pair_modes(measured: &[modes::MeasuredMode], model: &[(f64, f64)]) -> Vec<Option<usize>> {
    let mut order: Vec<(f64, usize, usize)> = Vec::new();
    for (i, m) in measured.iter().enumerate() {
        for (j, (f, _)) in model.iter().enumerate() {
            order.push(((f / m.frequency_hz).ln().abs(), i, j));
        }
    }
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = vec![None; measured.len()];
    let mut used = vec![false; model.len()];
    for (_, i, j) in order {
        if out[i].is_none() && !used[j] {
            out[i] = Some(j);
            used[j] = true;
        }
    }
    out
}

/// The comparison of `structure` with `effects` against `set` over `band`.
pub fn compare(
    set: &FrfSet,
    structure: &Structure,
    effects: &[Effect],
    band: (f64, f64),
) -> Result<FrfComparison, Error> {
    let lines = set.band(band);
    let model = model_of(structure, effects, set)?;
    let error = rms_log_error_db(set, &model, &lines);
    let pairs = set
        .pairs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let one = FrfSet {
                pairs: vec![p.clone()],
                ..set.clone()
            };
            (p.name(), rms_log_error_db(&one, &model[i..=i], &lines))
        })
        .collect();
    let measured = modes::measured_modes(set, &lines);
    let model_modes: Vec<(f64, f64)> = rths_models::effects::apply_structure(structure, effects)?
        .modes()?
        .iter()
        .map(|m| (m.frequency_hz, m.damping_ratio))
        .collect();
    let matched = pair_modes(&measured, &model_modes);
    let modes = measured
        .iter()
        .zip(matched)
        .map(|(m, j)| {
            let near: Vec<usize> = set.band((0.95 * m.frequency_hz, 1.05 * m.frequency_hz));
            let model_peak = near
                .iter()
                .map(|&k| model[m.pair][k].norm())
                .fold(0.0, f64::max);
            ModePair {
                measured_hz: m.frequency_hz,
                model_hz: j.map(|j| model_modes[j].0),
                measured_damping: m.damping_ratio,
                model_damping: j.map(|j| model_modes[j].1),
                pair: set.pairs[m.pair].name(),
                measured_peak: m.peak,
                model_peak,
            }
        })
        .collect();
    Ok(FrfComparison {
        band_hz: band,
        lines: lines.len(),
        band_rms_log_error_db: error,
        pairs,
        modes,
        model,
    })
}
