//! The Eigensystem Realization Algorithm (seed Sec. 3.2, after Juang and
//! Pappa 1985): Markov parameters → Hankel matrix (Eq. 3.11) → SVD
//! (Eq. 3.12) → a minimal discrete realization (Eq. 3.13) → modes
//! (Eq. 3.14), each judged by its EMAC (Pappa 1994) and MPC.

use nalgebra::{Complex, DMatrix, DVector};

use crate::Error;

type C64 = Complex<f64>;

/// ERA's sizes: block rows `r` and columns `s` of the Hankel matrix and
/// the model order `n` (twice the number of modes sought).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EraSizes {
    pub rows: usize,
    pub columns: usize,
    pub order: usize,
}

/// One identified mode.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifiedMode {
    /// Natural frequency |s| / 2π [Hz] (exact, not Eq. 3.15's approximation).
    pub frequency_hz: f64,
    /// Damping ratio −Re(s) / |s| (Eq. 3.14d).
    pub damping: f64,
    /// The complex mode shape at the outputs (Eq. 3.14e).
    pub shape: Vec<C64>,
    /// Extended modal amplitude coherence, 0–1: how consistently the
    /// mode's amplitude and phase run through the data.
    pub emac: f64,
    /// Modal phase collinearity, 0–1: 1 for a real (classically damped)
    /// shape.
    pub mpc: f64,
}

/// The realization and its modes.
#[derive(Debug, Clone)]
pub struct Realization {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    /// The Hankel matrix's singular values, largest first (all of them,
    /// for choosing the order).
    pub singular_values: Vec<f64>,
    /// The modes with a positive damped frequency, by frequency.
    pub modes: Vec<IdentifiedMode>,
}

/// The Hankel matrices H(0), H(1) of Eq. 3.11 and the SVD of H(0)
/// (Eq. 3.12), once: every model order realizes from them ([`Hankel::realize`]).
pub struct Hankel {
    /// Outputs p, inputs m, block rows r, block columns s.
    p: usize,
    m: usize,
    r: usize,
    s: usize,
    dt: f64,
    h1: DMatrix<f64>,
    /// Left and right singular vectors, columns by decreasing singular value.
    u: DMatrix<f64>,
    v: DMatrix<f64>,
    /// H(0)'s singular values, largest first.
    pub singular_values: Vec<f64>,
}

impl Hankel {
    /// The Markov parameters `markov[k]` (p outputs × m inputs) are the
    /// impulse response at `k·dt`, `markov[0]` the feedthrough (Eq. 3.10's
    /// Y(1) is `markov[1]`); `rows` × `columns` blocks.
    pub fn new(
        markov: &[DMatrix<f64>],
        dt: f64,
        rows: usize,
        columns: usize,
    ) -> Result<Self, Error> {
        let (r, s) = (rows, columns);
        let (p, m) = markov
            .first()
            .map(|y| (y.nrows(), y.ncols()))
            .ok_or_else(|| Error::Data("ERA: no impulse response".into()))?;
        if r == 0 || s == 0 {
            return Err(Error::Data(
                "ERA: the Hankel sizes and the order must be positive".into(),
            ));
        }
        if markov.len() < r + s + 1 {
            return Err(Error::Data(format!(
                "ERA: {r} rows + {s} columns need {} samples of impulse response, the data has {}",
                r + s + 1,
                markov.len()
            )));
        }
        let hankel = |shift: usize| {
            DMatrix::from_fn(r * p, s * m, |i, j| {
                markov[1 + shift + i / p + j / m][(i % p, j % m)]
            })
        };
        let svd = hankel(0).svd(true, true);
        let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
            return Err(Error::Data("ERA: the SVD did not converge".into()));
        };
        // nalgebra orders singular values largest first only after sorting.
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|a, b| svd.singular_values[*b].total_cmp(&svd.singular_values[*a]));
        Ok(Self {
            p,
            m,
            r,
            s,
            dt,
            h1: hankel(1),
            u: DMatrix::from_fn(r * p, order.len(), |i, j| u[(i, order[j])]),
            v: DMatrix::from_fn(s * m, order.len(), |i, j| vt[(order[j], i)]),
            singular_values: order.iter().map(|i| svd.singular_values[*i]).collect(),
        })
    }

    /// The realization of order `n` (Eq. 3.13) and its modes.
    pub fn realize(&self, n: usize) -> Result<Realization, Error> {
        let Self { p, m, r, s, .. } = *self;
        if n == 0 {
            return Err(Error::Data(
                "ERA: the Hankel sizes and the order must be positive".into(),
            ));
        }
        if n > (r * p).min(s * m) {
            return Err(Error::Data(format!(
                "ERA: order {n} above the Hankel matrix's rank bound {} ({r}·{p} × {s}·{m})",
                (r * p).min(s * m)
            )));
        }
        let sv = &self.singular_values;
        if sv[n - 1] <= sv[0] * 1e-13 {
            return Err(Error::Data(format!(
                "ERA: order {n} above the data's rank ({} singular values above the noise floor)",
                sv.iter().take_while(|v| **v > sv[0] * 1e-13).count()
            )));
        }
        let pn = self.u.columns(0, n);
        let qn = self.v.columns(0, n);
        let d_half = DVector::from_fn(n, |i, _| sv[i].sqrt());
        let d_inv_half = d_half.map(|v| 1.0 / v);
        let a = DMatrix::from_diagonal(&d_inv_half)
            * pn.transpose()
            * &self.h1
            * qn
            * DMatrix::from_diagonal(&d_inv_half);
        let observability = pn * DMatrix::from_diagonal(&d_half);
        let controllability = DMatrix::from_diagonal(&d_half) * qn.transpose();
        let b = controllability.columns(0, m).into_owned();
        let c = observability.rows(0, p).into_owned();
        let modes = modes_of(
            &a,
            &observability,
            &controllability,
            (p, m),
            (r, s),
            self.dt,
        )?;
        Ok(Realization {
            a,
            b,
            c,
            singular_values: sv.clone(),
            modes,
        })
    }
}

