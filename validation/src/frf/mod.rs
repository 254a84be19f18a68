//! Measured frequency response functions, as labs keep them from hammer
//! or shaker tests (the DAQ's H1 estimates, seed Eq. 3.24–3.29): read from
//! a table ([`table`]) or Universal File Format dataset 58 ([`uff`]),
//! computed for a model ([`model_frf`]), reduced to modes ([`modes`]),
//! compared ([`compare`]) and diagnosed ([`diagnose`]).
//!
//! Every FRF is kept in SI units: per newton of force at a floor, or per
//! m/s² of ground acceleration (a transmissibility).

pub mod compare;
pub mod diagnose;
pub mod modes;
pub mod table;
pub mod uff;

use nalgebra::Complex;
use rths_models::{
    effects::{self, Effect},
    structure::Structure,
};

use crate::Error;

pub type C64 = Complex<f64>;

/// What a response channel measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Displacement relative to the ground [m]: receptance.
    Displacement,
    /// Velocity relative to the ground [m/s]: mobility.
    Velocity,
    /// Absolute acceleration [m/s²]: accelerance (inertance).
    Acceleration,
}

impl Quantity {
    /// The channel letter: x, v or a.
    pub fn letter(self) -> char {
        match self {
            Quantity::Displacement => 'x',
            Quantity::Velocity => 'v',
            Quantity::Acceleration => 'a',
        }
    }

    /// The FRF kind of this response per force.
    pub fn kind(self) -> &'static str {
        match self {
            Quantity::Displacement => "receptance",
            Quantity::Velocity => "mobility",
            Quantity::Acceleration => "accelerance",
        }
    }

    /// From a kind's name (`receptance`, `mobility`, `accelerance` or
    /// `inertance`).
    pub fn from_kind(kind: &str) -> Option<Self> {
        match kind.trim().to_ascii_lowercase().as_str() {
            "receptance" | "compliance" => Some(Quantity::Displacement),
            "mobility" => Some(Quantity::Velocity),
            "accelerance" | "inertance" => Some(Quantity::Acceleration),
            _ => None,
        }
    }
}

/// What excites the structure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reference {
    /// A force at floor `j` (1-based) [N].
    Force(usize),
    /// The ground's acceleration [m/s²].
    Ground,
}

/// One measured FRF: response `quantity` at floor `floor` (1-based) per
/// `reference`, on the set's lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    pub quantity: Quantity,
    pub floor: usize,
    pub reference: Reference,
    pub h: Vec<C64>,
}

impl Pair {
    /// Its name in a table's header: `a2/f1`, `a3/ag`.
    pub fn name(&self) -> String {
        let r = match self.reference {
            Reference::Force(j) => format!("f{j}"),
            Reference::Ground => "ag".into(),
        };
        format!("{}{}/{r}", self.quantity.letter(), self.floor)
    }

    /// The response channel's name (`a2`), as the effects name channels.
    pub fn channel(&self) -> String {
        format!("{}{}", self.quantity.letter(), self.floor)
    }
}

/// A set of FRFs on common frequency lines, SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct FrfSet {
    /// Lines [Hz], strictly increasing, all > 0.
    pub f_hz: Vec<f64>,
    pub pairs: Vec<Pair>,
    /// Where it came from, for messages.
    pub source: String,
}

