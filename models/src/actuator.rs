//! Servo-hydraulic actuator models: command → measured displacement transfer
//! functions identified in Ch. 6 (Eq. 6.1, 6.2a–c), as rational functions and
//! as state-space models for the plant.

use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};

use crate::{Error, Result, state_space::StateSpace};

/// G(s) = num(s)/den(s), coefficients highest power first; `den` is monic
/// after construction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferFunction {
    pub num: Vec<f64>,
    pub den: Vec<f64>,
}

/// The actuator models a model file names (`[actuator] model = …`).
pub const NAMES: [&str; 5] = [
    "none",
    "hit-eq-6.1",
    "purdue-off-eq-6.2a",
    "purdue-on-eq-6.2b",
    "purdue-avg-eq-6.2c",
];

/// The actuator model `name` (one of [`NAMES`]); `None` for `none`, ideal
/// tracking.
pub fn by_name(name: &str) -> Result<Option<TransferFunction>> {
    Ok(match name {
        "none" => None,
        "hit-eq-6.1" => Some(TransferFunction::hit_eq_6_1()),
        "purdue-off-eq-6.2a" => Some(TransferFunction::purdue_off_eq_6_2a()),
        "purdue-on-eq-6.2b" => Some(TransferFunction::purdue_on_eq_6_2b()),
        "purdue-avg-eq-6.2c" => Some(TransferFunction::purdue_avg_eq_6_2c()),
        other => {
            return Err(Error::invalid(
                "actuator.model",
                format!(
                    "unknown actuator {other:?}; expected none, hit-eq-6.1, purdue-off-eq-6.2a, purdue-on-eq-6.2b or purdue-avg-eq-6.2c"
                ),
            ));
        }
    })
}

impl TransferFunction {
    /// A strictly proper or proper rational function; normalizes `den` to monic.
    pub fn new(num: Vec<f64>, den: Vec<f64>) -> Result<Self> {
        let bad = |m: &str| Error::invalid("actuator.transfer_function", m.to_string());
        if den.is_empty() || den[0] == 0.0 {
            return Err(bad("den must start with a non-zero leading coefficient"));
        }
        if num.is_empty() || num.len() > den.len() {
            return Err(bad(
                "num must be non-empty and of degree ≤ den (a proper system)",
            ));
        }
        if num.iter().chain(&den).any(|v| !v.is_finite()) {
            return Err(bad("coefficients must be finite"));
        }
        let lead = den[0];
        Ok(Self {
            num: num.iter().map(|v| v / lead).collect(),
            den: den.iter().map(|v| v / lead).collect(),
        })
    }

    /// HIT load frame, Eq. 6.1 (≈ 38 ms delay at 2.9 Hz).
    pub fn hit_eq_6_1() -> Self {
        Self {
            num: vec![1.5091e8],
            den: vec![1.0, 281.795, 6.6017e4, 6.0044e6, 1.4966e8],
        }
    }
    /// Purdue actuator with the damper at passive-off, Eq. 6.2a.
    pub fn purdue_off_eq_6_2a() -> Self {
        Self {
            num: vec![3.12e9],
            den: vec![1.0, 517.47, 3.008e5, 5.49e7, 3.17e9],
        }
    }
    /// Purdue actuator with the damper at passive-on, Eq. 6.2b.
    pub fn purdue_on_eq_6_2b() -> Self {
        Self {
            num: vec![4.70e9],
            den: vec![1.0, 639.55, 3.50e5, 7.51e7, 4.79e9],
        }
    }
    /// Purdue average model, Eq. 6.2c (≈ 16 ms delay at 2.9 Hz).
    pub fn purdue_avg_eq_6_2c() -> Self {
        Self {
            num: vec![3.91e9],
            den: vec![1.0, 578.51, 3.25e5, 6.50e7, 3.98e9],
        }
    }

    /// Every coefficient (numerator and the non-leading denominator ones)
    /// scaled by 1 + fraction·u with u uniform in [−1, 1] from `seed`: the
    /// ±20 % plant uncertainty of issue 5. A perturbation that makes the
    /// actuator unstable is an error.
    pub fn perturbed(&self, fraction: f64, seed: u64) -> Result<Self> {
        if !(fraction.is_finite() && (0.0..1.0).contains(&fraction)) {
            return Err(Error::invalid(
                "actuator.perturbation",
                format!("must be a fraction in [0, 1), got {fraction}"),
            ));
        }
        if fraction == 0.0 {
            return Ok(self.clone());
        }
        use rand_core::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let mut scale =
            || 1.0 + fraction * (2.0 * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 1.0);
        let num = self.num.iter().map(|c| c * scale()).collect();
        let mut den = self.den.clone();
        for c in den.iter_mut().skip(1) {
            *c *= scale();
        }
        let tf = Self::new(num, den)?;
        if !crate::linalg::is_hurwitz(&tf.state_space()?.a) {
            return Err(Error::invalid(
                "actuator.perturbation_seed",
                format!(
                    "perturbation {fraction} with seed {seed} makes the actuator unstable; pick another seed"
                ),
            ));
        }
        Ok(tf)
    }

    /// Evaluates num(jω)/den(jω) by Horner's rule.
    pub fn eval(&self, f_hz: f64) -> Complex<f64> {
        let s = Complex::new(0.0, 2.0 * std::f64::consts::PI * f_hz);
        let horner = |c: &[f64]| c.iter().fold(Complex::new(0.0, 0.0), |acc, &v| acc * s + v);
        horner(&self.num) / horner(&self.den)
    }

