//! Linear time-invariant systems: the continuous form of Eq. 3.4–3.5 and its
//! exact zero-order-hold discretization (Eq. 3.9).

use nalgebra::{Complex, DMatrix, DVector, SMatrix, SVector};

use crate::{Error, Result, linalg};

/// ẋ = A x + B u, y = C x + D u (Eq. 3.4–3.5, with the ground acceleration
/// treated as one more input column).
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

impl StateSpace {
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>) -> Result<Self> {
        let n = a.nrows();
        if a.ncols() != n
            || b.nrows() != n
            || c.ncols() != n
            || d.nrows() != c.nrows()
            || d.ncols() != b.ncols()
        {
            return Err(Error::numerical(
                "state space",
                format!(
                    "inconsistent sizes A {:?}, B {:?}, C {:?}, D {:?}",
                    a.shape(),
                    b.shape(),
                    c.shape(),
                    d.shape()
                ),
            ));
        }
        Ok(Self { a, b, c, d })
    }

    pub fn states(&self) -> usize {
        self.a.nrows()
    }
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }

    /// The same system with `n` states: the extra ones decoupled, neither
    /// driven nor seen, decaying at 1/s (so a fixed-size loop of `n` states
    /// runs a lower-order model unchanged). Fails above `n` states.
    pub fn padded(&self, n: usize) -> Result<Self> {
        let m = self.states();
        if m > n {
            return Err(Error::invalid(
                "state space",
                format!("{m} states, more than the {n} this loop holds"),
            ));
        }
        let mut a = DMatrix::zeros(n, n);
        a.view_mut((0, 0), (m, m)).copy_from(&self.a);
        for i in m..n {
            a[(i, i)] = -1.0;
        }
        let mut b = DMatrix::zeros(n, self.inputs());
        b.view_mut((0, 0), (m, self.inputs())).copy_from(&self.b);
        let mut c = DMatrix::zeros(self.outputs(), n);
        c.view_mut((0, 0), (self.outputs(), m)).copy_from(&self.c);
        Self::new(a, b, c, self.d.clone())
    }

    /// G(jω) = C (jωI − A)⁻¹ B + D at `f_hz`, every output × input entry.
    pub fn frequency_response(&self, f_hz: f64) -> Result<DMatrix<Complex<f64>>> {
        let n = self.states();
        let s = Complex::new(0.0, 2.0 * std::f64::consts::PI * f_hz);
        let cplx = |m: &DMatrix<f64>| m.map(|v| Complex::new(v, 0.0));
        let si_a = DMatrix::<Complex<f64>>::identity(n, n) * s - cplx(&self.a);
        let x = si_a
            .lu()
            .solve(&cplx(&self.b))
            .ok_or_else(|| Error::numerical("frequency response", format!("pole at {f_hz} Hz")))?;
        Ok(cplx(&self.c) * x + cplx(&self.d))
    }

    /// Exact ZOH discretization at `dt` seconds into a fixed-size system for the
    /// hot loop. The sizes must match the model (checked).
    pub fn discretize<const N: usize, const M: usize, const P: usize>(
        &self,
        dt: f64,
    ) -> Result<Discrete<N, M, P>> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::invalid(
                "dt",
                format!("must be a positive time step, got {dt}"),
            ));
        }
        if (self.states(), self.inputs(), self.outputs()) != (N, M, P) {
            return Err(Error::numerical(
                "discretize",
                format!(
                    "model has {} states, {} inputs, {} outputs; expected {N}, {M}, {P}",
                    self.states(),
                    self.inputs(),
                    self.outputs()
                ),
            ));
        }
        let (ad, bd) = linalg::zoh(&self.a, &self.b, dt);
        Ok(Discrete {
            a: SMatrix::from_iterator(ad.iter().copied()),
            b: SMatrix::from_iterator(bd.iter().copied()),
            c: SMatrix::from_iterator(self.c.iter().copied()),
            d: SMatrix::from_iterator(self.d.iter().copied()),
            dt,
        })
    }
}

impl StateSpace {
    /// Exact ZOH discretization at `dt` seconds into a system of any size
    /// that steps without allocating ([`DiscreteDyn`]): for the sizes a
    /// model file decides (a controller of n floors and m devices).
    pub fn discretize_dyn(&self, dt: f64) -> Result<DiscreteDyn> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::invalid(
                "dt",
                format!("must be a positive time step, got {dt}"),
            ));
        }
        let (a, b) = linalg::zoh(&self.a, &self.b, dt);
        Ok(DiscreteDyn {
            x: DVector::zeros(self.states()),
            next: DVector::zeros(self.states()),
            y: DVector::zeros(self.outputs()),
            a,
            b,
            c: self.c.clone(),
            d: self.d.clone(),
        })
    }
}

/// [`Discrete`] of run-time sizes with its state: each step computes into
/// buffers made at construction.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteDyn {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    x: DVector<f64>,
    next: DVector<f64>,
    y: DVector<f64>,
}

