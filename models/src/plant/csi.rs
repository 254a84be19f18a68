//! A servo-hydraulic actuator with control–structure interaction (CSI)
//! driving a linear specimen: the plant of the RTHS benchmark control
//! problem (Silva, Gomez, Maghareh, Dyke and Spencer, MSSP 135, 2020).
//!
//! The servo-valve (a₁β₀/(s² + β₁s + β₂)) is driven by the inner
//! displacement loop's error gain·u − x; the actuator's force obeys
//! Ḟ = q − a₃F − a₂ẋ (the a₂s term is the CSI: the specimen's velocity
//! feeds back on the oil column); the specimen m_e ẍ + c_e ẋ + k_e x = F.
//! Closed, x/u is the benchmark's
//!
//!   G_P(s) = gain·a₁β₀ / [(s² + β₁s + β₂)((s + a₃)(m_e s² + c_e s + k_e) + a₂s) + a₁β₀].
//!
//! The states are scaled to the displacement's size (p = β₂q/a₁β₀,
//! f = F/k_e) so that the exact ZOH discretization is well conditioned.

use nalgebra::{DMatrix, SVector, Vector1};
use rand_core::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;
use serde::Deserialize;

use crate::{
    Error, Result,
    actuator::TransferFunction,
    state_space::{Discrete, StateSpace},
};

/// The servo-hydraulic parameters (`[actuator.csi]`), SI units.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CsiParams {
    /// Gain on the command [-].
    pub gain: f64,
    /// Servo-valve gain a₁β₀ [1/s³ per the loop's units].
    pub a1b0: f64,
    /// CSI coefficient a₂ [N/m per the valve's flow units].
    pub a2: f64,
    /// Actuator pole a₃ [1/s].
    pub a3: f64,
    /// Servo-valve damping coefficient β₁ [1/s].
    pub beta1: f64,
    /// Servo-valve stiffness coefficient β₂ [1/s²].
    pub beta2: f64,
}

/// Standard deviations of the perturbed plants (`[actuator.uncertainty]`):
/// each parameter is drawn from a normal distribution around its nominal
/// value, the specimen's stiffness too (benchmark §5).
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CsiUncertainty {
    #[serde(default)]
    pub beta1: f64,
    #[serde(default)]
    pub beta2: f64,
    #[serde(default)]
    pub a3: f64,
    /// Specimen stiffness [N/m].
    #[serde(default, rename = "k_e_N_per_m")]
    pub k_e: f64,
}

/// A linear specimen at one DOF of the reference structure (`[specimen]`
/// with `kind = "linear"`): the physical substructure of the benchmark.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearSpecimen {
    /// The DOF it takes from the reference structure, 1-based.
    pub dof: usize,
    #[serde(rename = "mass_kg")]
    pub mass: f64,
    #[serde(rename = "stiffness_N_per_m")]
    pub stiffness: f64,
    /// ζ_e, with c_e = 2ζ_e·√(k_e·m_e).
    pub damping_ratio: f64,
}

impl LinearSpecimen {
    /// c_e [N·s/m].
    pub fn damping(&self) -> f64 {
        2.0 * self.damping_ratio * (self.stiffness * self.mass).sqrt()
    }

    pub fn validate(&self) -> Result<()> {
        if self.dof == 0 {
            return Err(Error::invalid("specimen.dof", "DOFs count from 1"));
        }
        for (f, v) in [
            ("specimen.mass_kg", self.mass),
            ("specimen.stiffness_N_per_m", self.stiffness),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(f, format!("must be positive, got {v}")));
            }
        }
        if !(self.damping_ratio.is_finite() && self.damping_ratio >= 0.0) {
            return Err(Error::invalid(
                "specimen.damping_ratio",
                format!("must be ≥ 0, got {}", self.damping_ratio),
            ));
        }
        Ok(())
    }
}

