//! Semi-active damper control (Ch. 4.3): passive-off / passive-on constant
//! voltage and the clipped-optimal controller (Eq. 4.4) around an H2/LQG
//! regulator (Eq. 4.5–4.15).

use nalgebra::{DMatrix, DVector, SVector};
use serde::{Deserialize, Serialize};

use crate::{
    Error, Result, linalg,
    sample::Floors,
    state_space::{Discrete, DiscreteDyn, StateSpace},
    structure::Structure,
};

/// What the damper controller measures at a step: the floor absolute
/// accelerations [m/s²], and each damper's displacement [m] and force [N]
/// (one entry per damper the controller commands, in substructure order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement<'a> {
    pub accel: &'a Floors,
    pub xd: &'a [f64],
    pub fd: &'a [f64],
}

/// A constant-voltage (passive) damper: passive-off at 0 V, passive-on at
/// 1.7 V for the HIT damper (2.1 V for the Purdue one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Passive {
    pub voltage: f64,
}

/// Weights and noise intensities of the H2/LQG design.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqgWeights {
    /// Weight on each floor's absolute acceleration in Eq. 4.7 (seed: 23000).
    pub q_accel: f64,
    /// Weight on the control force (seed: R = 1).
    pub r_force: f64,
    /// Ground-acceleration process-noise intensity Q_LQE [(m/s²)²·s].
    pub process_noise: f64,
    /// Measurement-noise intensity of each accelerometer [(m/s²)²·s].
    pub accel_noise: f64,
    /// Measurement-noise intensity of the damper LVDT [m²·s].
    pub displacement_noise: f64,
}

impl Default for LqgWeights {
    /// The seed's regulator weights (Sec. 5.1); the estimator's noise
    /// intensities follow Dyke et al. (1996): process-to-accelerometer-noise
    /// ratio 50, and an LVDT noise scaled by the squared ratio of typical
    /// displacement (5 mm) to acceleration (3 m/s²) magnitudes.
    fn default() -> Self {
        Self {
            q_accel: 23000.0,
            r_force: 1.0,
            process_noise: 1.0,
            accel_noise: 0.02,
            displacement_noise: 0.02 * (0.005f64 / 3.0).powi(2),
        }
    }
}

/// The continuous LQG design: regulator gain K (f_c = −K x̂, in damper-force
/// convention) and estimator gain L, with both Riccati residuals.
#[derive(Debug, Clone)]
pub struct LqgDesign {
    pub k: DMatrix<f64>,
    pub l: DMatrix<f64>,
    pub regulator_residual: f64,
    pub estimator_residual: f64,
    /// The estimator as a continuous system: inputs [a1…an, xd1…xdm,
    /// fd1…fdm] (n floors, m dampers), state x̂, outputs f_c = −K x̂
    /// (Eq. 4.5–4.6).
    pub estimator: StateSpace,
    /// Closed-loop matrices A − B K and A − L C (for stability checks).
    pub regulator_closed_loop: DMatrix<f64>,
    pub estimator_closed_loop: DMatrix<f64>,
}

impl LqgDesign {
    /// Designs the regulator on the structure model with the damper force as
    /// the control input (it acts as −f on floor 1), weighting the absolute
    /// floor accelerations (MATLAB `lqry`), and the Kalman filter with the
    /// ground acceleration as process noise (`lqew`), measuring the floor
    /// accelerations and the damper displacement.
    pub fn new(structure: &Structure, w: &LqgWeights) -> Result<Self> {
        Self::for_dampers(structure, w, &[1])
    }

