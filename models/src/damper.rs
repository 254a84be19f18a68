//! The physical substructure's device: the Spencer et al. (1997) phenomenological
//! MR-damper model (Bouc–Wen hysteresis with a roll-off dashpot, Eq. 4.1) with
//! linear voltage dependence and the current-driver lag (Eq. 4.2).
//!
//! Sign convention: `x` is the damper (piston) displacement, the damper force
//! F is the force the damper exerts on whatever drives it, *resisting* motion,
//! so ∮ F dx > 0 over a cycle. The structure sees −F on floor 1.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Damper kinematics at one instant: displacement [m] and velocity [m/s].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Kinematics {
    pub x: f64,
    pub v: f64,
}

/// A damper model as the simulator and the plant see it: an algebraic force
/// from the current internal state and kinematics, and a state update over
/// one run step during which the kinematics move linearly from `from` to `to`
/// and the command voltage is held.
pub trait Damper {
    /// Damper force [N] for the current internal state.
    fn force(&self, k: Kinematics) -> f64;
    /// Integrates the internal state over one step of `dt` seconds.
    fn advance(&mut self, from: Kinematics, to: Kinematics, command_v: f64, dt: f64);
}

/// Spencer model parameters, Table 4.1 names. Units: α [N/m], α_b [N/m/V],
/// c [N·s/m], c_b [N·s/m/V], k [N/m], γ, β [m⁻ⁿ], A [-], x0 [m], n [-], η [1/s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpencerParams {
    pub alpha_a: f64,
    pub alpha_b: f64,
    pub c0a: f64,
    pub c0b: f64,
    pub c1a: f64,
    pub c1b: f64,
    pub k0: f64,
    pub k1: f64,
    pub gamma: f64,
    pub beta: f64,
    #[serde(rename = "A")]
    pub a: f64,
    pub x0: f64,
    pub n: f64,
    pub eta: f64,
}

impl SpencerParams {
    /// The HIT RD-1005-3 damper, Table 4.1 (η is printed with unit "sec"; as
    /// the rate of Eq. 4.2d it is s⁻¹).
    pub fn hit_table_4_1() -> Self {
        Self {
            alpha_a: 2740.734,
            alpha_b: 10010.25,
            c0a: 175.13,
            c0b: 1709.24,
            c1a: 3353.68,
            c1b: 175.13,
            k0: 1940.41,
            k1: 1.58,
            gamma: 36332.07,
            beta: 36332.07,
            a: 155.32,
            x0: 0.0,
            n: 2.0,
            eta: 60.0,
        }
    }

    /// Scales every force coefficient (α, c0, c1, k0, k1, Eq. 4.1–4.2) by
    /// `s`: the force of the same motion and command, `s` times over (the
    /// evolutionary shape γ, β, A, n, η is unchanged).
    pub fn scale_force(&mut self, s: f64) {
        for c in [
            &mut self.alpha_a,
            &mut self.alpha_b,
            &mut self.c0a,
            &mut self.c0b,
            &mut self.c1a,
            &mut self.c1b,
            &mut self.k0,
            &mut self.k1,
        ] {
            *c *= s;
        }
    }

    /// Rejects non-finite or non-physical values, naming the parameter.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let fields = [
            ("alpha_a", self.alpha_a, false),
            ("alpha_b", self.alpha_b, false),
            ("c0a", self.c0a, false),
            ("c0b", self.c0b, false),
            ("c1a", self.c1a, true),
            ("c1b", self.c1b, false),
            ("k0", self.k0, false),
            ("k1", self.k1, false),
            ("gamma", self.gamma, false),
            ("beta", self.beta, false),
            ("A", self.a, false),
            ("n", self.n, true),
            ("eta", self.eta, true),
        ];
        for (name, v, strictly_positive) in fields {
            let ok = v.is_finite() && if strictly_positive { v > 0.0 } else { v >= 0.0 };
            if !ok {
                return Err(Error::invalid(
                    format!("{prefix}{name}"),
                    format!(
                        "must be a finite {} number, got {v}",
                        if strictly_positive {
                            "positive"
                        } else {
                            "non-negative"
                        }
                    ),
                ));
            }
        }
        if !self.x0.is_finite() {
            return Err(Error::invalid(format!("{prefix}x0"), "must be finite"));
        }
        Ok(())
    }
}

/// Internal state of Eq. 4.1–4.2: the internal displacement y [m], the
/// evolutionary variable z [m·…] and the filtered voltage u [V].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpencerState {
    pub y: f64,
    pub z: f64,
    pub u: f64,
}

