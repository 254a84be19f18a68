//! The RIAC class of tracking control (seed Ch. 6: robust integrated
//! actuator control): model-based feed-forward plus feedback through a
//! Kalman estimator, all designed on a nominal actuator model P₀.
//!
//! - Feed-forward: the stable, proper inverse of P₀ applied to the desired
//!   displacement r ([`crate::inverse::InverseTracking`], fixed).
//! - A copy of P₀ driven by the total command u: the displacement the
//!   actuator would have if it were P₀.
//! - A steady-state Kalman filter on the output disturbance
//!   d = y − P₀u (an integrated random walk seen through the LVDT noise):
//!   d̂, what the model gets wrong, with the LVDT noise filtered out.
//! - Feedback: u = u_ff − P₀⁻¹Q d̂, with Q(s) = (1 + 5τs)/(1 + τs)⁵ a
//!   low-pass of unit gain and zero slope at DC, so that P₀⁻¹Q is proper.
//!
//! This is the disturbance-observer form of internal model control. With
//! the actuator P = P₀(1 + Δ) and F the Kalman filter's transfer function,
//! the tracking error is e = Δ(1 − QF)/(1 + QFΔ)·r: the feed-forward alone
//! leaves Δ·r; the feedback divides it by ~(ω/ω_Q)⁻² in the band of r, and
//! is robustly stable while |QFΔ| < 1. The LVDT noise reaches the command
//! through P₀⁻¹QF, whose gain above ω_Q is ~5(ω_Q/ω₀)⁴ for P₀ = b₀/(s⁴ + …)
//! with ω₀ = b₀^¼; the default ω_Q = ω₀ keeps it ≈ 5. (The seed shapes its
//! loop with H∞ (Ch. 6); this is the same trade-off, set by one bandwidth.)

use nalgebra::{Matrix2, SVector, Vector2};

use crate::{
    Error, Result, actuator::TransferFunction, inverse::InverseTracking, linalg::dare,
    state_space::Discrete,
};

type V1 = SVector<f64, 1>;

/// The design, SI units; `None` takes the default.
#[derive(Debug, Clone, Copy, Default)]
pub struct RiacDesign {
    /// Bandwidth of Q [Hz]; default: the model's own ω₀/2π = b₀^(1/n)/2π
    /// for an n-th order model.
    pub feedback_hz: Option<f64>,
    /// Bandwidth of the Kalman filter [Hz]; default 3 × `feedback_hz`.
    pub estimator_hz: Option<f64>,
    /// LVDT noise std [m]; default 2 µm.
    pub lvdt_std: Option<f64>,
    /// The design model's transport delay [s]: the feed-forward leads by
    /// it and the nominal copy lags by it (whole steps).
    pub delay_s: f64,
}

/// Polynomial product, coefficients highest power first.
fn poly_mul(p: &[f64], q: &[f64]) -> Vec<f64> {
    let mut r = vec![0.0; p.len() + q.len() - 1];
    for (i, a) in p.iter().enumerate() {
        for (j, b) in q.iter().enumerate() {
            r[i + j] += a * b;
        }
    }
    r
}

/// The running controller.
#[derive(Debug, Clone)]
pub struct Riac {
    ff: InverseTracking,
    /// P₀ (up to 4 states, checked by the inverse), driven by the total
    /// command as it was `lag` steps ago (the design model's delay).
    nominal: Discrete<4, 1, 1>,
    lag: std::collections::VecDeque<f64>,
    x_nominal: SVector<f64, 4>,
    /// P₀⁻¹Q (5 states, biproper), driven by d̂.
    feedback: Discrete<5, 1, 1>,
    x_feedback: SVector<f64, 5>,
    /// Kalman gain and the predicted [d, ḋ].
    gain: Vector2<f64>,
    transition: Matrix2<f64>,
    d_hat: Vector2<f64>,
    /// The feedback part of the next command [m].
    correction: f64,
    u: f64,
    dt: f64,
}