impl DiscreteDyn {
    /// y[k] = C x[k] + D u[k], then x[k+1] = A x[k] + B u[k]; returns y[k].
    /// `u` has the system's inputs.
    pub fn step(&mut self, u: &DVector<f64>) -> &DVector<f64> {
        self.y.gemv(1.0, &self.c, &self.x, 0.0);
        self.y.gemv(1.0, &self.d, u, 1.0);
        self.next.gemv(1.0, &self.a, &self.x, 0.0);
        self.next.gemv(1.0, &self.b, u, 1.0);
        std::mem::swap(&mut self.x, &mut self.next);
        &self.y
    }

    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }
}

/// x[k+1] = Ad x[k] + Bd u[k], y[k] = C x[k] + D u[k] (Eq. 3.9), fixed sizes so
/// a step is a few dozen fused multiply-adds without allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct Discrete<const N: usize, const M: usize, const P: usize> {
    pub a: SMatrix<f64, N, N>,
    pub b: SMatrix<f64, N, M>,
    pub c: SMatrix<f64, P, N>,
    pub d: SMatrix<f64, P, M>,
    /// Sample period [s].
    pub dt: f64,
}

impl<const N: usize, const M: usize, const P: usize> Discrete<N, M, P> {
    /// y[k] for the current state and input.
    #[inline]
    pub fn output(&self, x: &SVector<f64, N>, u: &SVector<f64, M>) -> SVector<f64, P> {
        self.c * x + self.d * u
    }

    /// x[k+1] from x[k] and the input held over the step.
    #[inline]
    pub fn advance(&self, x: &SVector<f64, N>, u: &SVector<f64, M>) -> SVector<f64, N> {
        self.a * x + self.b * u
    }

    /// [`Self::output`] and [`Self::advance`] in one pass over x and u, the
    /// hot loop's step. Every entry sums its terms in column order, as the
    /// matrix products do (`c₀x₀ + c₁x₁ + …`, then the inputs', then the
    /// two sums), so the result is the same to the bit; a column is a
    /// contiguous run of the column-major storage, which the compiler turns
    /// into vector operations.
    #[inline]
    pub fn output_and_advance(
        &self,
        x: &SVector<f64, N>,
        u: &SVector<f64, M>,
    ) -> (SVector<f64, P>, SVector<f64, N>) {
        let (cx, ax) = columns::<P, N>(self.c.as_slice(), self.a.as_slice(), x.as_slice());
        let (du, bu) = columns::<P, N>(self.d.as_slice(), self.b.as_slice(), u.as_slice());
        (
            SVector::from_fn(|i, _| cx[i] + du[i]),
            SVector::from_fn(|i, _| ax[i] + bu[i]),
        )
    }
}

/// `(C v, A v)` for column-major `c` (P rows) and `a` (N rows), each entry
/// summed over the columns in order, the first term as is (so a −0.0 stays
/// −0.0, as in the matrix product).
#[inline(always)]
fn columns<const P: usize, const N: usize>(
    c: &[f64],
    a: &[f64],
    v: &[f64],
) -> ([f64; P], [f64; N]) {
    let (mut cv, mut av) = ([0.0; P], [0.0; N]);
    for (j, &vj) in v.iter().enumerate() {
        let (cj, aj) = (&c[j * P..(j + 1) * P], &a[j * N..(j + 1) * N]);
        if j == 0 {
            for (s, c) in cv.iter_mut().zip(cj) {
                *s = c * vj;
            }
            for (s, a) in av.iter_mut().zip(aj) {
                *s = a * vj;
            }
        } else {
            for (s, c) in cv.iter_mut().zip(cj) {
                *s += c * vj;
            }
            for (s, a) in av.iter_mut().zip(aj) {
                *s += a * vj;
            }
        }
    }
    (cv, av)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fused step equals the two products to the bit, a −0.0 included.
    #[test]
    fn output_and_advance_is_output_and_advance_to_the_bit() {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut r = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let d: Discrete<6, 2, 9> = Discrete {
            a: SMatrix::from_fn(|_, _| r()),
            b: SMatrix::from_fn(|_, _| r()),
            c: SMatrix::from_fn(|_, _| r() * 1e3),
            d: SMatrix::from_fn(|_, _| r() * 1e-3),
            dt: 2e-4,
        };
        for _ in 0..1000 {
            let x = SVector::from_fn(|_, _| r());
            let u = SVector::from_fn(|_, _| r() * 1e6);
            let (y, next) = d.output_and_advance(&x, &u);
            assert_eq!(y, d.output(&x, &u));
            assert_eq!(next, d.advance(&x, &u));
        }
        // A zero row times −0.0: the product keeps the sign.
        let z: Discrete<1, 1, 1> = Discrete {
            a: SMatrix::from_element(1.0),
            b: SMatrix::from_element(0.0),
            c: SMatrix::from_element(1.0),
            d: SMatrix::from_element(0.0),
            dt: 1.0,
        };
        let (x, u) = (SVector::from_element(-0.0), SVector::from_element(-1.0));
        let (y, next) = z.output_and_advance(&x, &u);
        assert_eq!(y[0].to_bits(), z.output(&x, &u)[0].to_bits());
        assert_eq!(next[0].to_bits(), z.advance(&x, &u)[0].to_bits());
    }
}
