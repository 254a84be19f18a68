//! The in-process simulation: the numerical substructure, the tracking
//! compensator, the simulated plant and the damper controller stepped in one
//! process, in exactly the order the distributed graph runs them, so a
//! lockstep run over Zenoh gives the same numbers.
//!
//! Step k:
//! 1. numerical: desired damper kinematics from the structure state (x1, v1);
//! 2. actuator: tracking command from the desired kinematics;
//! 3. plant: actuator moves (Eq. 6.x), the damper advances from k−1 to k with
//!    v[k−1] held (RK4), damper force fd[k] (Eq. 4.1c), sensors read;
//! 4. numerical: outputs y[k] with −fd[k] on floor 1 (Eq. 3.5, 3.7), then
//!    the ZOH step to k+1 with fd[k] and ẍg[k] held;
//! 5. damper controller: v[k] from [a1..a3, xd, fd] (Eq. 4.4).

use crate::{
    Result,
    config::{ControllerSection, ModelFile},
    control::{ClippedOptimal, DamperController, LqgDesign, Measurement, Passive},
    damper::{DamperModel, Spencer, Viscous},
    effects::{self, Effect},
    numerical::NumericalSubstructure,
    plant::{self, Interlock, SimPlant},
    structure::Structure,
    tracking::{Tracking, TrackingSpec},
};

/// One row of a run: the measurement-table channels (SPEC §5) plus velocities.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time k·dt [s].
    pub t: f64,
    /// Ground (table) absolute acceleration [m/s²].
    pub ag: f64,
    /// Floor displacements relative to the ground [m].
    pub x: [f64; 3],
    /// Floor velocities relative to the ground [m/s].
    pub v: [f64; 3],
    /// Floor absolute accelerations [m/s²].
    pub a: [f64; 3],
    /// Damper force [N] (resisting floor-1 motion).
    pub fd: f64,
    /// Damper displacement [m] (= x1).
    pub xd: f64,
    /// Damper command voltage [V].
    pub v_cmd: f64,
}

impl Sample {
    /// Column names, in the order of [`Sample::values`].
    pub const COLUMNS: [&'static str; 14] = [
        "t", "ag", "x1", "x2", "x3", "v1", "v2", "v3", "a1", "a2", "a3", "fd", "xd", "v_cmd",
    ];

    /// A recorded channel by its measurement-table name (`x1`…`a3`, `fd`, `xd`).
    pub fn channel(&self, name: &str) -> Option<f64> {
        let mut copy = *self;
        copy.channel_mut(name).map(|v| *v)
    }

    /// The recorded channel `name`, writable.
    pub fn channel_mut(&mut self, name: &str) -> Option<&mut f64> {
        Some(match name {
            "x1" => &mut self.x[0],
            "x2" => &mut self.x[1],
            "x3" => &mut self.x[2],
            "a1" => &mut self.a[0],
            "a2" => &mut self.a[1],
            "a3" => &mut self.a[2],
            "fd" => &mut self.fd,
            "xd" => &mut self.xd,
            _ => return None,
        })
    }

    pub fn values(&self) -> [f64; 14] {
        [
            self.t, self.ag, self.x[0], self.x[1], self.x[2], self.v[0], self.v[1], self.v[2],
            self.a[0], self.a[1], self.a[2], self.fd, self.xd, self.v_cmd,
        ]
    }
}

/// The parts of a run, one per node of the distributed graph.
#[derive(Debug, Clone)]
pub struct Parts {
    pub numerical: NumericalSubstructure,
    pub tracking: Tracking,
    pub plant: SimPlant,
    pub controller: DamperController,
}

