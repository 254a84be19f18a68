//! The physical substructure, simulated (the `plant` node's `sim` backend):
//! the servo-hydraulic actuator (Eq. 6.1/6.2) moving the MR damper
//! (Eq. 4.1–4.2), measured by an LVDT and a load cell with seeded noise.

use nalgebra::{DMatrix, SVector, Vector1};
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::Deserialize;

use crate::{
    Error, Result,
    actuator::TransferFunction,
    damper::{Damper, DamperModel, Kinematics},
    state_space::{Discrete, StateSpace},
};

/// Sensor noise of the physical side (`[sensors]` in a model file).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoise {
    /// Load-cell noise standard deviation [N].
    #[serde(rename = "force_noise_N")]
    pub force_std: f64,
    /// LVDT noise standard deviation [m].
    #[serde(rename = "displacement_noise_m")]
    pub displacement_std: f64,
    /// Seed of the noise generator (PCG-64 MCG): equal seeds, equal runs.
    pub seed: u64,
}

/// Interlock limits of the physical side (`[limits]` in a model file). A
/// command beyond them is not applied: the plant holds its last position,
/// switches the damper off and the run aborts. SPEC §4 gives the seed's
/// hardware: shake-table stroke ±75 mm with the damper fixture, Purdue
/// actuator ±5000 N, load cell ±9000 N, HIT load frame ±90 mm/s.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Largest commanded |displacement| [m].
    pub stroke_m: f64,
    /// Largest commanded |velocity| [m/s].
    pub velocity_m_s: f64,
    /// Largest measured |damper force| [N] (load cell / actuator capacity).
    #[serde(rename = "force_N")]
    pub force: f64,
    /// Speed of the return to zero after a stop [m/s].
    #[serde(default = "default_return_speed")]
    pub return_speed_m_s: f64,
}

fn default_return_speed() -> f64 {
    0.005
}

/// How the plant went to its safe state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeReturn {
    /// Position held when the run stopped [m].
    pub from_m: f64,
    /// Measured position at the end [m].
    pub final_m: f64,
    /// Time from the stop to the actuator settled at zero [s].
    pub seconds: f64,
    /// Largest commanded speed during the return [m/s].
    pub peak_speed_m_s: f64,
}

/// A tripped interlock: what exceeded which limit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("interlock: {quantity} {value:.6} exceeds the limit ±{limit} ({field})")]
pub struct Interlock {
    pub quantity: &'static str,
    pub field: &'static str,
    pub value: f64,
    pub limit: f64,
}

impl Limits {
    pub fn validate(&self) -> Result<()> {
        for (f, v) in [
            ("limits.stroke_m", self.stroke_m),
            ("limits.velocity_m_s", self.velocity_m_s),
            ("limits.force_N", self.force),
            ("limits.return_speed_m_s", self.return_speed_m_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    f,
                    format!("must be a positive limit, got {v}"),
                ));
            }
        }
        Ok(())
    }

    fn check(
        &self,
        quantity: &'static str,
        field: &'static str,
        value: f64,
        limit: f64,
    ) -> Result<(), Interlock> {
        if value.is_finite() && value.abs() <= limit {
            Ok(())
        } else {
            Err(Interlock {
                quantity,
                field,
                value,
                limit,
            })
        }
    }
}

/// Actuator models by name (`[actuator] model = …`).
pub fn actuator_by_name(name: &str) -> Result<Option<TransferFunction>> {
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

/// What the plant reports at a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantMeasurement {
    /// Measured damper force [N] (load cell).
    pub fd: f64,
    /// Measured damper displacement [m] (LVDT).
    pub xm: f64,
}

/// Actuator in discrete form with outputs [x; ẋ] (ẋ = C A x + C B u).
#[derive(Debug, Clone)]
struct Actuator {
    model: Discrete<4, 1, 2>,
    state: SVector<f64, 4>,
}

/// A pure delay and gain after the actuator, linear interpolation between
/// samples for a fractional delay; at rest before the first sample.
#[derive(Debug, Clone)]
struct ActuatorLag {
    /// Delay in samples.
    steps: f64,
    gain: f64,
    /// Newest first.
    history: std::collections::VecDeque<Kinematics>,
}

impl ActuatorLag {
    fn push(&mut self, k: Kinematics) -> Kinematics {
        let n = self.steps.floor() as usize;
        self.history.push_front(k);
        self.history.truncate(n + 2);
        let at = |i: usize| self.history.get(i).copied().unwrap_or_default();
        let f = self.steps - n as f64;
        let (a, b) = (at(n), at(n + 1));
        Kinematics {
            x: self.gain * (a.x + f * (b.x - a.x)),
            v: self.gain * (a.v + f * (b.v - a.v)),
        }
    }
}