impl CsiParams {
    pub fn validate(&self) -> Result<()> {
        for (f, v) in [
            ("actuator.csi.gain", self.gain),
            ("actuator.csi.a1b0", self.a1b0),
            ("actuator.csi.a2", self.a2),
            ("actuator.csi.a3", self.a3),
            ("actuator.csi.beta1", self.beta1),
            ("actuator.csi.beta2", self.beta2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(f, format!("must be positive, got {v}")));
            }
        }
        Ok(())
    }

    /// A perturbed plant and specimen drawn with `seed` from `u`'s normal
    /// distributions (benchmark §5: β₁, β₂, a₃ and k_e); an unstable draw is
    /// an error naming the seed.
    pub fn perturbed(
        &self,
        specimen: &LinearSpecimen,
        u: &CsiUncertainty,
        seed: u64,
    ) -> Result<(Self, LinearSpecimen)> {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut draw = |mean: f64, std: f64| -> Result<f64> {
            let n = Normal::new(mean, std).map_err(|_| {
                Error::invalid(
                    "actuator.uncertainty",
                    format!("standard deviations must be finite and ≥ 0, got {std}"),
                )
            })?;
            Ok(n.sample(&mut rng))
        };
        let mut p = *self;
        p.beta1 = draw(self.beta1, u.beta1)?;
        p.beta2 = draw(self.beta2, u.beta2)?;
        p.a3 = draw(self.a3, u.a3)?;
        let mut s = *specimen;
        s.stiffness = draw(specimen.stiffness, u.k_e)?;
        let stable = p.validate().is_ok()
            && s.validate().is_ok()
            && crate::linalg::is_hurwitz(&p.state_space(&s)?.a);
        if !stable {
            return Err(Error::invalid(
                "actuator.draw_seed",
                format!("the plant drawn with seed {seed} is unstable; pick another seed"),
            ));
        }
        Ok((p, s))
    }

    /// The denominator of G_P, highest power first (degree 5).
    fn denominator(&self, s: &LinearSpecimen) -> [f64; 6] {
        let (m, c, k) = (s.mass, s.damping(), s.stiffness);
        let (a2, a3, b1, b2) = (self.a2, self.a3, self.beta1, self.beta2);
        // P(s) = (s + a₃)(m s² + c s + k) + a₂ s.
        let p = [m, c + a3 * m, k + a3 * c + a2, a3 * k];
        let v = [1.0, b1, b2];
        let mut d = [0.0; 6];
        for (i, vi) in v.iter().enumerate() {
            for (j, pj) in p.iter().enumerate() {
                d[i + j] += vi * pj;
            }
        }
        d[5] += self.a1b0;
        d
    }

    /// G_P(s) = x/u as a rational function.
    pub fn transfer_function(&self, s: &LinearSpecimen) -> Result<TransferFunction> {
        TransferFunction::new(vec![self.gain * self.a1b0], self.denominator(s).to_vec())
    }

    /// The model with states [p, ṗ, f, x, ẋ] (p = β₂q/a₁β₀, f = F/k_e),
    /// input the command u [m] and outputs [x; F].
    pub fn state_space(&self, s: &LinearSpecimen) -> Result<StateSpace> {
        let (m, c, k) = (s.mass, s.damping(), s.stiffness);
        let mut a = DMatrix::zeros(5, 5);
        let mut b = DMatrix::zeros(5, 1);
        // p̈ = −β₂p − β₁ṗ + β₂(gain·u − x)
        a[(0, 1)] = 1.0;
        a[(1, 0)] = -self.beta2;
        a[(1, 1)] = -self.beta1;
        a[(1, 3)] = -self.beta2;
        b[(1, 0)] = self.beta2 * self.gain;
        // ḟ = (a₁β₀/β₂k)p − a₃f − (a₂/k)ẋ
        a[(2, 0)] = self.a1b0 / (self.beta2 * k);
        a[(2, 2)] = -self.a3;
        a[(2, 4)] = -self.a2 / k;
        // ẍ = (k f − k x − c ẋ)/m
        a[(3, 4)] = 1.0;
        a[(4, 2)] = k / m;
        a[(4, 3)] = -k / m;
        a[(4, 4)] = -c / m;
        let mut cm = DMatrix::zeros(2, 5);
        cm[(0, 3)] = 1.0;
        cm[(1, 2)] = k;
        StateSpace::new(a, b, cm, DMatrix::zeros(2, 1))
    }
}

