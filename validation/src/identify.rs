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

use rths_models::actuator::TransferFunction;

use crate::Error;

/// y[k] = q^−d·(b1 q⁻¹ + … + bn q⁻ⁿ)/(1 + a1 q⁻¹ + … + an q⁻ⁿ) u[k] at
/// `fs_hz`, the command having been held at `hold_hz`; d is the transport
/// delay in samples (`delay_steps`), searched by the fit.
#[derive(Debug, Clone, Serialize)]
pub struct OutputError {
    pub fs_hz: f64,
    pub hold_hz: f64,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub delay_steps: usize,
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
        num / den * z1(self.delay_steps)
    }

    /// The continuous system's response the data implies: the discrete one
    /// with the zero-order hold of the command divided out.
    pub fn continuous_response(&self, f_hz: f64) -> Complex<f64> {
        self.response(f_hz) / zoh(f_hz, self.hold_hz)
    }

    /// Simulates the model on `u` from rest.
    pub fn simulate(&self, u: &[f64]) -> Vec<f64> {
        let u = &delayed(u, self.delay_steps);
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
    // The normal equations (2n unknowns): as exact as the SVD of the
    // whole regressor for data of one scale, and O(rows) instead of
    // O(rows·n²) in memory traffic — the delay search fits many times.
    let ata = phi.tr_mul(&phi);
    let atb = phi.tr_mul(&target);
    // (The SVD of a non-finite matrix does not converge.)
    if !ata.iter().chain(atb.iter()).all(|v| v.is_finite()) {
        return Err(Error::Data(
            "identification: the regression overflowed (an unstable intermediate model)"
                .to_string(),
        ));
    }
    let theta = ata
        .clone()
        .cholesky()
        .map(|c| c.solve(&atb))
        .or_else(|| ata.svd(true, true).solve(&atb, 1e-12).ok())
        .ok_or_else(|| Error::Data("identification: a singular regression".to_string()))?;
    Ok((
        theta.rows(0, n).iter().copied().collect(),
        theta.rows(n, n).iter().copied().collect(),
    ))
}

/// `u` delayed by `d` samples (at rest before).
fn delayed(u: &[f64], d: usize) -> Vec<f64> {
    let d = d.min(u.len());
    let mut v = vec![0.0; d];
    v.extend_from_slice(&u[..u.len() - d]);
    v
}

/// Relative simulation error of B/A on (u, y).
fn simulation_error(a: &[f64], b: &[f64], u: &[f64], y: &[f64]) -> f64 {
    let m = OutputError {
        fs_hz: 1.0,
        hold_hz: 1.0,
        a: a.to_vec(),
        b: b.to_vec(),
        delay_steps: 0,
    };
    let sim = m.simulate(u);
    let e: f64 = y.iter().zip(&sim).map(|(p, q)| (p - q).powi(2)).sum();
    let r: f64 = y.iter().map(|p| p * p).sum();
    if e.is_finite() {
        (e / r.max(1e-300)).sqrt()
    } else {
        f64::INFINITY
    }
}

/// Transport delays the fit searches [samples beyond the model's one].
const MAX_DELAY_STEPS: usize = 8;

/// ARX, then the Steiglitz–McBride iteration (ARX on the data prefiltered
/// by 1/A) to the output-error fit.
fn steiglitz_mcbride(u: &[f64], y: &[f64], n: usize) -> Result<(Vec<f64>, Vec<f64>), Error> {
    let (mut a, mut b) = arx(u, y, n)?;
    for _ in 0..20 {
        let (uf, yf) = (inverse_filter(&a, u), inverse_filter(&a, y));
        if !uf.iter().chain(&yf).all(|v| v.is_finite()) {
            break; // an unstable intermediate A: keep the last good one
        }
        let Ok((na, nb)) = arx(&uf, &yf, n) else {
            break; // keep the last good one
        };
        let change: f64 = na.iter().zip(&a).map(|(x, y)| (x - y).abs()).sum();
        a = na;
        b = nb;
        if change < 1e-12 {
            break;
        }
    }
    Ok((a, b))
}

