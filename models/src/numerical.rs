//! The numerical substructure as the `numerical` node runs it: the structure
//! model, exact ZOH (Eq. 3.9), stepping on the measured forces of its
//! physical substructures, each across its own story (the seed's damper
//! across story 1, Eq. 3.1's P; further ones through their own ZOH input
//! columns, exact alike).
//!
//! The frame has any number of floors; `appendage` effects add coupled DOFs
//! after them (up to [`MAX_APPENDAGES`]), integrated with the frame in the
//! same exact ZOH step, up to [`MAX_DOFS`] in all. The state dimension is a
//! const generic, so each size is its own monomorphized, allocation-free
//! step.

use nalgebra::{SVector, Vector2};

use crate::effects::{
    Effect,
    restoring::{ForceTerm, drift, story_force},
};

use crate::{
    Error, Result, damper::Kinematics, sample::Floors, state_space::Discrete, structure::Structure,
};

/// Appended DOFs (`appendage` effects) the substructure integrates.
pub const MAX_APPENDAGES: usize = 3;

/// DOFs in all, floors and appendages ([`crate::sample::MAX_FLOORS`]).
pub const MAX_DOFS: usize = crate::sample::MAX_FLOORS;

/// Floor responses at one step (Eq. 3.5, 3.7 outputs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Response {
    /// Displacements relative to the ground [m].
    pub x: Floors,
    /// Velocities relative to the ground [m/s].
    pub v: Floors,
    /// Absolute accelerations [m/s²].
    pub a: Floors,
}

/// The frame (with its appendages) integrated step by step.
#[derive(Debug, Clone)]
pub struct NumericalSubstructure {
    frame: Frame,
    /// The floors it reports (the DOFs before the appended ones).
    floors: usize,
    /// Per physical substructure, the measured forces still to be used,
    /// oldest first, as many as the force-feedback delay's steps (none
    /// without one).
    forces: Vec<std::collections::VecDeque<f64>>,
    /// Whether there is a force-feedback delay.
    delayed: bool,
}

/// The discretized model by its number of DOFs (states S = 2n, outputs
/// P = 3n: [q; q̇; q̈ + ẍg]), boxed once at construction (the sizes differ
/// by kilobytes).
#[derive(Debug, Clone)]
enum Frame {
    Dof1(Box<Core<2, 3>>),
    Dof2(Box<Core<4, 6>>),
    Dof3(Box<Core<6, 9>>),
    Dof4(Box<Core<8, 12>>),
    Dof5(Box<Core<10, 15>>),
    Dof6(Box<Core<12, 18>>),
    Dof7(Box<Core<14, 21>>),
    Dof8(Box<Core<16, 24>>),
}

/// `$body` with `$c` bound to the frame's core, whatever its size.
macro_rules! each {
    ($frame:expr, $c:ident => $body:expr) => {
        match $frame {
            Frame::Dof1($c) => $body,
            Frame::Dof2($c) => $body,
            Frame::Dof3($c) => $body,
            Frame::Dof4($c) => $body,
            Frame::Dof5($c) => $body,
            Frame::Dof6($c) => $body,
            Frame::Dof7($c) => $body,
            Frame::Dof8($c) => $body,
        }
    };
}

#[derive(Debug, Clone)]
struct Core<const S: usize, const P: usize> {
    /// Inputs [−f₁ along the first substructure's P, ẍg].
    model: Discrete<S, 2, P>,
    x: SVector<f64, S>,
    /// Each physical substructure's displacement and velocity selectors.
    selectors: Vec<Selector<S>>,
    /// The ZOH input columns of the substructures after the first.
    others: Vec<(SVector<f64, S>, SVector<f64, P>)>,
    explicit: Vec<Explicit<S, P>>,
}

/// Which combination of the state a physical substructure's motion is.
#[derive(Debug, Clone)]
enum Selector<const S: usize> {
    /// Story 1: the first floor's displacement and velocity (the seed's
    /// damper; the hot loop's case).
    First,
    /// Pᵀq and Pᵀq̇, as rows over the state.
    Rows(Box<(SVector<f64, S>, SVector<f64, S>)>),
}

/// A nonlinear force from the state at step k, held over the step through
/// its own ZOH input column (explicit): `friction` at a floor and
/// `story_restoring_force` across a story.
#[derive(Debug, Clone)]
struct Explicit<const S: usize, const P: usize> {
    law: Law,
    b: SVector<f64, S>,
    d: SVector<f64, P>,
    /// The force at the previous step (for the story law's extrapolation).
    last: Option<f64>,
}

