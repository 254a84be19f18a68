//! Modes of measured FRFs: the peaks of a mode indicator, each fitted by a
//! single-degree-of-freedom model with residual terms over its half-power
//! neighbourhood, jointly over all pairs (one frequency and damping, one
//! residue per pair). The SDOF form r/(ωₙ² − ω² + 2iζωₙω) + b on the
//! receptance-equivalent FRF gives ωₙ = |λ| and ζ = −Re λ/|λ|, the same
//! sense as the model's eigenvalues.

use super::{C64, FrfSet, Pair, Quantity, Reference};
use crate::fit;

/// One mode of a measured set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredMode {
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    /// The line of the indicator's peak.
    pub line: usize,
    /// The pair with the largest response there, and its magnitude (SI).
    pub pair: usize,
    pub peak: f64,
}

/// The pair's value at line `k` as a receptance-like FRF (relative
/// displacement per excitation), whose modes are plain resonances: an
/// accelerance over −ω², a transmissibility's relative part (T − 1)/(−ω²).
pub fn receptance_like(p: &Pair, f_hz: f64, h: C64) -> C64 {
    let iw = C64::new(0.0, std::f64::consts::TAU * f_hz);
    match (p.quantity, p.reference) {
        (Quantity::Displacement, _) => h,
        (Quantity::Velocity, _) => h / iw,
        (Quantity::Acceleration, Reference::Force(_)) => h / (iw * iw),
        (Quantity::Acceleration, Reference::Ground) => (h - 1.0) / (iw * iw),
    }
}

/// The mode indicator on `lines`: Σ over pairs of |R|² normalized by each
/// pair's largest, R the receptance-like FRF.
fn indicator(set: &FrfSet, lines: &[usize]) -> Vec<f64> {
    let mut ind = vec![0.0; lines.len()];
    for p in &set.pairs {
        let r: Vec<f64> = lines
            .iter()
            .map(|&k| receptance_like(p, set.f_hz[k], p.h[k]).norm_sqr())
            .collect();
        let max = r.iter().cloned().fold(0.0, f64::max);
        if max > 0.0 {
            for (i, v) in r.iter().enumerate() {
                ind[i] += v / max;
            }
        }
    }
    ind
}

/// Peaks of `ind` at least `min_db` above the deeper side's valley: for
/// each side, the lowest value between the peak and the nearest higher
/// value (or the end).
fn prominent_peaks(ind: &[f64], min_db: f64) -> Vec<usize> {
    let n = ind.len();
    let mut out = Vec::new();
    for i in 1..n.saturating_sub(1) {
        if !(ind[i] > ind[i - 1] && ind[i] >= ind[i + 1]) {
            continue;
        }
        let side = |range: &mut dyn Iterator<Item = usize>| {
            let mut low = ind[i];
            for j in range {
                if ind[j] > ind[i] {
                    break;
                }
                low = low.min(ind[j]);
            }
            low
        };
        let left = side(&mut (0..i).rev());
        let right = side(&mut (i + 1..n));
        let valley = left.max(right);
        if 10.0 * (ind[i] / valley.max(1e-300)).log10() >= min_db {
            out.push(i);
        }
    }
    out
}

/// The SDOF fit of the lines `window` (indices into `set.f_hz`) from
/// (f0, ζ0): least squares of the residual relative to each pair's peak,
/// the residues and constants solved linearly for each (ωₙ, ζ).
fn fit_sdof(set: &FrfSet, window: &[usize], f0: f64, z0: f64) -> (f64, f64) {
    let data: Vec<Vec<C64>> = set
        .pairs
        .iter()
        .map(|p| {
            window
                .iter()
                .map(|&k| receptance_like(p, set.f_hz[k], p.h[k]))
                .collect()
        })
        .collect();
    let scale: Vec<f64> = data
        .iter()
        .map(|d| d.iter().map(|v| v.norm()).fold(0.0, f64::max).max(1e-300))
        .collect();
    let residual = |x: &[f64]| -> Option<Vec<f64>> {
        let (wn, z) = (std::f64::consts::TAU * x[0].exp(), x[1].exp());
        let basis: Vec<C64> = window
            .iter()
            .map(|&k| {
                let w = std::f64::consts::TAU * set.f_hz[k];
                C64::new(1.0, 0.0) / C64::new(wn * wn - w * w, 2.0 * z * wn * w)
            })
            .collect();
        let mut out = Vec::with_capacity(2 * window.len() * data.len());
        for (d, s) in data.iter().zip(&scale) {
            // Complex least squares of d ≈ r·basis + b.
            let n = basis.len() as f64;
            let (sb, sd) = (basis.iter().sum::<C64>(), d.iter().sum::<C64>());
            let sbb: f64 = basis.iter().map(|b| b.norm_sqr()).sum();
            let sbd: C64 = basis.iter().zip(d).map(|(b, v)| b.conj() * v).sum();
            let det = sbb * n - sb.norm_sqr();
            let r = (sbd * n - sb.conj() * sd) / det;
            let b = (sd - r * sb) / n;
            for (bv, v) in basis.iter().zip(d) {
                let e = (r * bv + b - v) / *s;
                out.push(e.re);
                out.push(e.im);
            }
        }
        Some(out)
    };
    let (x, _) = fit::levenberg_marquardt(
        residual,
        &[f0.ln(), z0.ln()],
        &[(0.8 * f0).ln(), 1e-5f64.ln()],
        &[(1.25 * f0).ln(), 0.5f64.ln()],
        60,
    );
    (x[0].exp(), x[1].exp())
}

