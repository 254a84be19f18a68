//! The open-loop tests of a physical substructure (seed Ch. 4 and 6.1.1),
//! as the command sequences `rths excite` sends through the plant's
//! backend: band-limited random displacement for the actuator's transfer
//! function; sines at set amplitudes and frequencies under constant damper
//! commands for the damper's characterization (Sec. 4.2); random
//! displacement under a random damper command for the command dynamics.
//! Each starts and ends at rest: a ramp-in and ramp-out of the envelope,
//! so the first and last commands move no faster than the motion.

use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal, Uniform};
use rand_pcg::Pcg64Mcg;

use crate::Error;

/// One step's command: actuator displacement [m] and velocity [m/s], and
/// damper command [V].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Step {
    pub x: f64,
    pub v: f64,
    pub damper: f64,
}

/// Band-limited random displacement (8th-order Butterworth below
/// `band_hz`, RMS `rms_m`, seeded) for `duration_s` at `rate_hz`, under a
/// constant damper command `damper_v`; 1 s ramps in and out.
pub fn random(
    rate_hz: f64,
    duration_s: f64,
    band_hz: f64,
    rms_m: f64,
    damper_v: f64,
    seed: u64,
) -> Result<Vec<Step>, Error> {
    check(rate_hz, duration_s, rms_m)?;
    if !(band_hz > 0.0 && band_hz < 0.5 * rate_hz) {
        return Err(Error::Data(format!(
            "--band must be in (0, {}) Hz (below Nyquist), got {band_hz}",
            0.5 * rate_hz
        )));
    }
    let n = (duration_s * rate_hz).round() as usize + 1;
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let white: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
    let lp = rths_analysis::filter::Butterworth::low_pass(8, band_hz, rate_hz)
        .map_err(|e| Error::Data(format!("--band: {e}")))?;
    let x = lp.filter(&white);
    let r = (x.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    let env = envelope(n, rate_hz, 1.0);
    let x: Vec<f64> = x
        .iter()
        .zip(&env)
        .map(|(x, e)| x * e * rms_m / r.max(1e-300))
        .collect();
    Ok(with_velocity(&x, rate_hz, |_| damper_v))
}

/// Sines of `cycles` cycles at each frequency [Hz] × amplitude [m] ×
/// damper command [V] (in that nesting: all frequencies at one amplitude
/// and command, then the next), each with a one-cycle ramp in and out and
/// 0.5 s at rest between: the seed's characterization (Sec. 4.2: 1–4 Hz,
/// 2.5–10 mm, 0–1.7 V).
pub fn sines(
    rate_hz: f64,
    frequencies_hz: &[f64],
    amplitudes_m: &[f64],
    damper_v: &[f64],
    cycles: f64,
) -> Result<Vec<Step>, Error> {
    check(
        rate_hz,
        3.0,
        amplitudes_m.iter().copied().fold(1.0, f64::min),
    )?;
    for &f in frequencies_hz {
        if !(f > 0.0 && f < 0.1 * rate_hz) {
            return Err(Error::Data(format!(
                "--frequencies: {f} Hz must be positive and under a tenth of the rate ({} Hz)",
                0.1 * rate_hz
            )));
        }
    }
    if !(cycles.is_finite() && cycles >= 3.0) {
        return Err(Error::Data(format!(
            "--cycles must be at least 3 (one ramps in, one out), got {cycles}"
        )));
    }
    if frequencies_hz.is_empty() || amplitudes_m.is_empty() || damper_v.is_empty() {
        return Err(Error::Data(
            "--frequencies, --amplitudes and --voltages need a value each".into(),
        ));
    }
    let rest = (0.5 * rate_hz).round() as usize;
    let mut steps = vec![Step::default(); rest];
    for &v in damper_v {
        for &a in amplitudes_m {
            for &f in frequencies_hz {
                let n = (cycles / f * rate_hz).round() as usize;
                let env = envelope(n, rate_hz, 1.0 / f);
                let w = 2.0 * std::f64::consts::PI * f;
                let x: Vec<f64> = (0..n)
                    .map(|k| a * env[k] * (w * k as f64 / rate_hz).sin())
                    .collect();
                steps.extend(with_velocity(&x, rate_hz, |_| v));
                steps.extend(vec![
                    Step {
                        damper: v,
                        ..Step::default()
                    };
                    rest
                ]);
            }
        }
    }
    Ok(steps)
}

/// [`random`] displacement under a random damper command: a level drawn
/// uniformly in [0, `max_v`] held for `hold_s`, then the next.
pub fn random_damper(
    rate_hz: f64,
    duration_s: f64,
    band_hz: f64,
    rms_m: f64,
    max_v: f64,
    hold_s: f64,
    seed: u64,
) -> Result<Vec<Step>, Error> {
    if !(max_v.is_finite() && max_v >= 0.0) {
        return Err(Error::Data(format!(
            "--max-voltage must be ≥ 0 V, got {max_v}"
        )));
    }
    if !(hold_s.is_finite() && hold_s * rate_hz >= 1.0) {
        return Err(Error::Data(format!(
            "--hold-s must be at least one step, got {hold_s}"
        )));
    }
    let mut steps = random(rate_hz, duration_s, band_hz, rms_m, 0.0, seed)?;
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5eed);
    let uniform = Uniform::new_inclusive(0.0, max_v)
        .map_err(|e| Error::Data(format!("--max-voltage: {e}")))?;
    let hold = (hold_s * rate_hz).round() as usize;
    let mut level = 0.0;
    for (k, s) in steps.iter_mut().enumerate() {
        if k % hold == 0 {
            level = uniform.sample(&mut rng);
        }
        s.damper = level;
    }
    Ok(steps)
}

