//! Structure identification (seed Ch. 3.2–3.3): measured transfer functions
//! → impulse responses → ERA → a modal table → an updated structure.
//!
//! - [`era`]: the Eigensystem Realization Algorithm with EMAC and MPC;
//! - [`update`]: the CK and MCK model updating.
//!
//! Two kinds of test give the transfer functions: impact-hammer hits (the
//! force at one floor, the floors' accelerations; H1 per hit with the
//! exponential window, averaged) and base excitation (the ground
//! acceleration and the floors' absolute accelerations; the correlogram).

pub mod era;
pub mod hammer;
pub mod update;

use nalgebra::{Complex, DMatrix};
use rths_analysis::frf::{self, Frf};

use crate::Error;
pub use era::{EraSizes, IdentifiedMode, Realization};

/// An impact-hammer test: the hammer force at each hit floor and the
/// floors' accelerations, all sampled at `dt`.
#[derive(Debug, Clone)]
pub struct HammerTest {
    pub dt: f64,
    /// (floor index from 0, force [N]) for each floor hit.
    pub forces: Vec<(usize, Vec<f64>)>,
    /// The floors' accelerations [m/s²].
    pub responses: Vec<Vec<f64>>,
}

/// A base-excitation test: ground acceleration and the floors' absolute
/// accelerations [m/s²].
#[derive(Debug, Clone)]
pub struct BaseTest {
    pub dt: f64,
    pub ag: Vec<f64>,
    pub responses: Vec<Vec<f64>>,
}

/// How to identify.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// The band kept for the impulse response [Hz] (the seed: 0–40 Hz).
    pub band_hz: f64,
    /// The exponential window's value at the end of a hit's record.
    pub window_end: f64,
    pub sizes: EraSizes,
    /// Modes below this EMAC or MPC are spurious.
    pub min_emac: f64,
    pub min_mpc: f64,
    /// Base excitation: the correlations' largest lag [s].
    pub lags_s: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            band_hz: 40.0,
            window_end: 0.01,
            sizes: EraSizes {
                rows: 100,
                columns: 300,
                order: 12,
            },
            min_emac: 0.8,
            min_mpc: 0.5,
            lags_s: 20.0,
        }
    }
}

/// One hit found in a force channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The floor hit (from 0).
    pub floor: usize,
    /// First sample above the detection threshold.
    pub onset: usize,
    /// Samples above the threshold.
    pub samples: usize,
}

/// What an identification found.
#[derive(Debug, Clone)]
pub struct Identification {
    /// The structure's modes, by frequency, one per DOF, their damping
    /// free of the exponential window's.
    pub modes: Vec<IdentifiedMode>,
    /// Every mode ERA found at the chosen order, before the selection.
    pub candidates: Vec<IdentifiedMode>,
    /// The measured FRFs, `frfs[output][input]`.
    pub frfs: Vec<Vec<Frf>>,
    /// The inputs' floors (from 0); base excitation: none.
    pub inputs: Vec<usize>,
    pub hits: Vec<Hit>,
    /// The Hankel matrix's leading singular values.
    pub singular_values: Vec<f64>,
    /// Stabilization diagram: for each model order, its poles.
    pub stabilization: Vec<(usize, Vec<Pole>)>,
}

/// A pole of the stabilization diagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pole {
    pub frequency_hz: f64,
    pub damping: f64,
    /// Within 1 % in f and 10 % in ζ of a pole of the order before.
    pub stable: bool,
}