/// Fits an order-`n` output-error model to command `u` and measurement `y`
/// sampled at `fs_hz`, the command held at `hold_hz` (≥ `fs_hz`): the
/// transport delay (0–8 samples) whose ARX fit simulates best, then the
/// Steiglitz–McBride iteration at that delay.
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
    let mut best: Option<(f64, usize, Vec<f64>, Vec<f64>)> = None;
    for d in 0..=MAX_DELAY_STEPS.max(64) {
        // 0–8 samples, and on while the best is the last one tried (a rig
        // with a longer transport delay), up to 64.
        if d > MAX_DELAY_STEPS && best.as_ref().is_none_or(|b| b.1 + 1 != d) {
            break;
        }
        let ud = delayed(u, d);
        let Ok((a, b)) = steiglitz_mcbride(&ud, y, n) else {
            continue;
        };
        let e = simulation_error(&a, &b, &ud, y);
        if best.as_ref().is_none_or(|b| e < b.0) {
            best = Some((e, d, a, b));
        }
    }
    let Some((_, delay_steps, a, b)) = best else {
        return Err(Error::Data("identification: no delay fits".to_string()));
    };
    Ok(OutputError {
        fs_hz,
        hold_hz,
        a,
        b,
        delay_steps,
    })
}

/// A continuous all-pole model b₀/(sᵐ + …), m = 1–4, with a transport
/// delay: what a model file's `[actuator]` and the inverse and RIAC take,
/// fitted to an output-error model's continuous-equivalent response.
#[derive(Debug, Clone, Serialize)]
pub struct ContinuousFit {
    pub tf: TransferFunction,
    pub delay_s: f64,
    /// The band of the fit [Hz].
    pub band_hz: [f64; 2],
    /// Largest |gain ratio − 1| and |phase error| [deg] against the
    /// output-error model over the band.
    pub gain_error: f64,
    pub phase_error_deg: f64,
}

/// The largest gain and phase [deg] errors of `g` against `h`.
fn errors(g: &[Complex<f64>], h: &[Complex<f64>]) -> (f64, f64) {
    g.iter().zip(h).fold((0.0f64, 0.0f64), |(ge, pe), (g, h)| {
        let r = g / h;
        (
            ge.max((r.norm() - 1.0).abs()),
            pe.max(r.arg().to_degrees().abs()),
        )
    })
}

/// The order-`m` all-pole fit at delay `tau`: Σ pᵢ(jω)ⁱ = e^{−jωτ}/H(jω),
/// each frequency weighted by |H| (a relative error), linear least squares
/// on the real and imaginary parts; b₀ = 1/pₘ. `None` when a coefficient is
/// not positive or the model is not stable.
fn all_pole(w: &[f64], h: &[Complex<f64>], m: usize, tau: f64) -> Option<TransferFunction> {
    let rows = 2 * w.len();
    let mut a = DMatrix::zeros(rows, m + 1);
    let mut t = DVector::zeros(rows);
    for (k, (&w, &h)) in w.iter().zip(h).enumerate() {
        let target = Complex::from_polar(1.0, -w * tau) / h * h.norm();
        for i in 0..=m {
            let si = Complex::new(0.0, w).powu(i as u32) * h.norm();
            a[(2 * k, i)] = si.re;
            a[(2 * k + 1, i)] = si.im;
        }
        t[2 * k] = target.re;
        t[2 * k + 1] = target.im;
    }
    let p = a.svd(true, true).solve(&t, 1e-14).ok()?;
    if p.iter().any(|c| !(c.is_finite() && *c > 0.0)) {
        return None;
    }
    let pm = p[m];
    let tf =
        TransferFunction::new(vec![1.0 / pm], (0..=m).rev().map(|i| p[i] / pm).collect()).ok()?;
    let stable = tf
        .state_space()
        .is_ok_and(|ss| rths_models::linalg::is_hurwitz(&ss.a));
    stable.then_some(tf)
}

