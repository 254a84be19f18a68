//! Model-based tracking compensation: the inverse of an all-pole actuator
//! model G(s) = b0/D(s) (Eq. 6.1, 6.2) applied as a differential operator,
//! u = D(s)/b0 · d, to the desired displacement, with the derivatives from a
//! causal least-squares polynomial fit of the recent desired samples
//! evaluated half a step ahead (the command is held over the step). The
//! operator is a set of FIR filters: stable and proper.
//!
//! Optionally adaptive: the operator's coefficients are re-identified online
//! by recursive least squares from the command actually sent and the
//! measured displacement, so a controller designed on the nominal model
//! converges to the real actuator's inverse (±20 % coefficient perturbation,
//! another actuator entirely). The regression uses the state-variable filter
//! method: D(s)x = b0·u holds for F(s)x and F(s)u too, with F = ω_f⁵/(s+ω_f)⁵,
//! whose states give the derivatives of F·x up to the 4th exactly — noise in
//! the LVDT is differentiated only through F.

use std::collections::VecDeque;

use nalgebra::{DMatrix, SMatrix, SVector};

use crate::{Error, Result, actuator::TransferFunction, pi_lead::Pi};

/// Derivative orders 0..=4 of the operator.
const TERMS: usize = 5;

/// Weights w[j][i] on the last `n` samples (oldest first) giving the j-th
/// derivative at time `at` (in steps, 0 = the newest sample) of the degree
/// `degree` least-squares polynomial through them.
fn derivative_weights(n: usize, degree: usize, at: f64, dt: f64) -> Result<Vec<Vec<f64>>> {
    let h = (n as f64 - 1.0) / 2.0; // scale positions to about ±1
    let pos: Vec<f64> = (0..n).map(|i| (i as f64 - (n as f64 - 1.0)) / h).collect();
    let v = DMatrix::from_fn(n, degree + 1, |i, m| pos[i].powi(m as i32));
    let pinv = v
        .clone()
        .pseudo_inverse(1e-12)
        .map_err(|e| Error::numerical("derivative weights", e.to_string()))?;
    let t = at / h;
    let mut out = Vec::with_capacity(TERMS);
    for j in 0..TERMS {
        // d^j/dτ^j of Σ a_m (τ/h)^m at τ = t·h, in seconds: × 1/(h·dt)^j.
        let g: Vec<f64> = (0..=degree)
            .map(|m| {
                if m < j {
                    0.0
                } else {
                    let falling: f64 = (0..j).map(|q| (m - q) as f64).product();
                    falling * t.powi((m - j) as i32) / (h * dt).powi(j as i32)
                }
            })
            .collect();
        let g = DMatrix::from_column_slice(1, degree + 1, &g);
        out.push((g * &pinv).iter().copied().collect());
    }
    Ok(out)
}

/// The state-variable filter F(s) = ω⁵/(s + ω)⁵ as a chain of five first-order
/// stages, discretized exactly for an input held over each step.
#[derive(Debug, Clone)]
struct Svf {
    ad: SMatrix<f64, 5, 5>,
    bd: SVector<f64, 5>,
    /// Rows e5ᵀ·A^j: the j-th derivative of the output (relative degree 5,
    /// so no input term for j ≤ 4).
    derivative_rows: [SVector<f64, 5>; TERMS],
    z: SVector<f64, 5>,
}

impl Svf {
    fn new(omega: f64, dt: f64) -> Self {
        let mut a = DMatrix::zeros(5, 5);
        for i in 0..5 {
            a[(i, i)] = -omega;
            if i > 0 {
                a[(i, i - 1)] = omega;
            }
        }
        let mut b = DMatrix::zeros(5, 1);
        b[(0, 0)] = omega;
        let (ad, bd) = crate::linalg::zoh(&a, &b, dt);
        let mut row = DMatrix::zeros(1, 5);
        row[(0, 4)] = 1.0;
        let mut rows = [SVector::<f64, 5>::zeros(); TERMS];
        for r in rows.iter_mut() {
            *r = SVector::from_iterator(row.iter().copied());
            row = &row * &a;
        }
        Self {
            ad: SMatrix::from_iterator(ad.iter().copied()),
            bd: SVector::from_iterator(bd.iter().copied()),
            derivative_rows: rows,
            z: SVector::zeros(),
        }
    }

    fn advance(&mut self, input: f64) {
        self.z = self.ad * self.z + self.bd * input;
    }

    fn derivative(&self, j: usize) -> f64 {
        self.derivative_rows[j].dot(&self.z)
    }
}

/// Recursive least squares for θ in u = φᵀθ, with forgetting.
#[derive(Debug, Clone)]
struct Rls {
    theta: SVector<f64, TERMS>,
    p: SMatrix<f64, TERMS, TERMS>,
    lambda: f64,
}