impl FrfSet {
    /// Checks the lines and values, naming the source and what is wrong.
    pub fn new(f_hz: Vec<f64>, pairs: Vec<Pair>, source: &str) -> Result<Self, Error> {
        let bad = |m: String| Err(Error::Data(format!("{source}: {m}")));
        if f_hz.len() < 8 {
            return bad(format!(
                "{} frequency lines; an FRF needs at least 8",
                f_hz.len()
            ));
        }
        if let Some(i) = f_hz.iter().position(|f| !f.is_finite() || *f < 0.0) {
            return bad(format!(
                "frequency line {} is {}, expected a finite frequency ≥ 0 Hz",
                i + 1,
                f_hz[i]
            ));
        }
        if let Some(i) = f_hz.windows(2).position(|w| w[1] <= w[0]) {
            return bad(format!(
                "the frequencies are not increasing at line {} ({} Hz after {} Hz)",
                i + 2,
                f_hz[i + 1],
                f_hz[i]
            ));
        }
        if pairs.is_empty() {
            return bad("no FRF columns".into());
        }
        for p in &pairs {
            if p.h.len() != f_hz.len() {
                return bad(format!(
                    "{} has {} values for {} lines",
                    p.name(),
                    p.h.len(),
                    f_hz.len()
                ));
            }
            if let Some(i) =
                p.h.iter()
                    .position(|h| !(h.re.is_finite() && h.im.is_finite()))
            {
                return bad(format!(
                    "{} at line {} ({} Hz) is not a finite number",
                    p.name(),
                    i + 1,
                    f_hz[i]
                ));
            }
            if p.floor == 0 || matches!(p.reference, Reference::Force(0)) {
                return bad(format!("{}: floors count from 1", p.name()));
            }
        }
        let mut names: Vec<String> = pairs.iter().map(Pair::name).collect();
        names.sort();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return bad(format!("{} appears twice", w[0]));
        }
        Ok(Self {
            f_hz,
            pairs,
            source: source.to_string(),
        })
    }

    /// The highest floor any pair names.
    pub fn floors(&self) -> usize {
        self.pairs
            .iter()
            .map(|p| match p.reference {
                Reference::Force(j) => p.floor.max(j),
                Reference::Ground => p.floor,
            })
            .max()
            .unwrap_or(0)
    }

    /// The line indices within [lo, hi] Hz, above 0 Hz.
    pub fn band(&self, (lo, hi): (f64, f64)) -> Vec<usize> {
        (0..self.f_hz.len())
            .filter(|&k| self.f_hz[k] > 0.0 && self.f_hz[k] >= lo && self.f_hz[k] <= hi)
            .collect()
    }
}

/// The model's FRFs of `pairs` at `f_hz`, with the model's effects: the
/// structural ones in M, C, K (appended DOFs included, not measured), the
/// measurement chain's `sensor_gain` on its channel and `time_offset` as
/// the phase e^{−iωτ}. The plant's effects (damper, actuator) are not the
/// frame's and are left out; a nonlinear effect (friction, a story law, a
/// sensor's backlash) or a filter has no FRF here and is an error.
///
/// Per force at floor j: X = D(ω)⁻¹ e_j with D = K − ω²M + iωC (Eq. 3.1 in
/// the frequency domain). Per ground acceleration: the relative motion
/// X = −D⁻¹ G 1 (G the mass the ground acts on) and the absolute
/// acceleration −ω²X + 1. Velocity is iωX; acceleration per force −ω²X.
pub fn model_frf(
    structure: &Structure,
    effects_list: &[Effect],
    f_hz: &[f64],
    pairs: &[(Quantity, usize, Reference)],
) -> Result<Vec<Vec<C64>>, Error> {
    if let Some((i, e)) = effects_list
        .iter()
        .enumerate()
        .find(|(_, e)| !e.is_linear() && e.place() != rths_models::effects::Place::Plant)
    {
        return Err(Error::Data(format!(
            "effects[{i}]: {} has no FRF (the FRF comparison takes linear effects: story_stiffness, floor_mass, modal_damping, appendage, sensor_mass, base_flexibility, sensor_gain, time_offset)",
            e.name()
        )));
    }
    let s = effects::apply_structure(structure, effects_list)?;
    let n = s.dofs();
    let frame = structure.dofs();
    for &(q, floor, r) in pairs {
        let j = match r {
            Reference::Force(j) => j,
            Reference::Ground => 1,
        };
        if floor > frame || j > frame {
            return Err(Error::Data(format!(
                "{}{floor}/{}: the structure has floors 1…{frame}",
                q.letter(),
                match r {
                    Reference::Force(j) => format!("f{j}"),
                    Reference::Ground => "ag".into(),
                }
            )));
        }
    }
    let g = s.ground_mass.clone().unwrap_or_else(|| s.m.clone());
    let ground: Vec<f64> = (0..n)
        .map(|i| -(0..n).map(|j| g[(i, j)]).sum::<f64>())
        .collect();
    let gain = |channel: &str| -> f64 {
        effects_list
            .iter()
            .map(|e| match e {
                Effect::SensorGain { channel: c, gain } if c == channel => *gain,
                _ => 1.0,
            })
            .product()
    };
    let offset: f64 = effects_list
        .iter()
        .map(|e| match e {
            Effect::TimeOffset { seconds } => *seconds,
            _ => 0.0,
        })
        .sum();
    let gains: Vec<f64> = pairs
        .iter()
        .map(|(q, f, _)| gain(&format!("{}{f}", q.letter())))
        .collect();
    // The distinct excitations, each solved once per line: index 0 the
    // ground, j a force at floor j.
    let mut wanted = vec![false; frame + 1];
    for (_, _, r) in pairs {
        wanted[match r {
            Reference::Ground => 0,
            Reference::Force(j) => *j,
        }] = true;
    }
    let mut out = vec![Vec::with_capacity(f_hz.len()); pairs.len()];
    let mut lu = Lu::new(n);
    let mut x: Vec<Vec<C64>> = vec![vec![C64::new(0.0, 0.0); n]; frame + 1];
    for &f in f_hz {
        let w = std::f64::consts::TAU * f;
        let iw = C64::new(0.0, w);
        lu.factor(|i, j| C64::new(s.k[(i, j)] - w * w * s.m[(i, j)], w * s.c[(i, j)]));
        for (r, xr) in x.iter_mut().enumerate() {
            if !wanted[r] {
                continue;
            }
            for (i, v) in xr.iter_mut().enumerate() {
                *v = C64::new(
                    match r {
                        0 => ground[i],
                        j => f64::from(u8::from(i + 1 == j)),
                    },
                    0.0,
                );
            }
            lu.solve(xr);
        }
        let delay = (-iw * offset).exp();
        for (p, &(q, floor, r)) in pairs.iter().enumerate() {
            let xi = match r {
                Reference::Ground => x[0][floor - 1],
                Reference::Force(j) => x[j][floor - 1],
            };
            let h = match (q, r) {
                (Quantity::Displacement, _) => xi,
                (Quantity::Velocity, _) => iw * xi,
                (Quantity::Acceleration, Reference::Force(_)) => -(w * w) * xi,
                (Quantity::Acceleration, Reference::Ground) => -(w * w) * xi + 1.0,
            };
            out[p].push(h * gains[p] * delay);
        }
    }
    Ok(out)
}

