//! Model updating from an identified modal table (seed Sec. 3.3): the
//! physical M, C, K a numerical substructure needs, rebuilt so that its
//! modes are the identified ones.
//!
//! For mass-normalised modes Φ (ΦᵀMΦ = I) the eigenproblem KΦ = MΦΩ²
//! gives Φ⁻¹ = ΦᵀM, so
//!
//! ```text
//! K = M Φ Ω² Φᵀ M,    C = M Φ (2ΞΩ) Φᵀ M,    Ω = diag(2π fᵢ), Ξ = diag(ζᵢ)
//! ```
//!
//! (the printed Eq. 3.30, 3.31 and 3.36 drop the square of 2πf and the
//! second M). **CK** (Eq. 3.30) keeps the analytical M and its modes Φ_A
//! and takes only the identified frequencies and damping ratios. **MCK**
//! (Eq. 3.31–3.36) takes the identified shapes Φ_E as well; they are not
//! M_A-orthogonal, so M is replaced by the nearest mass matrix that makes
//! them so: M_E = Z_Eᵀ D Z_E with Z_E = Φ_E⁻¹ (Eq. 3.33, 3.34) and D
//! diagonal, chosen to minimise ‖W ∘ vec(M_E − M_A)‖ (Eq. 3.32), a linear
//! least-squares problem in D's diagonal. Then Φ_EᵀM_EΦ_E = D (Eq. 3.35),
//! Φ_E D^(−1/2) is mass-normalised, and the formulas above become
//! K_E = Z_Eᵀ (DΩ²) Z_E and C_E = Z_Eᵀ (2DΞΩ) Z_E (Eq. 3.36).

use nalgebra::{DMatrix, DVector};
use rths_models::structure::{Structure, normal_modes};

use crate::Error;

/// The identified modes, one per DOF of the structure.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalTable {
    pub frequencies_hz: Vec<f64>,
    pub damping: Vec<f64>,
    /// Real mode shapes at the structure's DOFs, one per mode (MCK only).
    pub shapes: Option<Vec<Vec<f64>>>,
}

/// Which updating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Eq. 3.30: the analytical mass and mode shapes.
    Ck,
    /// Eq. 3.31–3.36: the identified mode shapes, the mass adjusted.
    Mck,
}

impl ModalTable {
    fn check(&self, dofs: usize) -> Result<(), Error> {
        let n = self.frequencies_hz.len();
        if n != dofs {
            return Err(Error::Data(format!(
                "{n} modes for a structure of {dofs} DOFs: updating needs one mode per DOF"
            )));
        }
        if self.damping.len() != n {
            return Err(Error::Data(format!(
                "{} damping ratios for {n} frequencies",
                self.damping.len()
            )));
        }
        if let Some(f) = self
            .frequencies_hz
            .iter()
            .find(|f| !(f.is_finite() && **f > 0.0))
        {
            return Err(Error::Data(format!("a frequency must be > 0 Hz, got {f}")));
        }
        if let Some(z) = self
            .damping
            .iter()
            .find(|z| !(z.is_finite() && (0.0..1.0).contains(*z)))
        {
            return Err(Error::Data(format!(
                "a damping ratio must be in [0, 1), got {z}"
            )));
        }
        Ok(())
    }

    fn omega2(&self) -> DVector<f64> {
        DVector::from_iterator(
            self.frequencies_hz.len(),
            self.frequencies_hz
                .iter()
                .map(|f| (std::f64::consts::TAU * f).powi(2)),
        )
    }

    fn two_zeta_omega(&self) -> DVector<f64> {
        DVector::from_iterator(
            self.frequencies_hz.len(),
            self.frequencies_hz
                .iter()
                .zip(&self.damping)
                .map(|(f, z)| 2.0 * z * std::f64::consts::TAU * f),
        )
    }
}