/// The hits of a force channel: onsets where |f| first exceeds 5 % of
/// its peak (and 5× its noise) after at least `quiet` samples below. The
/// noise is 1.4826 × the median |f| (hits fill a tiny part of a record);
/// a channel whose peak is not 20× above it holds no hit, only the noise
/// of a load cell that was not struck (a run on another floor).
pub fn find_hits(floor: usize, force: &[f64], quiet: usize) -> Vec<Hit> {
    let peak = force.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut magnitudes: Vec<f64> = force.iter().map(|v| v.abs()).collect();
    let mid = magnitudes.len() / 2;
    let noise = if magnitudes.is_empty() {
        0.0
    } else {
        1.4826 * *magnitudes.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    if peak == 0.0 || peak <= 20.0 * noise {
        return Vec::new();
    }
    let threshold = (0.05 * peak).max(5.0 * noise);
    let mut hits: Vec<Hit> = Vec::new();
    let mut below = quiet;
    for (i, v) in force.iter().enumerate() {
        if v.abs() > threshold {
            match hits.last_mut() {
                Some(h) if below < quiet => h.samples += 1,
                _ => hits.push(Hit {
                    floor,
                    onset: i,
                    samples: 1,
                }),
            }
            below = 0;
        } else {
            below += 1;
        }
    }
    hits
}

/// A hit the FRF cannot come from, in words; `None` for a good one.
fn bad_hit(force: &[f64], hit: &Hit, dt: f64) -> Option<String> {
    let t = hit.onset as f64 * dt;
    if hit.samples < 2 {
        return Some(format!(
            "the hit at {t:.3} s on floor {} lasts one sample: too short to resolve (sample faster)",
            hit.floor + 1
        ));
    }
    let pulse = &force[hit.onset..hit.onset + hit.samples];
    let peak = pulse.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let flat = pulse.windows(3).any(|w| w.iter().all(|v| v.abs() == peak));
    flat.then(|| {
        format!(
            "the hit at {t:.3} s on floor {} is clipped (flat at {peak} N for 3 samples or more): \
             its force, and so its FRF, is unknown",
            hit.floor + 1
        )
    })
}

/// Identification from impact-hammer tests, for a structure of `dofs`
/// DOFs. The tests may each hit other floors, as the seed records them
/// (Sec. 3.2: one run per contact point): their FRFs combine into one
/// multi-reference set, each column averaged over the hits on its floor in
/// every test. Only a real mismatch, another rate or another set of
/// response channels, is refused.
pub fn identify_hammer(
    tests: &[HammerTest],
    dofs: usize,
    opts: &Options,
) -> Result<Identification, Error> {
    let first = tests
        .first()
        .ok_or_else(|| Error::Data("no hammer test".into()))?;
    let dt = first.dt;
    let p = first.responses.len();
    let mut inputs: Vec<usize> = tests
        .iter()
        .flat_map(|t| t.forces.iter().map(|(f, _)| *f))
        .collect();
    inputs.sort_unstable();
    inputs.dedup();
    if p == 0 || inputs.is_empty() {
        return Err(Error::Data(
            "a hammer test needs force (f1, f2, …) and acceleration (a1, a2, …) channels".into(),
        ));
    }
    if let Some((i, t)) = tests
        .iter()
        .enumerate()
        .find(|(_, t)| (t.dt - dt).abs() > 1e-9 * dt)
    {
        return Err(Error::Data(format!(
            "hammer test {} is sampled at {:.6} Hz, the first at {:.6} Hz: resample one of them",
            i + 1,
            1.0 / t.dt,
            1.0 / dt
        )));
    }
    if let Some((i, t)) = tests
        .iter()
        .enumerate()
        .find(|(_, t)| t.responses.len() != p)
    {
        return Err(Error::Data(format!(
            "hammer test {} has {} acceleration channels, the first {p}: the response channels must be the same",
            i + 1,
            t.responses.len()
        )));
    }
    let quiet = (0.5 / dt) as usize;
    let pre = (0.01 / dt).ceil() as usize;
    // Each test's hits, and the records' common length: from 10 ms before
    // a hit up to the next one, so that every FRF has one frequency axis.
    let mut found: Vec<Vec<Hit>> = Vec::new();
    let mut length = usize::MAX;
    for t in tests {
        let mut hits: Vec<Hit> = Vec::new();
        for (floor, f) in &t.forces {
            let h = find_hits(*floor, f, quiet);
            if let Some(why) = h.iter().find_map(|h| bad_hit(f, h, dt)) {
                return Err(Error::Data(why));
            }
            hits.extend(h);
        }
        hits.sort_by_key(|h| h.onset);
        let n_total = t.responses[0].len();
        if let Some(last) = hits.last() {
            length = hits
                .windows(2)
                .map(|w| w[1].onset - w[0].onset)
                .chain(std::iter::once(n_total - last.onset + pre))
                .fold(length, usize::min);
        }
        found.push(hits);
    }
    if found.iter().all(Vec::is_empty) {
        return Err(Error::Data("no hit in the force channels".into()));
    }
    let length = length.saturating_sub(pre);
    if (length as f64) * dt < 2.0 || length < 64 {
        return Err(Error::Data(format!(
            "the hits are {:.3} s apart: too close for an FRF (each response must ring out)",
            length as f64 * dt
        )));
    }
    let mut sums = vec![vec![vec![Complex::new(0.0, 0.0); length / 2 + 1]; inputs.len()]; p];
    let mut counts = vec![0usize; inputs.len()];
    let mut tau = f64::INFINITY;
    for (test, hits) in tests.iter().zip(&found) {
        let n_total = test.responses[0].len();
        for h in hits {
            let j = inputs
                .iter()
                .position(|f| *f == h.floor)
                .unwrap_or_default();
            let start = h.onset.saturating_sub(pre);
            if start + length > n_total {
                continue;
            }
            let Some((_, force)) = test.forces.iter().find(|(f, _)| *f == h.floor) else {
                continue;
            };
            // The seed's boxcar on the force: the pulse only, its noise
            // elsewhere removed.
            let end = h.onset + h.samples + pre;
            let f: Vec<f64> = (start..start + length)
                .map(|i| if i < end { force[i] } else { 0.0 })
                .collect();
            let fs = frf::spectrum(&f, dt);
            let (w, t) = frf::exponential_window(length, h.onset - start, opts.window_end, dt);
            tau = tau.min(t);
            for (i, y) in test.responses.iter().enumerate() {
                let seg = &y[start..start + length];
                let before = (h.onset - start).max(1);
                let mean = seg[..before].iter().sum::<f64>() / before as f64;
                let yw: Vec<f64> = seg.iter().zip(&w).map(|(v, w)| (v - mean) * w).collect();
                let h1 = frf::h1(&fs, &frf::spectrum(&yw, dt));
                for (s, v) in sums[i][j].iter_mut().zip(h1) {
                    *s += v;
                }
            }
            counts[j] += 1;
        }
    }
    if let Some(j) = counts.iter().position(|c| *c == 0) {
        return Err(Error::Data(format!(
            "no complete hit on floor {}",
            inputs[j] + 1
        )));
    }
    let df = 1.0 / (length as f64 * dt);
    let frfs: Vec<Vec<Frf>> = sums
        .into_iter()
        .map(|row| {
            row.into_iter()
                .zip(&counts)
                .map(|(s, c)| Frf {
                    df_hz: df,
                    h: s.into_iter().map(|v| v / *c as f64).collect(),
                })
                .collect()
        })
        .collect();
    let mut id = identify_frfs(frfs, inputs, dofs, opts, Some(tau))?;
    id.hits = found.into_iter().flatten().collect();
    Ok(id)
}

/// Identification from measured FRFs (a DAQ's H1 estimates, as a table
/// or UFF): ERA through their impulse responses, as from hammer tests.
/// The pairs must be force → response pairs on a full grid (every
/// response floor per every force floor) and on equally spaced lines
/// k·df; lines below the first are zero (an accelerance vanishes at 0 Hz).
/// Mobility and receptance are turned into accelerance (× iω, × −ω²).
pub fn identify_measured_frfs(
    set: &crate::frf::FrfSet,
    dofs: usize,
    opts: &Options,
) -> Result<Identification, Error> {
    use crate::frf::{Quantity, Reference};
    let bad = |m: String| Err(Error::Data(format!("{}: {m}", set.source)));
    let f = &set.f_hz;
    let df = f[1] - f[0];
    let first = (f[0] / df).round() as usize;
    if let Some(k) = f
        .iter()
        .enumerate()
        .position(|(k, x)| ((x / df) - (first + k) as f64).abs() > 1e-6 * (first + k).max(1) as f64)
    {
        return bad(format!(
            "the lines are not equally spaced k·df (line {} is {} Hz with df {df} Hz): ERA needs uniform lines",
            k + 1,
            f[k]
        ));
    }
    let mut outputs: Vec<usize> = set.pairs.iter().map(|p| p.floor).collect();
    let mut inputs: Vec<usize> = Vec::new();
    for p in &set.pairs {
        match p.reference {
            Reference::Force(j) => inputs.push(j),
            Reference::Ground => {
                return bad(format!(
                    "{} is a transmissibility: structure identification from FRFs takes force → response pairs",
                    p.name()
                ));
            }
        }
    }
    outputs.sort_unstable();
    outputs.dedup();
    inputs.sort_unstable();
    inputs.dedup();
    let bins = first + f.len();
    let mut frfs = Vec::new();
    for &i in &outputs {
        let mut row = Vec::new();
        for &j in &inputs {
            let Some(p) = set
                .pairs
                .iter()
                .find(|p| p.floor == i && p.reference == Reference::Force(j))
            else {
                return bad(format!(
                    "no FRF of floor {i} per force at floor {j}: ERA needs every response floor per every force floor"
                ));
            };
            let mut h = vec![Complex::new(0.0, 0.0); bins];
            for (k, v) in p.h.iter().enumerate() {
                let iw = Complex::new(0.0, std::f64::consts::TAU * f[k]);
                h[first + k] = match p.quantity {
                    Quantity::Acceleration => *v,
                    Quantity::Velocity => v * iw,
                    Quantity::Displacement => v * iw * iw,
                };
            }
            row.push(Frf { df_hz: df, h });
        }
        frfs.push(row);
    }
    if outputs.len() != dofs || outputs.iter().enumerate().any(|(k, i)| *i != k + 1) {
        return bad(format!(
            "the FRFs have responses at floors {outputs:?}; identifying a structure of {dofs} floors needs each of 1…{dofs}"
        ));
    }
    identify_frfs(
        frfs,
        inputs.iter().map(|j| j - 1).collect(),
        dofs,
        opts,
        None,
    )
}

/// Identification from a base-excitation test: the ground-to-floor
/// absolute-acceleration FRFs by the correlogram method (lags up to
/// `opts.lags_s`, the exponential window's damping taken back out).
pub fn identify_base(
    test: &BaseTest,
    dofs: usize,
    opts: &Options,
) -> Result<Identification, Error> {
    if test.responses.is_empty() {
        return Err(Error::Data(
            "a base-excitation test needs acceleration channels".into(),
        ));
    }
    let n = test.ag.len() as f64 * test.dt;
    if n < 4.0 * opts.lags_s {
        return Err(Error::Data(format!(
            "a base-excitation test of {n:.1} s: at least {:.0} s (4 × the {} s of lags) are needed",
            4.0 * opts.lags_s,
            opts.lags_s
        )));
    }
    let mut tau = f64::INFINITY;
    let frfs: Vec<Vec<Frf>> = test
        .responses
        .iter()
        .map(|y| {
            let (f, t) = frf::correlogram_frf(&test.ag, y, test.dt, opts.lags_s, opts.window_end);
            tau = tau.min(t);
            vec![f]
        })
        .collect();
    identify_frfs(frfs, Vec::new(), dofs, opts, Some(tau))
}

/// The impulse responses of `frfs`, ERA on them and the selection of
/// `dofs` physical modes; `tau` is the exponential window's time constant
/// [s] whose damping is taken out.
fn identify_frfs(
    frfs: Vec<Vec<Frf>>,
    inputs: Vec<usize>,
    dofs: usize,
    opts: &Options,
    tau: Option<f64>,
) -> Result<Identification, Error> {
    let p = frfs.len();
    let m = frfs[0].len();
    let irfs: Vec<Vec<(Vec<f64>, f64)>> = frfs
        .iter()
        .map(|row| {
            row.iter()
                .map(|f| frf::impulse_response(f, opts.band_hz))
                .collect()
        })
        .collect();
    let dt = irfs[0][0].1;
    let samples = irfs[0][0].0.len();
    let markov: Vec<DMatrix<f64>> = (0..samples)
        .map(|k| DMatrix::from_fn(p, m, |i, j| irfs[i][j].0[k]))
        .collect();
    let corrected = |mut modes: Vec<IdentifiedMode>| {
        if let Some(tau) = tau {
            for md in &mut modes {
                let (f, z) = frf::exponential_window_damping(md.frequency_hz, md.damping, tau);
                md.frequency_hz = f;
                md.damping = z;
            }
        }
        modes
    };
    let hankel = era::Hankel::new(&markov, dt, opts.sizes.rows, opts.sizes.columns)?;
    let realization = hankel.realize(opts.sizes.order)?;
    let candidates = corrected(realization.modes.clone());
    let mut physical: Vec<IdentifiedMode> = candidates
        .iter()
        .filter(|md| {
            md.frequency_hz < opts.band_hz
                && (0.0..0.2).contains(&md.damping)
                && md.emac >= opts.min_emac
                && md.mpc >= opts.min_mpc
        })
        .cloned()
        .collect();
    if physical.len() < dofs {
        return Err(Error::Data(format!(
            "ERA found {} physical modes below {} Hz (EMAC ≥ {}, MPC ≥ {}) for a structure of {dofs} DOFs: \
             raise the order, widen the band or check the data (candidates: {})",
            physical.len(),
            opts.band_hz,
            opts.min_emac,
            opts.min_mpc,
            describe(&candidates)
        )));
    }
    // The strongest modes are the structure's; a weaker pole within 2 %
    // of a stronger one with the same shape (MAC > 0.9) is that mode split
    // in two by the noise, not another.
    physical.sort_by(|a, b| strength(b).total_cmp(&strength(a)));
    let mut kept: Vec<IdentifiedMode> = Vec::new();
    for md in physical {
        let twin = kept.iter().any(|k| {
            (k.frequency_hz - md.frequency_hz).abs() <= 0.02 * k.frequency_hz
                && mac(&k.shape, &md.shape) > 0.9
        });
        if !twin {
            kept.push(md);
        }
    }
    let mut physical = kept;
    if physical.len() < dofs {
        return Err(Error::Data(format!(
            "ERA found {} distinct physical modes below {} Hz for a structure of {dofs} DOFs: \
             raise the order, widen the band or check the data (candidates: {})",
            physical.len(),
            opts.band_hz,
            describe(&candidates)
        )));
    }
    physical.truncate(dofs);
    physical.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    let mut stabilization = Vec::new();
    let mut previous: Vec<IdentifiedMode> = Vec::new();
    for order in (2..=opts.sizes.order).step_by(2) {
        let modes = if order == opts.sizes.order {
            candidates.clone()
        } else {
            match hankel.realize(order) {
                Ok(r) => corrected(r.modes),
                Err(_) => continue,
            }
        };
        let row = modes
            .iter()
            .filter(|md| md.frequency_hz < opts.band_hz)
            .map(|md| {
                let stable = previous.iter().any(|q| {
                    (q.frequency_hz - md.frequency_hz).abs() <= 0.01 * md.frequency_hz
                        && (q.damping - md.damping).abs() <= 0.1 * md.damping.abs().max(1e-4)
                });
                Pole {
                    frequency_hz: md.frequency_hz,
                    damping: md.damping,
                    stable,
                }
            })
            .collect();
        stabilization.push((order, row));
        previous = modes;
    }
    Ok(Identification {
        modes: physical,
        candidates,
        frfs,
        inputs,
        hits: Vec::new(),
        singular_values: realization
            .singular_values
            .iter()
            .take(40)
            .copied()
            .collect(),
        stabilization,
    })
}

/// The modal assurance criterion of two complex shapes, 0–1.
fn mac(a: &[Complex<f64>], b: &[Complex<f64>]) -> f64 {
    let dot: Complex<f64> = a.iter().zip(b).map(|(x, y)| x.conj() * y).sum();
    let (na, nb): (f64, f64) = (
        a.iter().map(|x| x.norm_sqr()).sum(),
        b.iter().map(|x| x.norm_sqr()).sum(),
    );
    if na * nb > 0.0 {
        dot.norm_sqr() / (na * nb)
    } else {
        0.0
    }
}

/// A mode's weight in the data: the norm of its shape.
fn strength(md: &IdentifiedMode) -> f64 {
    md.shape.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt()
}

fn describe(modes: &[IdentifiedMode]) -> String {
    modes
        .iter()
        .map(|md| {
            format!(
                "{:.2} Hz ζ {:.2} % EMAC {:.2} MPC {:.2}",
                md.frequency_hz,
                md.damping * 100.0,
                md.emac,
                md.mpc
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}