/// An LU factorization with partial pivoting of an n × n complex matrix,
/// in place and reused line after line (the FRF's inner loop: no
/// allocation per line). A singular matrix (an undamped resonance hit
/// exactly) solves to NaN.
struct Lu {
    n: usize,
    a: Vec<C64>,
    piv: Vec<usize>,
}

impl Lu {
    fn new(n: usize) -> Self {
        Self {
            n,
            a: vec![C64::new(0.0, 0.0); n * n],
            piv: vec![0; n],
        }
    }

    fn factor(&mut self, entry: impl Fn(usize, usize) -> C64) {
        let n = self.n;
        for i in 0..n {
            for j in 0..n {
                self.a[i * n + j] = entry(i, j);
            }
        }
        for col in 0..n {
            let p = (col..n)
                .max_by(|&i, &j| {
                    self.a[i * n + col]
                        .norm_sqr()
                        .total_cmp(&self.a[j * n + col].norm_sqr())
                })
                .unwrap_or(col);
            self.piv[col] = p;
            if p != col {
                for j in 0..n {
                    self.a.swap(col * n + j, p * n + j);
                }
            }
            let d = self.a[col * n + col];
            for row in col + 1..n {
                let l = self.a[row * n + col] / d;
                self.a[row * n + col] = l;
                for j in col + 1..n {
                    let u = self.a[col * n + j];
                    self.a[row * n + j] -= l * u;
                }
            }
        }
    }

    fn solve(&self, b: &mut [C64]) {
        let n = self.n;
        for col in 0..n {
            b.swap(col, self.piv[col]);
        }
        for row in 0..n {
            for j in 0..row {
                let v = self.a[row * n + j] * b[j];
                b[row] -= v;
            }
        }
        for row in (0..n).rev() {
            for j in row + 1..n {
                let v = self.a[row * n + j] * b[j];
                b[row] -= v;
            }
            b[row] /= self.a[row * n + row];
        }
    }
}