/// The Spencer MR damper, integrated with classical RK4 over `substeps`
/// sub-steps per run step (kinematics interpolated linearly inside the step).
#[derive(Debug, Clone, PartialEq)]
pub struct Spencer {
    pub params: SpencerParams,
    pub state: SpencerState,
    substeps: u32,
}

impl Spencer {
    /// A damper at rest whose filtered voltage starts at `initial_voltage`
    /// (a passive test starts in equilibrium with its constant command).
    pub fn new(params: SpencerParams, substeps: u32, initial_voltage: f64) -> Result<Self> {
        params.validate("damper.")?;
        if substeps == 0 {
            return Err(Error::invalid("damper.substeps", "must be at least 1"));
        }
        Ok(Self {
            params,
            state: SpencerState {
                u: initial_voltage,
                ..SpencerState::default()
            },
            substeps,
        })
    }

    /// α(u), c0(u), c1(u) — Eq. 4.2a–c.
    #[inline]
    fn coefficients(&self, u: f64) -> (f64, f64, f64) {
        let p = &self.params;
        (
            p.alpha_a + p.alpha_b * u,
            p.c0a + p.c0b * u,
            p.c1a + p.c1b * u,
        )
    }

    /// What the derivative needs of the filtered voltage u at one RK4
    /// stage: α(u), c0(u) and 1/(c0 + c1)(u), Eq. 4.2a–c.
    #[inline]
    fn at_voltage(&self, u: f64) -> Coefficients {
        let (alpha, c0, c1) = self.coefficients(u);
        Coefficients {
            alpha,
            c0,
            inv_c: 1.0 / (c0 + c1),
        }
    }

    /// ẏ and ż at kinematics `k` with the stage's voltage coefficients `c`:
    /// Eq. 4.1a solved for ẏ, (c0 + c1) ẏ = αz + k0(x − y) + c0 ẋ, and 4.1b.
    #[inline]
    fn derivative(&self, y: f64, z: f64, k: Kinematics, c: &Coefficients) -> (f64, f64) {
        let p = &self.params;
        let yd = (c.alpha * z + p.k0 * (k.x - y) + c.c0 * k.v) * c.inv_c;
        let rel = k.v - yd;
        let zd = if p.n == 2.0 {
            -p.gamma * rel.abs() * z * z.abs() - p.beta * rel * z * z + p.a * rel
        } else {
            let za = z.abs();
            -p.gamma * rel.abs() * z * za.powf(p.n - 1.0) - p.beta * rel * za.powf(p.n) + p.a * rel
        };
        (yd, zd)
    }
}

/// The voltage's part of one RK4 stage ([`Spencer::at_voltage`]).
#[derive(Debug, Clone, Copy)]
struct Coefficients {
    alpha: f64,
    c0: f64,
    /// 1/(c0 + c1) [m/(N·s)].
    inv_c: f64,
}

impl Damper for Spencer {
    /// Eq. 4.1c.
    #[inline]
    fn force(&self, k: Kinematics) -> f64 {
        let p = &self.params;
        let s = &self.state;
        let c = self.at_voltage(s.u);
        let yd = (c.alpha * s.z + p.k0 * (k.x - s.y) + c.c0 * k.v) * c.inv_c;
        c.alpha * s.z + c.c0 * (k.v - yd) + p.k0 * (k.x - s.y) + p.k1 * (k.x - p.x0)
    }

