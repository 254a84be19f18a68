//! The physical substructure, simulated (the `plant` node's `sim` backend):
//! the servo-hydraulic actuator (Eq. 6.1/6.2) moving the MR damper
//! (Eq. 4.1–4.2), measured by an LVDT and a load cell with seeded noise.
//! The physics and the sensors are apart: a trial moves the specimen, the
//! DAQ reads it.

use nalgebra::{DMatrix, SVector, Vector1};
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::Deserialize;

use super::{PlantBackend, PlantFault, PlantMeasurement, Trial};
use crate::{
    Error, Result,
    actuator::TransferFunction,
    damper::{Damper, DamperModel, Kinematics},
    plant::csi::CsiPlant,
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

/// The LVDT and the load cell: the true force and displacement plus their
/// seeded noise.
#[derive(Debug, Clone)]
struct Sensors {
    noise: Option<(SensorNoise, Pcg64Mcg)>,
}

impl Sensors {
    #[inline]
    fn read(&mut self, fd: f64, x: f64) -> PlantMeasurement {
        let (mut fd_m, mut xm) = (fd, x);
        if let Some((n, rng)) = self.noise.as_mut() {
            let e1: f64 = StandardNormal.sample(rng);
            let e2: f64 = StandardNormal.sample(rng);
            fd_m += n.force_std * e1;
            xm += n.displacement_std * e2;
        }
        PlantMeasurement { fd: fd_m, xm }
    }
}

/// The simulated physical substructure: the actuator's transfer function
/// (and the `actuator_dynamics` lag) moving the damper, and its sensors.
#[derive(Debug, Clone)]
pub struct SimPlant {
    actuator: Option<Actuator>,
    /// The benchmark's actuator with CSI and its linear specimen, in
    /// place of the actuator and damper.
    csi: Option<CsiPlant>,
    damper: Option<DamperModel>,
    lag: Option<ActuatorLag>,
    sensors: Sensors,
    /// The damper's kinematics at the last step.
    last: Option<Kinematics>,
    /// The true force and displacement after the last trial.
    response: (f64, f64),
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
                if !(2..=5).contains(&tf.den.len()) {
                    return Err(Error::invalid(
                        "actuator.model",
                        format!(
                            "the plant takes actuator models of order 1 to 4 (Eq. 6.1, 6.2 are 4th), got order {}",
                            tf.den.len() - 1
                        ),
                    ));
                }
                let ss = tf.state_space()?.padded(4)?;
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
            csi: None,
            damper,
            lag: None,
            sensors: Sensors {
                noise: noise.map(|n| (n, Pcg64Mcg::seed_from_u64(n.seed))),
            },
            last: None,
            response: (0.0, 0.0),
            dt,
        })
    }

    /// The benchmark's plant (actuator with CSI and a linear specimen) read
    /// by the sensors `noise`. Its reading after a trial is at the end of
    /// the step: the command in force over the step has moved the specimen.
    pub fn csi(plant: CsiPlant, noise: Option<SensorNoise>, dt: f64) -> Result<Self> {
        let mut s = Self::new(None, None, noise, dt)?;
        s.csi = Some(plant);
        Ok(s)
    }

    /// Whether the reading after a trial is at the end of the step (the CSI
    /// plant) rather than at its start (the actuator and damper, whose
    /// force at step k is that of the kinematics at k).
    pub fn reads_at_end_of_step(&self) -> bool {
        self.csi.is_some()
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

    /// One step without interlocks: the trial, then the sensors.
    #[inline]
    pub fn measure(&mut self, trial: Trial) -> PlantMeasurement {
        self.apply(trial);
        self.read()
    }

    /// The actuator receives the command (held over the step), and the
    /// damper is advanced to this step's kinematics with the command in
    /// force, to the damper force of this step (Eq. 4.1c).
    #[inline]
    fn apply(&mut self, trial: Trial) {
        let command = trial.actuator;
        if let Some(p) = self.csi.as_mut() {
            let (x, f) = p.step(command.x);
            self.response = (f, x);
            return;
        }
        let kin = match self.actuator.as_mut() {
            None => command,
            Some(a) => {
                let u = Vector1::new(command.x);
                let (y, next) = a.model.output_and_advance(&a.state, &u);
                a.state = next;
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
                    d.advance(prev, kin, trial.damper_command, self.dt);
                }
                d.force(kin)
            }
        };
        self.last = Some(kin);
        self.response = (fd, kin.x);
    }

    #[inline]
    fn read(&mut self) -> PlantMeasurement {
        let (fd, x) = self.response;
        self.sensors.read(fd, x)
    }
}

impl PlantBackend for SimPlant {
    #[inline]
    fn set_trial(&mut self, trial: Trial) -> Result<(), PlantFault> {
        self.apply(trial);
        Ok(())
    }

    #[inline]
    fn daq_response(&mut self) -> Result<PlantMeasurement, PlantFault> {
        Ok(self.read())
    }

    fn describe(&self) -> String {
        "sim".to_string()
    }
}
