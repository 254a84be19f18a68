//! Butterworth low-pass (Sec. 5.2: 5th order, 50 Hz) and high-pass (an
//! AC-coupled sensor) filters as cascaded second-order sections from the
//! bilinear transform with pre-warping, and zero-phase forward–backward
//! filtering.

use std::f64::consts::PI;

/// Why a filter cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("cutoff {cutoff_hz} Hz must be between 0 and the Nyquist frequency {nyquist_hz} Hz")]
    Cutoff { cutoff_hz: f64, nyquist_hz: f64 },
    #[error("order must be 1..=12, got {0}")]
    Order(usize),
}

/// One section: y = (b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²) x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    pub b: [f64; 3],
    pub a: [f64; 2],
}

/// A digital Butterworth filter as cascaded sections.
#[derive(Debug, Clone, PartialEq)]
pub struct Butterworth {
    pub sections: Vec<Section>,
}

impl Butterworth {
    /// Low-pass of `order` with −3 dB at `cutoff_hz` for samples at `fs_hz`.
    pub fn low_pass(order: usize, cutoff_hz: f64, fs_hz: f64) -> Result<Self, FilterError> {
        Self::design(order, cutoff_hz, fs_hz, false)
    }

    /// High-pass of `order` with −3 dB at `cutoff_hz` for samples at `fs_hz`.
    pub fn high_pass(order: usize, cutoff_hz: f64, fs_hz: f64) -> Result<Self, FilterError> {
        Self::design(order, cutoff_hz, fs_hz, true)
    }

    fn design(order: usize, cutoff_hz: f64, fs_hz: f64, high: bool) -> Result<Self, FilterError> {
        if !(1..=12).contains(&order) {
            return Err(FilterError::Order(order));
        }
        if !(cutoff_hz > 0.0 && cutoff_hz < fs_hz / 2.0) {
            return Err(FilterError::Cutoff {
                cutoff_hz,
                nyquist_hz: fs_hz / 2.0,
            });
        }
        // Pre-warped analog cutoff; analog poles wa·exp(iπ(2k+n+1)/(2n)).
        // Low-pass sections |p|²/(s² − 2 re s + |p|²), high-pass s²/(…); the
        // bilinear s = k2 (z − 1)/(z + 1) gives the same denominators.
        let k2 = 2.0 * fs_hz;
        let wa = k2 * (PI * cutoff_hz / fs_hz).tan();
        let mut sections = Vec::new();
        for k in 0..order / 2 {
            let theta = PI * (2 * k + order + 1) as f64 / (2 * order) as f64;
            let (re, im) = (wa * theta.cos(), wa * theta.sin());
            let p2 = re * re + im * im;
            let a0 = k2 * k2 - 2.0 * re * k2 + p2;
            let a1 = 2.0 * (p2 - k2 * k2);
            let a2 = k2 * k2 + 2.0 * re * k2 + p2;
            let b = if high {
                let g = k2 * k2 / a0;
                [g, -2.0 * g, g]
            } else {
                let g = p2 / a0;
                [g, 2.0 * g, g]
            };
            sections.push(Section {
                b,
                a: [a1 / a0, a2 / a0],
            });
        }
        if order % 2 == 1 {
            // Real pole −wa: wa/(s + wa) or s/(s + wa).
            let a0 = k2 + wa;
            let b = if high {
                [k2 / a0, -k2 / a0, 0.0]
            } else {
                [wa / a0, wa / a0, 0.0]
            };
            sections.push(Section {
                b,
                a: [(wa - k2) / a0, 0.0],
            });
        }
        Ok(Self { sections })
    }

    /// |H(e^{jω})| at `f_hz`.
    pub fn gain(&self, f_hz: f64, fs_hz: f64) -> f64 {
        let w = 2.0 * PI * f_hz / fs_hz;
        let (c1, s1, c2, s2) = (w.cos(), w.sin(), (2.0 * w).cos(), (2.0 * w).sin());
        self.sections
            .iter()
            .map(|s| {
                let num = ((s.b[0] + s.b[1] * c1 + s.b[2] * c2).powi(2)
                    + (s.b[1] * s1 + s.b[2] * s2).powi(2))
                .sqrt();
                let den = ((1.0 + s.a[0] * c1 + s.a[1] * c2).powi(2)
                    + (s.a[0] * s1 + s.a[1] * s2).powi(2))
                .sqrt();
                num / den
            })
            .product()
    }

