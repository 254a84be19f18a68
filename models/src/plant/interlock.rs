//! The interlocks around any plant backend: the `[limits]` of a model file
//! checked on every command and every measurement, and the return to zero
//! after a stop. A command beyond a limit is not applied: the plant holds
//! its last position, the damper is switched off and the run aborts.

use serde::Deserialize;

use super::{PlantBackend, PlantFault, PlantMeasurement, Trial};
use crate::{Error, Result, damper::Kinematics};

/// Interlock limits of the physical side (`[limits]` in a model file): the
/// seed's hardware has a shake-table stroke of ±75 mm with the damper
/// fixture, a Purdue actuator of ±5000 N, a load cell of ±9000 N and a HIT
/// load frame that saturates at ±90 mm/s.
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

/// The return speed without `[limits]` [m/s].
fn default_return_speed() -> f64 {
    0.005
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

    /// The command is within the stroke and velocity limits.
    pub fn check_command(&self, c: Kinematics) -> Result<(), Interlock> {
        self.check(
            "commanded displacement [m]",
            "limits.stroke_m",
            c.x,
            self.stroke_m,
        )?;
        self.check(
            "commanded velocity [m/s]",
            "limits.velocity_m_s",
            c.v,
            self.velocity_m_s,
        )
    }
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

/// A backend with the interlocks around it.
#[derive(Debug, Clone)]
pub struct Interlocked<B> {
    backend: B,
    limits: Option<Limits>,
    /// The step of the loop [s].
    dt: f64,
}

impl<B: PlantBackend> Interlocked<B> {
    /// `backend` behind `limits` (none: no interlock), stepped every `dt` s.
    pub fn new(backend: B, limits: Option<Limits>, dt: f64) -> Result<Self> {
        if let Some(l) = &limits {
            l.validate()?;
        }
        Ok(Self {
            backend,
            limits,
            dt,
        })
    }

    /// One step: checks the command against the stroke and velocity limits
    /// (a command beyond them is not applied), runs the trial, reads the
    /// sensors and checks the measured force.
    #[inline]
    pub fn step(&mut self, trial: Trial) -> Result<PlantMeasurement, PlantFault> {
        if let Some(l) = &self.limits {
            l.check_command(trial.actuator)?;
        }
        self.backend.set_trial(trial)?;
        let m = self.backend.daq_response()?;
        if let Some(l) = &self.limits {
            l.check("damper force [N]", "limits.force_N", m.fd, l.force)?;
        }
        Ok(m)
    }

    /// The safe state after a stop: the damper at 0, the actuator commanded
    /// from `held` back to zero along a ramp at the limits' return speed,
    /// then held at zero until it settles (|x| < 10 µm, at most 2 s more),
    /// each step through the interlocks; then the backend's own safe state.
    pub fn return_to_zero(&mut self, held: f64) -> Result<SafeReturn, PlantFault> {
        self.backend.begin_safe_state();
        let ramp = self.ramp_to_zero(held);
        let safe = self.backend.safe_state();
        let r = ramp?;
        safe?;
        Ok(r)
    }

    fn ramp_to_zero(&mut self, held: f64) -> Result<SafeReturn, PlantFault> {
        let dt = self.dt;
        let step = self.return_speed() * dt;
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
            let m = self.step(Trial {
                actuator: Kinematics { x, v },
                damper_command: 0.0,
            })?;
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

    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The backend without its interlocks (the target emulator's specimen).
    pub fn into_backend(self) -> B {
        self.backend
    }

    /// The same interlocks around `backend` (a hardware backend in place of
    /// the simulated one).
    pub fn with_backend<C: PlantBackend>(self, backend: C) -> Interlocked<C> {
        Interlocked {
            backend,
            limits: self.limits,
            dt: self.dt,
        }
    }

    /// The limits it checks.
    pub fn limits(&self) -> Option<&Limits> {
        self.limits.as_ref()
    }

    /// The same interlocks around the backend behind a trait object, so a
    /// node can hold any backend.
    pub fn boxed(self) -> Interlocked<Box<dyn PlantBackend>>
    where
        B: 'static,
    {
        Interlocked {
            backend: Box::new(self.backend),
            limits: self.limits,
            dt: self.dt,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        actuator::TransferFunction,
        damper::{DamperModel, Spencer, SpencerParams},
        plant::SimPlant,
    };

    #[test]
    fn return_to_zero_is_bounded_in_speed_and_ends_at_zero() {
        let tf = TransferFunction::purdue_avg_eq_6_2c();
        let damper = Spencer::new(SpencerParams::hit_table_4_1(), 2, 0.0).unwrap();
        let sim = SimPlant::new(Some(&tf), Some(DamperModel::Spencer(damper)), None, 2e-4).unwrap();
        let mut p = Interlocked::new(sim, None, 2e-4).unwrap();
        // Drive it to 6 mm, then stop.
        for k in 0..10_000 {
            let x = 0.006 * (k as f64 / 10_000.0);
            p.step(Trial {
                actuator: Kinematics { x, v: 0.006 / 2.0 },
                damper_command: 0.0,
            })
            .unwrap();
        }
        assert_eq!(p.return_speed(), 0.005);
        let r = p.return_to_zero(0.006).unwrap();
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
            Interlocked::new(
                SimPlant::new(None, None, None, 2e-4).unwrap(),
                Some(limits),
                2e-4,
            )
            .unwrap()
        };
        let trial = |x, v, u| Trial {
            actuator: Kinematics { x, v },
            damper_command: u,
        };
        let field = |r: Result<PlantMeasurement, PlantFault>| match r {
            Err(PlantFault::Interlock(i)) => i.field,
            other => panic!("no interlock: {other:?}"),
        };
        assert!(bare().step(trial(0.001, 0.01, 0.0)).is_ok());
        assert_eq!(
            field(bare().step(trial(0.003, 0.0, 0.0))),
            "limits.stroke_m"
        );
        assert_eq!(
            field(bare().step(trial(0.0, -0.06, 0.0))),
            "limits.velocity_m_s"
        );
        // The damper at 1.7 V moving at 0.049 m/s pushes back with ~90 N > 50 N.
        let damper = Spencer::new(SpencerParams::hit_table_4_1(), 2, 1.7).unwrap();
        let sim = SimPlant::new(None, Some(DamperModel::Spencer(damper)), None, 2e-4).unwrap();
        let mut p = Interlocked::new(sim, Some(limits), 2e-4).unwrap();
        assert_eq!(field(p.step(trial(0.0015, 0.049, 1.7))), "limits.force_N");
        let negative = Limits {
            stroke_m: -1.0,
            ..limits
        };
        assert!(
            Interlocked::new(
                SimPlant::new(None, None, None, 1e-3).unwrap(),
                Some(negative),
                1e-3
            )
            .is_err()
        );
    }
}