impl Parts {
    /// Builds what a model file describes on an already loaded structure
    /// (the file reference is resolved by the caller).
    pub fn from_model(model: &ModelFile, structure: &Structure) -> Result<Self> {
        let dt = 1.0 / model.run.rate_hz;
        let controller = match &model.controller {
            ControllerSection::Passive { voltage_v } => DamperController::Passive(Passive {
                voltage: *voltage_v,
            }),
            ControllerSection::ClippedOptimal { v_max_v, .. } => {
                let weights = model.lqg_weights().unwrap_or_default();
                let design = LqgDesign::new(structure, &weights)?;
                DamperController::ClippedOptimal(Box::new(ClippedOptimal::new(
                    &design, *v_max_v, dt,
                )?))
            }
        };
        let structure = &effects::apply_structure(structure, &model.effects)?;
        let damper = damper_from_model(model, controller.initial_voltage())?;
        let mut actuator = model.actuator.as_ref().map_or("none", |a| a.model.as_str());
        let mut lag = None;
        for e in &model.effects {
            if let Effect::ActuatorDynamics {
                delay_s,
                gain,
                transfer_function,
            } = e
            {
                if let Some(tf) = transfer_function {
                    actuator = tf.as_str();
                }
                lag = Some((*delay_s, *gain));
            }
        }
        let mut actuator = plant::actuator_by_name(actuator)?;
        if let (Some(tf), Some(a)) = (actuator.as_mut(), &model.actuator) {
            *tf = tf.perturbed(a.perturbation, a.perturbation_seed)?;
        }
        let tracking = Tracking::new(model.tracking.as_ref().unwrap_or(&TrackingSpec::None), dt)?;
        let mut plant = SimPlant::new(actuator.as_ref(), damper, model.sensors, dt)?
            .with_limits(model.limits)?;
        if let Some((delay, gain)) = lag {
            plant = plant.with_actuator_lag(delay, gain)?;
        }
        Ok(Self {
            numerical: NumericalSubstructure::new(structure, dt)?
                .with_friction(structure, &model.effects)?,
            tracking,
            plant,
            controller,
        })
    }
}

/// The damper a model file describes, with its damper effects
/// (`damper_hysteresis`, `damper_voltage_lag`) applied; `None` for a bare
/// structure. `u0` is the initial (filtered) voltage.
pub fn damper_from_model(model: &ModelFile, u0: f64) -> Result<Option<DamperModel>> {
    let d = &model.damper;
    let mut damper = match (d.model.as_str(), d.parameters, d.viscous) {
        ("spencer", Some(p), _) => Some(DamperModel::Spencer(Spencer::new(p, d.substeps, u0)?)),
        ("viscous", _, Some(p)) => Some(DamperModel::Viscous(Viscous { params: p, u: u0 })),
        _ => None,
    };
    for e in &model.effects {
        match e {
            Effect::DamperHysteresis { parameters } => {
                damper = Some(DamperModel::Spencer(Spencer::new(
                    *parameters,
                    d.substeps,
                    u0,
                )?));
            }
            Effect::DamperVoltageLag { eta } => match damper.as_mut() {
                Some(DamperModel::Spencer(s)) => s.params.eta = *eta,
                Some(DamperModel::Viscous(v)) => v.params.eta = *eta,
                None => {
                    return Err(crate::Error::invalid(
                        "damper_voltage_lag",
                        "the model has no damper (damper.model = \"none\")",
                    ));
                }
            },
            _ => {}
        }
    }
    Ok(damper)
}

/// The whole loop in one process, in the order the distributed graph runs it.
#[derive(Debug, Clone)]
pub struct Simulation {
    parts: Parts,
    v_prev: f64,
    k: u64,
}

impl Simulation {
    /// A system at rest.
    pub fn new(parts: Parts) -> Self {
        let v_prev = parts.controller.initial_voltage();
        Self {
            parts,
            v_prev,
            k: 0,
        }
    }

    /// Builds the simulation a model file describes.
    pub fn from_model(model: &ModelFile, structure: &Structure) -> Result<Self> {
        Ok(Self::new(Parts::from_model(model, structure)?))
    }

    pub fn dt(&self) -> f64 {
        self.parts.numerical.dt()
    }

    /// Advances one step under the ground acceleration `ag` [m/s²] held over
    /// the step; returns the sample at the start of the step, or the
    /// interlock that stopped the plant.
    #[inline]
    pub fn step(&mut self, ag: f64) -> Result<Sample, Interlock> {
        let p = &mut self.parts;
        let desired = p.numerical.desired();
        let command = p.tracking.command(desired);
        let m = p.plant.measure(command, self.v_prev)?;
        p.tracking.observe(m.xm);
        let r = p.numerical.respond(m.fd, ag);
        let v_cmd = p.controller.command(&Measurement {
            accel: r.a,
            xd: m.xm,
            fd: m.fd,
        });
        self.v_prev = v_cmd;
        let sample = Sample {
            t: self.k as f64 * self.dt(),
            ag,
            x: r.x,
            v: r.v,
            a: r.a,
            fd: m.fd,
            xd: m.xm,
            v_cmd,
        };
        self.k += 1;
        Ok(sample)
    }

    /// Runs the whole record, calling `each` with every sample, until the
    /// end or an interlock.
    pub fn run(
        &mut self,
        ground_accel: &[f64],
        mut each: impl FnMut(&Sample),
    ) -> Result<(), Interlock> {
        for &ag in ground_accel {
            let s = self.step(ag)?;
            each(&s);
        }
        Ok(())
    }
}
