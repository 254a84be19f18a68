//! The model and the data prepared for fast repeated comparison: every
//! candidate's fit calls [`Evaluator::eval`] many times.

use std::collections::BTreeMap;

use rths_analysis::{
    criteria::{FloorCriteria, rms},
    filter::Butterworth,
};
use rths_models::{
    config::ModelFile,
    damper::Kinematics,
    effects::{self, Effect, Place},
    sample::Sample,
    structure::Structure,
};

use super::Options;
use crate::{Error, damper_fit::kinematics, lab, measured::Measured};

/// Filtered, windowed channels by name.
pub(super) type Channels = BTreeMap<&'static str, Vec<f64>>;

/// The model and the data prepared for fast repeated comparison.
pub(super) struct Evaluator<'a> {
    pub(super) model: &'a ModelFile,
    pub(super) structure: &'a Structure,
    pub(super) data: &'a Measured,
    pub(super) dt: f64,
    pub(super) ag: Vec<f64>,
    pub(super) compared: Vec<&'static str>,
    pub(super) filter: Option<Butterworth>,
    pub(super) window: std::ops::Range<usize>,
    /// Filtered, windowed measured channels and their variances.
    pub(super) meas: BTreeMap<&'static str, (Vec<f64>, f64)>,
    /// The nominal run before the measurement chain.
    pub(super) raw: Vec<Sample>,
    pub(super) base_sensors: Vec<Effect>,
    pub(super) band_fraction: f64,
    pub(super) sims: std::sync::atomic::AtomicUsize,
}

impl<'a> Evaluator<'a> {
    pub(super) fn prepare(&self, x: &[f64]) -> Vec<f64> {
        let y = match &self.filter {
            Some(f) => f.filtfilt(x),
            None => x.to_vec(),
        };
        y[self.window.clone()].to_vec()
    }

    pub(super) fn simulate(&self, extra: &[Effect]) -> Option<Vec<Sample>> {
        self.sims.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut m = self.model.clone();
        m.effects.extend(extra.iter().cloned());
        lab::run_raw(&m, self.structure, &self.ag, self.data.fs_hz).ok()
    }

    /// The recorded run with `extra` effects added (re-simulating only when
    /// one of them acts on the structure or the plant).
    pub(super) fn sensed(&self, extra: &[Effect]) -> Option<Vec<Sample>> {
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

    pub(super) fn model_channels(&self, s: &[Sample]) -> Channels {
        self.compared
            .iter()
            .map(|&c| (c, self.prepare(&effects::column(s, c).unwrap_or_default())))
            .collect()
    }

    pub(super) fn objective_of(&self, y: &Channels) -> f64 {
        let mut total = 0.0;
        for (c, (m, var)) in &self.meas {
            let Some(y) = y.get(c) else { continue };
            let sse: f64 = m.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum();
            total += sse / (m.len() as f64 * var.max(1e-300));
        }
        total / self.meas.len().max(1) as f64
    }

    pub(super) fn objective(&self, s: &[Sample]) -> f64 {
        self.objective_of(&self.model_channels(s))
    }

    pub(super) fn eval(&self, extra: &[Effect]) -> f64 {
        self.sensed(extra)
            .map_or(f64::INFINITY, |s| self.objective(&s))
    }

    /// Criteria average (J1–J6 per floor, Table 3.1, averaged over floors) [%].
    pub(super) fn criteria_of(&self, y: &Channels) -> f64 {
        let mut floors = Vec::new();
        for f in 1..=rths_models::floors::MAX_FLOORS {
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

    /// The damper's kinematics from the measured LVDT signal `xd`, its
    /// velocity band-limited to the compared band.
    pub(super) fn damper_kinematics(&self, xd: &[f64]) -> Vec<Kinematics> {
        let fs = self.data.fs_hz;
        let band = self.filter.as_ref().map(|_| self.band_fraction * fs / 2.0);
        kinematics(xd, fs, band)
    }

    /// Independent samples in the window: the low-pass keeps a fraction
    /// 2·fc/fs of the band.
    pub(super) fn effective_samples(&self) -> f64 {
        self.window.len() as f64 * self.band_fraction
    }

    /// ΔBIC of an objective with `k` parameters over the nominal `j0`.
    pub(super) fn score(&self, j0: f64, j: f64, k: usize) -> f64 {
        let n = self.effective_samples();
        n * (j0 / j).ln() - k as f64 * n.ln()
    }
}

/// Median of finite values.
pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// RMS error over RMS reference on the samples `idx`.
pub(super) fn subset_error(m: &[f64], y: &[f64], idx: &[usize]) -> f64 {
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
pub(super) fn quartiles(key: &[f64]) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..key.len()).collect();
    idx.sort_by(|a, b| key[*a].total_cmp(&key[*b]));
    let q = key.len() / 4;
    (idx[..q].to_vec(), idx[key.len() - q..].to_vec())
}

pub(super) fn lag1(r: &[f64]) -> f64 {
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
    pub(super) fn new(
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