impl Rls {
    fn update(&mut self, phi: &SVector<f64, TERMS>, u: f64) {
        let pphi = self.p * phi;
        let denom = self.lambda + (phi.transpose() * pphi)[0];
        if !(denom.is_finite() && denom > 0.0) {
            return;
        }
        let k = pphi / denom;
        let err = u - (phi.transpose() * self.theta)[0];
        let theta = self.theta + k * err;
        // D(s) of an actuator has positive coefficients (a necessary
        // condition of its stability): an update that would make one
        // negative is noise fitted in a direction the data do not excite,
        // and is not taken.
        if theta.iter().any(|c| *c < 0.0) {
            return;
        }
        self.theta = theta;
        self.p = (self.p - k * pphi.transpose()) / self.lambda;
    }
}

/// The running compensator.
#[derive(Debug, Clone)]
pub struct InverseTracking {
    /// θ_j = c_j·ω_s^j, u = Σ c_j d^(j): scaled so every θ is O(1).
    rls: Rls,
    adapt: bool,
    /// Regressor scales ω_s^j (ω_s = 2π·10 rad/s), j = 0..=4.
    scale: SVector<f64, TERMS>,
    /// Causal weights: derivatives half a step after the newest desired sample.
    ahead: Vec<Vec<f64>>,
    desired: VecDeque<f64>,
    window: usize,
    /// State-variable filters of the measured displacement and the command.
    svf_x: Svf,
    svf_u: Svf,
    /// Last measured displacement and the command in force since it.
    last_x: Option<f64>,
    held_u: f64,
    dt: f64,
    last_u: f64,
    /// PI feedback on the tracking error (desired − measured), added to
    /// the feed-forward: it takes out what the inverse of the design model
    /// leaves on the real plant.
    feedback: Option<Pi>,
    measured: f64,
    last_ff: f64,
    from_velocity: bool,
}

impl InverseTracking {
    /// Designed on `model`; `adapt` turns on the online re-identification
    /// with forgetting factor `forgetting` (e.g. 0.9999 at 5 kHz: ~2 s memory).
    pub fn new(model: &TransferFunction, adapt: bool, forgetting: f64, dt: f64) -> Result<Self> {
        if !(2..=TERMS).contains(&model.den.len()) || model.num.len() != 1 {
            return Err(Error::invalid(
                "tracking.model",
                "the inverse needs an all-pole actuator model b0/(sⁿ + …) of order 1 to 4",
            ));
        }
        // A lower order is the same operator with its higher derivatives'
        // coefficients zero.
        let mut den = vec![0.0; TERMS - model.den.len()];
        den.extend_from_slice(&model.den);
        if !(forgetting > 0.99 && forgetting <= 1.0) {
            return Err(Error::invalid(
                "tracking.forgetting",
                format!("must be in (0.99, 1], got {forgetting}"),
            ));
        }
        let b0 = model.num[0];
        let omega_s: f64 = 2.0 * std::f64::consts::PI * 10.0;
        let scale = SVector::<f64, TERMS>::from_fn(|j, _| omega_s.powi(j as i32));
        // c_j = coefficient of s^j in D(s) over b0; den is highest power first.
        let theta = SVector::<f64, TERMS>::from_fn(|j, _| den[TERMS - 1 - j] / b0 * scale[j]);
        // A window of ~6 ms (at least 16 samples) and a degree-7 fit keep the
        // 4th derivative of a 20 Hz signal within a few 0.1 %.
        let window = ((0.006 / dt).round() as usize).clamp(16, 200);
        let degree = 7.min(window - 2);
        let ahead = derivative_weights(window, degree, 0.5, dt)?;
        let svf = Svf::new(2.0 * std::f64::consts::PI * 30.0, dt);
        Ok(Self {
            rls: Rls {
                theta,
                // Regressors are O(1 mm): a prior this wide lets the data
                // override the design model within a few periods.
                p: SMatrix::identity() * 1e6,
                lambda: forgetting,
            },
            adapt,
            scale,
            ahead,
            desired: VecDeque::with_capacity(window + 1),
            window,
            svf_x: svf.clone(),
            svf_u: svf,
            last_x: None,
            held_u: 0.0,
            dt,
            last_u: 0.0,
            feedback: None,
            measured: 0.0,
            last_ff: 0.0,
            from_velocity: false,
        })
    }

    /// Leads by the design model's transport delay `delay_s`: the
    /// derivatives are taken that much further ahead of the newest desired
    /// sample (the inverse of G·e^{−sτ} is D(s)/b₀·e^{sτ}).
    pub fn with_lead(mut self, delay_s: f64) -> Result<Self> {
        if delay_s != 0.0 {
            let degree = 7.min(self.window - 2);
            self.ahead = derivative_weights(self.window, degree, 0.5 + delay_s / self.dt, self.dt)?;
        }
        Ok(self)
    }