#[derive(Debug, Clone)]
enum Law {
    /// F = −F_c·tanh(v_i/v_s) on 0-based floor i.
    Friction {
        floor: usize,
        force: f64,
        smoothing: f64,
    },
    /// F = Σ c·φ(d, v) of 0-based story s's drift, −F on floor s and +F on
    /// floor s − 1; the input column is e_{s−1} − e_s.
    Story { story: usize, terms: Vec<ForceTerm> },
}

impl Law {
    #[inline]
    fn force<const S: usize>(&self, x: &SVector<f64, S>) -> f64 {
        let n = S / 2;
        match self {
            Law::Friction {
                floor,
                force,
                smoothing,
            } => -force * (x[n + floor] / smoothing).tanh(),
            Law::Story { story, terms } => {
                let (q, qd) = x.as_slice().split_at(n);
                let (d, v) = drift(*story, q, qd);
                story_force(terms, d, v)
            }
        }
    }
}

impl<const S: usize, const P: usize> Core<S, P> {
    fn new(structure: &Structure, dt: f64, stories: &[usize]) -> Result<Self> {
        let n = S / 2;
        let inputs = stories
            .iter()
            .map(|s| structure.story_input(*s))
            .collect::<Result<Vec<_>>>()?;
        let first = inputs.first().ok_or_else(|| {
            Error::invalid(
                "substructures",
                "the numerical substructure couples at least one",
            )
        })?;
        let model: Discrete<S, 2, P> = structure.state_space_with_input(first)?.discretize(dt)?;
        let selectors = stories
            .iter()
            .zip(&inputs)
            .map(|(s, p)| {
                if *s == 1 {
                    return Selector::First;
                }
                let (mut x, mut v) = (SVector::zeros(), SVector::zeros());
                for i in 0..n {
                    x[i] = p[i];
                    v[n + i] = p[i];
                }
                Selector::Rows(Box::new((x, v)))
            })
            .collect();
        let mut core = Self {
            model,
            x: SVector::zeros(),
            selectors,
            others: Vec::new(),
            explicit: Vec::new(),
        };
        for p in &inputs[1..] {
            let c = core.columns_of(structure, p)?;
            core.others.push(c);
        }
        Ok(core)
    }

    /// The ZOH input columns (B, D) of a unit force distributed by `p`.
    fn columns_of(
        &self,
        structure: &Structure,
        p: &nalgebra::DVector<f64>,
    ) -> Result<(SVector<f64, S>, SVector<f64, P>)> {
        let d: Discrete<S, 2, P> = structure
            .state_space_with_input(p)?
            .discretize(self.model.dt)?;
        Ok((d.b.column(0).into_owned(), d.d.column(0).into_owned()))
    }

    /// The ZOH input columns (B, D) of a unit force on 0-based `floor`.
    fn columns(
        &self,
        structure: &Structure,
        floor: usize,
    ) -> Result<(SVector<f64, S>, SVector<f64, P>)> {
        let mut p = nalgebra::DVector::zeros(S / 2);
        p[floor] = 1.0;
        self.columns_of(structure, &p)
    }

    fn add(&mut self, structure: &Structure, law: Law) -> Result<()> {
        let (b, d) = match &law {
            Law::Friction { floor, .. } => self.columns(structure, *floor)?,
            Law::Story { story, .. } => {
                let (mut b, mut d) = self.columns(structure, *story)?;
                b = -b;
                d = -d;
                if *story > 0 {
                    let (b1, d1) = self.columns(structure, story - 1)?;
                    b += b1;
                    d += d1;
                }
                (b, d)
            }
        };
        self.explicit.push(Explicit {
            law,
            b,
            d,
            last: None,
        });
        Ok(())
    }

    #[inline]
    fn desired(&self, i: usize) -> Kinematics {
        match &self.selectors[i] {
            Selector::First => Kinematics {
                x: self.x[0],
                v: self.x[S / 2],
            },
            Selector::Rows(r) => Kinematics {
                x: r.0.dot(&self.x),
                v: r.1.dot(&self.x),
            },
        }
    }