/// ERA of order `sizes.order` on the Markov parameters ([`Hankel::new`]).
pub fn era(markov: &[DMatrix<f64>], dt: f64, sizes: EraSizes) -> Result<Realization, Error> {
    Hankel::new(markov, dt, sizes.rows, sizes.columns)?.realize(sizes.order)
}

/// Eq. 3.14 and the modal quality of each eigenvalue of `a` with a
/// positive imaginary part.
fn modes_of(
    a: &DMatrix<f64>,
    observability: &DMatrix<f64>,
    controllability: &DMatrix<f64>,
    (p, m): (usize, usize),
    (r, s): (usize, usize),
    dt: f64,
) -> Result<Vec<IdentifiedMode>, Error> {
    let ac = a.map(|v| C64::new(v, 0.0));
    let mut modes = Vec::new();
    for z in a.complex_eigenvalues().iter() {
        if z.im <= 0.0 || z.norm() == 0.0 {
            continue;
        }
        let sl = z.ln() / dt;
        let wn = sl.norm();
        let v = eigenvector(&ac, *z)?;
        // Modal observability and controllability: O v and w* Q, with w
        // the left eigenvector (the row of V⁻¹ for this mode).
        let w = eigenvector(&ac.adjoint(), z.conj())?;
        let scale = w.dotc(&v);
        let ov = observability.map(|x| C64::new(x, 0.0)) * &v;
        let qw = controllability.map(|x| C64::new(x, 0.0)).transpose() * w.conjugate();
        let qw = qw / scale;
        let shape: Vec<C64> = (0..p).map(|i| ov[i]).collect();
        let out_emac = coherence(&ov, p, r, *z);
        let in_emac = coherence(&qw, m, s, *z);
        modes.push(IdentifiedMode {
            frequency_hz: wn / std::f64::consts::TAU,
            damping: -sl.re / wn,
            mpc: mpc(&shape),
            emac: out_emac * in_emac,
            shape,
        });
    }
    modes.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    Ok(modes)
}

/// An eigenvector of `a` for its eigenvalue `z`, by inverse iteration on
/// `a − z'I` with `z'` a hair off `z` (nalgebra has no eigenvectors of
/// a general matrix).
fn eigenvector(a: &DMatrix<C64>, z: C64) -> Result<DVector<C64>, Error> {
    let n = a.nrows();
    let shift = z + C64::new(1e-10, 1e-10) * (1.0 + z.norm());
    let lu = (a - DMatrix::from_diagonal_element(n, n, shift)).lu();
    let mut v = DVector::from_fn(n, |i, _| C64::new(1.0 + (i as f64 * 0.37).sin(), 0.3));
    for _ in 0..3 {
        v = lu
            .solve(&v)
            .ok_or_else(|| Error::Data("ERA: a singular eigenproblem".into()))?;
        let norm = v.norm();
        if !norm.is_finite() || norm == 0.0 {
            return Err(Error::Data("ERA: an eigenvector did not converge".into()));
        }
        v /= C64::new(norm, 0.0);
    }
    Ok(v)
}

/// EMAC of one side (Pappa 1994): `history` holds the mode's amplitude at
/// `channels` channels for `blocks` time shifts (block after block). The
/// last block, as identified, against the first advanced by z^(blocks−1):
/// magnitude ratio times phase agreement (zero at 45°), weighted by each
/// channel's share of the mode.
fn coherence(history: &DVector<C64>, channels: usize, blocks: usize, z: C64) -> f64 {
    let advance = z.powu((blocks - 1) as u32);
    let (mut sum, mut weight) = (0.0, 0.0);
    for q in 0..channels {
        let first = history[q];
        let last = history[(blocks - 1) * channels + q];
        let predicted = first * advance;
        let (a, b) = (last.norm(), predicted.norm());
        if a == 0.0 || b == 0.0 {
            continue;
        }
        let ratio = (a / b).min(b / a);
        let dphase = (last / predicted).arg().abs();
        let phase = (1.0 - dphase / std::f64::consts::FRAC_PI_4).max(0.0);
        let w = first.norm_sqr();
        sum += w * ratio * phase;
        weight += w;
    }
    if weight > 0.0 { sum / weight } else { 0.0 }
}

