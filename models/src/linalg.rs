//! Dense linear-algebra procedures that nalgebra does not ship: the continuous
//! Lyapunov and algebraic Riccati equations (Eq. 4.8, 4.14), the discrete
//! algebraic Riccati equation (the RIAC Kalman filter) and the exact
//! zero-order-hold discretization.
//!
//! The Riccati solver combines two classical methods: the matrix sign function
//! of the Hamiltonian (Roberts 1971, with determinant scaling, Byers 1987) gives
//! a stabilizing first guess for any stabilizable/detectable problem, and
//! Newton–Kleinman iteration (Kleinman 1968) then refines it to the accuracy of
//! the Lyapunov solves, which is what makes residuals of 1e-12 reachable on the
//! badly scaled structural problems (Q ≈ 1e11, R = 1).

use nalgebra::{DMatrix, SMatrix, SVector};

use crate::{Error, Result};

/// Solves Aᵀ X + X A + W = 0 for X (continuous Lyapunov equation).
///
/// Kronecker form (I ⊗ Aᵀ + Aᵀ ⊗ I) vec X = −vec W, solved by LU: O(n⁶), which is
/// fine for the n ≤ 20 models of this project and exact to round-off.
pub fn lyapunov(a: &DMatrix<f64>, w: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    if a.ncols() != n || w.shape() != (n, n) {
        return Err(Error::numerical(
            "lyapunov",
            "A and W must be square and of equal size",
        ));
    }
    let at = a.transpose();
    let mut big = DMatrix::<f64>::zeros(n * n, n * n);
    // vec is column-major: vec(Aᵀ X) = (I ⊗ Aᵀ) vec X, vec(X A) = (Aᵀ ⊗ I) vec X.
    for j in 0..n {
        for i in 0..n {
            let row = j * n + i;
            for k in 0..n {
                big[(row, j * n + k)] += at[(i, k)];
                big[(row, k * n + i)] += a[(k, j)];
            }
        }
    }
    let rhs = DMatrix::from_iterator(n * n, 1, w.iter().map(|v| -v));
    let x = big
        .lu()
        .solve(&rhs)
        .ok_or_else(|| Error::numerical("lyapunov", "A has eigenvalues λi + λj = 0"))?;
    let x = DMatrix::from_column_slice(n, n, x.as_slice());
    Ok((&x + x.transpose()) * 0.5)
}

/// A solved continuous algebraic Riccati equation.
#[derive(Debug, Clone)]
pub struct Care {
    /// The stabilizing solution X = Xᵀ ≥ 0.
    pub x: DMatrix<f64>,
    /// The optimal gain K = R⁻¹ (Bᵀ X + Nᵀ) (Eq. 4.9), so that u = −K x.
    pub k: DMatrix<f64>,
    /// ‖Aᵀ X + X A − (XB + N) R⁻¹ (BᵀX + Nᵀ) + Q‖_F / ‖Q‖_F.
    pub relative_residual: f64,
}

