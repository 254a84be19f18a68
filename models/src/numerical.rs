//! The numerical substructure as the `numerical` node runs it: the structure
//! model, exact ZOH (Eq. 3.9), stepping on the measured damper force.

use nalgebra::{SVector, Vector2};

use crate::effects::Effect;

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
    friction: Vec<Friction>,
}

/// Coulomb friction at a floor (the `friction` effect), explicit: the force
/// from the velocity at step k is held over the step through its own ZOH
/// input column.
#[derive(Debug, Clone)]
struct Friction {
    /// 0-based floor.
    floor: usize,
    force: f64,
    smoothing: f64,
    b: SVector<f64, 6>,
    d: SVector<f64, 9>,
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
            friction: Vec::new(),
        })
    }

    /// Adds the `friction` effects of `effects` (others are ignored here).
    /// The explicit force update is stable while dt·F/(v_s·m) < 1; a
    /// smoothing velocity below that is an error.
    pub fn with_friction(mut self, structure: &Structure, effects: &[Effect]) -> Result<Self> {
        for e in effects {
            if let Effect::Friction {
                floor,
                force_n,
                smoothing_m_s,
            } = *e
            {
                let i = floor - 1;
                let ss = structure.state_space_with_force_at(i)?;
                let d: Discrete<6, 2, 9> = ss.discretize(self.dt())?;
                let stiffness = self.dt() * force_n / (smoothing_m_s * structure.m[(i, i)]);
                if stiffness >= 1.0 {
                    return Err(Error::invalid(
                        "friction.smoothing_m_s",
                        format!(
                            "{smoothing_m_s} m/s is too sharp for dt = {} s (dt·F/(v_s·m) = {stiffness:.2} ≥ 1); use at least {:.2e} m/s",
                            self.dt(),
                            self.dt() * force_n / structure.m[(i, i)]
                        ),
                    ));
                }
                self.friction.push(Friction {
                    floor: i,
                    force: force_n,
                    smoothing: smoothing_m_s,
                    b: d.b.column(0).into_owned(),
                    d: d.d.column(0).into_owned(),
                });
            }
        }
        Ok(self)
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
        let (mut y, mut next) = self.model.output_and_advance(&self.x, &u);
        for f in &self.friction {
            let force = -f.force * (self.x[3 + f.floor] / f.smoothing).tanh();
            y += f.d * force;
            next += f.b * force;
        }
        self.x = next;
        Response {
            x: [y[0], y[1], y[2]],
            v: [y[3], y[4], y[5]],
            a: [y[6], y[7], y[8]],
        }
    }
}
