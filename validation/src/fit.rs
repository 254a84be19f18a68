//! Derivative-free minimizers for the effect parameters: a grid scan that
//! finds the basin (objectives such as a stiffness factor have several local
//! minima once the phase drifts by a cycle), then golden-section refinement;
//! Nelder–Mead for two or three parameters; and Levenberg–Marquardt with
//! bounds for least squares in many (the full damper model).

/// Minimizes `f` over [lo, hi]: `grid` evenly spaced points, then golden
/// section on the bracket around the best of them for `iters` steps.
/// Returns (x, f(x)). Non-finite values count as +∞.
pub fn scan_then_golden(
    mut f: impl FnMut(f64) -> f64,
    lo: f64,
    hi: f64,
    grid: usize,
    iters: usize,
) -> (f64, f64) {
    let grid = grid.max(3);
    let mut g = |x: f64| {
        let v = f(x);
        if v.is_finite() { v } else { f64::INFINITY }
    };
    let step = (hi - lo) / (grid - 1) as f64;
    let values: Vec<(f64, f64)> = (0..grid)
        .map(|i| {
            let x = lo + step * i as f64;
            (x, g(x))
        })
        .collect();
    let (ib, best) =
        values.iter().enumerate().fold(
            (0, values[0]),
            |b, (i, v)| if v.1 < b.1.1 { (i, *v) } else { b },
        );
    let (mut a, mut b) = (
        values[ib.saturating_sub(1)].0,
        values[(ib + 1).min(grid - 1)].0,
    );
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (g(c), g(d));
    for _ in 0..iters {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = g(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = g(d);
        }
    }
    let (x, v) = if fc < fd { (c, fc) } else { (d, fd) };
    if v < best.1 { (x, v) } else { best }
}

