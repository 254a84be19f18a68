//! The time axis of a sampled record: its rate from a least-squares line
//! through every row, so that a time column rounded to a few digits (as
//! exported files often are) is read at its true rate, while a gap or a
//! time that goes back is an error naming its row.

/// Deviation from the uniform grid accepted beyond the column's rounding,
/// as a fraction of a step: clock jitter far below a lost sample (a whole
/// step).
pub const MAX_JITTER: f64 = 0.01;

/// The finest decimal digit a rounded column is looked for at.
const MAX_DECIMALS: i32 = 12;

/// A uniform time axis t_k = t0 + k·dt fitted to a time column.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeBase {
    pub t0_s: f64,
    pub dt_s: f64,
    /// Largest |t_k − (t0 + k·dt)| over the rows, as a fraction of dt.
    pub jitter: f64,
}

/// Why a time column is not a uniform axis; `row` is the 0-based index of
/// the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimeError {
    #[error("a time axis needs at least two samples, got {0}")]
    TooShort(usize),
    #[error("time is not finite ({value})")]
    NotFinite { row: usize, value: f64 },
    #[error("time does not increase (t = {value} s after {previous} s)")]
    NotIncreasing {
        row: usize,
        value: f64,
        previous: f64,
    },
    #[error(
        "non-uniform time: a step of {} s where the record's steps are dt = {} s (a gap or a change of rate)",
        sig(*step_s), sig(*dt_s)
    )]
    Gap { row: usize, step_s: f64, dt_s: f64 },
    #[error(
        "non-uniform time: t = {value} s is {deviation:.1} % of a step off the uniform grid fitted to every row, dt = {} s (at most {allowed:.1} % is read as rounding and jitter)",
        sig(*dt_s)
    )]
    Jitter {
        row: usize,
        value: f64,
        /// |t − grid| as a percentage of a step.
        deviation: f64,
        /// The percentage accepted.
        allowed: f64,
        dt_s: f64,
    },
}

impl TimeError {
    /// The 0-based row the error is at (0 when it is about the whole column).
    pub fn row(&self) -> usize {
        match self {
            TimeError::TooShort(_) => 0,
            TimeError::NotFinite { row, .. }
            | TimeError::NotIncreasing { row, .. }
            | TimeError::Gap { row, .. }
            | TimeError::Jitter { row, .. } => *row,
        }
    }
}

impl TimeBase {
    /// Fits the axis to `t`. Each step must lie within ±50 % of the (lower)
    /// median step (else a gap), and every time within half the column's rounding
    /// quantum plus [`MAX_JITTER`] of a step of the least-squares line. The
    /// quantum is the finest power of ten every value is a multiple of
    /// (1e-4 s for a column written with 4 decimals); rounding is read as
    /// such only when the quantum is below half a step, so that a column
    /// too coarse to resolve its own step is not excused.
    pub fn fit(t: &[f64]) -> Result<Self, TimeError> {
        let n = t.len();
        if n < 2 {
            return Err(TimeError::TooShort(n));
        }
        if let Some(row) = t.iter().position(|v| !v.is_finite()) {
            return Err(TimeError::NotFinite { row, value: t[row] });
        }
        if let Some(k) = t.windows(2).position(|w| w[1] <= w[0]) {
            return Err(TimeError::NotIncreasing {
                row: k + 1,
                value: t[k + 1],
                previous: t[k],
            });
        }
        let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        let step_at = steps.clone();
        steps.sort_by(f64::total_cmp);
        // The lower median: with two steps, the smaller is the record's.
        let median = steps[(steps.len() - 1) / 2];
        if let Some(k) = step_at
            .iter()
            .position(|s| (s - median).abs() > 0.5 * median)
        {
            return Err(TimeError::Gap {
                row: k + 1,
                step_s: step_at[k],
                dt_s: median,
            });
        }
        // Least squares of t_k on k, centred for accuracy.
        let km = (n - 1) as f64 / 2.0;
        let tm = t.iter().sum::<f64>() / n as f64;
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for (k, v) in t.iter().enumerate() {
            let dk = k as f64 - km;
            sxy += dk * (v - tm);
            sxx += dk * dk;
        }
        let dt = sxy / sxx;
        let t0 = tm - dt * km;
        let (row, dev) = t
            .iter()
            .enumerate()
            .map(|(k, v)| (k, (v - (t0 + dt * k as f64)).abs() / dt))
            .fold((0, 0.0), |b, x| if x.1 > b.1 { x } else { b });
        let q = quantum(t).filter(|q| *q < 0.5 * dt).unwrap_or(0.0);
        let allowed = MAX_JITTER + 0.5 * q / dt * (1.0 + 1e-6);
        if dev > allowed {
            return Err(TimeError::Jitter {
                row,
                value: t[row],
                deviation: 100.0 * dev,
                allowed: 100.0 * allowed,
                dt_s: dt,
            });
        }
        Ok(Self {
            t0_s: t0,
            dt_s: dt,
            jitter: dev,
        })
    }

