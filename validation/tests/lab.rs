//! The virtual lab's model is consistent across sample rates: with the
//! excitation held at its mid-step value, a 1 kHz run equals a 5 kHz run at
//! the common instants (no half-sample lag for the diagnosis to absorb).

use rths_models::{config::ModelFile, ground_motion, structure::Structure};
use rths_validation::lab;

#[test]
fn runs_at_1_and_5_khz_agree_at_common_samples() {
    let model = ModelFile::from_toml(
        include_str!("../../configs/models/uncontrolled.toml"),
        "uncontrolled.toml",
    )
    .unwrap();
    let s = Structure::mck_eq_3_41().symmetrized();
    let mut ag5 = ground_motion::elcentro()
        .scaled(0.5)
        .and_then(|r| r.resampled(5000.0))
        .unwrap()
        .accel;
    ag5.truncate(50_001);
    let ag1: Vec<f64> = ag5.iter().step_by(5).copied().collect();
    let r5 = lab::run_raw(&model, &s, &ag5, 5000.0).unwrap();
    let r1 = lab::run_raw(&model, &s, &ag1, 1000.0).unwrap();
    for floor in 0..3 {
        let a: Vec<f64> = r5.iter().step_by(5).map(|s| s.x[floor]).collect();
        let b: Vec<f64> = r1.iter().map(|s| s.x[floor]).collect();
        let err: f64 = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt();
        let norm: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt();
        // Holding ag[k] instead would lag by 0.5 ms: ≈ 0.9 % here.
        assert!(
            err / norm < 2e-4,
            "x{}: relative difference {}",
            floor + 1,
            err / norm
        );
    }
}