/// The plant stepped at the loop's rate, the command held over each step.
#[derive(Debug, Clone)]
pub struct CsiPlant {
    model: Discrete<5, 1, 2>,
    state: SVector<f64, 5>,
}

impl CsiPlant {
    pub fn new(params: &CsiParams, specimen: &LinearSpecimen, dt: f64) -> Result<Self> {
        params.validate()?;
        specimen.validate()?;
        Ok(Self {
            model: params.state_space(specimen)?.discretize(dt)?,
            state: SVector::zeros(),
        })
    }

    /// Applies the command `u` [m] over one step; returns the specimen's
    /// displacement [m] and force [N] at the end of it.
    #[inline]
    pub fn step(&mut self, u: f64) -> (f64, f64) {
        self.state = self.model.advance(&self.state, &Vector1::new(u));
        let y = self.model.output(&self.state, &Vector1::new(0.0));
        (y[0], y[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nominal() -> (CsiParams, LinearSpecimen) {
        (
            CsiParams {
                gain: 1.0261,
                a1b0: 2.1283e13,
                a2: 4.2297e6,
                a3: 3.3,
                beta1: 425.0,
                beta2: 99976.0,
            },
            LinearSpecimen {
                dof: 1,
                mass: 29.13,
                stiffness: 1.19e6,
                damping_ratio: 0.0097,
            },
        )
    }

    #[test]
    fn state_space_is_the_benchmark_transfer_function() {
        let (p, s) = nominal();
        let tf = p.transfer_function(&s).unwrap();
        let ss = p.state_space(&s).unwrap();
        // DC: gain·a₁β₀/(β₂a₃k_e + a₁β₀) = 1.0076.
        let dc = p.gain * p.a1b0 / (p.beta2 * p.a3 * s.stiffness + p.a1b0);
        assert!((tf.eval(0.0).re - dc).abs() < 1e-12 && (dc - 1.00755).abs() < 1e-4);
        for f in [0.5, 3.6, 16.0, 38.0, 200.0] {
            let g = tf.eval(f);
            let h = ss.frequency_response(f).unwrap()[(0, 0)];
            assert!((g - h).norm() < 1e-9 * g.norm(), "{f} Hz: {g} vs {h}");
            // The force output is the specimen's m s² + c s + k times x.
            let w = nalgebra::Complex::new(0.0, 2.0 * std::f64::consts::PI * f);
            let z = w * w * s.mass + w * s.damping() + s.stiffness;
            let force = ss.frequency_response(f).unwrap()[(1, 0)];
            assert!((force - z * h).norm() < 1e-7 * (z * h).norm());
        }
    }

    #[test]
    fn steps_to_the_dc_gain_and_perturbs_reproducibly() {
        let (p, s) = nominal();
        let mut plant = CsiPlant::new(&p, &s, 1.0 / 4096.0).unwrap();
        let mut last = (0.0, 0.0);
        for _ in 0..4096 * 3 {
            last = plant.step(1e-3);
        }
        let dc = p.transfer_function(&s).unwrap().eval(0.0).re;
        assert!((last.0 - 1e-3 * dc).abs() < 1e-9, "{last:?}");
        assert!((last.1 - s.stiffness * last.0).abs() < 1e-3);
        let u = CsiUncertainty {
            beta1: 3.3,
            beta2: 3300.0,
            a3: 1.3,
            k_e: 5e4,
        };
        let a = p.perturbed(&s, &u, 7).unwrap();
        assert_eq!(a, p.perturbed(&s, &u, 7).unwrap());
        assert_ne!(a, p.perturbed(&s, &u, 8).unwrap());
        assert!((a.0.beta1 - p.beta1).abs() < 5.0 * 3.3 && a.0.beta1 != p.beta1);
    }
}
