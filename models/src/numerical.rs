//! The numerical substructure as the `numerical` node runs it: the structure
//! model, exact ZOH (Eq. 3.9), stepping on the measured damper force.

use nalgebra::{SVector, Vector2};

use crate::{Error, Result, damper::Kinematics, state_space::Discrete, structure::Structure};

/// Floor responses at one step (Eq. 3.5, 3.7 outputs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Response {
    /// Displacements relative to the ground [m].
    pub x: [f64; 3],
    /// Velocities relative to the ground [m/s].
    pub v: [f64; 3],
    /// Absolute accelerations [m/s²].
    pub a: [f64; 3],
}

/// The 3-story frame integrated step by step.
#[derive(Debug, Clone)]
pub struct NumericalSubstructure {
    model: Discrete<6, 2, 9>,
    x: SVector<f64, 6>,
}

impl NumericalSubstructure {
    /// At rest, discretized at `dt`.
    pub fn new(structure: &Structure, dt: f64) -> Result<Self> {
        let model = structure
            .state_space()?
            .discretize(dt)
            .map_err(|e| match e {
                Error::Numerical { .. } => Error::invalid(
                    "structure",
                    format!(
                        "the simulator models 3-story frames; this one has {} floors",
                        structure.dofs()
                    ),
                ),
                other => other,
            })?;
        Ok(Self {
            model,
            x: SVector::zeros(),
        })
    }

    pub fn dt(&self) -> f64 {
        self.model.dt
    }

    /// The damper (floor-1) displacement and velocity the physical side must
    /// impose at this step: states, so known before the force is.
    #[inline]
    pub fn desired(&self) -> Kinematics {
        Kinematics {
            x: self.x[0],
            v: self.x[3],
        }
    }

    /// Outputs at this step with the measured damper force `fd` (acting as
    /// −fd on floor 1) and ground acceleration `ag`, then the ZOH step to the
    /// next sample with both held.
    #[inline]
    pub fn respond(&mut self, fd: f64, ag: f64) -> Response {
        let u = Vector2::new(-fd, ag);
        let y = self.model.output(&self.x, &u);
        self.x = self.model.advance(&self.x, &u);
        Response {
            x: [y[0], y[1], y[2]],
            v: [y[3], y[4], y[5]],
            a: [y[6], y[7], y[8]],
        }
    }
}
