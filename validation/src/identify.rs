//! System identification of the servo-hydraulic actuator (seed Sec. 6.1.1):
//! a discrete output-error model B(q)/A(q) of a chosen order fitted to
//! open-loop data (command → measured displacement) by the Steiglitz–McBride
//! iteration (ARX on data prefiltered by 1/A), reported as a
//! continuous-equivalent frequency response (the zero-order hold's
//! e^{−jωT/2}·sinc(ωT/2) divided out) beside the empirical H1 estimate.
//!
//! The hold is the command's, at the loop's rate, which need not be the
//! data's: a 5 kHz loop recorded at 1 kHz held its command for 0.2 ms, not
//! 1 ms, and dividing out a 1 kHz hold would credit the actuator with
//! 0.4 ms of phase lead it does not have.

use nalgebra::{Complex, DMatrix, DVector};
use rths_analysis::spectral::welch;
use serde::Serialize;

use crate::Error;

/// y[k] = (b1 q⁻¹ + … + bn q⁻ⁿ)/(1 + a1 q⁻¹ + … + an q⁻ⁿ) u[k] at `fs_hz`,
/// the command having been held at `hold_hz`.
#[derive(Debug, Clone, Serialize)]
pub struct OutputError {
    pub fs_hz: f64,
    pub hold_hz: f64,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
}

impl OutputError {
    /// The discrete frequency response at `f_hz`.
    pub fn response(&self, f_hz: f64) -> Complex<f64> {
        let w = 2.0 * std::f64::consts::PI * f_hz / self.fs_hz;
        let z1 = |k: usize| Complex::from_polar(1.0, -w * k as f64);
        let num: Complex<f64> = self.b.iter().enumerate().map(|(i, b)| z1(i + 1) * *b).sum();
        let den: Complex<f64> = Complex::new(1.0, 0.0)
            + self
                .a
                .iter()
                .enumerate()
                .map(|(i, a)| z1(i + 1) * *a)
                .sum::<Complex<f64>>();
        num / den
    }

    /// The continuous system's response the data implies: the discrete one
    /// with the zero-order hold of the command divided out.
    pub fn continuous_response(&self, f_hz: f64) -> Complex<f64> {
        self.response(f_hz) / zoh(f_hz, self.hold_hz)
    }

    /// Simulates the model on `u` from rest.
    pub fn simulate(&self, u: &[f64]) -> Vec<f64> {
        let n = self.a.len();
        let mut y = vec![0.0; u.len()];
        for k in 0..u.len() {
            let mut v = 0.0;
            for i in 1..=n {
                if k >= i {
                    v += self.b[i - 1] * u[k - i] - self.a[i - 1] * y[k - i];
                }
            }
            y[k] = v;
        }
        y
    }
}

/// The zero-order hold's response e^{−jωT/2}·sinc(ωT/2).
fn zoh(f_hz: f64, fs_hz: f64) -> Complex<f64> {
    let half = std::f64::consts::PI * f_hz / fs_hz;
    if half > 0.0 {
        Complex::from_polar(half.sin() / half, -half)
    } else {
        Complex::new(1.0, 0.0)
    }
}

/// Filters `x` by 1/A(q).
fn inverse_filter(a: &[f64], x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; x.len()];
    for k in 0..x.len() {
        let mut v = x[k];
        for (i, ai) in a.iter().enumerate() {
            if k > i {
                v -= ai * y[k - i - 1];
            }
        }
        y[k] = v;
    }
    y
}

/// Least-squares ARX fit of `y` on `u` (order n, one-sample input delay).
fn arx(u: &[f64], y: &[f64], n: usize) -> Result<(Vec<f64>, Vec<f64>), Error> {
    let rows = y.len() - n;
    let mut phi = DMatrix::zeros(rows, 2 * n);
    let mut target = DVector::zeros(rows);
    for r in 0..rows {
        let k = r + n;
        for i in 1..=n {
            phi[(r, i - 1)] = -y[k - i];
            phi[(r, n + i - 1)] = u[k - i];
        }
        target[r] = y[k];
    }
    let theta = phi
        .svd(true, true)
        .solve(&target, 1e-12)
        .map_err(|e| Error::Data(format!("identification: {e}")))?;
    Ok((
        theta.rows(0, n).iter().copied().collect(),
        theta.rows(n, n).iter().copied().collect(),
    ))
}