    /// Controllable canonical realization. States are scaled by powers of
    /// ω₀ = a₀^{1/n} so that the companion matrix is O(ω₀) instead of
    /// O(ω₀ⁿ): with a₀ ≈ 4e9 the unscaled form would lose digits.
    pub fn state_space(&self) -> Result<StateSpace> {
        let n = self.den.len() - 1;
        if n == 0 {
            return StateSpace::new(
                DMatrix::zeros(0, 0),
                DMatrix::zeros(0, 1),
                DMatrix::zeros(1, 0),
                DMatrix::from_element(1, 1, self.num[0] / self.den[0]),
            );
        }
        let a0 = self.den[n].abs();
        let w0 = if a0 > 0.0 {
            a0.powf(1.0 / n as f64)
        } else {
            1.0
        };
        // Pad num to n+1 coefficients and split off the direct term.
        let mut num = vec![0.0; n + 1 - self.num.len()];
        num.extend_from_slice(&self.num);
        let d = num[0];
        // Strictly proper remainder: num − d·den, coefficients of s^{n−1}..s^0.
        let rem: Vec<f64> = (1..=n).map(|i| num[i] - d * self.den[i]).collect();
        // With ξ_j = X^{(j)} the unscaled companion form has entries up to
        // a₀ ≈ ω₀ⁿ. Scaled states ζ_j = ξ_j·ω₀^{n−1−j} give ζ̇_j = ω₀ ζ_{j+1},
        // ζ̇_{n−1} = −Σ a_j ζ_j / ω₀^{n−1−j} + u and y = Σ b_j ζ_j / ω₀^{n−1−j}.
        let scale = |j: usize| w0.powi((n - 1 - j) as i32);
        let mut a = DMatrix::zeros(n, n);
        for i in 0..n - 1 {
            a[(i, i + 1)] = w0;
        }
        let mut c = DMatrix::zeros(1, n);
        for j in 0..n {
            a[(n - 1, j)] = -self.den[n - j] / scale(j);
            c[(0, j)] = rem[n - 1 - j] / scale(j);
        }
        let mut b = DMatrix::zeros(n, 1);
        b[(n - 1, 0)] = 1.0;
        StateSpace::new(a, b, c, DMatrix::from_element(1, 1, d))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all() -> [TransferFunction; 4] {
        [
            TransferFunction::hit_eq_6_1(),
            TransferFunction::purdue_off_eq_6_2a(),
            TransferFunction::purdue_on_eq_6_2b(),
            TransferFunction::purdue_avg_eq_6_2c(),
        ]
    }

    #[test]
    fn state_space_matches_transfer_function() {
        for tf in all() {
            let ss = tf.state_space().unwrap();
            for f in [1.0, 2.9, 10.0, 20.0] {
                let g = tf.eval(f);
                let h = ss.frequency_response(f).unwrap()[(0, 0)];
                assert!(
                    (h.norm() - g.norm()).abs() < 1e-6,
                    "gain at {f} Hz: {} vs {}",
                    h.norm(),
                    g.norm()
                );
                assert!((h.arg() - g.arg()).abs() < 1e-6, "phase at {f} Hz");
            }
        }
    }

    #[test]
    fn seed_delay_and_gain_at_2_9_hz() {
        // The seed: HIT ≈ 38 ms, gain 0.90; Purdue average ≈ 16 ms, gain 0.97.
        let delay =
            |tf: &TransferFunction| -tf.eval(2.9).arg() / (2.0 * std::f64::consts::PI * 2.9);
        let hit = TransferFunction::hit_eq_6_1();
        assert!((delay(&hit) - 0.038).abs() < 0.002, "{}", delay(&hit));
        assert!((hit.eval(2.9).norm() - 0.90).abs() < 0.02);
        let avg = TransferFunction::purdue_avg_eq_6_2c();
        assert!((delay(&avg) - 0.016).abs() < 0.002, "{}", delay(&avg));
        assert!((avg.eval(2.9).norm() - 0.97).abs() < 0.02);
    }

    #[test]
    fn perturbation_stays_within_its_bound_and_is_seeded() {
        for tf in all() {
            let p = tf.perturbed(0.2, 7).unwrap();
            assert_eq!(p, tf.perturbed(0.2, 7).unwrap());
            assert_ne!(p, tf.perturbed(0.2, 8).unwrap());
            for (a, b) in p.num.iter().chain(&p.den).zip(tf.num.iter().chain(&tf.den)) {
                assert!((a / b - 1.0).abs() <= 0.2 + 1e-12, "{a} vs {b}");
            }
            assert!(
                p.den
                    .iter()
                    .zip(&tf.den)
                    .skip(1)
                    .any(|(a, b)| (a / b - 1.0).abs() > 0.01)
            );
        }
        assert!(TransferFunction::hit_eq_6_1().perturbed(1.5, 1).is_err());
    }

    #[test]
    fn dc_gain_is_b0_over_a0() {
        for tf in all() {
            let ss = tf.state_space().unwrap();
            let h = ss.frequency_response(0.0).unwrap()[(0, 0)];
            let want = tf.num[0] / tf.den[4];
            assert!((h.re - want).abs() < 1e-12 && h.im.abs() < 1e-12);
        }
    }
}