    /// Classical RK4 over `substeps` sub-steps. The filtered voltage's
    /// equation (Eq. 4.2d) is linear and needs nothing of y and z: its four
    /// stages, and the coefficients each gives, come first, so that the
    /// y–z stages, which follow one another, wait on no division.
    fn advance(&mut self, from: Kinematics, to: Kinematics, command_v: f64, dt: f64) {
        let h = dt / self.substeps as f64;
        let lerp = |t: f64| Kinematics {
            x: from.x + (to.x - from.x) * t,
            v: from.v + (to.v - from.v) * t,
        };
        let eta = self.params.eta;
        let du = |u: f64| -eta * (u - command_v);
        let n = self.substeps as f64;
        let mut s = self.state;
        for i in 0..self.substeps {
            let t0 = i as f64 / n;
            let (k0, kh, k1) = (lerp(t0), lerp(t0 + 0.5 / n), lerp(t0 + 1.0 / n));
            let u1 = du(s.u);
            let u2 = du(s.u + h / 2.0 * u1);
            let u3 = du(s.u + h / 2.0 * u2);
            let u4 = du(s.u + h * u3);
            let c1 = self.at_voltage(s.u);
            let c2 = self.at_voltage(s.u + h / 2.0 * u1);
            let c3 = self.at_voltage(s.u + h / 2.0 * u2);
            let c4 = self.at_voltage(s.u + h * u3);
            let (y1, z1) = self.derivative(s.y, s.z, k0, &c1);
            let (y2, z2) = self.derivative(s.y + h / 2.0 * y1, s.z + h / 2.0 * z1, kh, &c2);
            let (y3, z3) = self.derivative(s.y + h / 2.0 * y2, s.z + h / 2.0 * z2, kh, &c3);
            let (y4, z4) = self.derivative(s.y + h * y3, s.z + h * z3, k1, &c4);
            s = SpencerState {
                y: s.y + h / 6.0 * (y1 + 2.0 * y2 + 2.0 * y3 + y4),
                z: s.z + h / 6.0 * (z1 + 2.0 * z2 + 2.0 * z3 + z4),
                u: s.u + h / 6.0 * (u1 + 2.0 * u2 + 2.0 * u3 + u4),
            };
        }
        self.state = s;
    }
}

/// Default RK4 sub-steps per run step; `sine_force_converges` shows one is
/// within 1 % of a 100 kHz reference at 5 kHz, two leave margin at lower rates.
/// A linear viscous damper with voltage-dependent damping, F = (c_a + c_b·u)·ẋ
/// with the current-driver lag u̇ = −η(u − v) (Eq. 4.2d): the model a lab
/// starts from before it knows the device is hysteretic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViscousParams {
    /// Damping at 0 V [N·s/m].
    pub c_a: f64,
    /// Damping per volt [N·s/m/V].
    pub c_b: f64,
    /// Voltage lag rate [1/s].
    pub eta: f64,
}

