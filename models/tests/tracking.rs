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
    plant::{SensorNoise, SimPlant},
    tracking::{Tracking, TrackingSpec},
};

const RATE: f64 = 5000.0;

fn desired(seconds: f64, seed: u64) -> Vec<f64> {
    let n = (seconds * RATE) as usize;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let white: Vec<f64> = (0..n)
        .map(|_| (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
        .collect();
    let d = Butterworth::low_pass(8, 20.0, RATE).unwrap().filter(&white);
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    d.iter().map(|v| v * 2e-3 / rms).collect()
}

/// (RMS error / RMS desired, delay of the response [s]) over the last 20 s.
fn track(plant_tf: &TransferFunction, spec: &TrackingSpec) -> (f64, f64) {
    track_with(plant_tf, spec, None)
}

/// As [`track`] with LVDT noise on the measured displacement; the error is
/// judged on the true displacement.
fn track_with(
    plant_tf: &TransferFunction,
    spec: &TrackingSpec,
    noise: Option<SensorNoise>,
) -> (f64, f64) {
    let dt = 1.0 / RATE;
    let d = desired(30.0, 5);
    let mut tracking = Tracking::new(spec, dt).unwrap();
    let mut plant = SimPlant::new(Some(plant_tf), None, None, dt).unwrap();
    let mut sensor = noise.map(|n| (n, rand_pcg::Pcg64Mcg::seed_from_u64(n.seed)));
    let mut x = Vec::with_capacity(d.len());
    for &dk in &d {
        let c = tracking.command(Kinematics { x: dk, v: 0.0 });
        let m = plant.measure(c, 0.0).unwrap();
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
        adapt,
        forgetting: 0.9999,
    }
}

#[test]
fn inverse_tracks_band_limited_noise_on_the_nominal_models() {
    for (name, tf) in [
        ("hit-eq-6.1", TransferFunction::hit_eq_6_1()),
        ("purdue-off-eq-6.2a", TransferFunction::purdue_off_eq_6_2a()),
        ("purdue-on-eq-6.2b", TransferFunction::purdue_on_eq_6_2b()),
    ] {
        let (none, delay_none) = track(&tf, &TrackingSpec::None);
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
        let (err, delay) = track_with(&real, &inverse(name, true), Some(noise));
        eprintln!(
            "{name} with LVDT noise: adaptive {:.3} % ({:.3} ms)",
            100.0 * err,
            1e3 * delay
        );
        assert!(err <= 0.03 && delay.abs() <= 5e-4, "{name}: {err} {delay}");
    }
}
