//! The in-process simulation of the seed's pure-simulation study (Ch. 5): the
//! 3-story structure (exact ZOH, Eq. 3.9), the Spencer damper on floor 1 and
//! the damper controller, stepped at the run rate.
//!
//! Step k, in the order a distributed run follows too:
//! 1. damper kinematics from the structure state (xd = x1, vd = v1);
//! 2. damper force fd[k] from its internal state (Eq. 4.1c);
//! 3. structure outputs y[k] with −fd[k] on floor 1 (Eq. 3.5, 3.7);
//! 4. controller command v[k] from [a1..a3, xd, fd] (Eq. 4.4);
//! 5. structure state to k+1 with fd[k] and ẍg[k] held (ZOH);
//! 6. damper state to k+1 along the structure's floor-1 motion, v[k] held.

use nalgebra::{SVector, Vector2};

use crate::{
    Result,
    control::{DamperController, Measurement},
    damper::{Damper, Kinematics, Spencer},
    state_space::Discrete,
    structure::Structure,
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

    pub fn values(&self) -> [f64; 14] {
        [
            self.t, self.ag, self.x[0], self.x[1], self.x[2], self.v[0], self.v[1], self.v[2],
            self.a[0], self.a[1], self.a[2], self.fd, self.xd, self.v_cmd,
        ]
    }
}

/// The structure + damper + controller system, ready to step.
#[derive(Debug, Clone)]
pub struct Simulation {
    structure: Discrete<6, 2, 9>,
    x: SVector<f64, 6>,
    damper: Option<Spencer>,
    controller: DamperController,
    k: u64,
}

impl Simulation {
    /// A system at rest. `damper` is `None` for the bare (uncontrolled) frame.
    pub fn new(
        structure: &Structure,
        damper: Option<Spencer>,
        controller: DamperController,
        dt: f64,
    ) -> Result<Self> {
        let ss = structure.state_space()?;
        let structure = ss.discretize(dt).map_err(|e| match e {
            crate::Error::Numerical { .. } => crate::Error::invalid(
                "structure",
                format!(
                    "the simulator models 3-story frames; this one has {} floors",
                    structure.dofs()
                ),
            ),
            other => other,
        })?;
        Ok(Self {
            structure,
            x: SVector::zeros(),
            damper,
            controller,
            k: 0,
        })
    }

    pub fn dt(&self) -> f64 {
        self.structure.dt
    }

    #[inline]
    fn kinematics(&self) -> Kinematics {
        Kinematics {
            x: self.x[0],
            v: self.x[3],
        }
    }

    /// Advances one step under the ground acceleration `ag` [m/s²] held over
    /// the step; returns the sample at the start of the step.
    #[inline]
    pub fn step(&mut self, ag: f64) -> Sample {
        let kin = self.kinematics();
        let fd = self.damper.as_ref().map_or(0.0, |d| d.force(kin));
        let u = Vector2::new(-fd, ag);
        let y = self.structure.output(&self.x, &u);
        let accel = [y[6], y[7], y[8]];
        let v_cmd = self.controller.command(&Measurement {
            accel,
            xd: kin.x,
            fd,
        });
        let sample = Sample {
            t: self.k as f64 * self.structure.dt,
            ag,
            x: [y[0], y[1], y[2]],
            v: [y[3], y[4], y[5]],
            a: accel,
            fd,
            xd: kin.x,
            v_cmd,
        };
        self.x = self.structure.advance(&self.x, &u);
        let next = self.kinematics();
        let dt = self.structure.dt;
        if let Some(d) = self.damper.as_mut() {
            d.advance(kin, next, v_cmd, dt);
        }
        self.k += 1;
        sample
    }

    /// Runs the whole record, calling `each` with every sample.
    pub fn run(&mut self, ground_accel: &[f64], mut each: impl FnMut(&Sample)) {
        for &ag in ground_accel {
            let s = self.step(ag);
            each(&s);
        }
    }
}

impl Simulation {
    /// Builds the simulation a model file describes, on an already loaded
    /// structure (the file reference is resolved by the caller).
    pub fn from_model(model: &crate::config::ModelFile, structure: &Structure) -> Result<Self> {
        use crate::config::ControllerSection;
        use crate::control::{ClippedOptimal, LqgDesign, Passive};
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
        let damper = match (model.damper.model.as_str(), model.damper.parameters) {
            ("spencer", Some(p)) => Some(Spencer::new(
                p,
                model.damper.substeps,
                controller.initial_voltage(),
            )?),
            _ => None,
        };
        Self::new(structure, damper, controller, dt)
    }
}