    /// Causal filtering (direct form II transposed), starting at rest.
    pub fn filter(&self, x: &[f64]) -> Vec<f64> {
        let mut y = x.to_vec();
        for s in &self.sections {
            let (mut z1, mut z2) = (0.0, 0.0);
            for v in y.iter_mut() {
                let xin = *v;
                let out = s.b[0] * xin + z1;
                z1 = s.b[1] * xin - s.a[0] * out + z2;
                z2 = s.b[2] * xin - s.a[1] * out;
                *v = out;
            }
        }
        y
    }

    /// Samples for the slowest pole to decay by e⁻⁸: |p|ⁿ = e⁻⁸.
    fn settling_samples(&self) -> usize {
        self.sections
            .iter()
            .map(|s| {
                // |p|² = a2 for a complex pair; |p| = |a1| for a real pole.
                let r = if s.a[1] > 0.0 {
                    s.a[1].sqrt()
                } else {
                    s.a[0].abs()
                };
                if r > 0.0 && r < 1.0 {
                    (-8.0 / r.ln()).ceil() as usize
                } else {
                    0
                }
            })
            .max()
            .unwrap_or(0)
    }

    /// Zero-phase filtering: forward, then backward (squared magnitude, no
    /// delay). The ends are padded by odd reflection over the filter's
    /// settling time (at least 6 samples per section) so start-up
    /// transients decay before the signal begins.
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n == 0 {
            return Vec::new();
        }
        let pad = (6 * self.sections.len())
            .max(self.settling_samples())
            .min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        ext.extend((1..=pad).rev().map(|i| 2.0 * x[0] - x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=pad).map(|i| 2.0 * x[n - 1] - x[n - 1 - i]));
        let mut y = self.filter(&ext);
        y.reverse();
        let mut y = self.filter(&y);
        y.reverse();
        y[pad..pad + n].to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifth_order_50_hz_at_5_khz_has_butterworth_response() {
        let f = Butterworth::low_pass(5, 50.0, 5000.0).unwrap();
        assert_eq!(f.sections.len(), 3);
        assert!((f.gain(0.0, 5000.0) - 1.0).abs() < 1e-12);
        assert!((f.gain(50.0, 5000.0) - 0.5f64.sqrt()).abs() < 1e-9);
        // Maximally flat: |H|² = 1/(1 + (Ωw/Ωc)^10) with pre-warped Ω.
        for fr in [10.0, 30.0, 80.0, 200.0] {
            let r = (PI * fr / 5000.0).tan() / (PI * 50.0 / 5000.0).tan();
            let want = 1.0 / (1.0 + r.powi(10)).sqrt();
            assert!((f.gain(fr, 5000.0) - want).abs() < 1e-9, "{fr} Hz");
        }
    }

    #[test]
    fn filtfilt_has_no_delay_and_removes_high_frequency() {
        let fs = 1000.0;
        let f = Butterworth::low_pass(5, 50.0, fs).unwrap();
        let n = 4000;
        let low: Vec<f64> = (0..n)
            .map(|i| (2.0 * PI * 3.0 * i as f64 / fs).sin())
            .collect();
        let noisy: Vec<f64> = low
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.3 * (2.0 * PI * 200.0 * i as f64 / fs).sin())
            .collect();
        let y = f.filtfilt(&noisy);
        let err = y[200..n - 200]
            .iter()
            .zip(&low[200..n - 200])
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(err < 2e-3, "max error {err}");
    }

    #[test]
    fn high_pass_has_butterworth_response_and_blocks_dc() {
        // |H|² = (f/fc)^2n / (1 + (f/fc)^2n) for the analog prototype; the
        // pre-warped bilinear map keeps −3 dB at fc exactly.
        for order in 1..=4 {
            let f = Butterworth::high_pass(order, 0.5, 1000.0).unwrap();
            assert!((f.gain(0.5, 1000.0) - 0.5f64.sqrt()).abs() < 1e-9);
            let r: f64 = 4.0;
            let expected = (r.powi(2 * order as i32) / (1.0 + r.powi(2 * order as i32))).sqrt();
            assert!(
                (f.gain(2.0, 1000.0) - expected).abs() < 1e-4,
                "order {order}"
            );
            let y = f.filter(&vec![1.0; 20000]);
            assert!(
                y[19999].abs() < 1e-6,
                "order {order}: DC passes {}",
                y[19999]
            );
        }
    }

    #[test]
    fn bad_cutoff_is_an_error() {
        assert!(Butterworth::low_pass(5, 3000.0, 5000.0).is_err());
        assert!(Butterworth::low_pass(0, 10.0, 5000.0).is_err());
    }
}