/// Modal phase collinearity of a complex shape: ((λ₁ − λ₂)/(λ₁ + λ₂))² of
/// the 2×2 covariance of its real and imaginary parts; 1 when every
/// component has the same phase (up to sign).
pub fn mpc(shape: &[C64]) -> f64 {
    let (sxx, syy, sxy) = shape.iter().fold((0.0, 0.0, 0.0), |(xx, yy, xy), c| {
        (xx + c.re * c.re, yy + c.im * c.im, xy + c.re * c.im)
    });
    let tr = sxx + syy;
    if tr == 0.0 {
        return 0.0;
    }
    let det = sxx * syy - sxy * sxy;
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (l1, l2) = (tr / 2.0 + disc, tr / 2.0 - disc);
    ((l1 - l2) / (l1 + l2)).powi(2)
}

/// The real mode shape of Eq. 3.16: the complex shape rotated by its
/// first component's phase, then each component's magnitude with the sign
/// of its real part.
pub fn real_shape(shape: &[C64]) -> Vec<f64> {
    let reference = shape
        .iter()
        .copied()
        .find(|c| c.norm() > 0.0)
        .unwrap_or(C64::new(1.0, 0.0));
    let phase = reference / reference.norm();
    shape
        .iter()
        .map(|c| {
            let r = c / phase;
            r.re.signum() * r.norm()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rths_models::structure::Structure;

    /// The Markov parameters of the seed's MCK structure (force at floors
    /// 1–3 to the floors' accelerations, exact ZOH at 100 Hz): ERA of order
    /// 6 returns its three modes, EMAC and MPC near 1 for this nearly
    /// classically damped frame.
    #[test]
    fn era_recovers_the_modes_of_a_known_structure() {
        let s = Structure::mck_eq_3_41();
        let dt = 0.01;
        let n = 3;
        let m_inv = s.m.clone().try_inverse().unwrap();
        let mut a = DMatrix::zeros(6, 6);
        a.view_mut((0, 3), (3, 3)).fill_with_identity();
        a.view_mut((3, 0), (3, 3)).copy_from(&(-(&m_inv * &s.k)));
        a.view_mut((3, 3), (3, 3)).copy_from(&(-(&m_inv * &s.c)));
        let mut aug = DMatrix::zeros(9, 9);
        aug.view_mut((0, 0), (6, 6)).copy_from(&a);
        aug.view_mut((3, 6), (3, 3)).copy_from(&m_inv);
        let e = (aug * dt).exp();
        let (ad, bd) = (
            e.view((0, 0), (6, 6)).into_owned(),
            e.view((0, 6), (6, 3)).into_owned(),
        );
        let c = a.rows(3, 3).into_owned();
        let mut markov = vec![m_inv.clone()];
        let mut x = bd.clone();
        for _ in 0..600 {
            markov.push(&c * &x);
            x = &ad * x;
        }
        let r = era(
            &markov,
            dt,
            EraSizes {
                rows: 60,
                columns: 180,
                order: 6,
            },
        )
        .unwrap();
        let truth = s.modes().unwrap();
        assert_eq!(r.modes.len(), n);
        for (m, t) in r.modes.iter().zip(&truth) {
            assert!(
                (m.frequency_hz - t.frequency_hz).abs() < 1e-6 * t.frequency_hz,
                "{} vs {}",
                m.frequency_hz,
                t.frequency_hz
            );
            assert!(
                (m.damping - t.damping_ratio).abs() < 1e-6,
                "{} vs {}",
                m.damping,
                t.damping_ratio
            );
            assert!(m.emac > 0.99 && m.mpc > 0.95, "{m:?}");
        }
        // A higher order than the data's rank is refused.
        let too_high = era(
            &markov,
            dt,
            EraSizes {
                rows: 60,
                columns: 180,
                order: 10,
            },
        );
        assert!(too_high.is_err());
        // Real shapes by Eq. 3.16: the first mode bends all floors one way.
        let first = real_shape(&r.modes[0].shape);
        assert!(first.iter().all(|v| *v > 0.0), "{first:?}");
    }

    #[test]
    fn mpc_is_one_for_a_real_shape_and_low_for_a_rotating_one() {
        let real = [C64::new(1.0, 0.5), C64::new(2.0, 1.0), C64::new(-1.0, -0.5)];
        assert!((mpc(&real) - 1.0).abs() < 1e-12);
        let rotating = [C64::new(1.0, 0.0), C64::new(0.0, 1.0)];
        assert!(mpc(&rotating) < 1e-12);
    }
}
