//! Where the model's error is: per channel (worst window, delay, gain,
//! whiteness, amplitude bins), per frequency band around the modes, and by
//! floor-1 speed.

use rths_analysis::{
    criteria::{moving_normalized_rms_error, rms},
    spectral::{phase_slope_delay, welch, xcorr_delay},
};
use rths_models::{effects, sample::Sample};

use super::{
    evaluator::{Channels, Evaluator, dot, lag1, quartiles, subset_error},
    report::{Band, ChannelReport, Localization},
};

pub(super) fn localize(
    ev: &Evaluator,
    nominal: &[Sample],
    y0: &Channels,
    modes: &[f64],
) -> Localization {
    let fs = ev.data.fs_hz;
    let top = ev
        .filter
        .as_ref()
        .map_or(fs / 2.0, |_| (ev.band_fraction * fs / 2.0).min(fs / 2.0));
    let mut channels = Vec::new();
    let mut band_power: Vec<(String, f64, f64, f64)> = Vec::new();
    let mut bands: Vec<(String, f64, f64)> = vec![("below 1 Hz".into(), 0.0, 1.0)];
    for (i, f) in modes.iter().enumerate() {
        bands.push((
            format!("mode {} ({f:.2} Hz ± 15 %)", i + 1),
            0.85 * f,
            1.15 * f,
        ));
    }
    let above = modes.last().copied().unwrap_or(10.0) * 1.15;
    bands.push((format!("above the modes (> {above:.1} Hz)"), above, top));
    for b in &bands {
        band_power.push((b.0.clone(), b.1, b.2, 0.0));
    }
    let mut total_power = 0.0;
    for (&c, (m, var)) in &ev.meas {
        let y = &y0[c];
        let raw_m = &ev.data.get(c).unwrap_or_default()[ev.window.clone()];
        let raw_y = effects::column(nominal, c).unwrap_or_default();
        let raw_r: Vec<f64> = raw_m
            .iter()
            .zip(&raw_y[ev.window.clone()])
            .map(|(a, b)| a - b)
            .collect();
        let t0 = ev.window.start as f64 / fs;
        let (report, rs) = channel_report(c, m, y, &raw_r, fs, t0, top);
        let df = rs.f.get(1).copied().unwrap_or(1.0);
        for k in 0..rs.f.len() {
            let p = rs.pxx[k] * df / var;
            if rs.f[k] > top {
                continue;
            }
            total_power += p;
            for b in band_power.iter_mut() {
                if rs.f[k] >= b.1 && rs.f[k] < b.2 {
                    b.3 += p;
                }
            }
        }
        channels.push(report);
    }
    // Floor error against floor-1 speed (friction and damper effects live
    // at low / high velocity).
    let v1: Vec<f64> = nominal[ev.window.clone()]
        .iter()
        .map(|s| s.v[0].abs())
        .collect();
    let (slow, fast) = quartiles(&v1);
    let bin = |idx: &[usize]| {
        let v: Vec<f64> = ev
            .meas
            .iter()
            .map(|(c, (m, _))| subset_error(m, &y0[c], idx))
            .filter(|v| v.is_finite())
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    Localization {
        model_modes_hz: modes.to_vec(),
        channels,
        bands: band_power
            .into_iter()
            .map(|(band, lo, hi, p)| Band {
                band,
                lo_hz: lo,
                hi_hz: hi,
                residual_fraction: if total_power > 0.0 {
                    p / total_power
                } else {
                    0.0
                },
            })
            .collect(),
        slow_error_pct: bin(&slow),
        fast_error_pct: bin(&fast),
    }
}

/// Localization of one channel: measured `m` against model `y` (filtered,
/// windowed from `t0`), `raw_r` the unfiltered residual. Also returns the
/// residual's spectrum.
pub(super) fn channel_report(
    name: &str,
    m: &[f64],
    y: &[f64],
    raw_r: &[f64],
    fs: f64,
    t0: f64,
    top: f64,
) -> (ChannelReport, rths_analysis::spectral::Spectra) {
    let seg = 4096.min(m.len() / 4).max(64);
    let tau = (fs.round() as usize).max(1);
    let r: Vec<f64> = m.iter().zip(y).map(|(a, b)| a - b).collect();
    let err = 100.0 * rms(&r) / rms(m).max(1e-300);
    let moving = moving_normalized_rms_error(y, m, tau);
    let (wi, wv) = moving
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .fold((0, 0.0), |b, (i, v)| if *v > b.1 { (i, *v) } else { b });
    let w_start = t0 + wi.saturating_sub(tau / 2) as f64 / fs;
    let spec = welch(y, m, fs, seg);
    let rs = welch(&r, &r, fs, seg);
    let (peak_i, _) = rs
        .pxx
        .iter()
        .enumerate()
        .filter(|(k, _)| rs.f[*k] >= 0.2 && rs.f[*k] <= top)
        .fold((0, -1.0), |b, (k, v)| if *v > b.1 { (k, *v) } else { b });
    let abs_m: Vec<f64> = m.iter().map(|v| v.abs()).collect();
    let (small, large) = quartiles(&abs_m);
    let report = ChannelReport {
        channel: name.to_string(),
        error_pct: err,
        worst_window_s: [w_start, w_start + tau as f64 / fs],
        worst_window_error_pct: 100.0 * wv,
        xcorr_delay_ms: 1e3 * xcorr_delay(y, m, fs, 0.1),
        phase_delay_ms: phase_slope_delay(&spec, (0.5, top.min(20.0))).map(|d| 1e3 * d),
        gain: dot(m, y) / dot(y, y).max(1e-300),
        residual_lag1: lag1(raw_r),
        residual_peak_hz: rs.f[peak_i],
        small_amplitude_error_pct: subset_error(m, y, &small),
        large_amplitude_error_pct: subset_error(m, y, &large),
    };
    (report, rs)
}