    pub fn rate_hz(&self) -> f64 {
        1.0 / self.dt_s
    }

    /// The fitted times of `n` rows.
    pub fn times(&self, n: usize) -> Vec<f64> {
        (0..n).map(|k| self.t0_s + self.dt_s * k as f64).collect()
    }

    /// Whether the column deviates from its line by more than the last
    /// digits of a double (worth telling the user the rate was fitted).
    pub fn is_rounded(&self) -> bool {
        self.jitter > 1e-6
    }
}

/// `x` to 6 significant digits, so that a step printed in an error reads
/// 0.01, not 0.010000000000000002.
fn sig(x: f64) -> f64 {
    format!("{x:.5e}").parse().unwrap_or(x)
}

/// The finest 10^-D (D ≤ [`MAX_DECIMALS`]) every value of `t` is a whole
/// multiple of, if any: the rounding of a column written with D decimals.
/// (A spurious match at a fine D, where the product outgrows a double's
/// digits, only adds a negligible allowance.)
fn quantum(t: &[f64]) -> Option<f64> {
    (0..=MAX_DECIMALS).find_map(|d| {
        let s = 10f64.powi(d);
        t.iter()
            .all(|v| {
                let x = v * s;
                (x - x.round()).abs() <= 1e-9 * x.abs().max(1.0)
            })
            .then(|| 10f64.powi(-d))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rounded(fs: f64, n: usize, decimals: i32) -> Vec<f64> {
        let s = 10f64.powi(decimals);
        (0..n).map(|k| (k as f64 / fs * s).round() / s).collect()
    }

    #[test]
    fn a_rounded_column_gives_the_true_rate() {
        // 3 kHz written with 7 decimals (≤ 0.015 % of a step) down to 4
        // (≤ 15 %): each read at its true rate.
        for (decimals, most) in [(7, 0.00016), (6, 0.0016), (5, 0.016), (4, 0.16)] {
            let tb = TimeBase::fit(&rounded(3000.0, 30_000, decimals)).unwrap();
            assert!((tb.rate_hz() - 3000.0).abs() < 1e-3, "{}", tb.rate_hz());
            assert!(tb.is_rounded() && tb.jitter < most, "{}", tb.jitter);
        }
        // The same jitter in a column with all its digits is not rounding.
        let mut t: Vec<f64> = (0..3000).map(|k| k as f64 / 3000.0).collect();
        t[1500] += 0.05 / 3000.0;
        let e = TimeBase::fit(&t).unwrap_err();
        assert!(matches!(e, TimeError::Jitter { row: 1500, .. }), "{e}");
        // Nor is a column too coarse for its step (0.1 s digits, steps of
        // 0.1 and 0.2 s): the longer step is a gap.
        let e = TimeBase::fit(&[0.0, 0.1, 0.3]).unwrap_err();
        assert!(matches!(e, TimeError::Gap { row: 2, .. }), "{e}");
        // Exact: nothing to say.
        let exact: Vec<f64> = (0..1000).map(|k| k as f64 * 0.001).collect();
        assert!(!TimeBase::fit(&exact).unwrap().is_rounded());
    }

    #[test]
    fn gaps_and_reversals_name_their_row() {
        let mut t: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
        t.remove(40);
        assert_eq!(TimeBase::fit(&t).unwrap_err().row(), 40);
        let mut t: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
        t[60] = t[58];
        let e = TimeBase::fit(&t).unwrap_err();
        assert!(matches!(e, TimeError::NotIncreasing { row: 60, .. }), "{e}");
        // A drift of 2 % of a step in the middle, too small for a gap.
        let mut t: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
        for v in t.iter_mut().skip(50) {
            *v += 0.0004;
        }
        assert!(matches!(
            TimeBase::fit(&t).unwrap_err(),
            TimeError::Jitter { .. }
        ));
    }
}
