//! Linear time-invariant systems: the continuous form of Eq. 3.4–3.5 and its
//! exact zero-order-hold discretization (Eq. 3.9).

use nalgebra::{Complex, DMatrix, SMatrix, SVector};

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
}