    #[inline]
    fn respond(&mut self, forces: &[f64], ag: f64, floors: usize, out: [&mut Floors; 3]) {
        let n = S / 2;
        let u = Vector2::new(-forces.first().copied().unwrap_or(0.0), ag);
        let (mut y, mut next) = self.model.output_and_advance(&self.x, &u);
        for ((b, d), f) in self.others.iter().zip(forces.get(1..).unwrap_or_default()) {
            y -= d * *f;
            next -= b * *f;
        }
        for e in &mut self.explicit {
            let now = e.law.force(&self.x);
            // The output sees the force of this instant; the step holds
            // its mean over the step. A story law is smooth: its mean is
            // extrapolated to second order (Adams–Bashforth, (3F_k −
            // F_{k−1})/2), which removes the half-step lag of holding F_k
            // that a stiff story spring would otherwise feel. Friction's
            // tanh is too sharp to extrapolate: held.
            let held = match (&e.law, e.last) {
                (Law::Story { .. }, Some(prev)) => 1.5 * now - 0.5 * prev,
                _ => now,
            };
            e.last = Some(now);
            y += e.d * now;
            next += e.b * held;
        }
        self.x = next;
        let [x, v, a] = out;
        x.set_from_fn(floors, |i| y[i]);
        v.set_from_fn(floors, |i| y[n + i]);
        a.set_from_fn(floors, |i| y[2 * n + i]);
    }
}

impl NumericalSubstructure {
    /// At rest, discretized at `dt`, with one physical substructure across
    /// story 1 (the seed's damper). `structure` is the frame with
    /// `appended` DOFs after its floors (`effects::apply_structure` appends
    /// one per `appendage` effect).
    pub fn new(structure: &Structure, dt: f64, appended: usize) -> Result<Self> {
        Self::coupled(structure, dt, appended, &[1])
    }

    /// As [`Self::new`] with a physical substructure across each of
    /// `stories` (1-based), in that order: the forces of
    /// [`Self::respond`] and the kinematics of [`Self::desired`] are theirs.
    pub fn coupled(
        structure: &Structure,
        dt: f64,
        appended: usize,
        stories: &[usize],
    ) -> Result<Self> {
        let n = structure.dofs();
        if appended > MAX_APPENDAGES || n <= appended || n > MAX_DOFS {
            return Err(Error::invalid(
                "structure",
                format!(
                    "the simulator models frames of 1 to {MAX_DOFS} DOFs with up to {MAX_APPENDAGES} appendages; this one has {n} DOFs, {appended} appended"
                ),
            ));
        }
        if let Some(s) = stories.iter().find(|s| **s == 0 || **s > n - appended) {
            return Err(Error::invalid(
                "story",
                format!(
                    "a physical substructure across story {s}: the frame has stories 1 to {}",
                    n - appended
                ),
            ));
        }
        let frame = match n {
            1 => Frame::Dof1(Box::new(Core::new(structure, dt, stories)?)),
            2 => Frame::Dof2(Box::new(Core::new(structure, dt, stories)?)),
            3 => Frame::Dof3(Box::new(Core::new(structure, dt, stories)?)),
            4 => Frame::Dof4(Box::new(Core::new(structure, dt, stories)?)),
            5 => Frame::Dof5(Box::new(Core::new(structure, dt, stories)?)),
            6 => Frame::Dof6(Box::new(Core::new(structure, dt, stories)?)),
            7 => Frame::Dof7(Box::new(Core::new(structure, dt, stories)?)),
            _ => Frame::Dof8(Box::new(Core::new(structure, dt, stories)?)),
        };
        Ok(Self {
            frame,
            floors: n - appended,
            forces: vec![std::collections::VecDeque::new(); stories.len()],
            delayed: false,
        })
    }

    /// The step uses the measured force received `steps` steps before the
    /// newest (zero before the run has that many): a force-feedback delay,
    /// the RTHS benchmark's one sample. At rest before the first force.
    pub fn with_force_delay(mut self, steps: usize) -> Self {
        for f in &mut self.forces {
            *f = std::iter::repeat_n(0.0, steps).collect();
        }
        self.delayed = steps > 0;
        self
    }