/// The modes in the lines `band` (indices, increasing): each prominent
/// peak of the indicator (≥ 3 dB) fitted over its half-power
/// neighbourhood (at least 2.5 half-power widths and 3 lines each side,
/// at most halfway to the next peak).
pub fn measured_modes(set: &FrfSet, band: &[usize]) -> Vec<MeasuredMode> {
    if band.len() < 5 {
        return Vec::new();
    }
    let ind = indicator(set, band);
    let peaks = prominent_peaks(&ind, 3.0);
    let f = |i: usize| set.f_hz[band[i]];
    let mut modes = Vec::new();
    for (n, &i) in peaks.iter().enumerate() {
        let half = ind[i] / 2.0;
        let mut lo = i;
        while lo > 0 && ind[lo] > half {
            lo -= 1;
        }
        let mut hi = i;
        while hi + 1 < ind.len() && ind[hi] > half {
            hi += 1;
        }
        let width = (f(hi) - f(lo)).max(f(i.min(band.len() - 2) + 1) - f(i.min(band.len() - 2)));
        let z0 = (width / (2.0 * f(i))).clamp(2e-4, 0.3);
        let reach = 2.5 * width;
        let left_limit = if n > 0 { (peaks[n - 1] + i) / 2 + 1 } else { 0 };
        let right_limit = peaks.get(n + 1).map_or(band.len() - 1, |&j| (i + j) / 2);
        let mut a = i;
        while a > left_limit && (f(i) - f(a - 1) <= reach || i - a < 3) {
            a -= 1;
        }
        let mut b = i;
        while b < right_limit && (f(b + 1) - f(i) <= reach || b - i < 3) {
            b += 1;
        }
        let window: Vec<usize> = band[a..=b].to_vec();
        if window.len() < 5 {
            continue;
        }
        let (fn_hz, zeta) = fit_sdof(set, &window, f(i), z0);
        let (pair, peak) = set
            .pairs
            .iter()
            .enumerate()
            .map(|(p, pr)| (p, pr.h[band[i]].norm()))
            .fold((0, 0.0), |b, v| if v.1 > b.1 { v } else { b });
        modes.push(MeasuredMode {
            frequency_hz: fn_hz,
            damping_ratio: zeta,
            line: band[i],
            pair,
            peak,
        });
    }
    modes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frf::virtual_test;
    use rths_models::structure::Structure;

    /// On the model's own FRFs (0.05 Hz lines), the fitted modes are the
    /// eigenvalues' to 0.1 % in frequency and 2 % in damping.
    #[test]
    fn the_fitted_modes_of_a_models_frfs_are_its_eigenvalues() {
        let s = Structure::mck_eq_3_41();
        let f: Vec<f64> = (1..=400).map(|k| 0.05 * k as f64).collect();
        let pairs = [
            (Quantity::Acceleration, 1, Reference::Force(1)),
            (Quantity::Acceleration, 2, Reference::Force(1)),
            (Quantity::Acceleration, 3, Reference::Force(1)),
        ];
        let set = virtual_test(&s, &[], &f, &pairs, 0.0, 1, "model").unwrap();
        let band: Vec<usize> = (0..set.f_hz.len()).collect();
        let got = measured_modes(&set, &band);
        let want = s.modes().unwrap();
        assert_eq!(got.len(), 3, "{got:?}");
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g.frequency_hz / w.frequency_hz - 1.0).abs() < 1e-3,
                "{g:?} {w:?}"
            );
            assert!(
                (g.damping_ratio / w.damping_ratio - 1.0).abs() < 0.02,
                "{g:?} {w:?}"
            );
        }
    }
}