/// `analytical` updated by `table` with `method`; `weights` are Eq. 3.32's
/// W for MCK (row-major, one per element of M; `None`: all ones).
pub fn update(
    analytical: &Structure,
    table: &ModalTable,
    method: Method,
    weights: Option<&DMatrix<f64>>,
) -> Result<Structure, Error> {
    let n = analytical.dofs();
    table.check(n)?;
    let (m, phi) = match method {
        Method::Ck => {
            let modes = normal_modes(&analytical.m, &analytical.k)?;
            let phi = DMatrix::from_fn(n, n, |i, j| modes[j].1[i]);
            (analytical.m.clone(), phi)
        }
        Method::Mck => {
            let shapes = table
                .shapes
                .as_ref()
                .ok_or_else(|| Error::Data("MCK needs the identified mode shapes".into()))?;
            if shapes.len() != n || shapes.iter().any(|s| s.len() != n) {
                return Err(Error::Data(format!(
                    "MCK needs {n} mode shapes of {n} components each"
                )));
            }
            let phi_e = DMatrix::from_fn(n, n, |i, j| shapes[j][i]);
            let (m_e, d) = nearest_orthogonalising_mass(&analytical.m, &phi_e, weights)?;
            let phi = &phi_e * DMatrix::from_diagonal(&d.map(|v| 1.0 / v.sqrt()));
            (m_e, phi)
        }
    };
    let mp = &m * &phi;
    let k = &mp * DMatrix::from_diagonal(&table.omega2()) * mp.transpose();
    let c = &mp * DMatrix::from_diagonal(&table.two_zeta_omega()) * mp.transpose();
    Ok(Structure::new(m, c, k)?.symmetrized())
}