    /// Adds the `friction` and `story_restoring_force` effects of `effects`
    /// (others are ignored here). The explicit friction update is stable
    /// while dt·F/(v_s·m) < 1; a smoothing velocity below that is an error.
    pub fn with_explicit_forces(
        mut self,
        structure: &Structure,
        effects: &[Effect],
    ) -> Result<Self> {
        let dt = self.dt();
        for e in effects {
            if let Effect::StoryRestoringForce { story, terms } = e {
                let law = Law::Story {
                    story: story - 1,
                    terms: terms.clone(),
                };
                each!(&mut self.frame, c => c.add(structure, law))?;
            }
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
                let law = Law::Friction {
                    floor: i,
                    force: force_n,
                    smoothing: smoothing_m_s,
                };
                each!(&mut self.frame, c => c.add(structure, law))?;
            }
        }
        Ok(self)
    }

    pub fn dt(&self) -> f64 {
        each!(&self.frame, c => c.model.dt)
    }

    /// The floors it reports.
    pub fn floors(&self) -> usize {
        self.floors
    }

    /// The physical substructures it couples.
    pub fn substructures(&self) -> usize {
        self.forces.len()
    }

    /// The displacement and velocity that physical substructure `i`
    /// (0-based) must impose at this step, its story's drift: states, so
    /// known before the force is.
    #[inline]
    pub fn desired(&self, i: usize) -> Kinematics {
        each!(&self.frame, c => c.desired(i))
    }

    /// Outputs at this step with the measured forces `forces` of the
    /// physical substructures (each resisting its story's drift: −f on its
    /// upper floor, +f on the lower) and the ground acceleration `ag`, then
    /// the ZOH step to the next sample with both held.
    #[inline]
    pub fn respond(&mut self, forces: &[f64], ag: f64) -> Response {
        let mut r = Response::default();
        self.respond_into(forces, ag, [&mut r.x, &mut r.v, &mut r.a]);
        r
    }

    /// [`Self::respond`] into the displacements, velocities and
    /// accelerations `out` (the hot loop's form: no copy of the floors).
    #[inline]
    pub fn respond_into(&mut self, forces: &[f64], ag: f64, out: [&mut Floors; 3]) {
        let floors = self.floors;
        if self.delayed {
            let mut used = [0.0; crate::sample::MAX_SUBSTRUCTURES];
            for ((u, f), ring) in used.iter_mut().zip(forces).zip(&mut self.forces) {
                ring.push_back(*f);
                *u = ring.pop_front().unwrap_or(0.0);
            }
            let used = &used[..self.forces.len()];
            return each!(&mut self.frame, c => c.respond(used, ag, floors, out));
        }
        each!(&mut self.frame, c => c.respond(forces, ag, floors, out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A constant force across story 2 (−f on floor 2, +f on floor 1)
    /// settles to the static solution x = −K⁻¹P f, and the second
    /// substructure's desired motion is that story's drift x2 − x1.
    #[test]
    fn a_force_across_story_2_settles_to_the_static_drift() {
        let s = Structure::mck_eq_3_41();
        let dt = 1e-3;
        let mut n = NumericalSubstructure::coupled(&s, dt, 0, &[1, 2]).unwrap();
        let f = 100.0;
        let mut r = Response::default();
        for _ in 0..120_000 {
            r = n.respond(&[0.0, f], 0.0);
        }
        let p = s.story_input(2).unwrap();
        let x = -(s.k.clone().try_inverse().unwrap() * p) * f;
        for i in 0..3 {
            assert!(
                (r.x[i] - x[i]).abs() < 0.02 * x.amax(),
                "floor {}: {} vs {}",
                i + 1,
                r.x[i],
                x[i]
            );
        }
        let d = n.desired(1);
        assert!((d.x - (r.x[1] - r.x[0])).abs() < 0.02 * x.amax(), "{d:?}");
        assert!((n.desired(0).x - r.x[0]).abs() < 1e-3 * x.amax());
        assert!(
            NumericalSubstructure::coupled(&s, dt, 0, &[4]).is_err(),
            "no story 4"
        );
    }

    #[test]
    fn a_force_delay_shifts_the_force_driven_response_by_its_steps() {
        let s = Structure::mck_eq_3_41();
        let dt = 2e-4;
        let mut now = NumericalSubstructure::new(&s, dt, 0).unwrap();
        let mut late = NumericalSubstructure::new(&s, dt, 0)
            .unwrap()
            .with_force_delay(2);
        let force = |k: usize| 100.0 * (0.01 * k as f64).sin() + if k == 3 { 50.0 } else { 0.0 };
        let (a, b): (Vec<Response>, Vec<Response>) = (0..400)
            .map(|k| {
                (
                    now.respond(&[force(k)], 0.0),
                    late.respond(&[force(k)], 0.0),
                )
            })
            .unzip();
        for k in 0..398 {
            assert_eq!(b[k + 2], a[k], "step {k}");
        }
        assert_eq!(b[1], Response::default());
    }
}
