//! The coupling of a numerical and a physical site across a long link
//! (150–250 ms round trip), after the geographically distributed RTHS of
//! Ozdagli et al. (2017, 2020): the numerical site steps on a *predicted*
//! specimen force, the physical site plays the desired motion out of a
//! buffer at a constant delay, and a monitor watches the energy the
//! prediction puts into the structure. docs/wan.md derives it.
//!
//! - [`SpecimenModel`]: the specimen's model as the model file gives it
//!   (the Spencer or viscous damper, the linear specimen), its force split
//!   into the parts that enter linearly;
//! - [`Rls`]: recursive least squares on the weights of those parts, from
//!   the delayed measurements;
//! - [`SmithPredictor`]: the force the numerical site steps on, the model's
//!   force now plus the model's error one round trip ago (low-passed);
//! - [`Playout`]: the physical site's buffer of desired motion;
//! - [`EnergyMonitor`]: the energy the prediction adds.

use std::collections::{BTreeMap, VecDeque};

use crate::{
    Error, Result,
    damper::{Damper, DamperModel, Kinematics},
    plant::{LinearSpecimen, SimPlant, Trial},
    tracking::Tracking,
};

/// The parts of a specimen force that enter linearly (at most three).
pub const PARTS: usize = 3;

/// The specimen's model at the numerical site, driven by the desired motion
/// (ideal tracking) and, for a damper, the command in force.
#[derive(Debug, Clone)]
pub enum SpecimenModel {
    /// An MR (or viscous) damper: its internal states advance as the
    /// plant's do (Eq. 4.1–4.2).
    Damper {
        damper: DamperModel,
        last: Option<Kinematics>,
        dt: f64,
    },
    /// A linear specimen: F = k x + c v + m a.
    Linear {
        specimen: LinearSpecimen,
        last_v: Option<f64>,
        dt: f64,
    },
    /// A twin of the physical site: its tracking compensator and its
    /// simulated plant, driven by the desired motion; the force's parts
    /// are those of `parts` (the specimen) at the twin's measured motion
    /// (its velocity differenced), where the specimen is: the actuator's
    /// lag and the control–structure interaction are in the prediction.
    Twin(Box<Twin>),
    /// No model: a predictor on it steps on the newest measured force,
    /// a round trip old (the naive coupling).
    None,
}

/// The parts of [`SpecimenModel::Twin`].
#[derive(Debug, Clone)]
pub struct Twin {
    tracking: Tracking,
    plant: SimPlant,
    parts: SpecimenModel,
    last_x: Option<f64>,
    dt: f64,
}

impl SpecimenModel {
    pub fn damper(damper: DamperModel, dt: f64) -> Self {
        SpecimenModel::Damper {
            damper,
            last: None,
            dt,
        }
    }

    pub fn linear(specimen: LinearSpecimen, dt: f64) -> Self {
        SpecimenModel::Linear {
            specimen,
            last_v: None,
            dt,
        }
    }

    /// A twin of the physical site ([`SpecimenModel::Twin`]); `parts` a
    /// damper or linear specimen model.
    pub fn twin(tracking: Tracking, plant: SimPlant, parts: SpecimenModel, dt: f64) -> Self {
        SpecimenModel::Twin(Box::new(Twin {
            tracking,
            plant,
            parts,
            last_x: None,
            dt,
        }))
    }