/// Fits b₀/(sᵐ + …)·e^{−sτ} to `m`'s continuous-equivalent response over
/// `band_hz`: each order 1–4 with its best delay (to 20 ms beyond the
/// discrete model's, to 1 µs), and
/// the lowest order within 0.5 % and 0.5° (else the best of all).
pub fn continuous(m: &OutputError, band_hz: [f64; 2]) -> Result<ContinuousFit, Error> {
    let [lo, hi] = band_hz;
    if !(lo > 0.0 && hi > lo && hi < 0.5 * m.fs_hz) {
        return Err(Error::Data(format!(
            "the fit band must be 0 < low < high < Nyquist ({} Hz), got {lo}–{hi} Hz",
            0.5 * m.fs_hz
        )));
    }
    let n = 200;
    let f: Vec<f64> = (0..n)
        .map(|k| lo * (hi / lo).powf(k as f64 / (n - 1) as f64))
        .collect();
    let w: Vec<f64> = f.iter().map(|f| 2.0 * std::f64::consts::PI * f).collect();
    let h: Vec<Complex<f64>> = f.iter().map(|&f| m.continuous_response(f)).collect();
    if !h
        .iter()
        .all(|h| h.re.is_finite() && h.im.is_finite() && h.norm() > 0.0)
    {
        return Err(Error::Data(
            "the discrete model's response is not finite over the band: nothing to fit".into(),
        ));
    }
    let response = |tf: &TransferFunction, tau: f64| -> Vec<Complex<f64>> {
        f.iter()
            .zip(&w)
            .map(|(&f, &w)| tf.eval(f) * Complex::from_polar(1.0, -w * tau))
            .collect()
    };
    let score = |tf: &TransferFunction, tau: f64| {
        let (g, p) = errors(&response(tf, tau), &h);
        g / 0.02 + p / 2.0
    };
    let mut per_order = Vec::new();
    for order in 1..=4 {
        // A coarse scan of the delay, then a fine one around its best.
        let mut best: Option<(f64, f64, TransferFunction)> = None;
        let longest = m.delay_steps as f64 / m.fs_hz + 0.02;
        for (from, to, step) in [(0.0f64, longest, 1e-4f64), (-1e-4, 1e-4, 1e-6)] {
            let centre = best.as_ref().map_or(0.0, |b| b.1);
            let steps = ((to - from) / step).round() as usize;
            for i in 0..=steps {
                let tau = centre + from + i as f64 * step;
                if tau < 0.0 {
                    continue;
                }
                if let Some(tf) = all_pole(&w, &h, order, tau) {
                    let sc = score(&tf, tau);
                    if best.as_ref().is_none_or(|b| sc < b.0) {
                        best = Some((sc, tau, tf));
                    }
                }
            }
        }
        if let Some(b) = best {
            per_order.push(b);
        }
    }
    let good = per_order
        .iter()
        .find(|(sc, ..)| *sc <= 0.5)
        .or_else(|| per_order.iter().min_by(|a, b| a.0.total_cmp(&b.0)))
        .ok_or_else(|| {
            Error::Data(
                "no stable all-pole model of order 1–4 fits the actuator's response".to_string(),
            )
        })?;
    let (_, tau, tf) = good.clone();
    let (gain_error, phase_error_deg) = errors(&response(&tf, tau), &h);
    Ok(ContinuousFit {
        tf,
        delay_s: tau,
        band_hz,
        gain_error,
        phase_error_deg,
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

    /// Second-order rigs unlike the seed's, with whole steps of transport
    /// delay at 5 kHz (up to 4 ms) and 1 % measurement noise: the delay is found and the
    /// all-pole fit with its delay is within 2 % and 2° over 1–20 Hz.
    #[test]
    fn a_second_order_rig_with_a_delay_is_fitted_as_one() {
        let fs = 5000.0;
        for (i, (fn_hz, zeta, steps)) in [
            (8.0, 1.0, 3usize),
            (12.0, 0.8, 2),
            (20.0, 0.6, 1),
            (10.0, 0.7, 20),
        ]
        .into_iter()
        .enumerate()
        {
            let w = 2.0 * std::f64::consts::PI * fn_hz;
            let tf = TransferFunction::new(vec![w * w], vec![1.0, 2.0 * zeta * w, w * w]).unwrap();
            let (u, y) =
                crate::lab::actuator_test(&tf, fs, 30.0, 25.0, 2e-3, 7 + i as u64).unwrap();
            let rms = (y.iter().map(|v| v * v).sum::<f64>() / y.len() as f64).sqrt();
            let noise = crate::lab::actuator_test(&tf, fs, 30.0, 1000.0, 0.01 * rms, 50 + i as u64)
                .unwrap()
                .0;
            let y: Vec<f64> = delayed(&y, steps)
                .iter()
                .zip(&noise)
                .map(|(a, b)| a + b)
                .collect();
            let m = fit(&u, &y, fs, fs, 4).unwrap();
            let c = continuous(&m, [1.0, 20.0]).unwrap();
            let truth_delay = steps as f64 / fs;
            for k in 1..=40 {
                let f = 0.5 * k as f64;
                let wf = 2.0 * std::f64::consts::PI * f;
                let g = c.tf.eval(f) * Complex::from_polar(1.0, -wf * c.delay_s);
                let t = tf.eval(f) * Complex::from_polar(1.0, -wf * truth_delay);
                let gain = (g.norm() / t.norm() - 1.0).abs();
                let phase = (g / t).arg().to_degrees().abs();
                assert!(
                    gain < 0.02 && phase < 2.0,
                    "rig {fn_hz} Hz ζ {zeta} +{steps}: at {f} Hz gain {gain}, phase {phase}° (fit {:?}, {} s)",
                    c.tf,
                    c.delay_s
                );
            }
        }
    }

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