    /// As [`Self::new`] for a damper across each of `stories` (1-based):
    /// one control force per damper (each acts as −f along its story,
    /// Eq. 3.1's P), one displacement measurement per damper (its story's
    /// drift), R = r·I over the forces.
    pub fn for_dampers(structure: &Structure, w: &LqgWeights, stories: &[usize]) -> Result<Self> {
        for (name, v) in [
            ("q_accel", w.q_accel),
            ("r_force", w.r_force),
            ("process_noise", w.process_noise),
            ("accel_noise", w.accel_noise),
            ("displacement_noise", w.displacement_noise),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    format!("controller.{name}"),
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        let n = structure.dofs();
        let m = stories.len();
        if m == 0 {
            return Err(Error::invalid(
                "controller",
                "clipped-optimal control commands at least one damper",
            ));
        }
        let ns = 2 * n;
        let inputs = stories
            .iter()
            .map(|s| structure.story_input(*s))
            .collect::<Result<Vec<_>>>()?;
        let ss = structure.state_space_with_input(&inputs[0])?;
        let a = ss.a.clone();
        let g = ss.b.columns(1, 1).into_owned();
        let cz = ss.c.rows(2 * n, n).into_owned();
        // Damper-force inputs: the structure receives −f_j along P_j.
        let mut bu = DMatrix::zeros(ns, m);
        let mut dz = DMatrix::zeros(n, m);
        for (j, p) in inputs.iter().enumerate() {
            let sj = structure.state_space_with_input(p)?;
            bu.column_mut(j).copy_from(&-sj.b.column(0));
            dz.column_mut(j).copy_from(&-sj.d.view((2 * n, 0), (n, 1)));
        }

        let qy = DMatrix::<f64>::identity(n, n) * w.q_accel;
        let q = cz.transpose() * &qy * &cz;
        let r = DMatrix::<f64>::identity(m, m) * w.r_force + dz.transpose() * &qy * &dz;
        let nn = cz.transpose() * &qy * &dz;
        let reg = linalg::care(&a, &bu, &q, &r, Some(&nn))?;

        // Measurements y_m = [a1..an, P_1ᵀq … P_mᵀq].
        let mut cm = DMatrix::zeros(n + m, ns);
        cm.rows_mut(0, n).copy_from(&cz);
        for (j, p) in inputs.iter().enumerate() {
            for i in 0..n {
                cm[(n + j, i)] = p[i];
            }
        }
        let mut dm = DMatrix::zeros(n + m, m);
        dm.rows_mut(0, n).copy_from(&dz);
        let mut rv = DMatrix::zeros(n + m, n + m);
        for i in 0..n {
            rv[(i, i)] = w.accel_noise;
        }
        for j in 0..m {
            rv[(n + j, n + j)] = w.displacement_noise;
        }
        let qn = &g * g.transpose() * w.process_noise;
        let est = linalg::care(&a.transpose(), &cm.transpose(), &qn, &rv, None)?;
        let l = est.k.transpose(); // L = P Cᵀ R⁻¹ (Eq. 4.15 with H = 0)

        let ae = &a - &l * &cm;
        let mut be = DMatrix::zeros(ns, n + 2 * m);
        be.columns_mut(0, n + m).copy_from(&l);
        be.columns_mut(n + m, m).copy_from(&(&bu - &l * &dm));
        let estimator = StateSpace::new(ae.clone(), be, -&reg.k, DMatrix::zeros(m, n + 2 * m))?;
        Ok(Self {
            regulator_closed_loop: &a - &bu * &reg.k,
            estimator_closed_loop: ae,
            k: reg.k,
            l,
            regulator_residual: reg.relative_residual,
            estimator_residual: est.relative_residual,
            estimator,
        })
    }
}

/// Clipped-optimal control, Eq. 4.4: v_j = V_max·H((f_cj − f_mj)·f_mj) for
/// each damper j, with f_c from the discretized LQG estimator/regulator.
#[derive(Debug, Clone)]
pub struct ClippedOptimal {
    estimator: Estimator,
    /// Maximum command voltage [V].
    pub v_max: f64,
    /// The desired forces of the last step [N] (for logging).
    pub last_desired_force: Floors,
}

/// The estimator and regulator in discrete form: fixed sizes for the seed's
/// three floors and one damper (the hot loop's case), run-time sizes else.
#[derive(Debug, Clone)]
enum Estimator {
    Seed {
        model: Box<Discrete<6, 5, 1>>,
        x_hat: SVector<f64, 6>,
    },
    Any {
        model: Box<DiscreteDyn>,
        u: DVector<f64>,
        floors: usize,
    },
}

impl ClippedOptimal {
    pub fn new(design: &LqgDesign, v_max: f64, dt: f64) -> Result<Self> {
        if !(v_max.is_finite() && v_max > 0.0) {
            return Err(Error::invalid(
                "controller.v_max",
                format!("must be a positive voltage, got {v_max}"),
            ));
        }
        Self::with_path(design, v_max, dt, true)
    }