    /// Advances to the motion `k` under the command `command_v` (held over
    /// the step) and returns the force's parts there, whose plain sum is
    /// the model's force [N]: the damper's hysteretic, viscous and
    /// stiffness parts (αz, c0(ẋ − ẏ), k0(x − y) + k1(x − x0), Eq. 4.1c);
    /// the linear specimen's k x, c v, m a.
    pub fn step(&mut self, k: Kinematics, command_v: f64) -> [f64; PARTS] {
        match self {
            SpecimenModel::Damper { damper, last, dt } => {
                if let Some(from) = *last {
                    damper.advance(from, k, command_v, *dt);
                }
                *last = Some(k);
                damper.force_parts(k)
            }
            SpecimenModel::Linear {
                specimen,
                last_v,
                dt,
            } => {
                let a = last_v.map_or(0.0, |v| (k.v - v) / *dt);
                *last_v = Some(k.v);
                [
                    specimen.stiffness * k.x,
                    specimen.damping() * k.v,
                    specimen.mass * a,
                ]
            }
            SpecimenModel::Twin(t) => {
                let actuator = t.tracking.command(k);
                let m = t.plant.measure(Trial {
                    actuator,
                    damper_command: command_v,
                });
                // As the actuator node feeds the physical site's back.
                t.tracking.observe(m.xm);
                let v = t.last_x.map_or(0.0, |x| (m.xm - x) / t.dt);
                t.last_x = Some(m.xm);
                t.parts.step(Kinematics { x: m.xm, v }, command_v)
            }
            SpecimenModel::None => [0.0; PARTS],
        }
    }
}

/// Recursive least squares with forgetting on the weights θ of a force's
/// parts: F ≈ θᵀφ, θ from 1 (the model as given). The weights stay within
/// [`Rls::BOUNDS`] of the model's: a fit gone astray (a silent specimen, a
/// saturated sensor) cannot scale the model without limit. The covariance
/// never grows past its initial trace: forgetting with little excitation
/// (the motion's quiet tail) would otherwise wind it up until one noisy
/// measurement throws the weights to their bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Rls {
    pub theta: [f64; PARTS],
    p: [[f64; PARTS]; PARTS],
    forgetting: f64,
    /// The initial covariance's trace, which it is held under.
    max_trace: f64,
    /// Updates so far.
    pub updates: u64,
}

impl Rls {
    /// The range each weight is kept in.
    pub const BOUNDS: (f64, f64) = (0.2, 5.0);

    /// `forgetting` λ ∈ (0, 1] per update; `confidence`: the initial
    /// covariance's inverse scale [N²] (the typical square of a part).
    pub fn new(forgetting: f64, confidence: f64) -> Result<Self> {
        if !(forgetting > 0.0 && forgetting <= 1.0) {
            return Err(Error::invalid(
                "rls_forgetting",
                format!("a factor in (0, 1], got {forgetting}"),
            ));
        }
        if !(confidence.is_finite() && confidence > 0.0) {
            return Err(Error::invalid(
                "rls_confidence",
                format!("a positive number, got {confidence}"),
            ));
        }
        let mut p = [[0.0; PARTS]; PARTS];
        for (i, row) in p.iter_mut().enumerate() {
            row[i] = 1.0 / confidence;
        }
        Ok(Self {
            theta: [1.0; PARTS],
            p,
            forgetting,
            max_trace: PARTS as f64 / confidence,
            updates: 0,
        })
    }

    /// θᵀφ.
    pub fn force(&self, phi: &[f64; PARTS]) -> f64 {
        self.theta.iter().zip(phi).map(|(t, p)| t * p).sum()
    }

    /// One measurement `f` [N] of the parts `phi`.
    pub fn update(&mut self, phi: &[f64; PARTS], f: f64) {
        let pphi: [f64; PARTS] =
            std::array::from_fn(|i| (0..PARTS).map(|j| self.p[i][j] * phi[j]).sum());
        let denom = self.forgetting + phi.iter().zip(&pphi).map(|(a, b)| a * b).sum::<f64>();
        if !(denom.is_finite() && denom > 0.0) {
            return;
        }
        let gain: [f64; PARTS] = std::array::from_fn(|i| pphi[i] / denom);
        let err = f - self.force(phi);
        let (lo, hi) = Self::BOUNDS;
        for (t, g) in self.theta.iter_mut().zip(&gain) {
            *t = (*t + g * err).clamp(lo, hi);
        }
        for (row, g) in self.p.iter_mut().zip(&gain) {
            for (p, q) in row.iter_mut().zip(&pphi) {
                *p = (*p - g * q) / self.forgetting;
            }
        }
        let trace: f64 = (0..PARTS).map(|i| self.p[i][i]).sum();
        if trace > self.max_trace {
            let s = self.max_trace / trace;
            self.p.iter_mut().flatten().for_each(|p| *p *= s);
        }
        self.updates += 1;
    }
}

