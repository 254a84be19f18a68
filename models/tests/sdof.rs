//! The exact ZOH discretization (Eq. 3.9) reproduces a single-degree-of-freedom
//! oscillator's closed-form free vibration and step response.

use nalgebra::{DMatrix, SVector, Vector2};
use rths_models::structure::Structure;

const M: f64 = 400.0;
const K: f64 = 1.3e5; // 2.87 Hz, like the frame's first mode
const ZETA: f64 = 0.02;

fn sdof() -> (rths_models::state_space::Discrete<2, 2, 3>, f64, f64) {
    let wn = (K / M).sqrt();
    let c = 2.0 * ZETA * wn * M;
    let s = Structure::new(
        DMatrix::from_element(1, 1, M),
        DMatrix::from_element(1, 1, c),
        DMatrix::from_element(1, 1, K),
    )
    .unwrap();
    let dt = 1.0 / 997.0; // not a divisor of the period
    (s.state_space().unwrap().discretize(dt).unwrap(), wn, dt)
}

fn max_rel_error(
    exact: impl Fn(f64) -> f64,
    run: impl Fn(usize) -> f64,
    steps: usize,
    dt: f64,
) -> f64 {
    let peak = (0..steps)
        .map(|k| exact(k as f64 * dt).abs())
        .fold(0.0, f64::max);
    (0..steps)
        .map(|k| (run(k) - exact(k as f64 * dt)).abs())
        .fold(0.0, f64::max)
        / peak
}

#[test]
fn free_vibration_matches_closed_form() {
    let (d, wn, dt) = sdof();
    let wd = wn * (1.0 - ZETA * ZETA).sqrt();
    let x0 = 0.01;
    let exact =
        |t: f64| (-ZETA * wn * t).exp() * x0 * ((wd * t).cos() + ZETA * wn / wd * (wd * t).sin());
    let steps = 5000;
    let mut xs = Vec::with_capacity(steps);
    let mut x = SVector::<f64, 2>::new(x0, 0.0);
    for _ in 0..steps {
        xs.push(x[0]);
        x = d.advance(&x, &Vector2::zeros());
    }
    let err = max_rel_error(exact, |k| xs[k], steps, dt);
    assert!(err < 1e-9, "relative error {err:e}");
}

#[test]
fn step_response_matches_closed_form() {
    let (d, wn, dt) = sdof();
    let wd = wn * (1.0 - ZETA * ZETA).sqrt();
    let f0 = 250.0;
    let exact = |t: f64| {
        f0 / K * (1.0 - (-ZETA * wn * t).exp() * ((wd * t).cos() + ZETA * wn / wd * (wd * t).sin()))
    };
    let steps = 5000;
    let mut xs = Vec::with_capacity(steps);
    let mut x = SVector::<f64, 2>::zeros();
    let u = Vector2::new(f0, 0.0);
    for _ in 0..steps {
        xs.push(x[0]);
        x = d.advance(&x, &u);
    }
    let err = max_rel_error(exact, |k| xs[k], steps, dt);
    assert!(err < 1e-9, "relative error {err:e}");
    // Absolute acceleration output under a pure ground step equals the relative
    // acceleration plus the ground's: check the output map on one sample.
    let y = d.output(&SVector::<f64, 2>::new(0.001, 0.0), &Vector2::new(0.0, 1.0));
    assert!((y[2] + K / M * 0.001).abs() < 1e-12);
}
