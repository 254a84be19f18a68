//! The numerical substructure as the `numerical` node runs it: the structure
//! model, exact ZOH (Eq. 3.9), stepping on the measured damper force.
//!
//! The frame has 3 floors; `appendage` effects add coupled DOFs after them
//! (up to [`MAX_APPENDAGES`]), integrated with the frame in the same exact
//! ZOH step. The state dimension is a const generic, so each size is its own
//! monomorphized, allocation-free step.

use nalgebra::{SVector, Vector2};

use crate::effects::Effect;

use crate::{Error, Result, damper::Kinematics, state_space::Discrete, structure::Structure};

/// The floors the substructure reports.
pub const FLOORS: usize = 3;

/// Appended DOFs (`appendage` effects) the substructure integrates.
pub const MAX_APPENDAGES: usize = 3;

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

/// The 3-story frame (with its appendages) integrated step by step.
#[derive(Debug, Clone)]
pub struct NumericalSubstructure {
    frame: Frame,
}

/// The discretized model by its number of DOFs (states S = 2n, outputs
/// P = 3n: [q; q̇; q̈ + ẍg]).
#[derive(Debug, Clone)]
enum Frame {
    Dof3(Core<6, 9>),
    Dof4(Core<8, 12>),
    Dof5(Core<10, 15>),
    Dof6(Core<12, 18>),
}

/// `$body` with `$c` bound to the frame's core, whatever its size.
macro_rules! each {
    ($frame:expr, $c:ident => $body:expr) => {
        match $frame {
            Frame::Dof3($c) => $body,
            Frame::Dof4($c) => $body,
            Frame::Dof5($c) => $body,
            Frame::Dof6($c) => $body,
        }
    };
}

#[derive(Debug, Clone)]
struct Core<const S: usize, const P: usize> {
    model: Discrete<S, 2, P>,
    x: SVector<f64, S>,
    friction: Vec<Friction<S, P>>,
}

/// Coulomb friction at a floor (the `friction` effect), explicit: the force
/// from the velocity at step k is held over the step through its own ZOH
/// input column.
#[derive(Debug, Clone)]
struct Friction<const S: usize, const P: usize> {
    /// 0-based floor.
    floor: usize,
    force: f64,
    smoothing: f64,
    b: SVector<f64, S>,
    d: SVector<f64, P>,
}

impl<const S: usize, const P: usize> Core<S, P> {
    fn new(structure: &Structure, dt: f64) -> Result<Self> {
        Ok(Self {
            model: structure.state_space()?.discretize(dt)?,
            x: SVector::zeros(),
            friction: Vec::new(),
        })
    }

    fn add_friction(
        &mut self,
        structure: &Structure,
        floor: usize,
        force: f64,
        smoothing: f64,
    ) -> Result<()> {
        let d: Discrete<S, 2, P> = structure
            .state_space_with_force_at(floor)?
            .discretize(self.model.dt)?;
        self.friction.push(Friction {
            floor,
            force,
            smoothing,
            b: d.b.column(0).into_owned(),
            d: d.d.column(0).into_owned(),
        });
        Ok(())
    }

    #[inline]
    fn desired(&self) -> Kinematics {
        Kinematics {
            x: self.x[0],
            v: self.x[S / 2],
        }
    }

    #[inline]
    fn respond(&mut self, fd: f64, ag: f64) -> Response {
        let n = S / 2;
        let u = Vector2::new(-fd, ag);
        let (mut y, mut next) = self.model.output_and_advance(&self.x, &u);
        for f in &self.friction {
            let force = -f.force * (self.x[n + f.floor] / f.smoothing).tanh();
            y += f.d * force;
            next += f.b * force;
        }
        self.x = next;
        Response {
            x: [y[0], y[1], y[2]],
            v: [y[n], y[n + 1], y[n + 2]],
            a: [y[2 * n], y[2 * n + 1], y[2 * n + 2]],
        }
    }
}

impl NumericalSubstructure {
    /// At rest, discretized at `dt`. `structure` is the 3-story frame with
    /// `appended` DOFs after its floors (`effects::apply_structure` appends
    /// one per `appendage` effect).
    pub fn new(structure: &Structure, dt: f64, appended: usize) -> Result<Self> {
        let n = structure.dofs();
        if n != FLOORS + appended || appended > MAX_APPENDAGES {
            return Err(Error::invalid(
                "structure",
                format!(
                    "the simulator models 3-story frames with up to {MAX_APPENDAGES} appendages; this one has {} floors",
                    n - appended.min(n)
                ),
            ));
        }
        let frame = match n {
            3 => Frame::Dof3(Core::new(structure, dt)?),
            4 => Frame::Dof4(Core::new(structure, dt)?),
            5 => Frame::Dof5(Core::new(structure, dt)?),
            _ => Frame::Dof6(Core::new(structure, dt)?),
        };
        Ok(Self { frame })
    }

    /// Adds the `friction` effects of `effects` (others are ignored here).
    /// The explicit force update is stable while dt·F/(v_s·m) < 1; a
    /// smoothing velocity below that is an error.
    pub fn with_friction(mut self, structure: &Structure, effects: &[Effect]) -> Result<Self> {
        let dt = self.dt();
        for e in effects {
            if let Effect::Friction {
                floor,
                force_n,
                smoothing_m_s,
            } = *e
            {
                let i = floor - 1;
                let stiffness = dt * force_n / (smoothing_m_s * structure.m[(i, i)]);
                if stiffness >= 1.0 {
                    return Err(Error::invalid(
                        "friction.smoothing_m_s",
                        format!(
                            "{smoothing_m_s} m/s is too sharp for dt = {dt} s (dt·F/(v_s·m) = {stiffness:.2} ≥ 1); use at least {:.2e} m/s",
                            dt * force_n / structure.m[(i, i)]
                        ),
                    ));
                }
                each!(&mut self.frame, c => c.add_friction(structure, i, force_n, smoothing_m_s))?;
            }
        }
        Ok(self)
    }

    pub fn dt(&self) -> f64 {
        each!(&self.frame, c => c.model.dt)
    }

    /// The damper (floor-1) displacement and velocity the physical side must
    /// impose at this step: states, so known before the force is.
    #[inline]
    pub fn desired(&self) -> Kinematics {
        each!(&self.frame, c => c.desired())
    }

    /// Outputs at this step with the measured damper force `fd` (acting as
    /// −fd on floor 1) and ground acceleration `ag`, then the ZOH step to the
    /// next sample with both held.
    #[inline]
    pub fn respond(&mut self, fd: f64, ag: f64) -> Response {
        each!(&mut self.frame, c => c.respond(fd, ag))
    }
}
