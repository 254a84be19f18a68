//! Frequency response functions from vibration tests and the impulse
//! responses ERA needs (seed Sec. 3.2.2): H1 = conj(F)·Y / |F|² of one
//! impact-hammer hit (Eq. 3.24–3.28) with the decaying exponential window
//! on the response, their average over hits (Eq. 3.29), and the inverse
//! FFT of an FRF restricted to a band.

use rustfft::{FftPlanner, num_complex::Complex};

/// An FRF on the bins k·df, k = 0 … n/2 of an n-sample record.
#[derive(Debug, Clone, PartialEq)]
pub struct Frf {
    /// Bin spacing [Hz].
    pub df_hz: f64,
    pub h: Vec<Complex<f64>>,
}

/// The decaying exponential window exp(−(t − t₀)/τ), 1 before the hit at
/// sample `onset`, down to `end` (e.g. 0.01) at the record's last sample;
/// returns it and τ [s]. It makes a response that has not died out by the
/// record's end leak less, at the price of added damping 1/τ on every mode
/// ([`exponential_window_damping`] takes it back out).
pub fn exponential_window(n: usize, onset: usize, end: f64, dt: f64) -> (Vec<f64>, f64) {
    let span = (n.saturating_sub(1).saturating_sub(onset)).max(1) as f64 * dt;
    let tau = span / (1.0 / end).ln();
    let w = (0..n)
        .map(|i| {
            if i <= onset {
                1.0
            } else {
                (-((i - onset) as f64 * dt) / tau).exp()
            }
        })
        .collect();
    (w, tau)
}

/// The damping ratio of a mode at `frequency_hz` once the exponential
/// window's decay rate 1/τ is taken out of the identified `damping`
/// (σ = ζω → σ − 1/τ, with the damped frequency kept).
pub fn exponential_window_damping(frequency_hz: f64, damping: f64, tau_s: f64) -> (f64, f64) {
    let w = std::f64::consts::TAU * frequency_hz;
    let (sigma, wd) = (damping * w, w * (1.0 - damping * damping).max(0.0).sqrt());
    let sigma = sigma - 1.0 / tau_s;
    let wn = (sigma * sigma + wd * wd).sqrt();
    (wn / std::f64::consts::TAU, sigma / wn)
}

/// The one-sided spectrum of `x` (n/2 + 1 bins, scaled by `dt`: the
/// Fourier integral's approximation).
pub fn spectrum(x: &[f64], dt: f64) -> Vec<Complex<f64>> {
    let n = x.len();
    let mut buf: Vec<Complex<f64>> = x.iter().map(|v| Complex::new(*v * dt, 0.0)).collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut buf);
    buf.truncate(n / 2 + 1);
    buf
}

/// H1 of one hit: the force spectrum `force` (from [`spectrum`]) and the
/// windowed response's. Bins where the force has no energy (below 1e-12 of
/// its peak) carry no information and are returned as NaN.
pub fn h1(force: &[Complex<f64>], response: &[Complex<f64>]) -> Vec<Complex<f64>> {
    let peak = force.iter().map(|f| f.norm_sqr()).fold(0.0, f64::max);
    force
        .iter()
        .zip(response)
        .map(|(f, y)| {
            let p = f.norm_sqr();
            if p > peak * 1e-12 {
                f.conj() * y / p
            } else {
                Complex::new(f64::NAN, f64::NAN)
            }
        })
        .collect()
}

/// The impulse response of `frf` band-limited to [0, `band_hz`]: the
/// inverse FFT of its bins up to the band's edge (a Hermitian spectrum of
/// 2K samples for K bins), sampled at 2·K·df. Returns the samples and
/// their step [s]. The top tenth of the band is tapered (half-cosine) so
/// that the edge does not ring as a mode would.
pub fn impulse_response(frf: &Frf, band_hz: f64) -> (Vec<f64>, f64) {
    let k = ((band_hz / frf.df_hz).floor() as usize).clamp(1, frf.h.len() - 1);
    let n = 2 * k;
    let taper_from = k - k / 10;
    let mut buf = vec![Complex::new(0.0, 0.0); n];
    for (i, slot) in buf.iter_mut().enumerate().take(k + 1) {
        let h = frf.h[i];
        let h = if h.re.is_finite() && h.im.is_finite() {
            h
        } else {
            Complex::new(0.0, 0.0)
        };
        let w = if i > taper_from {
            0.5 + 0.5
                * (std::f64::consts::PI * (i - taper_from) as f64 / (k - taper_from) as f64).cos()
        } else {
            1.0
        };
        *slot = h * w;
    }
    for i in 1..k {
        buf[n - i] = buf[i].conj();
    }
    FftPlanner::new().plan_fft_inverse(n).process(&mut buf);
    let df = frf.df_hz;
    (
        buf.iter().map(|c| c.re * df).collect(),
        1.0 / (n as f64 * df),
    )
}