/// Nelder–Mead from `x0` with initial steps `step`, for `iters` iterations.
/// Returns (x, f(x)).
pub fn nelder_mead(
    mut f: impl FnMut(&[f64]) -> f64,
    x0: &[f64],
    step: &[f64],
    iters: usize,
) -> (Vec<f64>, f64) {
    let n = x0.len();
    let mut g = |x: &[f64]| {
        let v = f(x);
        if v.is_finite() { v } else { f64::INFINITY }
    };
    let mut simplex: Vec<(Vec<f64>, f64)> = vec![(x0.to_vec(), g(x0))];
    for i in 0..n {
        let mut x = x0.to_vec();
        x[i] += step[i];
        let v = g(&x);
        simplex.push((x, v));
    }
    for _ in 0..iters {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let centroid: Vec<f64> = (0..n)
            .map(|j| simplex[..n].iter().map(|p| p.0[j]).sum::<f64>() / n as f64)
            .collect();
        let worst = simplex[n].clone();
        let along = |t: f64| -> Vec<f64> {
            (0..n)
                .map(|j| centroid[j] + t * (worst.0[j] - centroid[j]))
                .collect()
        };
        let xr = along(-1.0);
        let fr = g(&xr);
        if fr < simplex[0].1 {
            let xe = along(-2.0);
            let fe = g(&xe);
            simplex[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (xr, fr);
        } else {
            let xc = along(if fr < worst.1 { -0.5 } else { 0.5 });
            let fc = g(&xc);
            if fc < worst.1.min(fr) {
                simplex[n] = (xc, fc);
            } else {
                let best = simplex[0].0.clone();
                for p in simplex.iter_mut().skip(1) {
                    let x: Vec<f64> = (0..n).map(|j| best[j] + 0.5 * (p.0[j] - best[j])).collect();
                    *p = (x.clone(), g(&x));
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex.swap_remove(0)
}

/// How [`multistart`] searches a three-parameter effect [p0, p1, p2]:
/// for each of `starts` for p0, p1 scanned over `scan` (lo, hi, grid
/// points) with p2 at `p2`; then Nelder–Mead from the best of those scans
/// with initial `steps` for `iters`, and a restart with `restart` steps for
/// `restart_iters` (the simplex can collapse early on a long valley).
pub struct Multistart<'a> {
    pub starts: &'a [f64],
    pub scan: (f64, f64, usize),
    pub p2: f64,
    pub steps: [f64; 3],
    pub iters: usize,
    pub restart: [f64; 3],
    pub restart_iters: usize,
}

/// [`Multistart`]'s search of `f`: (x, f(x)).
pub fn multistart(f: impl Fn(&[f64]) -> f64, plan: &Multistart) -> (Vec<f64>, f64) {
    let (lo, hi, grid) = plan.scan;
    let x0 = plan
        .starts
        .iter()
        .map(|&p0| {
            let (p1, v) = scan_then_golden(|p1| f(&[p0, p1, plan.p2]), lo, hi, grid, 10);
            ([p0, p1, plan.p2], v)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or([0.0, lo, plan.p2], |(x, _)| x);
    let (x, v) = nelder_mead(&f, &x0, &plan.steps, plan.iters);
    if plan.restart_iters == 0 {
        (x, v)
    } else {
        nelder_mead(&f, &x, &plan.restart, plan.restart_iters)
    }
}

/// Bounded Levenberg–Marquardt on the residual vector `r(x)` (`None` or a
/// non-finite residual: a point outside the model's domain), Jacobian by
/// forward differences of `h` in each coordinate, every iterate clamped to
/// [lo, hi]. Scale `x` so that a step of 1 is a large change in every
/// coordinate (log-parameters, say). Returns (x, ½|r|²).
pub fn levenberg_marquardt(
    r: impl Fn(&[f64]) -> Option<Vec<f64>>,
    x0: &[f64],
    lo: &[f64],
    hi: &[f64],
    iters: usize,
) -> (Vec<f64>, f64) {
    use nalgebra::{DMatrix, DVector};
    let h = 1e-5;
    let clamp = |x: &mut [f64]| {
        for i in 0..x.len() {
            x[i] = x[i].clamp(lo[i], hi[i]);
        }
    };
    let eval = |x: &[f64]| -> Option<Vec<f64>> { r(x).filter(|v| v.iter().all(|e| e.is_finite())) };
    let cost = |v: &[f64]| 0.5 * v.iter().map(|e| e * e).sum::<f64>();
    let mut x = x0.to_vec();
    clamp(&mut x);
    let Some(mut res) = eval(&x) else {
        return (x, f64::INFINITY);
    };
    let mut c = cost(&res);
    let mut lambda = 1e-2;
    let n = x.len();
    for _ in 0..iters {
        // Forward differences, stepping inward at an upper bound.
        let mut jac = DMatrix::zeros(res.len(), n);
        for j in 0..n {
            let mut xp = x.clone();
            let step = if x[j] + h > hi[j] { -h } else { h };
            xp[j] += step;
            let Some(rp) = eval(&xp) else { continue };
            for (i, (a, b)) in rp.iter().zip(&res).enumerate() {
                jac[(i, j)] = (a - b) / step;
            }
        }
        let jt = jac.transpose();
        let jtj = &jt * &jac;
        let g = &jt * DVector::from_column_slice(&res);
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for d in 0..n {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(delta) = a.cholesky().map(|ch| ch.solve(&(-&g))) else {
                lambda *= 10.0;
                continue;
            };
            let mut xn: Vec<f64> = x.iter().zip(delta.iter()).map(|(a, d)| a + d).collect();
            clamp(&mut xn);
            if let Some(rn) = eval(&xn) {
                let cn = cost(&rn);
                if cn < c {
                    let gain = (c - cn) / c.max(1e-300);
                    (x, res, c) = (xn, rn, cn);
                    lambda = (lambda / 3.0).max(1e-9);
                    improved = gain > 1e-9;
                    break;
                }
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    (x, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levenberg_marquardt_fits_a_damped_sine_within_bounds() {
        // y = a·e^{−bt}·sin(ωt): from a start 30 % off in each; an upper
        // bound on b below the truth holds the fit at the bound.
        let t: Vec<f64> = (0..400).map(|k| k as f64 * 0.01).collect();
        let truth = [2.0, 0.7, 6.0];
        let model = |p: &[f64]| -> Vec<f64> {
            t.iter()
                .map(|t| p[0] * (-p[1] * t).exp() * (p[2] * t).sin())
                .collect()
        };
        let y = model(&truth);
        let r = |p: &[f64]| Some(model(p).iter().zip(&y).map(|(a, b)| a - b).collect());
        let (x, c) = levenberg_marquardt(r, &[1.4, 0.9, 5.8], &[0.0; 3], &[10.0; 3], 100);
        for (a, b) in x.iter().zip(&truth) {
            assert!((a - b).abs() < 1e-6, "{x:?}");
        }
        assert!(c < 1e-12, "{c}");
        let (x, _) = levenberg_marquardt(r, &[1.4, 0.5, 5.8], &[0.0; 3], &[10.0, 0.5, 10.0], 100);
        assert_eq!(x[1], 0.5, "{x:?}");
    }

    #[test]
    fn golden_finds_the_global_minimum_of_a_multimodal_function() {
        // Local minima every 0.1; the global one at 0.7312.
        let f = |x: f64| {
            (x - 0.7312).powi(2)
                + 0.001 * (1.0 - (2.0 * std::f64::consts::PI * (x - 0.7312) / 0.1).cos())
        };
        let (x, _) = scan_then_golden(f, 0.0, 2.0, 81, 40);
        assert!((x - 0.7312).abs() < 1e-6, "{x}");
    }

    #[test]
    fn nelder_mead_minimizes_rosenbrock() {
        let f = |x: &[f64]| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let (x, v) = nelder_mead(f, &[-1.2, 1.0], &[0.5, 0.5], 400);
        assert!(v < 1e-10 && (x[0] - 1.0).abs() < 1e-4, "{x:?} {v}");
    }
}
