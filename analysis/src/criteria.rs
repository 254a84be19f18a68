//! Evaluation criteria, seed Table 3.1 (values are fractions; multiply by
//! 100 for the seed's percentages). `actual` is the response under test,
//! `reference` the one it is judged against (e.g. the shake table).

/// RMS of a signal about its mean, Eq. 3.37.
pub fn rms(x: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    (x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt()
}

/// RMS of the difference of two signals, Eq. 3.38.
pub fn rms_error(actual: &[f64], reference: &[f64]) -> f64 {
    let n = actual.len().min(reference.len());
    if n == 0 {
        return 0.0;
    }
    (actual
        .iter()
        .zip(reference)
        .map(|(a, r)| (a - r) * (a - r))
        .sum::<f64>()
        / n as f64)
        .sqrt()
}

fn peak(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

fn range(x: &[f64]) -> f64 {
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
    if lo.is_finite() { hi - lo } else { 0.0 }
}

fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 { num / den } else { f64::NAN }
}

/// J1 (displacement) / J3 (acceleration): RMS error over the reference RMS.
pub fn normalized_rms_error(actual: &[f64], reference: &[f64]) -> f64 {
    ratio(rms_error(actual, reference), rms(reference))
}

/// J2 / J4: |peak actual − peak reference| over the peak reference.
pub fn peak_error(actual: &[f64], reference: &[f64]) -> f64 {
    ratio((peak(actual) - peak(reference)).abs(), peak(reference))
}

/// J5 / J6: RMS error over the reference's range (max − min).
pub fn range_normalized_rms_error(actual: &[f64], reference: &[f64]) -> f64 {
    ratio(rms_error(actual, reference), range(reference))
}

/// J7 / J8: the normalized RMS error in a window of `window` samples slid
/// along the signals (centred; shorter at the ends). Running sums make it
/// O(n), the seed's convolution in closed form.
pub fn moving_normalized_rms_error(actual: &[f64], reference: &[f64], window: usize) -> Vec<f64> {
    let n = actual.len().min(reference.len());
    let w = window.max(1);
    let (mut se, mut sr, mut srr) = (vec![0.0; n + 1], vec![0.0; n + 1], vec![0.0; n + 1]);
    for i in 0..n {
        let e = actual[i] - reference[i];
        se[i + 1] = se[i] + e * e;
        sr[i + 1] = sr[i] + reference[i];
        srr[i + 1] = srr[i] + reference[i] * reference[i];
    }
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(w / 2);
            let hi = (lo + w).min(n);
            let m = (hi - lo) as f64;
            let err = ((se[hi] - se[lo]) / m).sqrt();
            let mean = (sr[hi] - sr[lo]) / m;
            let var = ((srr[hi] - srr[lo]) / m - mean * mean).max(0.0);
            ratio(err, var.sqrt())
        })
        .collect()
}

/// J1–J6 for one floor, and their average (the "criteria average").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorCriteria {
    pub j: [f64; 6],
}

impl FloorCriteria {
    /// From the floor's displacement and acceleration (either may be absent,
    /// then its criteria are NaN and left out of the average).
    pub fn new(disp: Option<(&[f64], &[f64])>, accel: Option<(&[f64], &[f64])>) -> Self {
        let nan = f64::NAN;
        let (j1, j2, j5) = disp.map_or((nan, nan, nan), |(a, r)| {
            (
                normalized_rms_error(a, r),
                peak_error(a, r),
                range_normalized_rms_error(a, r),
            )
        });
        let (j3, j4, j6) = accel.map_or((nan, nan, nan), |(a, r)| {
            (
                normalized_rms_error(a, r),
                peak_error(a, r),
                range_normalized_rms_error(a, r),
            )
        });
        Self {
            j: [j1, j2, j3, j4, j5, j6],
        }
    }

    /// Mean of the finite criteria.
    pub fn average(&self) -> f64 {
        let v: Vec<f64> = self.j.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }
}

/// The bound of each criterion J1…J6 [fraction]: the largest value the
/// seed's Table 6.1 reports for it over every RTHS run it judged a valid
/// stand-in for the shake table (El Centro, Kobe and Morgan Hill; POFF,
/// PON and SA; floors 1–3). A run within them all errs no more than the
/// seed's own verified runs did.
pub const TABLE_6_1_BOUNDS: [f64; 6] = [0.5112, 0.2950, 0.4525, 0.2413, 0.1085, 0.0994];

/// The bound of the criteria average (Table 6.1's largest, Kobe PON floor 1).
pub const TABLE_6_1_AVERAGE_BOUND: f64 = 0.2233;

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(amp: f64, phase: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| amp * (2.0 * std::f64::consts::PI * i as f64 / 100.0 + phase).sin())
            .collect()
    }

    #[test]
    fn scaled_copy_has_known_criteria() {
        // actual = 1.1 · reference ⇒ J1 = J2 = 0.1, J5 = 0.1·RMS/range = 0.1/(2√2).
        let r = sine(2.0, 0.0, 10_000);
        let a: Vec<f64> = r.iter().map(|v| 1.1 * v).collect();
        assert!((normalized_rms_error(&a, &r) - 0.1).abs() < 1e-9);
        assert!((peak_error(&a, &r) - 0.1).abs() < 1e-9);
        assert!((range_normalized_rms_error(&a, &r) - 0.1 / (2.0 * 2f64.sqrt())).abs() < 1e-4);
    }

    #[test]
    fn phase_shift_error_is_chord_length() {
        // RMS(sin(θ+φ) − sin θ)/RMS(sin θ) = 2 sin(φ/2).
        let r = sine(1.0, 0.0, 10_000);
        let a = sine(1.0, 0.1, 10_000);
        assert!((normalized_rms_error(&a, &r) - 2.0 * (0.05f64).sin()).abs() < 1e-6);
        assert!(peak_error(&a, &r) < 1e-3);
    }

    #[test]
    fn moving_error_localizes_a_burst() {
        let r = sine(1.0, 0.0, 10_000);
        let mut a = r.clone();
        for v in &mut a[5000..5200] {
            *v *= 1.5;
        }
        let m = moving_normalized_rms_error(&a, &r, 200);
        assert!(m[1000] < 1e-12 && m[9000] < 1e-12);
        assert!((m[5100] - 0.5).abs() < 0.01, "{}", m[5100]);
    }

    #[test]
    fn identical_signals_have_zero_criteria_and_average() {
        let r = sine(1.0, 0.3, 1000);
        let c = FloorCriteria::new(Some((&r, &r)), None);
        assert_eq!(c.average(), 0.0);
        assert!(c.j[2].is_nan());
    }
}