/// What the predictor stepped on at one step, kept until its measurement
/// comes back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predicted {
    pub step: u64,
    phi: [f64; PARTS],
    /// The force stepped on [N].
    pub force: f64,
    /// The motion's velocity [m/s] (for the energy the error put in).
    pub v: f64,
}

/// The force the numerical site steps on (the modified Smith predictor):
/// F̂(n) = θᵀφ(n) + e, where φ(n) is the model's force at the motion of
/// step n and e the model's error, F_m(j) − θᵀφ(j), at the newest step j
/// whose measurement has come back, low-passed. The weights θ are updated
/// from the same pairs ([`Rls`]). Without a measurement yet, the model
/// alone.
#[derive(Debug, Clone)]
pub struct SmithPredictor {
    pub model: SpecimenModel,
    pub rls: Option<Rls>,
    /// φ(j) and the force stepped on at step j, for the last
    /// [`Self::HISTORY`] steps.
    history: VecDeque<Predicted>,
    /// The model's error, low-passed [N].
    pub correction: f64,
    /// The low-pass's weight of a new error per measurement (1: none).
    smoothing: f64,
    /// The newest step answered, and the round trip it showed [steps].
    pub answered: Option<u64>,
    pub round_trip_steps: u64,
}

impl SmithPredictor {
    /// Steps of history kept: a round trip of up to 1.6 s at 5 kHz.
    pub const HISTORY: usize = 8192;

    /// `correction_hz`: the correction's low-pass cutoff (`None`: none),
    /// updated once per measurement at `measurements_hz`.
    pub fn new(
        model: SpecimenModel,
        rls: Option<Rls>,
        correction_hz: Option<f64>,
        measurements_hz: f64,
    ) -> Self {
        let smoothing = correction_hz.map_or(1.0, |fc| {
            let a = 2.0 * std::f64::consts::PI * fc / measurements_hz;
            a / (1.0 + a)
        });
        Self {
            model,
            rls,
            history: VecDeque::with_capacity(Self::HISTORY),
            correction: 0.0,
            smoothing,
            answered: None,
            round_trip_steps: 0,
        }
    }

    /// The model's force for the weights as they are.
    fn model_force(&self, phi: &[f64; PARTS]) -> f64 {
        match &self.rls {
            Some(r) => r.force(phi),
            None => phi.iter().sum(),
        }
    }

    /// Step `n`: the motion `k` under `command_v`; returns the predicted
    /// force [N].
    pub fn predict(&mut self, n: u64, k: Kinematics, command_v: f64) -> f64 {
        let phi = self.model.step(k, command_v);
        let f = self.model_force(&phi) + self.correction;
        if self.history.len() == Self::HISTORY {
            self.history.pop_front();
        }
        self.history.push_back(Predicted {
            step: n,
            phi,
            force: f,
            v: k.v,
        });
        f
    }

    /// The measured force `f` [N] of step `j` (the step whose motion the
    /// physical site applied), received at step `n`: updates the weights and
    /// the correction. Returns what was stepped on at step j, for the
    /// energy monitor; `None` for a step no longer (or not yet) in the
    /// history, or one older than the newest answered.
    pub fn measured(&mut self, j: u64, f: f64, n: u64) -> Option<Predicted> {
        if self.answered.is_some_and(|a| j <= a) {
            return None;
        }
        let first = self.history.front()?.step;
        let i = usize::try_from(j.checked_sub(first)?).ok()?;
        let used = *self.history.get(i)?;
        debug_assert_eq!(used.step, j);
        if let Some(r) = &mut self.rls {
            r.update(&used.phi, f);
        }
        let err = f - self.model_force(&used.phi);
        self.correction += self.smoothing * (err - self.correction);
        self.answered = Some(j);
        self.round_trip_steps = n.saturating_sub(j);
        Some(used)
    }
}