/// The simulated physical substructure.
#[derive(Debug, Clone)]
pub struct SimPlant {
    actuator: Option<Actuator>,
    damper: Option<DamperModel>,
    lag: Option<ActuatorLag>,
    noise: Option<(SensorNoise, Pcg64Mcg)>,
    limits: Option<Limits>,
    last: Option<Kinematics>,
    dt: f64,
}

impl SimPlant {
    pub fn new(
        actuator: Option<&TransferFunction>,
        damper: Option<DamperModel>,
        noise: Option<SensorNoise>,
        dt: f64,
    ) -> Result<Self> {
        let actuator = match actuator {
            None => None,
            Some(tf) => {
                let ss = tf.state_space()?;
                if ss.states() != 4 {
                    return Err(Error::invalid(
                        "actuator.model",
                        "the plant takes 4th-order actuator models (Eq. 6.1, 6.2)",
                    ));
                }
                let c = DMatrix::from_rows(&[
                    ss.c.row(0).into_owned(),
                    (&ss.c * &ss.a).row(0).into_owned(),
                ]);
                let d = DMatrix::from_column_slice(2, 1, &[ss.d[(0, 0)], (&ss.c * &ss.b)[(0, 0)]]);
                let two = StateSpace::new(ss.a.clone(), ss.b.clone(), c, d)?;
                Some(Actuator {
                    model: two.discretize(dt)?,
                    state: SVector::zeros(),
                })
            }
        };
        if let Some(n) = &noise
            && !(n.force_std >= 0.0
                && n.displacement_std >= 0.0
                && n.force_std.is_finite()
                && n.displacement_std.is_finite())
        {
            return Err(Error::invalid(
                "sensors",
                "noise standard deviations must be finite and ≥ 0",
            ));
        }
        Ok(Self {
            actuator,
            damper,
            lag: None,
            noise: noise.map(|n| (n, Pcg64Mcg::seed_from_u64(n.seed))),
            limits: None,
            last: None,
            dt,
        })
    }

    /// Adds the `actuator_dynamics` effect: the achieved motion is `gain` ×
    /// the actuator output `delay_s` late.
    pub fn with_actuator_lag(mut self, delay_s: f64, gain: f64) -> Result<Self> {
        if !(delay_s.is_finite() && delay_s >= 0.0 && gain.is_finite() && gain > 0.0) {
            return Err(Error::invalid(
                "actuator_dynamics",
                format!("needs delay_s ≥ 0 and gain > 0, got {delay_s} s, {gain}"),
            ));
        }
        let steps = delay_s / self.dt;
        self.lag = Some(ActuatorLag {
            steps,
            gain,
            history: std::collections::VecDeque::with_capacity(steps.ceil() as usize + 2),
        });
        Ok(self)
    }

    /// Sets the interlock limits.
    pub fn with_limits(mut self, limits: Option<Limits>) -> Result<Self> {
        if let Some(l) = &limits {
            l.validate()?;
        }
        self.limits = limits;
        Ok(self)
    }

    /// One plant step: the actuator receives `command` (held over the step),
    /// the damper is advanced to this step's kinematics with the previous
    /// step's voltage `v_prev`, and the sensors are read. A command or force
    /// beyond the limits trips the interlock: the command is not applied.
    #[inline]
    pub fn measure(
        &mut self,
        command: Kinematics,
        v_prev: f64,
    ) -> Result<PlantMeasurement, Interlock> {
        if let Some(l) = &self.limits {
            l.check(
                "commanded displacement [m]",
                "limits.stroke_m",
                command.x,
                l.stroke_m,
            )?;
            l.check(
                "commanded velocity [m/s]",
                "limits.velocity_m_s",
                command.v,
                l.velocity_m_s,
            )?;
        }
        let kin = match self.actuator.as_mut() {
            None => command,
            Some(a) => {
                let u = Vector1::new(command.x);
                let y = a.model.output(&a.state, &u);
                a.state = a.model.advance(&a.state, &u);
                Kinematics { x: y[0], v: y[1] }
            }
        };
        let kin = match self.lag.as_mut() {
            None => kin,
            Some(l) => l.push(kin),
        };
        let fd = match self.damper.as_mut() {
            None => 0.0,
            Some(d) => {
                if let Some(prev) = self.last {
                    d.advance(prev, kin, v_prev, self.dt);
                }
                d.force(kin)
            }
        };
        self.last = Some(kin);
        let (mut fd_m, mut xm) = (fd, kin.x);
        if let Some((n, rng)) = self.noise.as_mut() {
            let e1: f64 = StandardNormal.sample(rng);
            let e2: f64 = StandardNormal.sample(rng);
            fd_m += n.force_std * e1;
            xm += n.displacement_std * e2;
        }
        if let Some(l) = &self.limits {
            l.check("damper force [N]", "limits.force_N", fd_m, l.force)?;
        }
        Ok(PlantMeasurement { fd: fd_m, xm })
    }

