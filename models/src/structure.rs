//! The numerical substructure: an n-story shear frame M ẍ + C ẋ + K x =
//! −M·1·ẍg + P f (Eq. 3.1–3.8), with the seed's identified matrices.

use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector};

use crate::{Error, Result, state_space::StateSpace};

/// Mass, damping and stiffness of the lumped model, SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Structure {
    /// Mass matrix M [kg].
    pub m: DMatrix<f64>,
    /// Damping matrix C [N·s/m].
    pub c: DMatrix<f64>,
    /// Stiffness matrix K [N/m].
    pub k: DMatrix<f64>,
    /// The mass the ground acceleration acts on, −G·1·ẍg, when it is not M:
    /// a numerical substructure partitioned from a reference structure
    /// (M_N = M − M_E) keeps the reference's M here, because a specimen
    /// fixed to the lab floor does not feel its own inertia force −m_E·ẍg.
    pub ground_mass: Option<DMatrix<f64>>,
}

/// One vibration mode of the damped structure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Undamped natural frequency |λ|/2π [Hz].
    pub frequency_hz: f64,
    /// Damping ratio −Re λ / |λ| [-].
    pub damping_ratio: f64,
}

/// The undamped modes of M q̈ + K q = 0, lowest first: ω² and the
/// mass-normalised shape φ (φᵀMφ = 1), from M = LLᵀ and the symmetric
/// eigenproblem L⁻¹KL⁻ᵀ = VΩ²Vᵀ, Φ = L⁻ᵀV.
pub fn normal_modes(m: &DMatrix<f64>, k: &DMatrix<f64>) -> Result<Vec<(f64, DVector<f64>)>> {
    let l = m
        .clone()
        .cholesky()
        .ok_or_else(|| Error::invalid("mass", "is not positive definite"))?
        .l();
    let l_inv = l
        .try_inverse()
        .ok_or_else(|| Error::invalid("mass", "is singular"))?;
    let ks = &l_inv * k * l_inv.transpose();
    let eig = ((&ks + ks.transpose()) * 0.5).symmetric_eigen();
    let mut modes: Vec<(f64, DVector<f64>)> = (0..m.nrows())
        .map(|i| {
            (
                eig.eigenvalues[i],
                l_inv.transpose() * eig.eigenvectors.column(i),
            )
        })
        .collect();
    modes.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(modes)
}

fn m3(rows: [[f64; 3]; 3]) -> DMatrix<f64> {
    DMatrix::from_fn(3, 3, |i, j| rows[i][j])
}

impl Structure {
    /// The smallest lumped mass M[i][i] among `floors` (1-based) [kg]; +∞
    /// for none: the scale an added mass (a sensor's) is judged against.
    pub fn lightest_floor(&self, floors: &[usize]) -> f64 {
        floors
            .iter()
            .map(|f| self.m[(f - 1, f - 1)])
            .fold(f64::INFINITY, f64::min)
    }