/// A sample of desired motion on its way to the physical site: the
/// displacement [m], velocity [m/s] and the damper command [V] of a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    pub x: f64,
    pub v: f64,
    pub command_v: f64,
}

/// What a playout buffer counted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlayoutCounts {
    pub received: u64,
    /// Samples that came after the step that needed them.
    pub late: u64,
    /// Steps played with no sample on each side to interpolate between:
    /// the last one held.
    pub held: u64,
    /// Samples not there at their turn (lost on the link, or late):
    /// the motion interpolated over the gap.
    pub missing: u64,
}

/// The physical site's playout buffer: samples of the numerical site's
/// steps, every `stride` steps, come in with the link's delay and jitter;
/// at step p it plays the motion of step p − D, interpolated between the
/// samples around it (a cubic through their positions and velocities),
/// with D fixed once: the largest one-way delay seen in the first `settle`
/// samples plus `margin` steps (and one stride less a step, so the sample
/// after a played step between two is there), or the step at which the
/// settling ended if that is later, so that the first step played is step
/// 0: the specimen starts from rest, never with a jump to a motion already
/// under way. So the jitter becomes a constant, known delay. A sample
/// later than its turn is counted late; a step without the sample after it
/// coasts to rest from the one before (counted held), and before the first
/// sample the buffer plays nothing: the specimen at rest.
#[derive(Debug, Clone)]
pub struct Playout {
    stride: u64,
    /// The step [s].
    dt: f64,
    settle: usize,
    margin: u64,
    delays: Vec<u64>,
    /// The playout delay D [steps], once fixed.
    pub delay: Option<u64>,
    samples: BTreeMap<u64, Motion>,
    /// The newest step played.
    last_played: Option<u64>,
    /// The end of the last gap counted missing.
    gap_counted: u64,
    /// One-way delays [steps] seen after D was fixed: min, max, sum, count.
    pub tracked: (u64, u64, u64, u64),
    pub counts: PlayoutCounts,
}

impl Playout {
    /// Samples every `stride` steps of `dt` [s]; D from the first
    /// `settle` samples plus `margin` steps.
    pub fn new(stride: u64, settle: usize, margin: u64, dt: f64) -> Self {
        Self {
            stride: stride.max(1),
            dt,
            settle: settle.max(1),
            margin,
            delays: Vec::new(),
            delay: None,
            samples: BTreeMap::new(),
            last_played: None,
            gap_counted: 0,
            tracked: (u64::MAX, 0, 0, 0),
            counts: PlayoutCounts::default(),
        }
    }

    /// Fixes the delay at `delay` steps (a second stream on the same link
    /// plays at the first one's delay).
    pub fn set_delay(&mut self, delay: u64) {
        self.delay = Some(delay);
    }

    /// The sample of step `k` arrived at step `now`.
    pub fn push(&mut self, k: u64, m: Motion, now: u64) {
        self.counts.received += 1;
        let d = now.saturating_sub(k);
        match self.delay {
            None => {
                self.delays.push(d);
                if self.delays.len() >= self.settle {
                    let max = self.delays.iter().copied().max().unwrap_or(0);
                    self.delay = Some((max + self.margin + self.stride - 1).max(now));
                }
            }
            Some(delay) => {
                let t = &mut self.tracked;
                *t = (t.0.min(d), t.1.max(d), t.2 + d, t.3 + 1);
                if k + delay < now {
                    self.counts.late += 1;
                }
            }
        }
        if self.last_played.is_some_and(|p| k <= p) {
            return; // past its turn; counted late
        }
        self.samples.insert(k, m);
    }