/// Solves Aᵀ X + X A − (X B + N) R⁻¹ (Bᵀ X + Nᵀ) + Q = 0 (Eq. 4.8 with the cross
/// term `n` that output weighting introduces, as MATLAB's `lqry`).
///
/// Returns the stabilizing solution, or an error when the problem has none
/// (not stabilizable/detectable, R not positive definite).
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    n: Option<&DMatrix<f64>>,
) -> Result<Care> {
    let dim = a.nrows();
    let m = b.ncols();
    if a.ncols() != dim || b.nrows() != dim || q.shape() != (dim, dim) || r.shape() != (m, m) {
        return Err(Error::numerical("care", "inconsistent matrix sizes"));
    }
    let r_chol = r
        .clone()
        .cholesky()
        .ok_or_else(|| Error::numerical("care", "R is not positive definite"))?;
    let r_inv = r_chol.inverse();
    let n_mat = n.cloned().unwrap_or_else(|| DMatrix::zeros(dim, m));
    // Remove the cross term: A' = A − B R⁻¹ Nᵀ, Q' = Q − N R⁻¹ Nᵀ.
    let a1 = a - b * &r_inv * n_mat.transpose();
    let q1 = q - &n_mat * &r_inv * n_mat.transpose();
    let q1 = (&q1 + q1.transpose()) * 0.5;
    let g = b * &r_inv * b.transpose();

    // Scale so that the Hamiltonian is well balanced: X(σQ, σR) = σ X.
    let x0 = match sign_function_guess(&a1, &g, &q1) {
        Ok(x) if is_hurwitz(&(&a1 - &g * &x)) => x,
        _ if is_hurwitz(&a1) => DMatrix::zeros(dim, dim),
        Ok(_) | Err(_) => {
            return Err(Error::numerical(
                "care",
                "no stabilizing initial guess (is (A, B) stabilizable?)",
            ));
        }
    };
    let x = newton_kleinman(&a1, &g, &q1, x0)?;
    let residual = |x: &DMatrix<f64>| {
        let xb_n = x * b + &n_mat;
        let res = a.transpose() * x + x * a - &xb_n * &r_inv * xb_n.transpose() + q;
        res.norm() / q.norm().max(f64::MIN_POSITIVE)
    };
    let k = &r_inv * (b.transpose() * &x + n_mat.transpose());
    let relative_residual = residual(&x);
    if !is_hurwitz(&(a - b * &k)) {
        return Err(Error::numerical("care", "the solution is not stabilizing"));
    }
    Ok(Care {
        x,
        k,
        relative_residual,
    })
}

/// Whether every eigenvalue of `a` has a negative real part.
pub fn is_hurwitz(a: &DMatrix<f64>) -> bool {
    a.clone()
        .complex_eigenvalues()
        .iter()
        .all(|l| l.re < 0.0 && l.re.is_finite())
}

/// Initial guess from sign(H), H = [[A, −G], [−Q, −Aᵀ]]: the stable invariant
/// subspace [I; X] is the null space of sign(H) + I.
fn sign_function_guess(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut z = h;
    for _ in 0..100 {
        let lu = z.clone().lu();
        let det = lu.determinant().abs();
        let z_inv = lu.try_inverse().ok_or_else(|| {
            Error::numerical("care", "Hamiltonian has imaginary-axis eigenvalues")
        })?;
        let c = if det.is_finite() && det > 0.0 {
            det.powf(1.0 / (2.0 * n as f64))
        } else {
            1.0
        };
        let next = (&z / c + &z_inv * c) * 0.5;
        let change = (&next - &z).norm() / next.norm();
        z = next;
        if change < 1e-13 {
            break;
        }
    }
    let w11 = z.view((0, 0), (n, n)).into_owned();
    let w12 = z.view((0, n), (n, n)).into_owned();
    let w21 = z.view((n, 0), (n, n)).into_owned();
    let w22 = z.view((n, n), (n, n)).into_owned();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n)).copy_from(&w12);
    lhs.view_mut((n, 0), (n, n)).copy_from(&(&w22 + &eye));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-(&w11 + &eye)));
    rhs.view_mut((n, 0), (n, n)).copy_from(&(-w21));
    let x = lhs
        .svd(true, true)
        .solve(&rhs, 1e-14)
        .map_err(|e| Error::numerical("care", e.to_string()))?;
    Ok((&x + x.transpose()) * 0.5)
}

/// Newton–Kleinman: X_{k+1} solves (A − G X_k)ᵀ X + X (A − G X_k) + Q + X_k G X_k = 0.
fn newton_kleinman(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    mut x: DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let riccati = |x: &DMatrix<f64>| a.transpose() * x + x * a - x * g * x + q;
    let mut best = riccati(&x).norm();
    for _ in 0..50 {
        let ac = a - g * &x;
        let w = q + &x * g * &x;
        let next = lyapunov(&ac, &w)?;
        let res = riccati(&next).norm();
        if !res.is_finite() {
            return Err(Error::numerical("care", "Newton–Kleinman diverged"));
        }
        let improved = res < best * 0.999;
        if res <= best {
            x = next;
            best = res;
        }
        if !improved {
            break;
        }
    }
    Ok(x)
}