    /// Checks sizes, finiteness and definiteness (M and K must be positive
    /// definite, C positive semi-definite) so that a typo in a model file
    /// becomes an error instead of an unstable run.
    pub fn new(m: DMatrix<f64>, c: DMatrix<f64>, k: DMatrix<f64>) -> Result<Self> {
        let n = m.nrows();
        for (name, mat) in [("mass", &m), ("damping", &c), ("stiffness", &k)] {
            if mat.shape() != (n, n) || n == 0 {
                return Err(Error::invalid(
                    name,
                    format!("must be a square {n}×{n} matrix, got {:?}", mat.shape()),
                ));
            }
            if let Some(v) = mat.iter().find(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    name,
                    format!("contains a non-finite value {v}"),
                ));
            }
        }
        for (name, mat, strict) in [
            ("mass", &m, true),
            ("stiffness", &k, true),
            ("damping", &c, false),
        ] {
            let sym = (mat + mat.transpose()) * 0.5;
            let min = sym.symmetric_eigenvalues().min();
            let tol = 1e-12 * sym.norm();
            if (strict && min <= tol) || (!strict && min < -tol) {
                return Err(Error::invalid(
                    name,
                    format!(
                        "must be positive {}definite (smallest eigenvalue of the symmetric part is {min:.6e})",
                        if strict { "" } else { "semi-" }
                    ),
                ));
            }
        }
        Ok(Self {
            m,
            c,
            k,
            ground_mass: None,
        })
    }

    /// M and K with the damping of given modal ratios: for mass-normalised
    /// modes Φ (ΦᵀMΦ = I, ΦᵀKΦ = Ω²), C = M Φ 2ZΩ Φᵀ M (classical damping).
    pub fn with_modal_damping(m: DMatrix<f64>, k: DMatrix<f64>, ratios: &[f64]) -> Result<Self> {
        let n = m.nrows();
        if ratios.len() != n {
            return Err(Error::invalid(
                "modal_damping",
                format!("needs one ratio per mode ({n}), got {}", ratios.len()),
            ));
        }
        if let Some(z) = ratios.iter().find(|z| !(z.is_finite() && **z >= 0.0)) {
            return Err(Error::invalid(
                "modal_damping",
                format!("ratios must be finite and ≥ 0, got {z}"),
            ));
        }
        if m.shape() != (n, n) || k.shape() != (n, n) {
            return Err(Error::invalid(
                "stiffness",
                "must be the size of the mass matrix",
            ));
        }
        let mut c = DMatrix::zeros(n, n);
        for (&z, (w2, phi)) in ratios.iter().zip(normal_modes(&m, &k)?) {
            if w2 <= 0.0 {
                return Err(Error::invalid("stiffness", "must be positive definite"));
            }
            let mphi = &m * phi;
            c += (2.0 * z * w2.sqrt()) * &mphi * mphi.transpose();
        }
        Self::new(m, c, k)
    }

    /// The numerical substructure of this reference structure when the
    /// physical substructure takes `m_e`, `c_e`, `k_e` at 0-based `dof`:
    /// M_N = M − M_E, C_N = C − C_E, K_N = K − K_E, with the ground
    /// acceleration still acting on the reference mass (the RTHS benchmark
    /// problem's partition, Silva et al. 2020).
    pub fn partitioned(&self, dof: usize, m_e: f64, c_e: f64, k_e: f64) -> Result<Self> {
        if dof >= self.dofs() {
            return Err(Error::invalid(
                "specimen.dof",
                format!("the structure has {} DOFs, no DOF {}", self.dofs(), dof + 1),
            ));
        }
        let (mut m, mut c, mut k) = (self.m.clone(), self.c.clone(), self.k.clone());
        m[(dof, dof)] -= m_e;
        c[(dof, dof)] -= c_e;
        k[(dof, dof)] -= k_e;
        let mut s = Self::new(m, c, k).map_err(|e| {
            Error::invalid(
                "specimen",
                format!("the numerical substructure left is not physical: {e}"),
            )
        })?;
        s.ground_mass = Some(self.ground_mass.clone().unwrap_or_else(|| self.m.clone()));
        Ok(s)
    }

    /// Baseline model from the lumped-mass idealization, Eq. 3.39.
    pub fn baseline_eq_3_39() -> Self {
        Self {
            m: m3([[400.1, 0.0, 0.0], [0.0, 355.3, 0.0], [0.0, 0.0, 355.3]]),
            c: m3([
                [211.1, -60.5, -13.6],
                [-60.5, 187.4, -71.1],
                [-13.6, -71.1, 128.5],
            ]),
            k: m3([
                [1222.2, -611.1, 0.0],
                [-611.1, 1222.2, -611.1],
                [0.0, -611.1, 611.1],
            ]) * 1e3,
            ground_mass: None,
        }
    }

    /// CK-updated model, Eq. 3.40.
    pub fn ck_eq_3_40() -> Self {
        Self {
            m: m3([[400.1, 0.0, 0.0], [0.0, 355.3, 0.0], [0.0, 0.0, 355.3]]),
            c: m3([[101.6, 3.3, 3.8], [3.3, 93.3, 6.2], [3.8, 6.2, 96.2]]),
            k: m3([
                [1316.4, -703.8, 30.5],
                [-703.8, 1357.1, -680.2],
                [30.5, -680.2, 649.8],
            ]) * 1e3,
            ground_mass: None,
        }
    }

    /// MCK-updated model, Eq. 3.41, symmetrized ((A + Aᵀ)/2): the matrices as
    /// printed in the report are slightly asymmetric (e.g. M₂₃ = 10.1 but
    /// M₃₂ = 1.1), which are typesetting errors for a reciprocal structure.
    pub fn mck_eq_3_41() -> Self {
        Self {
            m: m3([[419.1, 2.6, 2.4], [2.6, 359.1, 10.1], [2.4, 1.1, 325.9]]),
            c: m3([[91.4, -1.7, 0.3], [-1.7, 75.23, -0.1], [-0.1, -0.1, 69.0]]),
            k: m3([
                [1446.7, -726.0, 44.7],
                [-726.0, 1299.6, -615.9],
                [44.72, -609.3, 552.3],
            ]) * 1e3,
            ground_mass: None,
        }
        .symmetrized()
    }

    /// (A + Aᵀ)/2 for each of M, C, K.
    pub fn symmetrized(self) -> Self {
        let s = |a: DMatrix<f64>| (&a + a.transpose()) * 0.5;
        Self {
            m: s(self.m),
            c: s(self.c),
            k: s(self.k),
            ground_mass: self.ground_mass,
        }
    }

    /// Number of floors (degrees of freedom).
    pub fn dofs(&self) -> usize {
        self.m.nrows()
    }

    /// Eq. 3.4–3.8 with x = [q; q̇], inputs u = [f, ẍg] (f: force applied on
    /// floor 1 by the damper, P = [1 0 … 0]ᵀ; ẍg: ground acceleration) and
    /// outputs y = [q; q̇; q̈ + ẍg]: displacements and velocities relative to
    /// the ground and absolute accelerations.
    pub fn state_space(&self) -> Result<StateSpace> {
        self.state_space_with_force_at(0)
    }

    /// As [`Structure::state_space`] with the force input on floor
    /// `floor` (0-based; P = e_floor) instead of floor 1.
    pub fn state_space_with_force_at(&self, floor: usize) -> Result<StateSpace> {
        let n = self.dofs();
        if floor >= n {
            return Err(Error::invalid(
                "floor",
                format!("the structure has {n} floors, no floor {}", floor + 1),
            ));
        }
        let mut p = DVector::zeros(n);
        p[floor] = 1.0;
        self.state_space_with_input(&p)
    }

    /// The input vector of a device across story `story` (1-based; story 1
    /// spans the ground and floor 1): P = e_s − e_{s−1}, so its force pushes
    /// floor s and pulls floor s − 1, and its displacement is the story's
    /// drift Pᵀq (Eq. 3.1's P for story 1).
    pub fn story_input(&self, story: usize) -> Result<DVector<f64>> {
        let n = self.dofs();
        if story == 0 || story > n {
            return Err(Error::invalid(
                "story",
                format!("the structure has stories 1 to {n}, no story {story}"),
            ));
        }
        let mut p = DVector::zeros(n);
        p[story - 1] = 1.0;
        if story > 1 {
            p[story - 2] = -1.0;
        }
        Ok(p)
    }

    /// As [`Structure::state_space`] with the force input distributed by `p`
    /// (n entries, Eq. 3.1's P).
    pub fn state_space_with_input(&self, p: &DVector<f64>) -> Result<StateSpace> {
        let n = self.dofs();
        if p.len() != n {
            return Err(Error::invalid(
                "input",
                format!("{} entries for a structure of {n} DOFs", p.len()),
            ));
        }
        let m_inv = self
            .m
            .clone()
            .try_inverse()
            .ok_or_else(|| Error::invalid("mass", "is singular"))?;
        let mk = -(&m_inv * &self.k);
        let mc = -(&m_inv * &self.c);
        let mp = &m_inv * p;
        // The ground column −M⁻¹G·1 (−1 when G = M, Eq. 3.6).
        let ground = match &self.ground_mass {
            None => DVector::from_element(n, -1.0),
            Some(g) => -(&m_inv * g * DVector::from_element(n, 1.0)),
        };

        let mut a = DMatrix::zeros(2 * n, 2 * n);
        a.view_mut((0, n), (n, n)).fill_with_identity();
        a.view_mut((n, 0), (n, n)).copy_from(&mk);
        a.view_mut((n, n), (n, n)).copy_from(&mc);

        let mut b = DMatrix::zeros(2 * n, 2);
        b.view_mut((n, 0), (n, 1)).copy_from(&mp);
        b.view_mut((n, 1), (n, 1)).copy_from(&ground); // E = [0; −1] (Eq. 3.6)

        let mut c = DMatrix::zeros(3 * n, 2 * n);
        c.view_mut((0, 0), (2 * n, 2 * n)).fill_with_identity();
        c.view_mut((2 * n, 0), (n, n)).copy_from(&mk);
        c.view_mut((2 * n, n), (n, n)).copy_from(&mc);

        // Absolute acceleration q̈ + ẍg has no ẍg feedthrough (F = 0, Eq. 3.7)
        // unless the ground acts on another mass than M: then 1 − M⁻¹G·1.
        let mut d = DMatrix::zeros(3 * n, 2);
        d.view_mut((2 * n, 0), (n, 1)).copy_from(&mp);
        if self.ground_mass.is_some() {
            d.view_mut((2 * n, 1), (n, 1))
                .copy_from(&ground.add_scalar(1.0));
        }
        StateSpace::new(a, b, c, d)
    }

    /// Natural frequencies and damping ratios from the eigenvalues of A,
    /// lowest first. Only underdamped (complex-pair) modes are listed.
    pub fn modes(&self) -> Result<Vec<Mode>> {
        let ss = self.state_space()?;
        let mut modes: Vec<Mode> =
            ss.a.complex_eigenvalues()
                .iter()
                .filter(|l| l.im > 0.0)
                .map(|l| {
                    let wn = l.norm();
                    Mode {
                        frequency_hz: wn / (2.0 * PI),
                        damping_ratio: -l.re / wn,
                    }
                })
                .collect();
        modes.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
        Ok(modes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(s: &Structure, f: [f64; 3], zeta_pct: Option<[f64; 3]>) {
        let modes = s.modes().unwrap();
        assert_eq!(modes.len(), 3);
        for (i, mode) in modes.iter().enumerate() {
            assert!(
                (mode.frequency_hz - f[i]).abs() < 0.005,
                "mode {i}: {} Hz, expected {}",
                mode.frequency_hz,
                f[i]
            );
            if let Some(z) = zeta_pct {
                let got = 100.0 * mode.damping_ratio;
                assert!(
                    (got - z[i]).abs() < 0.01,
                    "mode {i}: ζ {got} %, expected {}",
                    z[i]
                );
            }
        }
    }

    #[test]
    fn baseline_modes_eq_3_39() {
        // ζ 0.5 % (the baseline C was built for 0.5 % in every mode, Eq. 3.3).
        check(
            &Structure::baseline_eq_3_39(),
            [2.918, 7.957, 11.672],
            Some([0.5, 0.5, 0.5]),
        );
    }

    #[test]
    fn ck_modes_eq_3_40() {
        check(&Structure::ck_eq_3_40(), [2.880, 8.100, 12.350], None);
    }

    #[test]
    fn mck_modes_eq_3_41() {
        check(
            &Structure::mck_eq_3_41(),
            [2.858, 8.056, 12.292],
            Some([0.573, 0.212, 0.142]),
        );
    }

    #[test]
    fn a_partition_keeps_the_reference_ground_mass() {
        let s = Structure::ck_eq_3_40();
        let (me, ce, ke) = (29.13, 10.0, 1.19e5);
        let p = s.partitioned(0, me, ce, ke).unwrap();
        assert_eq!(p.m[(0, 0)], s.m[(0, 0)] - me);
        assert_eq!(p.k[(0, 0)] + ke, s.k[(0, 0)]);
        assert_eq!(p.c[(0, 0)] + ce, s.c[(0, 0)]);
        let ss = p.state_space().unwrap();
        let m_inv = p.m.clone().try_inverse().unwrap();
        let g = &m_inv * &s.m * DVector::from_element(3, 1.0);
        for i in 0..3 {
            // −M_N⁻¹M·1 on the ground column; 1 − M_N⁻¹M·1 on the absolute
            // accelerations' feedthrough.
            assert!((ss.b[(3 + i, 1)] + g[i]).abs() < 1e-12);
            assert!((ss.d[(6 + i, 1)] - (1.0 - g[i])).abs() < 1e-12);
        }
        // Floor 1 also carries the ground force of the specimen it lost.
        assert!((g[0] - s.m[(0, 0)] / p.m[(0, 0)]).abs() < 1e-12 && g[0] > 1.07);
        assert!(s.partitioned(3, me, ce, ke).is_err());
        assert!(s.partitioned(0, 1e4, ce, ke).is_err());
    }

    #[test]
    fn rejects_indefinite_stiffness() {
        let mut s = Structure::baseline_eq_3_39();
        s.k[(2, 2)] = -1.0;
        let err = Structure::new(s.m, s.c, s.k).unwrap_err().to_string();
        assert!(err.starts_with("stiffness"), "{err}");
    }

    #[test]
    fn static_force_gives_flexibility_displacement() {
        // Steady state under a constant floor-1 force: q = K⁻¹ P f, zero acceleration.
        let s = Structure::mck_eq_3_41();
        let ss = s.state_space().unwrap();
        let x = -ss
            .a
            .clone()
            .lu()
            .solve(&ss.b.column(0).into_owned())
            .unwrap();
        let q =
            s.k.clone()
                .lu()
                .solve(&DVector::from_vec(vec![1.0, 0.0, 0.0]))
                .unwrap();
        for i in 0..3 {
            assert!((x[i] - q[i]).abs() < 1e-12 * q.norm());
        }
    }
}