    /// The motion to play at step `now`: step now − D's, interpolated;
    /// `None` before the delay is fixed or before the first sample's turn.
    pub fn play(&mut self, now: u64) -> Option<Motion> {
        let target = now.checked_sub(self.delay?)?;
        let before = self
            .samples
            .range(..=target)
            .next_back()
            .map(|(k, m)| (*k, *m));
        let after = self.samples.range(target..).next().map(|(k, m)| (*k, *m));
        let out = match (before, after) {
            (Some((a, ma)), Some((b, mb))) if b > a => {
                if b - a > self.stride && self.gap_counted < b {
                    self.counts.missing += (b - a) / self.stride - 1;
                    self.gap_counted = b;
                }
                hermite(
                    &ma,
                    &mb,
                    (target - a) as f64 / (b - a) as f64,
                    (b - a) as f64 * self.dt,
                )
            }
            (Some((_, m)), Some(_)) => m,
            (Some((a, m)), None) => {
                self.counts.held += 1;
                coast(&m, (target - a) as f64 * self.dt)
            }
            (None, _) => return None,
        };
        // Keep the sample at or before the target (the next step needs it).
        if let Some((a, _)) = before {
            self.samples = self.samples.split_off(&a);
        }
        self.last_played = Some(target);
        Some(out)
    }
}

/// How fast a motion whose samples stopped coming comes to rest [s].
const COAST_S: f64 = 0.02;

/// The motion `t` [s] after the last sample `m` while no later one has
/// come: its velocity decays to rest with [`COAST_S`], position and
/// velocity continuous. Holding the position instead would stop the
/// specimen within a step, a velocity step that the tracking compensator's
/// extrapolation turns into a swing past the velocity interlock.
fn coast(m: &Motion, t: f64) -> Motion {
    let decay = (-t / COAST_S).exp();
    Motion {
        x: m.x + m.v * COAST_S * (1.0 - decay),
        v: m.v * decay,
        command_v: m.command_v,
    }
}

/// The motion a fraction `s` of the way from `a` to `b`, `h` [s] apart:
/// the cubic through both positions with both velocities, so the motion
/// played across a lost sample keeps a continuous velocity. A straight line
/// would kink it, and a tracking compensator that extrapolates over the
/// actuator's delay (a cubic 16 ms ahead) turns a kink into a swing of
/// millimetres.
fn hermite(a: &Motion, b: &Motion, s: f64, h: f64) -> Motion {
    let (s2, s3) = (s * s, s * s * s);
    Motion {
        x: (2.0 * s3 - 3.0 * s2 + 1.0) * a.x
            + (s3 - 2.0 * s2 + s) * h * a.v
            + (-2.0 * s3 + 3.0 * s2) * b.x
            + (s3 - s2) * h * b.v,
        v: (6.0 * s2 - 6.0 * s) / h * a.x
            + (3.0 * s2 - 4.0 * s + 1.0) * a.v
            + (6.0 * s - 6.0 * s2) / h * b.x
            + (3.0 * s2 - 2.0 * s) * b.v,
        command_v: a.command_v,
    }
}

/// The energy the prediction adds to the numerical substructure: the
/// measured force is what the specimen resists with, the predicted one what
/// the structure was given; their difference times the specimen's velocity
/// is power the coupling puts in (a positive difference: too little
/// resistance). The run stops when it exceeds `ratio` × the work the
/// specimen's force exchanged with the structure, Σ|F v| dt (what a damper
/// dissipates; four times a spring's peak stored energy each cycle), plus
/// `floor_j`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyMonitor {
    /// Energy the coupling added [J].
    pub added_j: f64,
    /// The work the measured specimen's force exchanged, Σ|F v| dt [J].
    pub exchanged_j: f64,
    pub ratio: f64,
    pub floor_j: f64,
}

impl EnergyMonitor {
    pub fn new(ratio: f64, floor_j: f64) -> Self {
        Self {
            added_j: 0.0,
            exchanged_j: 0.0,
            ratio,
            floor_j,
        }
    }

    /// One aligned step: the measured force `measured` and the force
    /// stepped on `used` [N] at velocity `v` [m/s], over `dt` [s].
    pub fn add(&mut self, measured: f64, used: f64, v: f64, dt: f64) {
        self.added_j += (measured - used) * v * dt;
        self.exchanged_j += (measured * v * dt).abs();
    }

    /// The bound the added energy is held under [J].
    pub fn bound_j(&self) -> f64 {
        self.ratio * self.exchanged_j + self.floor_j
    }