/// The stabilizing solution X of the discrete algebraic Riccati equation
/// X = Q + Aᵀ X A − Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A, by the structure-preserving
/// doubling algorithm (Chu, Fan & Lin 2005): quadratic convergence, where
/// the plain recursion would need millions of steps at a 5 kHz rate.
pub fn dare<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    q: &SMatrix<f64, N, N>,
    r: f64,
) -> Result<SMatrix<f64, N, N>> {
    let id = SMatrix::<f64, N, N>::identity();
    let (mut ak, mut g, mut h) = (*a, b * b.transpose() / r, *q);
    for _ in 0..100 {
        let w = (id + g * h)
            .try_inverse()
            .ok_or_else(|| Error::numerical("dare", "singular matrix in the Riccati doubling"))?;
        let a_next = ak * w * ak;
        let g_next = g + ak * w * g * ak.transpose();
        let h_next = h + ak.transpose() * h * w * ak;
        let change = (h_next - h).norm() / h_next.norm().max(f64::MIN_POSITIVE);
        (ak, g, h) = (a_next, g_next, h_next);
        if change < 1e-14 {
            return Ok(h);
        }
    }
    Err(Error::numerical(
        "dare",
        "the Riccati doubling did not converge",
    ))
}

/// Exact zero-order-hold discretization of ẋ = A x + B u at step `dt`:
/// Ad = e^{A dt}, Bd = ∫₀^dt e^{A s} ds B, from one exponential of the
/// augmented matrix [[A, B], [0, 0]]·dt (Van Loan 1978).
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let m = b.ncols();
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let e = aug.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    #[test]
    fn scalar_care_matches_closed_form() {
        // a x + x a − x² b²/r + q = 0 → x = r(a + sqrt(a² + b² q / r)) / b².
        for &(a, b, q, r) in &[
            (1.0, 1.0, 1.0, 1.0),
            (-2.0, 0.5, 3.0, 0.1),
            (5.0, 2.0, 1e6, 1.0),
        ] {
            let s = care(
                &m(1, 1, &[a]),
                &m(1, 1, &[b]),
                &m(1, 1, &[q]),
                &m(1, 1, &[r]),
                None,
            )
            .unwrap();
            let exact = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
            assert!(
                (s.x[(0, 0)] - exact).abs() <= 1e-12 * exact.abs(),
                "{a} {b} {q} {r}"
            );
        }
    }

    #[test]
    fn double_integrator_care_is_known() {
        // Classic answer for ẍ = u, Q = I, R = 1: X = [[√3, 1], [1, √3]], K = [1, √3].
        let s = care(
            &m(2, 2, &[0.0, 1.0, 0.0, 0.0]),
            &m(2, 1, &[0.0, 1.0]),
            &DMatrix::identity(2, 2),
            &m(1, 1, &[1.0]),
            None,
        )
        .unwrap();
        let r3 = 3f64.sqrt();
        let want = m(2, 2, &[r3, 1.0, 1.0, r3]);
        assert!((&s.x - want).norm() < 1e-12);
        assert!((s.k[(0, 0)] - 1.0).abs() < 1e-12 && (s.k[(0, 1)] - r3).abs() < 1e-12);
        assert!(s.relative_residual < 1e-13);
    }

    #[test]
    fn unstable_open_loop_is_stabilized() {
        // Unstable A: the zero start would fail; the sign function must supply a start.
        let a = m(3, 3, &[1.0, 2.0, 0.0, 0.0, 0.5, 1.0, 0.3, 0.0, 2.0]);
        let b = m(3, 1, &[0.0, 0.0, 1.0]);
        let s = care(&a, &b, &DMatrix::identity(3, 3), &m(1, 1, &[0.1]), None).unwrap();
        assert!(is_hurwitz(&(&a - &b * &s.k)));
        assert!(s.relative_residual < 1e-12);
        assert!(s.x.clone().symmetric_eigenvalues().iter().all(|&l| l > 0.0));
    }

    #[test]
    fn cross_term_equals_completed_square() {
        // With output weighting y = C x + D u, lqry's (Q, R, N) must give the same
        // gain as the direct cost written in the augmented form: check by the
        // optimality condition K = R⁻¹(BᵀX + Nᵀ) at the residual level.
        let a = m(2, 2, &[0.0, 1.0, -4.0, -0.4]);
        let b = m(2, 1, &[0.0, 1.0]);
        let c = m(1, 2, &[-4.0, -0.4]);
        let d = m(1, 1, &[1.0]);
        let qy = 10.0;
        let q = c.transpose() * &c * qy;
        let r = m(1, 1, &[1.0]) + d.transpose() * &d * qy;
        let n = c.transpose() * &d * qy;
        let s = care(&a, &b, &q, &r, Some(&n)).unwrap();
        assert!(s.relative_residual < 1e-12);
        assert!(is_hurwitz(&(&a - &b * &s.k)));
    }

    #[test]
    fn unstabilizable_is_an_error() {
        let a = m(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b = m(2, 1, &[0.0, 1.0]);
        assert!(care(&a, &b, &DMatrix::identity(2, 2), &m(1, 1, &[1.0]), None).is_err());
    }

    #[test]
    fn lyapunov_solves() {
        let a = m(3, 3, &[-1.0, 2.0, 0.0, -3.0, -0.5, 1.0, 0.0, 0.2, -2.0]);
        let w = m(3, 3, &[2.0, 0.1, 0.0, 0.1, 1.0, 0.3, 0.0, 0.3, 4.0]);
        let x = lyapunov(&a, &w).unwrap();
        let res = a.transpose() * &x + &x * &a + &w;
        assert!(res.norm() < 1e-13 * w.norm());
    }

    #[test]
    fn zoh_of_integrator_is_exact() {
        // ẋ = u: Ad = 1, Bd = dt; ẍ = u: Bd = [dt²/2, dt].
        let (ad, bd) = zoh(&m(2, 2, &[0.0, 1.0, 0.0, 0.0]), &m(2, 1, &[0.0, 1.0]), 0.1);
        assert!((ad - m(2, 2, &[1.0, 0.1, 0.0, 1.0])).norm() < 1e-15);
        assert!((bd - m(2, 1, &[0.005, 0.1])).norm() < 1e-15);
    }

    #[test]
    fn dare_matches_the_scalar_closed_form_and_satisfies_the_equation() {
        // Scalar, b = r = 1: x = q + a²x − a²x²/(1 + x) reduces to
        // x² − (q + a² − 1)x − q = 0, whose positive root is the answer.
        let (a, q) = (0.9f64, 1.0f64);
        let x = dare(
            &SMatrix::<f64, 1, 1>::new(a),
            &SVector::<f64, 1>::new(1.0),
            &SMatrix::<f64, 1, 1>::new(q),
            1.0,
        )
        .unwrap()[0];
        let t = q + a * a - 1.0;
        let exact = (t + (t * t + 4.0 * q).sqrt()) / 2.0;
        assert!((x - exact).abs() < 1e-12, "{x} vs {exact}");
        // A 4-state actuator at 5 kHz (the Purdue average, Eq. 6.2c, in
        // controllable canonical form): the residual of the equation itself.
        let den = [578.51, 3.25e5, 6.50e7, 3.98e9];
        let a = DMatrix::from_fn(4, 4, |i, j| match i {
            0 => -den[j],
            _ => f64::from(u8::from(j + 1 == i)),
        });
        let b = DMatrix::from_fn(4, 1, |i, _| f64::from(u8::from(i == 0)));
        let (ad, bd) = zoh(&a, &b, 2e-4);
        let a4 = SMatrix::<f64, 4, 4>::from_fn(|i, j| ad[(i, j)]);
        let b4 = SVector::<f64, 4>::from_fn(|i, _| bd[(i, 0)]);
        let c4 = SVector::<f64, 4>::new(0.0, 0.0, 0.0, 3.91e9);
        let q4 = c4 * c4.transpose() * 1e3 + SMatrix::<f64, 4, 4>::identity() * 1e-9;
        let x = dare(&a4, &b4, &q4, 1.0).unwrap();
        let xb = x * b4;
        let res = q4 + a4.transpose() * (x - xb * xb.transpose() / (1.0 + b4.dot(&xb))) * a4 - x;
        assert!(
            res.norm() < 1e-9 * x.norm(),
            "residual {}",
            res.norm() / x.norm()
        );
    }
}