    /// Adds PI feedback on the tracking error.
    pub fn with_feedback(mut self, pi: Pi) -> Self {
        self.feedback = Some(pi);
        self
    }

    /// Whether it feeds the measured displacement back.
    pub fn feeds_back(&self) -> bool {
        self.feedback.is_some()
    }

    /// Whether it re-identifies the actuator online.
    pub fn adapts(&self) -> bool {
        self.adapt
    }

    /// Derivatives from the desired velocity instead of the displacement:
    /// one order fewer to estimate, which matters when the displacement
    /// arrives quantized (an 18-bit DAQ's steps, differentiated four times
    /// over a few ms, would be commands of centimetres).
    pub fn from_velocity(mut self) -> Self {
        self.from_velocity = true;
        self
    }

    /// The command for the desired displacement `d` [m] (and velocity `v`
    /// [m/s], used by [`Self::from_velocity`]) of this step; returns
    /// (command, its rate).
    pub fn command(&mut self, d: f64, v: f64) -> (f64, f64) {
        self.desired
            .push_back(if self.from_velocity { v } else { d });
        if self.desired.len() > self.window {
            self.desired.pop_front();
        }
        let fit = |w: &[f64]| w.iter().zip(&self.desired).map(|(a, b)| a * b).sum::<f64>();
        let u = if self.desired.len() < self.window {
            d // until the window fills: pass through (the test starts at rest)
        } else if self.from_velocity {
            // d^j x = d^(j−1) v, and x half a step ahead by its velocity.
            let phi = SVector::<f64, TERMS>::from_fn(|j, _| match j {
                0 => d + 0.5 * self.dt * v,
                _ => fit(&self.ahead[j - 1]) / self.scale[j],
            });
            (phi.transpose() * self.rls.theta)[0]
        } else {
            let phi = SVector::<f64, TERMS>::from_fn(|j, _| fit(&self.ahead[j]) / self.scale[j]);
            (phi.transpose() * self.rls.theta)[0]
        };
        // The rate the velocity interlock checks is that of the motion asked
        // for: the feed-forward's, or with the velocity given, the desired
        // velocity itself. The feedback's sample-to-sample corrections and
        // the derivative terms' jitter (sensor noise reaching the desired
        // motion through the measured force) are filtered by the actuator.
        let rate = if self.from_velocity {
            v
        } else {
            (u - self.last_ff) / self.dt
        };
        self.last_ff = u;
        let u = match self.feedback.as_mut() {
            Some(pi) => u + pi.step(d - self.measured),
            None => u,
        };
        self.last_u = u;
        (u, rate)
    }

    /// The measured displacement after this step's command was computed
    /// (the displacement at the start of the step: the command acts from now
    /// until the next sample).
    pub fn observe(&mut self, measured: f64) {
        self.measured = measured;
        if !self.adapt {
            return;
        }
        if let Some(prev) = self.last_x {
            // Over the step just ended: the command held, x by its mean.
            self.svf_x.advance(0.5 * (prev + measured));
            self.svf_u.advance(self.held_u);
            let phi = SVector::from_fn(|j, _| self.svf_x.derivative(j) / self.scale[j]);
            self.rls.update(&phi, self.svf_u.derivative(0));
        }
        self.last_x = Some(measured);
        self.held_u = self.last_u;
    }

    /// The actuator model the compensator currently inverts, 1/D(s) with
    /// D's coefficients as identified (not made monic: a model designed on
    /// a lower order has its highest ones at or near zero).
    pub fn identified(&self) -> TransferFunction {
        TransferFunction {
            num: vec![1.0],
            den: (0..TERMS)
                .rev()
                .map(|j| self.rls.theta[j] / self.scale[j])
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivative_weights_are_exact_on_polynomials() {
        let dt = 2e-4;
        let w = derivative_weights(30, 7, 0.5, dt).unwrap();
        // x(t) = t⁴ sampled at t_i = (i − 29)·dt; at t = 0.5 dt: x'''' = 24.
        let x: Vec<f64> = (0..30).map(|i| ((i as f64 - 29.0) * dt).powi(4)).collect();
        let d4: f64 = w[4].iter().zip(&x).map(|(a, b)| a * b).sum();
        let d1: f64 = w[1].iter().zip(&x).map(|(a, b)| a * b).sum();
        assert!((d4 - 24.0).abs() < 1e-6 * 24.0, "{d4}");
        assert!((d1 - 4.0 * (0.5 * dt).powi(3)).abs() < 1e-12, "{d1}");
    }
}