    /// Whether the added energy is past the bound.
    pub fn tripped(&self) -> bool {
        self.added_j > self.bound_j()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::damper::{DEFAULT_SUBSTEPS, Spencer, SpencerParams};

    const DT: f64 = 2e-4;

    /// The HIT damper with every force coefficient (α, c0, c1, k0, k1)
    /// scaled by `scale`: its force `scale` times the damper's.
    fn spencer(scale: f64) -> DamperModel {
        let mut p = SpencerParams::hit_table_4_1();
        p.scale_force(scale);
        DamperModel::Spencer(Spencer::new(p, DEFAULT_SUBSTEPS, 0.0).unwrap())
    }

    fn motion(n: u64) -> Kinematics {
        let t = n as f64 * DT;
        let w = 2.0 * std::f64::consts::PI * 2.9;
        Kinematics {
            x: 5e-3 * (w * t).sin(),
            v: 5e-3 * w * (w * t).cos(),
        }
    }

    /// With the specimen's own model and its measurements a round trip
    /// late, the predicted force is the force the specimen gives now: to
    /// the noise of the correction, 1 % of the peak.
    #[test]
    fn a_true_model_predicts_the_force_now_from_measurements_a_round_trip_late() {
        let d = 750; // 150 ms at 5 kHz
        let mut truth = SpecimenModel::damper(spencer(1.0), DT);
        let mut p = SmithPredictor::new(
            SpecimenModel::damper(spencer(1.0), DT),
            None,
            Some(0.5),
            5000.0,
        );
        let mut measured = VecDeque::new();
        let mut worst: f64 = 0.0;
        let mut peak: f64 = 0.0;
        for n in 0..20_000 {
            let f = truth.step(motion(n), 1.0).iter().sum::<f64>();
            measured.push_back((n, f));
            if n >= d {
                let (j, fj) = measured.pop_front().unwrap();
                p.measured(j, fj, n);
            }
            let fp = p.predict(n, motion(n), 1.0);
            if n > 5000 {
                worst = worst.max((fp - f).abs());
                peak = peak.max(f.abs());
            }
        }
        assert!(worst < 0.01 * peak, "worst {worst} of {peak} N");
        assert_eq!(p.round_trip_steps, d);
    }

    /// A model 30 % off: the weights learn the specimen's parts from the
    /// late measurements, and the prediction's error falls to a few percent.
    #[test]
    fn rls_learns_a_model_30_percent_off_from_late_measurements() {
        let d = 750;
        let mut truth = SpecimenModel::damper(spencer(1.0), DT);
        let run = |rls: Option<Rls>| {
            let mut truth = truth.clone();
            let mut p = SmithPredictor::new(
                SpecimenModel::damper(spencer(0.7), DT),
                rls,
                Some(0.5),
                5000.0,
            );
            let mut measured = VecDeque::new();
            let (mut err2, mut f2) = (0.0, 0.0);
            for n in 0..50_000u64 {
                let f = truth.step(motion(n), 1.0).iter().sum::<f64>();
                measured.push_back((n, f));
                if n >= d {
                    let (j, fj) = measured.pop_front().unwrap();
                    p.measured(j, fj, n);
                }
                let fp = p.predict(n, motion(n), 1.0);
                if n > 40_000 {
                    err2 += (fp - f).powi(2);
                    f2 += f * f;
                }
            }
            ((err2 / f2).sqrt(), p)
        };
        let (without, _) = run(None);
        let (with, p) = run(Some(Rls::new(0.9999, 1e4).unwrap()));
        let theta = p.rls.as_ref().unwrap().theta;
        println!("NRMS error: model alone {without:.3}, with RLS {with:.4}; θ {theta:?}");
        assert!(with < 0.02, "{with}");
        assert!(with < 0.2 * without, "{with} vs {without}");
        // The weights that matter (the parts that carry the force) near
        // 1/0.7.
        assert!((theta[0] - 1.0 / 0.7).abs() < 0.1, "{theta:?}");
        let _ = &mut truth;
    }

    /// Samples with jitter play out at one constant delay, in order, equal
    /// to what was sent; a late one is counted, a lost one interpolated
    /// over and counted, and nothing is played as zero.
    #[test]
    fn the_playout_buffer_turns_jitter_into_a_constant_delay() {
        let stride = 5;
        let mut b = Playout::new(stride, 200, 10, 1.0);
        let sent = |k: u64| Motion {
            x: k as f64,
            v: 1.0,
            command_v: 0.0,
        };
        // One-way delay 750 ± 100 steps, a pseudo-random jitter; the sample
        // of step 5000 is lost, the one of step 6000 comes 2000 steps late.
        let mut arrivals: Vec<(u64, u64)> = (0..2000u64)
            .map(|i| i * stride)
            .filter(|k| *k != 5000)
            .map(|k| {
                let jitter = (k * 2654435761) % 201;
                let extra = if k == 6000 { 2000 } else { 0 };
                (k + 650 + jitter + extra, k)
            })
            .collect();
        arrivals.sort();
        let mut played = Vec::new();
        let mut next = arrivals.iter().peekable();
        for now in 0..13_000u64 {
            while let Some((_, k)) = next.next_if(|(at, _)| *at <= now) {
                b.push(*k, sent(*k), now);
            }
            if let Some(m) = b.play(now) {
                played.push((now, m));
            }
        }
        // The largest delay of the first 200 samples, the margin and a
        // stride less a step, but no less than the step the 200th came at.
        let seen = arrivals[..200].iter().map(|(at, k)| at - k).max().unwrap();
        assert!(seen >= 840, "the settle saw {seen}");
        let fixed_at = arrivals[199].0;
        let d = b.delay.unwrap();
        assert_eq!(d, (seen + 10 + stride - 1).max(fixed_at));
        assert!(d > seen + 10 + stride - 1, "here the settling ends later");
        // Played from step 0 on: the motion starts from rest.
        assert_eq!(played.first().map(|(now, m)| (*now, m.x)), Some((d, 0.0)));
        // Played at the constant delay: x of step now − D, exactly, up to
        // the last step sent, the velocity never zero; then the motion
        // coasts to rest from the last sample, never jumping back.
        let last = 1999 * stride;
        let (sent_part, after): (Vec<_>, Vec<_>) =
            played.iter().partition(|(now, _)| now - d <= last);
        for (now, m) in &sent_part {
            assert!((m.x - (now - d) as f64).abs() < 1e-9, "at {now}: {}", m.x);
            assert!((m.v - 1.0).abs() < 1e-9, "at {now}: v {}", m.v);
        }
        for w in after.windows(2) {
            assert!(w[0].1.x <= w[1].1.x && w[1].1.x <= last as f64 + COAST_S * 1.0);
        }
        assert!(
            after.last().is_some_and(|(_, m)| m.v.abs() < 1e-9),
            "at rest"
        );
        // Step 5000's (lost) and 6000's (late) were missing at their turn.
        assert_eq!(b.counts.missing, 2);
        assert_eq!(b.counts.late, 1);
    }

    /// The monitor: the specimen's own force adds nothing; a force one
    /// round trip late on a 2.9 Hz motion puts energy in and trips it.
    #[test]
    fn the_energy_monitor_sees_a_late_force_put_energy_in() {
        let mut truth = SpecimenModel::damper(spencer(1.0), DT);
        let forces: Vec<f64> = (0..20_000)
            .map(|n| truth.step(motion(n), 1.0).iter().sum())
            .collect();
        let (mut same, mut late) = (EnergyMonitor::new(0.2, 1.0), EnergyMonitor::new(0.2, 1.0));
        for n in 750..20_000usize {
            let v = motion(n as u64).v;
            same.add(forces[n], forces[n], v, DT);
            late.add(forces[n], forces[n - 750], v, DT);
        }
        assert_eq!(same.added_j, 0.0);
        assert!(same.exchanged_j > 1.0 && !same.tripped());
        assert!(late.added_j > same.exchanged_j, "{late:?}");
        assert!(late.tripped());
    }
}