fn check(rate_hz: f64, duration_s: f64, amplitude_m: f64) -> Result<(), Error> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(Error::Data(format!(
            "the rate must be positive, got {rate_hz}"
        )));
    }
    if !(duration_s.is_finite() && duration_s >= 3.0) {
        return Err(Error::Data(format!(
            "--duration must be at least 3 s (1 s ramps in and out), got {duration_s}"
        )));
    }
    if !(amplitude_m.is_finite() && amplitude_m > 0.0) {
        return Err(Error::Data(format!(
            "the amplitude must be a positive displacement [m], got {amplitude_m}"
        )));
    }
    Ok(())
}

/// 1 − cos ramps of `ramp_s` at both ends of `n` samples, 1 between.
fn envelope(n: usize, rate_hz: f64, ramp_s: f64) -> Vec<f64> {
    let r = ((ramp_s * rate_hz).round() as usize).clamp(1, n / 2);
    (0..n)
        .map(|k| {
            let edge = k.min(n - 1 - k);
            if edge >= r {
                1.0
            } else {
                0.5 - 0.5 * (std::f64::consts::PI * edge as f64 / r as f64).cos()
            }
        })
        .collect()
}

/// The steps of displacement `x` with its central-difference velocity.
fn with_velocity(x: &[f64], rate_hz: f64, damper: impl Fn(usize) -> f64) -> Vec<Step> {
    let n = x.len();
    (0..n)
        .map(|k| {
            let (a, b) = (x[k.saturating_sub(1)], x[(k + 1).min(n - 1)]);
            let span = ((k + 1).min(n - 1) - k.saturating_sub(1)).max(1) as f64;
            Step {
                x: x[k],
                v: (b - a) * rate_hz / span,
                damper: damper(k),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_has_its_rms_band_and_rests_at_both_ends() {
        let fs = 1000.0;
        let s = random(fs, 30.0, 20.0, 2e-3, 0.5, 3).unwrap();
        assert_eq!(s.len(), 30_001);
        assert_eq!((s[0].x, s[s.len() - 1].x), (0.0, 0.0));
        // The ramps take a little of the RMS: 28 of 30 s at full level.
        let rms = (s.iter().map(|p| p.x * p.x).sum::<f64>() / s.len() as f64).sqrt();
        assert!((rms - 2e-3).abs() < 2e-4, "{rms}");
        assert!(s.iter().all(|p| p.damper == 0.5));
        // Little power above the band.
        let spec = rths_analysis::spectral::welch(
            &s.iter().map(|p| p.x).collect::<Vec<_>>(),
            &s.iter().map(|p| p.x).collect::<Vec<_>>(),
            fs,
            1024,
        );
        let (mut lo, mut hi) = (0.0, 0.0);
        for (f, p) in spec.f.iter().zip(&spec.pxx) {
            if *f < 20.0 {
                lo += p;
            } else if *f > 40.0 {
                hi += p;
            }
        }
        assert!(hi < 1e-4 * lo, "{hi} vs {lo}");
    }

    #[test]
    fn sines_hold_their_amplitude_velocity_and_command() {
        let fs = 2000.0;
        let s = sines(fs, &[1.0, 2.0], &[5e-3], &[0.0, 1.7], 5.0).unwrap();
        // 0.5 s rest, then per command: 5 s + rest, 2.5 s + rest.
        assert_eq!(s.len(), 1000 + 2 * (10_000 + 1000 + 5000 + 1000));
        let peak = s.iter().map(|p| p.x.abs()).fold(0.0, f64::max);
        assert!((peak - 5e-3).abs() < 1e-6, "{peak}");
        let vpeak = s.iter().map(|p| p.v.abs()).fold(0.0, f64::max);
        let expected = 5e-3 * 2.0 * std::f64::consts::PI * 2.0;
        assert!(
            (vpeak / expected - 1.0).abs() < 1e-3,
            "{vpeak} vs {expected}"
        );
        assert!(s[..18_000].iter().all(|p| p.damper == 0.0));
        assert!(s[18_000..].iter().all(|p| p.damper == 1.7));
        assert!(sines(fs, &[500.0], &[5e-3], &[0.0], 5.0).is_err());
    }

    #[test]
    fn the_random_damper_command_holds_levels_within_its_range() {
        let s = random_damper(1000.0, 10.0, 20.0, 1e-3, 2.0, 0.2, 1).unwrap();
        let levels: Vec<f64> = s.iter().step_by(200).map(|p| p.damper).collect();
        assert!(levels.iter().all(|v| (0.0..=2.0).contains(v)));
        let distinct = levels.windows(2).filter(|w| w[0] != w[1]).count();
        assert!(distinct > 40, "{distinct}");
        assert!(
            s.chunks(200)
                .all(|c| c.iter().all(|p| p.damper == c[0].damper))
        );
    }
}