impl ViscousParams {
    pub fn validate(&self, prefix: &str) -> Result<()> {
        for (name, v, strict) in [
            ("c_a", self.c_a, false),
            ("c_b", self.c_b, false),
            ("eta", self.eta, true),
        ] {
            if !(v.is_finite() && if strict { v > 0.0 } else { v >= 0.0 }) {
                return Err(Error::invalid(
                    format!("{prefix}{name}"),
                    format!(
                        "must be a finite {} number, got {v}",
                        if strict { "positive" } else { "non-negative" }
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The viscous damper with its filtered voltage state.
#[derive(Debug, Clone, PartialEq)]
pub struct Viscous {
    pub params: ViscousParams,
    /// Filtered voltage u [V].
    pub u: f64,
}

impl Damper for Viscous {
    #[inline]
    fn force(&self, k: Kinematics) -> f64 {
        (self.params.c_a + self.params.c_b * self.u) * k.v
    }

    fn advance(&mut self, _from: Kinematics, _to: Kinematics, command_v: f64, dt: f64) {
        // Exact for a held command.
        self.u = command_v + (self.u - command_v) * (-self.params.eta * dt).exp();
    }
}

/// The damper models a model file can name (`damper.model`).
#[derive(Debug, Clone, PartialEq)]
pub enum DamperModel {
    Spencer(Spencer),
    Viscous(Viscous),
}

impl DamperModel {
    /// The force's parts at `k` that enter it linearly, summing to
    /// [`Damper::force`]: the Spencer model's hysteretic αz, viscous
    /// c0(ẋ − ẏ) and stiffness k0(x − y) + k1(x − x0) (Eq. 4.1c); the viscous
    /// model's one.
    pub fn force_parts(&self, k: Kinematics) -> [f64; 3] {
        match self {
            DamperModel::Spencer(d) => {
                let p = &d.params;
                let s = &d.state;
                let c = d.at_voltage(s.u);
                let yd = (c.alpha * s.z + p.k0 * (k.x - s.y) + c.c0 * k.v) * c.inv_c;
                [
                    c.alpha * s.z,
                    c.c0 * (k.v - yd),
                    p.k0 * (k.x - s.y) + p.k1 * (k.x - p.x0),
                ]
            }
            DamperModel::Viscous(d) => [d.force(k), 0.0, 0.0],
        }
    }
}

impl Damper for DamperModel {
    #[inline]
    fn force(&self, k: Kinematics) -> f64 {
        match self {
            DamperModel::Spencer(d) => d.force(k),
            DamperModel::Viscous(d) => d.force(k),
        }
    }

    #[inline]
    fn advance(&mut self, from: Kinematics, to: Kinematics, command_v: f64, dt: f64) {
        match self {
            DamperModel::Spencer(d) => d.advance(from, to, command_v, dt),
            DamperModel::Viscous(d) => d.advance(from, to, command_v, dt),
        }
    }
}

pub const DEFAULT_SUBSTEPS: u32 = 2;

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// Runs `cycles` of x = X sin(2πft) at `rate` Hz and returns (t, x, F).
    fn sine_run(volts: f64, rate: f64, substeps: u32, cycles: f64) -> Vec<(f64, f64, f64)> {
        let (amp, f) = (0.005, 2.9);
        let w = 2.0 * PI * f;
        let dt = 1.0 / rate;
        let mut d = Spencer::new(SpencerParams::hit_table_4_1(), substeps, volts).unwrap();
        let kin = |t: f64| Kinematics {
            x: amp * (w * t).sin(),
            v: amp * w * (w * t).cos(),
        };
        let steps = (cycles / f * rate).round() as usize;
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            let t = k as f64 * dt;
            let now = kin(t);
            out.push((t, now.x, d.force(now)));
            d.advance(now, kin(t + dt), volts, dt);
        }
        out
    }

    fn last_cycle(run: &[(f64, f64, f64)], rate: f64) -> &[(f64, f64, f64)] {
        let n = (rate / 2.9).round() as usize;
        &run[run.len() - n..]
    }

    #[test]
    fn peak_force_matches_seed_check() {
        for (volts, expected) in [(0.0, 137.0), (1.7, 332.0)] {
            let run = sine_run(volts, 5000.0, DEFAULT_SUBSTEPS, 6.0);
            let peak = last_cycle(&run, 5000.0)
                .iter()
                .map(|s| s.2.abs())
                .fold(0.0, f64::max);
            assert!(
                (peak - expected).abs() < 0.03 * expected,
                "{volts} V: peak {peak:.1} N, expected {expected} N ± 3 %"
            );
        }
    }

    #[test]
    fn loop_dissipates_energy() {
        for volts in [0.0, 1.7] {
            let run = sine_run(volts, 5000.0, DEFAULT_SUBSTEPS, 6.0);
            let cyc = last_cycle(&run, 5000.0);
            let energy: f64 = cyc
                .windows(2)
                .map(|w| 0.5 * (w[0].2 + w[1].2) * (w[1].1 - w[0].1))
                .sum();
            // A viscous-like loop dissipates ≈ π F X; demand a substantial fraction.
            assert!(
                energy > 0.5 * 0.005 * 100.0,
                "{volts} V: ∮F dx = {energy} J"
            );
        }
    }

    #[test]
    fn sine_force_converges() {
        // 5 kHz run rate with the default sub-steps vs a 100 kHz reference,
        // compared at the 5 kHz instants over the last cycle.
        for volts in [0.0, 1.7] {
            let coarse = sine_run(volts, 5000.0, DEFAULT_SUBSTEPS, 4.0);
            let fine = sine_run(volts, 100_000.0, 4, 4.0);
            let peak = fine.iter().map(|s| s.2.abs()).fold(0.0, f64::max);
            let n = (5000.0 / 2.9) as usize;
            let max_err = coarse[coarse.len() - n..]
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let j = (coarse.len() - n + i) * 20;
                    assert!((fine[j].0 - c.0).abs() < 1e-9);
                    (fine[j].2 - c.2).abs()
                })
                .fold(0.0, f64::max);
            assert!(
                max_err < 0.01 * peak,
                "{volts} V: max error {max_err} N of {peak} N"
            );
        }
    }

    #[test]
    fn voltage_lag_is_first_order() {
        // Eq. 4.2d: after one time constant 1/η the filtered voltage reaches 1 − 1/e.
        let mut d = Spencer::new(SpencerParams::hit_table_4_1(), 1, 0.0).unwrap();
        let dt: f64 = 1e-4;
        let steps = (1.0 / 60.0 / dt).round() as usize;
        for _ in 0..steps {
            d.advance(Kinematics::default(), Kinematics::default(), 1.0, dt);
        }
        assert!((d.state.u - (1.0 - (-1.0f64).exp())).abs() < 1e-3);
    }

    #[test]
    fn rejects_bad_parameters() {
        let mut p = SpencerParams::hit_table_4_1();
        p.c1a = f64::NAN;
        let err = Spencer::new(p, 1, 0.0).unwrap_err().to_string();
        assert!(err.contains("damper.c1a"), "{err}");
    }
}
