//! Spectral estimates for the seed's frequency-domain comparison (Sec. 5.2
//! PSDs) and for locating a model error in frequency and time: Welch
//! power and cross spectra, coherence, and the delay between two signals by
//! cross-correlation and by the slope of the cross-spectrum phase.

use std::f64::consts::PI;

use rustfft::{FftPlanner, num_complex::Complex};

/// One-sided spectra on a common frequency axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectra {
    /// Frequencies [Hz].
    pub f: Vec<f64>,
    /// Auto spectrum of x [unit²/Hz].
    pub pxx: Vec<f64>,
    /// Auto spectrum of y [unit²/Hz].
    pub pyy: Vec<f64>,
    /// Cross spectrum conj(X)·Y [unit²/Hz].
    pub pxy: Vec<Complex<f64>>,
}

impl Spectra {
    /// Magnitude-squared coherence |Pxy|²/(Pxx·Pyy) per frequency.
    pub fn coherence(&self) -> Vec<f64> {
        self.pxy
            .iter()
            .zip(self.pxx.iter().zip(&self.pyy))
            .map(|(c, (a, b))| {
                if *a > 0.0 && *b > 0.0 {
                    c.norm_sqr() / (a * b)
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// The lowest frequency [Hz] below which `share` of x's power lies
    /// (the DC bin left out); 0 for a spectrum without power.
    pub fn band_edge(&self, share: f64) -> f64 {
        let total: f64 = self.pxx.iter().skip(1).sum();
        let mut acc = 0.0;
        (self.f.iter().zip(&self.pxx).skip(1))
            .find(|(_, p)| {
                acc += **p;
                acc >= share * total
            })
            .map_or(0.0, |(f, _)| *f)
    }
}

/// Welch's method: Hann-windowed segments of `segment` samples (rounded down
/// to a power of two, at most the signal length), 50 % overlap, mean removed
/// per segment, density scaling (the one-sided PSD integrates to the variance).
pub fn welch(x: &[f64], y: &[f64], fs_hz: f64, segment: usize) -> Spectra {
    let n = x.len().min(y.len());
    let mut seg = 1usize;
    while seg * 2 <= segment.min(n).max(2) {
        seg *= 2;
    }
    let window: Vec<f64> = (0..seg)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / seg as f64).cos())
        .collect();
    let wpow: f64 = window.iter().map(|w| w * w).sum();
    let fft = FftPlanner::new().plan_fft_forward(seg);
    let bins = seg / 2 + 1;
    let (mut pxx, mut pyy) = (vec![0.0; bins], vec![0.0; bins]);
    let mut pxy = vec![Complex::new(0.0, 0.0); bins];
    let step = (seg / 2).max(1);
    let mut count = 0usize;
    let mut start = 0;
    let prepare = |s: &[f64]| -> Vec<Complex<f64>> {
        let mean = s.iter().sum::<f64>() / s.len() as f64;
        s.iter()
            .zip(&window)
            .map(|(v, w)| Complex::new((v - mean) * w, 0.0))
            .collect()
    };
    while start + seg <= n {
        let mut a = prepare(&x[start..start + seg]);
        let mut b = prepare(&y[start..start + seg]);
        fft.process(&mut a);
        fft.process(&mut b);
        for k in 0..bins {
            pxx[k] += a[k].norm_sqr();
            pyy[k] += b[k].norm_sqr();
            pxy[k] += a[k].conj() * b[k];
        }
        count += 1;
        start += step;
    }
    let scale = 1.0 / (fs_hz * wpow * count.max(1) as f64);
    for k in 0..bins {
        // One-sided: double all but DC and Nyquist.
        let s = if k == 0 || (seg.is_multiple_of(2) && k == bins - 1) {
            scale
        } else {
            2.0 * scale
        };
        pxx[k] *= s;
        pyy[k] *= s;
        pxy[k] *= s;
    }
    Spectra {
        f: (0..bins).map(|k| k as f64 * fs_hz / seg as f64).collect(),
        pxx,
        pyy,
        pxy,
    }
}

/// The lag of `y` behind `x` [s] that maximizes their cross-correlation,
/// searched over ±`max_lag_s`, refined to a fraction of a sample by a
/// parabola through the peak and its neighbours.
pub fn xcorr_delay(x: &[f64], y: &[f64], fs_hz: f64, max_lag_s: f64) -> f64 {
    let n = x.len().min(y.len());
    let max_lag = ((max_lag_s * fs_hz).ceil() as usize).min(n / 2).max(1);
    let r = |lag: isize| -> f64 {
        // Overlap of x[i] with y[i + lag].
        let (i0, i1) = if lag >= 0 {
            (0, n - lag as usize)
        } else {
            ((-lag) as usize, n)
        };
        let s: f64 = (i0..i1)
            .map(|i| x[i] * y[(i as isize + lag) as usize])
            .sum();
        let c = i1.saturating_sub(i0);
        if c > 0 { s / c as f64 } else { 0.0 }
    };
    let lags: Vec<isize> = (-(max_lag as isize)..=max_lag as isize).collect();
    let values: Vec<f64> = lags.iter().map(|&l| r(l)).collect();
    let (i, _) =
        values.iter().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |b, (i, v)| {
                if *v > b.1 { (i, *v) } else { b }
            },
        );
    let mut lag = lags[i] as f64;
    if i > 0 && i + 1 < values.len() {
        let (a, b, c) = (values[i - 1], values[i], values[i + 1]);
        let den = a - 2.0 * b + c;
        if den < 0.0 {
            lag += 0.5 * (a - c) / den;
        }
    }
    lag / fs_hz
}

/// The delay of `y` behind `x` [s] from the slope of the cross-spectrum
/// phase, −dφ/dω, fitted by coherence-weighted least squares (through the
/// origin) over `band_hz`. A pure delay τ has phase −ωτ.
pub fn phase_slope_delay(s: &Spectra, band_hz: (f64, f64)) -> Option<f64> {
    let coh = s.coherence();
    let (mut sw, mut swx) = (0.0, 0.0);
    for (k, (&f, &c)) in s.f.iter().zip(&coh).enumerate() {
        if f < band_hz.0 || f > band_hz.1 || c < 0.5 {
            continue;
        }
        let w = 2.0 * PI * f;
        let phi = s.pxy[k].arg();
        let weight = c * (s.pxx[k] * s.pyy[k]).sqrt();
        sw += weight * w * w;
        swx += weight * w * phi;
    }
    (sw > 0.0).then(|| -swx / sw)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(n: usize, seed: u64) -> Vec<f64> {
        // A small LCG is enough for a test signal.
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    #[test]
    fn psd_of_a_sine_integrates_to_its_variance_at_its_frequency() {
        let fs = 1000.0;
        let x: Vec<f64> = (0..20000)
            .map(|i| 2.0 * (2.0 * PI * 12.5 * i as f64 / fs).sin())
            .collect();
        let s = welch(&x, &x, fs, 1024);
        let df = s.f[1] - s.f[0];
        let var: f64 = s.pxx.iter().sum::<f64>() * df;
        assert!((var - 2.0).abs() < 0.02, "variance {var}");
        let peak = s
            .pxx
            .iter()
            .enumerate()
            .fold((0, 0.0), |b, (i, v)| if *v > b.1 { (i, *v) } else { b })
            .0;
        assert!((s.f[peak] - 12.5).abs() <= df);
    }

    #[test]
    fn white_noise_psd_is_flat_at_its_variance_over_the_band() {
        let fs = 500.0;
        let x = noise(1 << 16, 3);
        let s = welch(&x, &x, fs, 512);
        let level = (1.0 / 12.0) / (fs / 2.0);
        let mean: f64 = s.pxx[5..250].iter().sum::<f64>() / 245.0;
        assert!((mean / level - 1.0).abs() < 0.03, "{mean} vs {level}");
    }

    #[test]
    fn delays_of_a_shifted_band_limited_signal_agree() {
        // y is x delayed by 7 samples: both estimators give 7 ms at 1 kHz.
        let fs = 1000.0;
        let raw = noise(20000, 9);
        let lp = crate::filter::Butterworth::low_pass(4, 40.0, fs).unwrap();
        let x = lp.filter(&raw);
        let y: Vec<f64> = (0..x.len())
            .map(|i| if i >= 7 { x[i - 7] } else { 0.0 })
            .collect();
        let d1 = xcorr_delay(&x, &y, fs, 0.05);
        assert!((d1 - 0.007).abs() < 2e-5, "xcorr {d1}");
        let s = welch(&x, &y, fs, 1024);
        let d2 = phase_slope_delay(&s, (1.0, 30.0)).unwrap();
        assert!((d2 - 0.007).abs() < 2e-4, "phase slope {d2}");
    }
}