/// Fits an order-`n` output-error model to command `u` and measurement `y`
/// sampled at `fs_hz`, the command held at `hold_hz` (≥ `fs_hz`).
pub fn fit(u: &[f64], y: &[f64], fs_hz: f64, hold_hz: f64, n: usize) -> Result<OutputError, Error> {
    if !(1..=8).contains(&n) {
        return Err(Error::Data(format!("--order must be 1..=8, got {n}")));
    }
    if !(hold_hz.is_finite() && hold_hz >= fs_hz * (1.0 - 1e-9)) {
        return Err(Error::Data(format!(
            "--hold-rate must be at least the data rate ({fs_hz} Hz), got {hold_hz}: a loop cannot hold its command longer than a recorded sample"
        )));
    }
    if u.len() != y.len() || u.len() < 20 * n + 100 {
        return Err(Error::Data(format!(
            "identification needs equal-length command and response of at least {} samples",
            20 * n + 100
        )));
    }
    let (mut a, mut b) = arx(u, y, n)?;
    for _ in 0..20 {
        let (uf, yf) = (inverse_filter(&a, u), inverse_filter(&a, y));
        if !uf.iter().chain(&yf).all(|v| v.is_finite()) {
            break; // an unstable intermediate A: keep the last good one
        }
        let (na, nb) = arx(&uf, &yf, n)?;
        let change: f64 = na.iter().zip(&a).map(|(x, y)| (x - y).abs()).sum();
        a = na;
        b = nb;
        if change < 1e-12 {
            break;
        }
    }
    Ok(OutputError {
        fs_hz,
        hold_hz,
        a,
        b,
    })
}

/// One row of the fit report.
#[derive(Debug, Clone, Serialize)]
pub struct FitPoint {
    pub f_hz: f64,
    /// Continuous-equivalent model gain and phase [deg].
    pub gain: f64,
    pub phase_deg: f64,
    /// Empirical H1 = Pxy/Pxx from the data (Welch, hold divided out, at the
    /// nearest bin) and its coherence.
    pub data_gain: f64,
    pub data_phase_deg: f64,
    pub coherence: f64,
}

/// The model against the data's empirical response at `freqs`.
pub fn report(m: &OutputError, u: &[f64], y: &[f64], freqs: &[f64]) -> Vec<FitPoint> {
    let s = welch(u, y, m.fs_hz, 4096.min(u.len() / 4).max(64));
    let coh = s.coherence();
    let df = s.f.get(1).copied().unwrap_or(1.0);
    freqs
        .iter()
        .map(|&f| {
            let k = ((f / df).round() as usize).min(s.f.len() - 1);
            let h1 = s.pxy[k] / s.pxx[k].max(1e-300) / zoh(s.f[k], m.hold_hz);
            let g = m.continuous_response(f);
            FitPoint {
                f_hz: f,
                gain: g.norm(),
                phase_deg: g.arg().to_degrees(),
                data_gain: h1.norm(),
                data_phase_deg: h1.arg().to_degrees(),
                coherence: coh[k],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rths_models::actuator::TransferFunction;

    #[test]
    fn recovers_the_four_actuator_models_within_2_percent_and_2_degrees() {
        let fs = 1000.0;
        for (i, tf) in [
            TransferFunction::hit_eq_6_1(),
            TransferFunction::purdue_off_eq_6_2a(),
            TransferFunction::purdue_on_eq_6_2b(),
            TransferFunction::purdue_avg_eq_6_2c(),
        ]
        .iter()
        .enumerate()
        {
            let (u, mut y) = crate::lab::actuator_test(tf, fs, 30.0, 20.0, 2e-3, i as u64).unwrap();
            // 1 % measurement noise.
            let rms = (y.iter().map(|v| v * v).sum::<f64>() / y.len() as f64).sqrt();
            let noise = crate::lab::actuator_test(tf, fs, 30.0, 400.0, 0.01 * rms, 100 + i as u64)
                .unwrap()
                .0;
            for (v, e) in y.iter_mut().zip(&noise) {
                *v += e;
            }
            let m = fit(&u, &y, fs, fs, 4).unwrap();
            for k in 1..=40 {
                let f = 0.5 * k as f64;
                let (g, t) = (m.continuous_response(f), tf.eval(f));
                let gain = (g.norm() / t.norm() - 1.0).abs();
                let phase = (g / t).arg().to_degrees().abs();
                assert!(
                    gain < 0.02 && phase < 2.0,
                    "model {i} at {f} Hz: gain {gain}, phase {phase}°"
                );
            }
        }
    }
}