    /// `seed`: the fixed-size estimator where the sizes are the seed's
    /// (else, and for any other sizes, the run-time sized one).
    fn with_path(design: &LqgDesign, v_max: f64, dt: f64, seed: bool) -> Result<Self> {
        let e = &design.estimator;
        let (dampers, floors) = (e.outputs(), e.states() / 2);
        let estimator = if seed && (floors, dampers) == (3, 1) {
            Estimator::Seed {
                model: Box::new(e.discretize(dt)?),
                x_hat: SVector::zeros(),
            }
        } else {
            Estimator::Any {
                model: Box::new(e.discretize_dyn(dt)?),
                u: DVector::zeros(e.inputs()),
                floors,
            }
        };
        Ok(Self {
            estimator,
            v_max,
            last_desired_force: Floors::zeros(dampers),
        })
    }

    /// The command voltages for this step, one per damper, into `v`;
    /// advances the estimator.
    #[inline]
    pub fn command(&mut self, m: &Measurement, v: &mut [f64]) {
        match &mut self.estimator {
            Estimator::Seed { model, x_hat } => {
                let (xd, fd) = (first(m.xd), first(m.fd));
                let u = SVector::<f64, 5>::new(m.accel[0], m.accel[1], m.accel[2], xd, fd);
                let (y, next) = model.output_and_advance(x_hat, &u);
                *x_hat = next;
                self.last_desired_force[0] = y[0];
            }
            Estimator::Any { model, u, floors } => {
                let (n, d) = (*floors, self.last_desired_force.len());
                for i in 0..n {
                    u[i] = m.accel.get(i).copied().unwrap_or(0.0);
                }
                for j in 0..d {
                    u[n + j] = m.xd.get(j).copied().unwrap_or(0.0);
                    u[n + d + j] = m.fd.get(j).copied().unwrap_or(0.0);
                }
                let y = model.step(u);
                for (f, y) in self.last_desired_force.iter_mut().zip(y.iter()) {
                    *f = *y;
                }
            }
        }
        for ((v, fc), fm) in v.iter_mut().zip(self.last_desired_force.iter()).zip(m.fd) {
            *v = if (fc - fm) * fm > 0.0 {
                self.v_max
            } else {
                0.0
            };
        }
    }
}

/// The first entry, 0 without one.
#[inline]
fn first(v: &[f64]) -> f64 {
    v.first().copied().unwrap_or(0.0)
}

/// The damper controllers a model file can name.
#[derive(Debug, Clone)]
pub enum DamperController {
    Passive(Passive),
    ClippedOptimal(Box<ClippedOptimal>),
}

impl DamperController {
    /// The command of each damper of `m` this step [V], into `v`.
    #[inline]
    pub fn command(&mut self, m: &Measurement, v: &mut [f64]) {
        match self {
            DamperController::Passive(p) => v.fill(p.voltage),
            DamperController::ClippedOptimal(c) => c.command(m, v),
        }
    }

    /// The desired force behind damper `j`'s last command [N] (0 for a
    /// passive controller).
    #[inline]
    pub fn desired_force(&self, j: usize) -> f64 {
        match self {
            DamperController::ClippedOptimal(c) => {
                c.last_desired_force.get(j).copied().unwrap_or(0.0)
            }
            DamperController::Passive(_) => 0.0,
        }
    }