    /// The safe state after a stop: the damper at 0 V, the actuator commanded
    /// from `held` back to zero along a ramp at `speed` [m/s], then held at
    /// zero until it settles (|x| < 10 µm, at most 2 s more). Runs the plant
    /// model at its own rate; a hardware backend ramps its servo the same way.
    pub fn return_to_zero(&mut self, held: f64, speed: f64) -> Result<SafeReturn, Interlock> {
        let dt = self.dt;
        let step = speed * dt;
        let mut x = held;
        let mut t = 0.0;
        let mut settled = 0.0;
        let mut peak: f64 = 0.0;
        let last = loop {
            let next = if x > 0.0 {
                (x - step).max(0.0)
            } else {
                (x + step).min(0.0)
            };
            let v = (next - x) / dt;
            peak = peak.max(v.abs());
            x = next;
            let m = self.measure(Kinematics { x, v }, 0.0)?;
            t += dt;
            if x == 0.0 {
                settled += dt;
                if m.xm.abs() < 1e-5 || settled > 2.0 {
                    break m.xm;
                }
            }
        };
        Ok(SafeReturn {
            from_m: held,
            final_m: last,
            seconds: t,
            peak_speed_m_s: peak,
        })
    }

    /// The return-to-zero speed of the limits [m/s] (5 mm/s without limits).
    pub fn return_speed(&self) -> f64 {
        self.limits
            .map_or_else(default_return_speed, |l| l.return_speed_m_s)
    }

    /// Whether the damper model is present.
    pub fn has_damper(&self) -> bool {
        self.damper.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn return_to_zero_is_bounded_in_speed_and_ends_at_zero() {
        let tf = TransferFunction::purdue_avg_eq_6_2c();
        let damper =
            crate::damper::Spencer::new(crate::damper::SpencerParams::hit_table_4_1(), 2, 0.0)
                .unwrap();
        let mut p =
            SimPlant::new(Some(&tf), Some(DamperModel::Spencer(damper)), None, 2e-4).unwrap();
        // Drive it to 6 mm, then stop.
        for k in 0..10_000 {
            let x = 0.006 * (k as f64 / 10_000.0);
            p.measure(Kinematics { x, v: 0.006 / 2.0 }, 0.0).unwrap();
        }
        let r = p.return_to_zero(0.006, 0.005).unwrap();
        assert!(r.peak_speed_m_s <= 0.005 + 1e-12);
        assert!(r.final_m.abs() < 1e-5, "{r:?}");
        // 6 mm at 5 mm/s is 1.2 s, plus the actuator settling.
        assert!(r.seconds >= 1.2 && r.seconds < 2.0, "{r:?}");
    }

    #[test]
    fn interlock_trips_on_stroke_velocity_and_force() {
        let limits = Limits {
            stroke_m: 0.002,
            velocity_m_s: 0.05,
            force: 50.0,
            return_speed_m_s: 0.005,
        };
        let bare = || {
            SimPlant::new(None, None, None, 2e-4)
                .unwrap()
                .with_limits(Some(limits))
                .unwrap()
        };
        let kin = |x, v| Kinematics { x, v };
        assert!(bare().measure(kin(0.001, 0.01), 0.0).is_ok());
        assert_eq!(
            bare().measure(kin(0.003, 0.0), 0.0).unwrap_err().field,
            "limits.stroke_m"
        );
        assert_eq!(
            bare().measure(kin(0.0, -0.06), 0.0).unwrap_err().field,
            "limits.velocity_m_s"
        );
        // The damper at 1.7 V moving at 0.049 m/s pushes back with ~90 N > 50 N.
        let damper =
            crate::damper::Spencer::new(crate::damper::SpencerParams::hit_table_4_1(), 2, 1.7)
                .unwrap();
        let mut p = SimPlant::new(None, Some(DamperModel::Spencer(damper)), None, 2e-4)
            .unwrap()
            .with_limits(Some(limits))
            .unwrap();
        assert_eq!(
            p.measure(kin(0.0015, 0.049), 1.7).unwrap_err().field,
            "limits.force_N"
        );
        let negative = Limits {
            stroke_m: -1.0,
            ..limits
        };
        assert!(
            SimPlant::new(None, None, None, 1e-3)
                .unwrap()
                .with_limits(Some(negative))
                .is_err()
        );
    }
}