/// Eq. 3.32–3.34: the mass matrix M_E = Z_Eᵀ D Z_E (Z_E = Φ_E⁻¹, D
/// diagonal) nearest `m_a` in the W-weighted Frobenius norm; returns it and
/// D's diagonal.
pub fn nearest_orthogonalising_mass(
    m_a: &DMatrix<f64>,
    phi_e: &DMatrix<f64>,
    weights: Option<&DMatrix<f64>>,
) -> Result<(DMatrix<f64>, DVector<f64>), Error> {
    let n = m_a.nrows();
    let z = phi_e
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::Data("the identified mode shapes are linearly dependent".into()))?;
    let w = weights
        .cloned()
        .unwrap_or_else(|| DMatrix::from_element(n, n, 1.0));
    if w.shape() != (n, n) || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(Error::Data(format!(
            "the MCK weights must be {n}×{n} and ≥ 0"
        )));
    }
    // vec(M_E) = Σᵢ dᵢ vec(zᵢ zᵢᵀ), zᵢ the i-th row of Z_E.
    let a = DMatrix::from_fn(n * n, n, |e, i| {
        let (r, c) = (e / n, e % n);
        w[(r, c)] * z[(i, r)] * z[(i, c)]
    });
    let b = DVector::from_fn(n * n, |e, _| {
        let (r, c) = (e / n, e % n);
        w[(r, c)] * m_a[(r, c)]
    });
    let d = a
        .svd(true, true)
        .solve(&b, 1e-12)
        .map_err(|e| Error::Data(format!("MCK least squares: {e}")))?;
    if let Some(v) = d.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        return Err(Error::Data(format!(
            "MCK: no positive-definite mass makes these shapes orthogonal (a modal mass {v:e})"
        )));
    }
    let m_e = z.transpose() * DMatrix::from_diagonal(&d) * &z;
    Ok(((&m_e + m_e.transpose()) * 0.5, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Elements of `a` whose magnitude exceeds 5 % of their row's diagonal
    /// match `b`'s within `tol` (relative).
    fn assert_close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64, what: &str) {
        for i in 0..a.nrows() {
            for j in 0..a.ncols() {
                if b[(i, j)].abs() > 0.05 * b[(i, i)].abs() {
                    let e = (a[(i, j)] - b[(i, j)]).abs() / b[(i, j)].abs();
                    assert!(
                        e <= tol,
                        "{what}[{i}][{j}]: {} vs {} ({:.2} %)",
                        a[(i, j)],
                        b[(i, j)],
                        e * 100.0
                    );
                }
            }
        }
    }

    /// The seed oracle: CK from the baseline (Eq. 3.39) with the seed's ERA
    /// frequencies (2.88, 8.10, 12.34 Hz) gives Eq. 3.40's K. Its printed C
    /// is not the one of the printed damping ratios (0.57, 0.21, 0.15 %):
    /// it holds 0.80, 0.25, 0.16 % (its own modes say so), the first 1.4
    /// times the printed one; with its own ratios CK gives its C as well.
    #[test]
    fn ck_of_the_baseline_with_the_seeds_modes_is_eq_3_40() {
        let seed = Structure::ck_eq_3_40();
        let table = ModalTable {
            frequencies_hz: vec![2.88, 8.10, 12.34],
            damping: vec![0.0057, 0.0021, 0.0015],
            shapes: None,
        };
        let ck = update(&Structure::baseline_eq_3_39(), &table, Method::Ck, None).unwrap();
        assert_close(&ck.k, &seed.k, 0.01, "K");
        assert_eq!(ck.m, seed.m);
        for (m, (f, z)) in ck
            .modes()
            .unwrap()
            .iter()
            .zip(table.frequencies_hz.iter().zip(&table.damping))
        {
            assert!(
                (m.frequency_hz - f).abs() < 0.005,
                "{} vs {f}",
                m.frequency_hz
            );
            assert!(
                (m.damping_ratio - z).abs() < 0.01 * z,
                "{} vs {z}",
                m.damping_ratio
            );
        }
        let own: Vec<f64> = seed
            .modes()
            .unwrap()
            .iter()
            .map(|m| m.damping_ratio)
            .collect();
        for (z, printed) in own.iter().zip([0.0080, 0.00245, 0.0016]) {
            assert!(
                (z - printed).abs() < 0.0002,
                "Eq. 3.40's C holds ζ = {own:?}"
            );
        }
        let with_own = ModalTable {
            damping: own,
            ..table
        };
        let ck = update(&Structure::baseline_eq_3_39(), &with_own, Method::Ck, None).unwrap();
        assert_close(&ck.c, &seed.c, 0.01, "C");
    }

    /// MCK from exact shapes of a structure with a non-diagonal mass: the
    /// shapes are orthogonal in the true M, the least-squares mass is M up
    /// to the weights' reach, and the updated model has the true modes.
    #[test]
    fn mck_with_exact_shapes_recovers_the_modes_and_orthogonalises_them() {
        let truth = Structure::mck_eq_3_41();
        let modes = normal_modes(&truth.m, &truth.k).unwrap();
        let table = ModalTable {
            frequencies_hz: modes
                .iter()
                .map(|(w2, _)| w2.sqrt() / std::f64::consts::TAU)
                .collect(),
            damping: vec![0.005, 0.003, 0.002],
            shapes: Some(
                modes
                    .iter()
                    .map(|(_, v)| v.iter().map(|x| x * 3.0).collect())
                    .collect(),
            ),
        };
        let mck = update(&Structure::baseline_eq_3_39(), &table, Method::Mck, None).unwrap();
        let phi = DMatrix::from_fn(3, 3, |i, j| modes[j].1[i]);
        let d = phi.transpose() * &mck.m * &phi;
        for i in 0..3 {
            for j in 0..3 {
                if i != j {
                    assert!(d[(i, j)].abs() < 1e-9 * d[(i, i)], "{d}");
                }
            }
        }
        for (m, f) in mck.modes().unwrap().iter().zip(&table.frequencies_hz) {
            assert!(
                (m.frequency_hz - f).abs() < 1e-6 * f,
                "{} vs {f}",
                m.frequency_hz
            );
        }
        // CK keeps the baseline's shapes, so its K differs from MCK's.
        let ck = update(&Structure::baseline_eq_3_39(), &table, Method::Ck, None).unwrap();
        assert!((&ck.k - &mck.k).norm() > 1e-3 * mck.k.norm());
    }
}