impl Riac {
    pub fn new(model: &TransferFunction, design: RiacDesign, dt: f64) -> Result<Self> {
        let ff = InverseTracking::new(model, false, 1.0, dt)?.with_lead(design.delay_s)?;
        let lag = (design.delay_s / dt).round() as usize;
        // ω₀ = b₀^(1/n) for an n-th order all-pole model (n ≤ 4, the
        // inverse checked it).
        let order = model.den.len() - 1;
        let omega0 = model.num[0].abs().powf(1.0 / order as f64);
        let feedback_hz = design
            .feedback_hz
            .unwrap_or(omega0 / (2.0 * std::f64::consts::PI));
        let estimator_hz = design.estimator_hz.unwrap_or(3.0 * feedback_hz);
        let lvdt_std = design.lvdt_std.unwrap_or(2e-6);
        let nyquist = 0.5 / dt;
        for (name, hz) in [
            ("tracking.feedback_hz", feedback_hz),
            ("tracking.estimator_hz", estimator_hz),
        ] {
            if !(hz.is_finite() && hz > 0.0 && hz < nyquist) {
                return Err(Error::invalid(
                    name,
                    format!("must be positive and below {nyquist} (Nyquist), got {hz}"),
                ));
            }
        }
        if !(lvdt_std.is_finite() && lvdt_std > 0.0) {
            return Err(Error::invalid(
                "tracking.lvdt_std",
                format!("must be a positive noise std [m], got {lvdt_std}"),
            ));
        }
        // P₀⁻¹Q = D₀(s)(1 + 5τs) / (b₀ (1 + τs)⁵).
        let tau = 1.0 / (2.0 * std::f64::consts::PI * feedback_hz);
        let q_den = (0..5).fold(vec![1.0], |p, _| poly_mul(&p, &[tau, 1.0]));
        let num = poly_mul(&model.den, &[5.0 * tau, 1.0]);
        let den: Vec<f64> = q_den.iter().map(|c| c * model.num[0]).collect();
        let feedback = TransferFunction::new(num, den)?
            .state_space()?
            .discretize(dt)?;
        // Kalman on d = y − P₀u as an integrated random walk, [d, ḋ]: with the
        // acceleration's spectral density q = ω_k⁴ r and the LVDT's
        // r = σ²·dt, the filter's poles sit at ω_k (damping 0.707).
        let transition = Matrix2::new(1.0, dt, 0.0, 1.0);
        let r = lvdt_std * lvdt_std;
        let q = (2.0 * std::f64::consts::PI * estimator_hz).powi(4) * r * dt;
        let w = Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * q;
        let c = Vector2::new(1.0, 0.0);
        let p = dare(&transition.transpose(), &c, &w, r)?;
        let gain = p * c / (p[(0, 0)] + r);
        Ok(Self {
            ff,
            nominal: model.state_space()?.padded(4)?.discretize(dt)?,
            x_nominal: SVector::zeros(),
            lag: std::collections::VecDeque::from(vec![0.0; lag]),
            feedback,
            x_feedback: SVector::zeros(),
            gain,
            transition,
            d_hat: Vector2::zeros(),
            correction: 0.0,
            u: 0.0,
            dt,
        })
    }

    /// The command (displacement, rate) for this step's desired displacement.
    pub fn command(&mut self, d: f64) -> (f64, f64) {
        let (u_ff, _) = self.ff.command(d, 0.0);
        let u = u_ff - self.correction;
        let rate = (u - self.u) / self.dt;
        self.u = u;
        (u, rate)
    }

    /// The LVDT at the start of the step whose command was just computed.
    pub fn observe(&mut self, measured: f64) {
        self.lag.push_back(self.u);
        let u = V1::new(self.lag.pop_front().unwrap_or(self.u));
        let e = measured - self.nominal.output(&self.x_nominal, &u)[0];
        let post = self.d_hat + self.gain * (e - self.d_hat[0]);
        let d_post = V1::new(post[0]);
        self.correction = self.feedback.output(&self.x_feedback, &d_post)[0];
        self.x_feedback = self.feedback.advance(&self.x_feedback, &d_post);
        self.d_hat = self.transition * post;
        self.x_nominal = self.nominal.advance(&self.x_nominal, &u);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_the_nominal_actuator_the_feedback_stays_silent() {
        // Plant = model: y − P₀u stays ≈ 0, so RIAC commands what the inverse does.
        let tf = TransferFunction::purdue_avg_eq_6_2c();
        let dt = 2e-4;
        let mut riac = Riac::new(&tf, RiacDesign::default(), dt).unwrap();
        let mut ff = InverseTracking::new(&tf, false, 1.0, dt).unwrap();
        let mut plant = crate::plant::SimPlant::new(Some(&tf), None, None, dt).unwrap();
        let mut worst = 0.0f64;
        for k in 0..10_000 {
            let d = 2e-3 * (2.0 * std::f64::consts::PI * 2.9 * k as f64 * dt).sin();
            let (u, v) = riac.command(d);
            let (u_ff, _) = ff.command(d, 0.0);
            worst = worst.max((u - u_ff).abs());
            let m = plant.measure(crate::plant::Trial {
                actuator: crate::damper::Kinematics { x: u, v },
                damper_command: 0.0,
            });
            riac.observe(m.xm);
        }
        assert!(
            worst < 1e-9,
            "feedback acted on the nominal plant: {worst:e} m"
        );
    }
}