/// The model's FRFs for the pairs `set` measured, on its lines.
pub fn model_of(
    structure: &Structure,
    effects_list: &[Effect],
    set: &FrfSet,
) -> Result<Vec<Vec<C64>>, Error> {
    let pairs: Vec<(Quantity, usize, Reference)> = set
        .pairs
        .iter()
        .map(|p| (p.quantity, p.floor, p.reference))
        .collect();
    model_frf(structure, effects_list, &set.f_hz, &pairs)
}

/// The virtual lab's FRF test: the model's FRFs of `pairs` at `f_hz`, each
/// line times (1 + ε) with ε complex Gaussian of RMS `noise` (an H1
/// estimate's relative scatter), seeded.
pub fn virtual_test(
    structure: &Structure,
    effects_list: &[Effect],
    f_hz: &[f64],
    pairs: &[(Quantity, usize, Reference)],
    noise: f64,
    seed: u64,
    source: &str,
) -> Result<FrfSet, Error> {
    use rand_core::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let h = model_frf(structure, effects_list, f_hz, pairs)?;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut e = || -> f64 { StandardNormal.sample(&mut rng) };
    let scale = noise / std::f64::consts::SQRT_2;
    let pairs = pairs
        .iter()
        .zip(h)
        .map(|(&(quantity, floor, reference), h)| Pair {
            quantity,
            floor,
            reference,
            h: h.into_iter()
                .map(|v| v * (C64::new(1.0, 0.0) + C64::new(e(), e()) * scale))
                .collect(),
        })
        .collect();
    FrfSet::new(f_hz.to_vec(), pairs, source)
}

/// 20·log10(|a| / |b|) [dB]; ±∞ where one is zero.
pub fn db_ratio(a: C64, b: C64) -> f64 {
    20.0 * (a.norm() / b.norm()).log10()
}

/// The RMS of the log-magnitude error [dB] of `model` against the
/// measured `set` over the lines `band`, every pair weighed alike.
pub fn rms_log_error_db(set: &FrfSet, model: &[Vec<C64>], band: &[usize]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (p, m) in set.pairs.iter().zip(model) {
        for &k in band {
            let e = db_ratio(m[k], p.h[k]);
            sum += if e.is_finite() { e * e } else { 1e6 };
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;

    use super::*;

    /// One mass on a spring and dashpot: receptance 1/(k − ω²m + iωc), its
    /// static value 1/k, and the transmissibility 1 at 0 Hz, Q-fold at
    /// resonance for light damping.
    #[test]
    fn a_single_dof_has_the_textbook_frfs() {
        let (m, k, zeta): (f64, f64, f64) = (10.0, 4e4, 0.02);
        let c = 2.0 * zeta * (k * m).sqrt();
        let s = Structure::new(
            DMatrix::from_element(1, 1, m),
            DMatrix::from_element(1, 1, c),
            DMatrix::from_element(1, 1, k),
        )
        .unwrap();
        let fn_hz = (k / m).sqrt() / std::f64::consts::TAU;
        let h = model_frf(
            &s,
            &[],
            &[0.01, fn_hz],
            &[
                (Quantity::Displacement, 1, Reference::Force(1)),
                (Quantity::Acceleration, 1, Reference::Ground),
            ],
        )
        .unwrap();
        assert!((h[0][0].norm() * k - 1.0).abs() < 1e-6);
        assert!((h[0][1].norm() * c * std::f64::consts::TAU * fn_hz - 1.0).abs() < 1e-9);
        assert!((h[1][0].norm() - 1.0).abs() < 1e-6);
        let q = (1.0 + (2.0 * zeta).powi(2)).sqrt() / (2.0 * zeta);
        assert!(
            (h[1][1].norm() / q - 1.0).abs() < 1e-9,
            "{}",
            h[1][1].norm()
        );
    }

    /// Maxwell–Betti: the receptance matrix is symmetric, x2/f1 = x1/f2.
    #[test]
    fn receptances_are_reciprocal() {
        let s = Structure::mck_eq_3_41();
        let h = model_frf(
            &s,
            &[],
            &[1.0, 5.0, 9.0],
            &[
                (Quantity::Displacement, 2, Reference::Force(1)),
                (Quantity::Displacement, 1, Reference::Force(2)),
            ],
        )
        .unwrap();
        for (a, b) in h[0].iter().zip(&h[1]) {
            assert!((a - b).norm() < 1e-12 * a.norm());
        }
    }
}