    /// The voltage the damper starts in equilibrium with.
    pub fn initial_voltage(&self) -> f64 {
        match self {
            DamperController::Passive(p) => p.voltage,
            DamperController::ClippedOptimal(_) => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lqg_riccati_residuals_and_stability() {
        for s in [
            Structure::mck_eq_3_41(),
            Structure::baseline_eq_3_39(),
            Structure::ck_eq_3_40(),
        ] {
            let d = LqgDesign::new(&s, &LqgWeights::default()).unwrap();
            assert!(
                d.regulator_residual < 1e-9,
                "LQR residual {}",
                d.regulator_residual
            );
            assert!(
                d.estimator_residual < 1e-9,
                "Kalman residual {}",
                d.estimator_residual
            );
            assert!(linalg::is_hurwitz(&d.regulator_closed_loop));
            assert!(linalg::is_hurwitz(&d.estimator_closed_loop));
        }
    }

    /// The decay rate of the slowest-decaying mode of the system matrix `a`.
    fn slowest(a: &DMatrix<f64>) -> f64 {
        a.clone()
            .complex_eigenvalues()
            .iter()
            .map(|l| -l.re)
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn regulator_adds_damping_to_first_mode() {
        // The optimal force should damp the structure: the closed loop's
        // slowest-decaying mode decays faster than the open loop's.
        let s = Structure::mck_eq_3_41();
        let d = LqgDesign::new(&s, &LqgWeights::default()).unwrap();
        let open = slowest(&s.state_space().unwrap().a);
        assert!(slowest(&d.regulator_closed_loop) > 2.0 * open);
    }

    /// The run-time sized estimator computes what the seed's fixed-size
    /// one does, for the seed's three floors and one damper.
    #[test]
    fn the_estimator_of_any_size_equals_the_seeds_fixed_one() {
        let s = Structure::mck_eq_3_41();
        let d = LqgDesign::new(&s, &LqgWeights::default()).unwrap();
        let mut fixed = ClippedOptimal::with_path(&d, 1.7, 2e-4, true).unwrap();
        let mut any = ClippedOptimal::with_path(&d, 1.7, 2e-4, false).unwrap();
        let (mut va, mut vb) = ([0.0], [0.0]);
        for k in 0..2000 {
            let t = k as f64 * 2e-4;
            let accel = Floors::from_slice(&[(9.0 * t).sin(), (20.0 * t).cos(), 0.3 * t]);
            let m = Measurement {
                accel: &accel,
                xd: &[1e-3 * (9.0 * t).sin()],
                fd: &[100.0 * (9.0 * t).cos()],
            };
            fixed.command(&m, &mut va);
            any.command(&m, &mut vb);
            let (a, b) = (fixed.last_desired_force[0], any.last_desired_force[0]);
            assert!(
                (a - b).abs() <= 1e-9 * a.abs().max(1.0),
                "step {k}: {a} vs {b}"
            );
            assert_eq!(va, vb, "step {k}");
        }
    }

    /// Two dampers, across stories 1 and 2: both Riccati equations solved,
    /// both closed loops stable, and the regulator damps the first mode
    /// more than one damper does.
    #[test]
    fn lqg_for_two_dampers_is_stable_and_damps_more_than_one() {
        let s = Structure::mck_eq_3_41();
        let w = LqgWeights::default();
        let one = LqgDesign::new(&s, &w).unwrap();
        let two = LqgDesign::for_dampers(&s, &w, &[1, 2]).unwrap();
        assert!(two.regulator_residual < 1e-9 && two.estimator_residual < 1e-9);
        assert!(linalg::is_hurwitz(&two.regulator_closed_loop));
        assert!(linalg::is_hurwitz(&two.estimator_closed_loop));
        assert_eq!((two.k.nrows(), two.k.ncols()), (2, 6));
        assert_eq!(two.estimator.inputs(), 3 + 2 + 2);
        assert!(slowest(&two.regulator_closed_loop) > slowest(&one.regulator_closed_loop));
        assert!(LqgDesign::for_dampers(&s, &w, &[4]).is_err(), "no story 4");
    }

    #[test]
    fn clipping_rule_eq_4_4() {
        let s = Structure::mck_eq_3_41();
        let d = LqgDesign::new(&s, &LqgWeights::default()).unwrap();
        let mut c = ClippedOptimal::new(&d, 1.7, 2e-4).unwrap();
        // x̂ = 0 → f_c = 0: (0 − f)·f < 0 for any f ≠ 0 → 0 V.
        let mut v = [1.0];
        c.command(
            &Measurement {
                accel: &Floors::zeros(3),
                xd: &[0.0],
                fd: &[10.0],
            },
            &mut v,
        );
        assert_eq!(v, [0.0]);
    }
}
