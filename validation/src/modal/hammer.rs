//! A virtual impact-hammer test (seed Sec. 3.2.2): half-sine hits of a few
//! milliseconds on each chosen floor in turn, the floors' absolute
//! accelerations ringing out between them, with seeded sensor noise.

use nalgebra::DMatrix;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal, Uniform};
use rand_pcg::Pcg64Mcg;
use rths_models::structure::Structure;

use crate::Error;

/// The test's plan.
#[derive(Debug, Clone, PartialEq)]
pub struct HammerPlan {
    /// Floors hit (from 0), each `hits` times before the next.
    pub floors: Vec<usize>,
    pub hits: usize,
    /// Sample rate [Hz].
    pub rate_hz: f64,
    /// Time from one hit to the next [s]: long enough to ring out.
    pub spacing_s: f64,
    /// Pulse length [s] (a steel tip: 2–5 ms).
    pub pulse_s: f64,
    /// Mean peak force [N]; each hit ±20 % of it.
    pub peak_n: f64,
    /// White noise on every channel, this fraction of its RMS.
    pub noise: f64,
    pub seed: u64,
}

/// The test's table: `t`, the force at every floor, the accelerations.
#[derive(Debug, Clone, PartialEq)]
pub struct HammerTable {
    pub t: Vec<f64>,
    /// `forces[i]`: the force on floor i [N] (zero where it is not hit).
    pub forces: Vec<Vec<f64>>,
    /// `accelerations[i]`: floor i's absolute acceleration [m/s²].
    pub accelerations: Vec<Vec<f64>>,
}

/// The hammer test of `plan` on `structure` (M q̈ + C q̇ + K q = f; the
/// ground at rest), exactly discretised with the force held over each
/// sample (Van Loan: exp of [[A, B], [0, 0]]·dt).
pub fn hammer_test(structure: &Structure, plan: &HammerPlan) -> Result<HammerTable, Error> {
    let n = structure.dofs();
    if let Some(f) = plan.floors.iter().find(|f| **f >= n) {
        return Err(Error::Data(format!(
            "floor {} to hit: the structure has {n} floors",
            f + 1
        )));
    }
    let valid = plan.rate_hz.is_finite()
        && plan.rate_hz > 0.0
        && plan.spacing_s.is_finite()
        && plan.pulse_s.is_finite()
        && plan.pulse_s > 0.0
        && plan.spacing_s > 2.0 * plan.pulse_s
        && plan.hits > 0
        && !plan.floors.is_empty();
    if !valid {
        return Err(Error::Data(
            "a hammer test needs a rate > 0, hits > 0, floors, and a spacing longer than two pulses"
                .into(),
        ));
    }
    let dt = 1.0 / plan.rate_hz;
    let m_inv = structure
        .m
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::Data("the mass matrix is singular".into()))?;
    let (mk, mc) = (-(&m_inv * &structure.k), -(&m_inv * &structure.c));
    // Augmented [[A, B], [0, 0]] with x = [q; q̇], u = f.
    let s = 2 * n;
    let mut aug = DMatrix::zeros(s + n, s + n);
    aug.view_mut((0, n), (n, n)).fill_with_identity();
    aug.view_mut((n, 0), (n, n)).copy_from(&mk);
    aug.view_mut((n, n), (n, n)).copy_from(&mc);
    aug.view_mut((n, s), (n, n)).copy_from(&m_inv);
    let e = (aug * dt).exp();
    let ad = e.view((0, 0), (s, s)).into_owned();
    let bd = e.view((0, s), (s, n)).into_owned();
    // a = q̈ = −M⁻¹K q − M⁻¹C q̇ + M⁻¹ f.
    let mut c = DMatrix::zeros(n, s);
    c.view_mut((0, 0), (n, n)).copy_from(&mk);
    c.view_mut((0, n), (n, n)).copy_from(&mc);

    let per_hit = (plan.spacing_s * plan.rate_hz).round() as usize;
    let lead = (1.0 * plan.rate_hz) as usize;
    let total = lead + per_hit * plan.hits * plan.floors.len();
    let pulse = (plan.pulse_s * plan.rate_hz).round().max(1.0) as usize;
    let mut rng = Pcg64Mcg::seed_from_u64(plan.seed);
    let spread = Uniform::new(0.8, 1.2).map_err(|e| Error::Data(e.to_string()))?;
    let mut forces = vec![vec![0.0; total]; n];
    for (h, floor) in plan
        .floors
        .iter()
        .flat_map(|f| std::iter::repeat_n(*f, plan.hits))
        .enumerate()
    {
        let peak = plan.peak_n * spread.sample(&mut rng);
        let start = lead + h * per_hit;
        for i in 0..pulse {
            forces[floor][start + i] =
                peak * (std::f64::consts::PI * (i as f64 + 0.5) / pulse as f64).sin();
        }
    }
    let mut x = vec![0.0; s];
    let mut next = vec![0.0; s];
    let mut accelerations = vec![vec![0.0; total]; n];
    for k in 0..total {
        for i in 0..n {
            let mut a = 0.0;
            for j in 0..s {
                a += c[(i, j)] * x[j];
            }
            for j in 0..n {
                a += m_inv[(i, j)] * forces[j][k];
            }
            accelerations[i][k] = a;
        }
        for i in 0..s {
            let mut v = 0.0;
            for j in 0..s {
                v += ad[(i, j)] * x[j];
            }
            for j in 0..n {
                v += bd[(i, j)] * forces[j][k];
            }
            next[i] = v;
        }
        std::mem::swap(&mut x, &mut next);
    }
    if plan.noise > 0.0 {
        for ch in forces.iter_mut().chain(accelerations.iter_mut()) {
            let rms = (ch.iter().map(|v| v * v).sum::<f64>() / ch.len() as f64).sqrt();
            if rms == 0.0 {
                continue;
            }
            for v in ch.iter_mut() {
                let e: f64 = StandardNormal.sample(&mut rng);
                *v += plan.noise * rms * e;
            }
        }
    }
    Ok(HammerTable {
        t: (0..total).map(|k| k as f64 * dt).collect(),
        forces,
        accelerations,
    })
}