/// The FRF of a system driven by random input `x` with output `y` by the
/// correlogram method: the cross- and auto-correlations over lags
/// |τ| ≤ `max_lag_s`, both under the even exponential window
/// exp(−|τ|/τ_w) (`end` at the largest lag), and H = S_xy / S_xx of their
/// Fourier transforms. Unlike Welch's Hann segments, the window's effect
/// is exactly added damping 1/τ_w on every mode
/// ([`exponential_window_damping`] takes it back out), so lightly damped
/// modes come out unbiased. Returns the FRF and τ_w [s].
pub fn correlogram_frf(x: &[f64], y: &[f64], dt: f64, max_lag_s: f64, end: f64) -> (Frf, f64) {
    let n = x.len().min(y.len());
    let lags = ((max_lag_s / dt) as usize).clamp(1, n.saturating_sub(1).max(1));
    // Correlations by FFT of the zero-padded records (no wrap-around).
    let size = (n + lags + 1).next_power_of_two();
    let mut planner = FftPlanner::new();
    let (fwd, inv) = (
        planner.plan_fft_forward(size),
        planner.plan_fft_inverse(size),
    );
    let padded = |s: &[f64]| {
        let mean = s[..n].iter().sum::<f64>() / n as f64;
        let mut b: Vec<Complex<f64>> = s[..n].iter().map(|v| Complex::new(v - mean, 0.0)).collect();
        b.resize(size, Complex::new(0.0, 0.0));
        b
    };
    let (mut fx, mut fy) = (padded(x), padded(y));
    fwd.process(&mut fx);
    fwd.process(&mut fy);
    // R_xy(τ) = Σ x(t) y(t + τ): the inverse transform of conj(X)·Y.
    let mut rxy: Vec<Complex<f64>> = fx.iter().zip(&fy).map(|(a, b)| a.conj() * b).collect();
    let mut rxx: Vec<Complex<f64>> = fx.iter().map(|a| a.conj() * a).collect();
    inv.process(&mut rxy);
    inv.process(&mut rxx);
    let tau = lags as f64 * dt / (1.0 / end).ln();
    let m = 2 * lags;
    // Lags 0 … lags−1 then −lags … −1, each under exp(−|τ|/τ_w).
    let arrange = |r: &[Complex<f64>]| -> Vec<f64> {
        (0..m)
            .map(|i| {
                let (lag, idx) = if i < lags {
                    (i as f64, i)
                } else {
                    ((m - i) as f64, size - (m - i))
                };
                r[idx].re * (-(lag * dt) / tau).exp()
            })
            .collect()
    };
    let (sxy, sxx) = (spectrum(&arrange(&rxy), dt), spectrum(&arrange(&rxx), dt));
    let h = sxy
        .iter()
        .zip(&sxx)
        .map(|(a, b)| {
            if b.norm() > 0.0 {
                a / b
            } else {
                Complex::new(f64::NAN, f64::NAN)
            }
        })
        .collect();
    (
        Frf {
            df_hz: 1.0 / (m as f64 * dt),
            h,
        },
        tau,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A single-DOF oscillator's impulse response, hit by a short pulse:
    /// H1 has its peak at the natural frequency and the band-limited
    /// impulse response decays at the windowed rate.
    #[test]
    fn h1_of_a_hit_peaks_at_the_natural_frequency() {
        let (fs, f0, zeta): (f64, f64, f64) = (1000.0, 5.0, 0.01);
        let dt = 1.0 / fs;
        let n = 8192;
        let w0 = std::f64::consts::TAU * f0;
        let wd = w0 * (1.0 - zeta * zeta).sqrt();
        // Unit mass: x = ∫ g(t − τ) f(τ) dτ, g = e^(−ζω t) sin(ωd t)/ωd,
        // the pulse a 2 ms half-sine of 100 N starting at sample 50.
        let force: Vec<f64> = (0..n)
            .map(|i| {
                let t = (i as f64 - 50.0) * dt;
                if (0.0..0.002).contains(&t) {
                    100.0 * (std::f64::consts::PI * t / 0.002).sin()
                } else {
                    0.0
                }
            })
            .collect();
        let g = |t: f64| (-zeta * w0 * t).exp() * (wd * t).sin() / wd;
        let x: Vec<f64> = (0..n)
            .map(|i| {
                (0..=i)
                    .filter(|j| force[*j] != 0.0)
                    .map(|j| g((i - j) as f64 * dt) * force[j] * dt)
                    .sum()
            })
            .collect();
        let (w, tau) = exponential_window(n, 50, 0.01, dt);
        let xw: Vec<f64> = x.iter().zip(&w).map(|(a, b)| a * b).collect();
        let h = h1(&spectrum(&force, dt), &spectrum(&xw, dt));
        let df = fs / n as f64;
        let peak = (1..h.len())
            .filter(|i| h[*i].re.is_finite())
            .max_by(|a, b| h[*a].norm().total_cmp(&h[*b].norm()))
            .unwrap();
        assert!(
            (peak as f64 * df - f0).abs() <= df,
            "peak at {} Hz",
            peak as f64 * df
        );
        // The static compliance 1/ω² at the lowest bins.
        let h0 = h[1].norm();
        assert!((h0 * w0 * w0 - 1.0).abs() < 0.05, "{}", h0 * w0 * w0);
        // The window's damping comes back out.
        // (the windowed mode: the same damped frequency, decaying 1/τ faster)
        let sigma = zeta * w0 + 1.0 / tau;
        let wn = (sigma * sigma + wd * wd).sqrt();
        let (f, z) = exponential_window_damping(wn / std::f64::consts::TAU, sigma / wn, tau);
        assert!((f - f0).abs() < 1e-9 && (z - zeta).abs() < 1e-9, "{f} {z}");
        // The impulse response over 0–50 Hz, at 100 Hz: g(t) delayed by the
        // hit's onset and scaled by the pulse's impulse (0.1273 N·s would
        // be the pulse's area; H1 divides it out).
        let (irf, dt2) = impulse_response(&Frf { df_hz: df, h }, 50.0);
        assert!((dt2 - 0.01).abs() < 1e-3, "{dt2}");
        // At the crests (0.05 s, 0.15 s: ωd·t = π/2, 3π/2), within 3 % of
        // the peak 1/ωd.
        for k in [5, 15] {
            let expected = g(k as f64 * dt2) * (-(k as f64 * dt2) / tau).exp();
            assert!(
                (irf[k] - expected).abs() < 0.03 / wd,
                "{} vs {expected}",
                irf[k]
            );
        }
    }
}
