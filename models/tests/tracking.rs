//! Closed-loop tracking of 0–20 Hz band-limited white noise (issue 5): the
//! model-based inverse compensator on the HIT (Eq. 6.1) and Purdue (6.2a,
//! 6.2b) actuators, designed on the nominal model, and adaptive under a
//! ±20 % coefficient perturbation. Target: RMS error ≤ 3 % of the desired
//! RMS and delay ≤ 0.5 ms by cross-correlation.

use rand_core::{Rng, SeedableRng};
use rths_analysis::{filter::Butterworth, spectral::xcorr_delay};
use rths_models::{
    actuator::TransferFunction,
    damper::Kinematics,
    plant::{SensorNoise, SimPlant, Trial},
    tracking::{Design, Tracking, TrackingSpec},
};

const RATE: f64 = 5000.0;

/// 2 mm RMS of white noise band-limited to `band_hz`.
fn desired(seconds: f64, seed: u64, band_hz: f64) -> Vec<f64> {
    let n = (seconds * RATE) as usize;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let white: Vec<f64> = (0..n)
        .map(|_| (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
        .collect();
    let d = Butterworth::low_pass(8, band_hz, RATE)
        .unwrap()
        .filter(&white);
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    d.iter().map(|v| v * 2e-3 / rms).collect()
}

/// (RMS error / RMS desired, delay of the response [s]) over the last 20 s
/// of 0–20 Hz noise.
fn track(plant_tf: &TransferFunction, spec: &TrackingSpec) -> (f64, f64) {
    track_with(plant_tf, spec, None, 20.0)
}

/// As [`track`] with LVDT noise on the measured displacement; the error is
/// judged on the true displacement.
fn track_with(
    plant_tf: &TransferFunction,
    spec: &TrackingSpec,
    noise: Option<SensorNoise>,
    band_hz: f64,
) -> (f64, f64) {
    let dt = 1.0 / RATE;
    let d = desired(30.0, 5, band_hz);
    let mut tracking = Tracking::new(spec, &Design::at(dt)).unwrap();
    let mut plant = SimPlant::new(Some(plant_tf), None, None, dt).unwrap();
    let mut sensor = noise.map(|n| (n, rand_pcg::Pcg64Mcg::seed_from_u64(n.seed)));
    let mut x = Vec::with_capacity(d.len());
    for &dk in &d {
        let c = tracking.command(Kinematics { x: dk, v: 0.0 });
        let m = plant.measure(Trial {
            actuator: c,
            damper_command: 0.0,
        });
        let measured = match sensor.as_mut() {
            Some((n, rng)) => {
                let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                // Uniform noise with the given standard deviation.
                m.xm + n.displacement_std * 12f64.sqrt() * (u - 0.5)
            }
            None => m.xm,
        };
        tracking.observe(measured);
        x.push(m.xm);
    }
    let from = (10.0 * RATE) as usize;
    let (d, x) = (&d[from..], &x[from..]);
    let e: f64 = d.iter().zip(x).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
    let r: f64 = d.iter().map(|a| a * a).sum::<f64>();
    ((e / r).sqrt(), xcorr_delay(d, x, RATE, 0.05))
}

fn inverse(model: &str, adapt: bool) -> TrackingSpec {
    TrackingSpec::Inverse {
        model: model.into(),
        num: None,
        den: None,
        delay_s: 0.0,
        adapt,
        forgetting: 0.9999,
        kp: 0.0,
        ki: 0.0,
        from_velocity: false,
        guard: Default::default(),
    }
}

#[test]
fn inverse_tracks_band_limited_noise_on_the_nominal_models() {
    for (name, tf) in [
        ("hit-eq-6.1", TransferFunction::hit_eq_6_1()),
        ("purdue-off-eq-6.2a", TransferFunction::purdue_off_eq_6_2a()),
        ("purdue-on-eq-6.2b", TransferFunction::purdue_on_eq_6_2b()),
    ] {
        let (none, delay_none) = track(&tf, &TrackingSpec::NONE);
        let (err, delay) = track(&tf, &inverse(name, false));
        eprintln!(
            "{name}: none {:.2} % ({:.2} ms) → inverse {:.3} % ({:.3} ms)",
            100.0 * none,
            1e3 * delay_none,
            100.0 * err,
            1e3 * delay
        );
        assert!(err <= 0.03 && delay.abs() <= 5e-4, "{name}: {err} {delay}");
        assert!(none > 0.2, "{name}: uncompensated error only {none}");
    }
}

#[test]
fn adaptive_inverse_tracks_perturbed_actuators() {
    for (name, tf) in [
        ("hit-eq-6.1", TransferFunction::hit_eq_6_1()),
        ("purdue-off-eq-6.2a", TransferFunction::purdue_off_eq_6_2a()),
        ("purdue-on-eq-6.2b", TransferFunction::purdue_on_eq_6_2b()),
    ] {
        for seed in [1, 2] {
            let real = tf.perturbed(0.2, seed).unwrap();
            let (fixed, _) = track(&real, &inverse(name, false));
            let (err, delay) = track(&real, &inverse(name, true));
            eprintln!(
                "{name} seed {seed}: nominal inverse {:.2} % → adaptive {:.3} % ({:.3} ms)",
                100.0 * fixed,
                100.0 * err,
                1e3 * delay
            );
            assert!(
                err <= 0.03 && delay.abs() <= 5e-4,
                "{name} seed {seed}: {err} {delay}"
            );
        }
    }
}

#[test]
fn adaptive_inverse_tolerates_lvdt_noise() {
    // The RTHS model's LVDT: 2 µm noise (configs/models/rths-sa.toml).
    let noise = SensorNoise {
        force_std: 0.0,
        displacement_std: 2e-6,
        seed: 3,
    };
    for (name, tf) in [
        ("hit-eq-6.1", TransferFunction::hit_eq_6_1()),
        ("purdue-off-eq-6.2a", TransferFunction::purdue_off_eq_6_2a()),
    ] {
        let real = tf.perturbed(0.2, 1).unwrap();
        let (err, delay) = track_with(&real, &inverse(name, true), Some(noise), 20.0);
        eprintln!(
            "{name} with LVDT noise: adaptive {:.3} % ({:.3} ms)",
            100.0 * err,
            1e3 * delay
        );
        assert!(err <= 0.03 && delay.abs() <= 5e-4, "{name}: {err} {delay}");
    }
}

fn riac(model: &str) -> TrackingSpec {
    TrackingSpec::Riac {
        model: model.into(),
        num: None,
        den: None,
        delay_s: 0.0,
        feedback_hz: None,
        estimator_hz: None,
        lvdt_std: None,
        guard: Default::default(),
    }
}

/// The largest command rate [m/s] on a 2 mm, 2.9 Hz sine (the structure's
/// first mode), faded in smoothly over 0.5 s from rest, with the LVDT's noise fed
/// back.
fn max_command_rate(plant_tf: &TransferFunction, spec: &TrackingSpec, noise: SensorNoise) -> f64 {
    let dt = 1.0 / RATE;
    let mut t = Tracking::new(spec, &Design::at(dt)).unwrap();
    let mut plant = SimPlant::new(Some(plant_tf), None, Some(noise), dt).unwrap();
    let mut rate: f64 = 0.0;
    for k in 0..20_000 {
        let t_s = k as f64 * dt;
        // A fade-in with four continuous derivatives, as the inverse needs.
        let f = (t_s / 0.5).min(1.0);
        let fade =
            f.powi(5) * (126.0 - 420.0 * f + 540.0 * f * f - 315.0 * f.powi(3) + 70.0 * f.powi(4));
        let d = fade * 2e-3 * (2.0 * std::f64::consts::PI * 2.9 * t_s).sin();
        let c = t.command(Kinematics { x: d, v: 0.0 });
        rate = rate.max(c.v.abs());
        t.observe(
            plant
                .measure(Trial {
                    actuator: c,
                    damper_command: 0.0,
                })
                .xm,
        );
    }
    rate
}

/// The RIAC class (fixed inverse + disturbance-observer feedback through a
/// Kalman estimator), designed on the nominal model only, with the RTHS
/// model's 2 µm LVDT noise. On the nominal actuator it is the inverse. On the
/// ±20 % actuators it takes the fixed inverse's error out within its
/// bandwidth (the actuator's own, 17.5 Hz for HIT and 40 Hz for Purdue):
/// tested on 0–5 Hz noise, where an earthquake response's energy is (the
/// structure's first mode is at 2.9 Hz). It does not on 0–20 Hz noise
/// (HIT seed 1 went 13.5 % → 18.0 % in a sweep made while designing it): near and above the actuator's
/// bandwidth the model error is not small, so a fixed-model loop can only
/// trade it; the adaptive inverse, which re-identifies the actuator, is the
/// compensator that meets 3 % there. The LVDT noise stays out of the servo:
/// the command rate stays a small fraction of the 0.5 m/s interlock.
#[test]
fn riac_feedback_removes_the_fixed_inverses_error_within_its_bandwidth() {
    let noise = SensorNoise {
        force_std: 0.0,
        displacement_std: 2e-6,
        seed: 9,
    };
    for (name, tf, bound) in [
        ("hit-eq-6.1", TransferFunction::hit_eq_6_1(), 0.05),
        (
            "purdue-off-eq-6.2a",
            TransferFunction::purdue_off_eq_6_2a(),
            0.015,
        ),
        (
            "purdue-on-eq-6.2b",
            TransferFunction::purdue_on_eq_6_2b(),
            0.015,
        ),
    ] {
        let (nominal, nd) = track(&tf, &riac(name));
        eprintln!(
            "{name} nominal, 0–20 Hz: RIAC {:.4} % ({:.3} ms)",
            100.0 * nominal,
            1e3 * nd
        );
        assert!(
            nominal <= 1e-3 && nd.abs() <= 5e-4,
            "{name}: {nominal} {nd}"
        );
        for seed in [1, 2] {
            let real = tf.perturbed(0.2, seed).unwrap();
            let (fixed, _) = track_with(&real, &inverse(name, false), None, 5.0);
            let (err, _) = track_with(&real, &riac(name), Some(noise), 5.0);
            let rate = max_command_rate(&real, &riac(name), noise);
            eprintln!(
                "{name} seed {seed}, 0–5 Hz: fixed inverse {:.2} % → RIAC {:.3} % with LVDT noise; max command rate {rate:.3} m/s",
                100.0 * fixed,
                100.0 * err,
            );
            assert!(
                err <= bound && err < 0.4 * fixed,
                "{name} seed {seed}: {err} (fixed {fixed})"
            );
            assert!(rate < 0.15, "{name} seed {seed}: command rate {rate} m/s");
        }
    }
}
