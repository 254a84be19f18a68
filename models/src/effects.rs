//! Effects: named, parameterised model augmentations (SPEC §5) that a model
//! file lists as `[[effects]]` tables and the diagnosis proposes. Each one is
//! a physical effect the seed names as a likely cause of model error
//! (Ch. 3.5, 5.3, 6.3): damper model error, LVDT sticking at small amplitude,
//! unmodelled higher or torsional modes, actuator dynamics, clock offsets.
//!
//! Where they act:
//! - structure (`story_stiffness`, `floor_mass`, `modal_damping`) and
//!   `friction`: the numerical substructure;
//! - `damper_hysteresis`, `damper_voltage_lag`, `actuator_dynamics`: the
//!   plant (physical side);
//! - `time_offset`, `sensor_backlash`, `sensor_highpass`, `sensor_gain`,
//!   `extra_mode`: the measurement chain, applied to the recorded channels
//!   ([`apply_sensors`]) and never fed back.
//!
//! ```toml
//! [[effects]]
//! effect = "story_stiffness"
//! story = 2
//! factor = 0.9
//! ```

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::{Error, Result, damper::SpencerParams, linalg, sim::Sample, structure::Structure};

/// The effect names of SPEC §5, in the order the diagnosis tries them.
pub const NAMES: [&str; 12] = [
    "time_offset",
    "sensor_backlash",
    "sensor_highpass",
    "sensor_gain",
    "story_stiffness",
    "floor_mass",
    "modal_damping",
    "friction",
    "extra_mode",
    "damper_hysteresis",
    "damper_voltage_lag",
    "actuator_dynamics",
];

/// Recorded channels an effect of the measurement chain may name.
pub const SENSOR_CHANNELS: [&str; 8] = ["x1", "x2", "x3", "a1", "a2", "a3", "fd", "xd"];

fn default_gain() -> f64 {
    1.0
}

fn default_smoothing() -> f64 {
    1e-3
}

/// One effect with its parameters; the TOML key `effect` is its name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "effect", rename_all = "snake_case", deny_unknown_fields)]
pub enum Effect {
    /// The response channels lag the excitation channel `ag` by `seconds`
    /// (a DAQ clock offset or a filter delay); negative: `ag` lags.
    TimeOffset { seconds: f64 },
    /// A sensor with play (an LVDT sticking): its reading follows the true
    /// value only once that has moved `width` (in the channel's unit) away,
    /// the classic backlash operator.
    SensorBacklash { channel: String, width: f64 },
    /// AC-coupled sensors: a causal Butterworth high-pass of `order` at
    /// `cutoff_hz` on each of `channels`.
    SensorHighpass {
        channels: Vec<String>,
        cutoff_hz: f64,
        order: usize,
    },
    /// A miscalibrated sensor: reading = `gain` × true value.
    SensorGain { channel: String, gain: f64 },
    /// Story `story` (1 = between ground and floor 1) is `factor` times as stiff.
    StoryStiffness { story: usize, factor: f64 },
    /// Floor `floor` has `factor` times its mass.
    FloorMass { floor: usize, factor: f64 },
    /// Mode `mode` (1 = lowest) has damping ratio `ratio` (a fraction).
    ModalDamping { mode: usize, ratio: f64 },
    /// Coulomb friction of `force_N` resisting floor `floor`'s motion relative
    /// to the ground, F = −F_c·tanh(v/v_s) with smoothing velocity `smoothing_m_s`.
    Friction {
        floor: usize,
        #[serde(rename = "force_N")]
        force_n: f64,
        #[serde(default = "default_smoothing")]
        smoothing_m_s: f64,
    },
    /// An unmodelled mode (a torsional or higher mode) seen by floor
    /// `floor`'s sensors: q̈ + 2ζωq̇ + ω²q = −Γ·ẍg added to x and a of the floor.
    ExtraMode {
        frequency_hz: f64,
        damping: f64,
        floor: usize,
        #[serde(default = "default_gain")]
        participation: f64,
    },
    /// The damper is hysteretic: the Spencer model (Eq. 4.1–4.2) with these
    /// parameters replaces the model's damper (e.g. a viscous one).
    DamperHysteresis { parameters: SpencerParams },
    /// The damper's current driver has the first-order lag rate `eta` [1/s]
    /// (Eq. 4.2d).
    DamperVoltageLag { eta: f64 },
    /// The actuator imposes `gain` × the commanded motion `delay_s` late, after
    /// the transfer function `transfer_function` (an `[actuator]` model
    /// name) when one is given.
    ActuatorDynamics {
        #[serde(default)]
        delay_s: f64,
        #[serde(default = "default_gain")]
        gain: f64,
        #[serde(default)]
        transfer_function: Option<String>,
    },
}

/// Where in the loop an effect acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    Structure,
    Plant,
    Sensors,
}

fn check(field: &str, ok: bool, expected: &str, got: impl std::fmt::Display) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(field, format!("{expected}, got {got}")))
    }
}

fn check_index(field: &str, i: usize, what: &str) -> Result<()> {
    check(
        field,
        (1..=3).contains(&i),
        &format!("must be a {what} 1..=3"),
        i,
    )
}

fn check_channel(field: &str, c: &str) -> Result<()> {
    check(
        field,
        SENSOR_CHANNELS.contains(&c),
        &format!("must be one of {}", SENSOR_CHANNELS.join(", ")),
        format!("{c:?}"),
    )
}

impl Effect {
    /// The SPEC §5 name.
    pub fn name(&self) -> &'static str {
        match self {
            Effect::TimeOffset { .. } => "time_offset",
            Effect::SensorBacklash { .. } => "sensor_backlash",
            Effect::SensorHighpass { .. } => "sensor_highpass",
            Effect::SensorGain { .. } => "sensor_gain",
            Effect::StoryStiffness { .. } => "story_stiffness",
            Effect::FloorMass { .. } => "floor_mass",
            Effect::ModalDamping { .. } => "modal_damping",
            Effect::Friction { .. } => "friction",
            Effect::ExtraMode { .. } => "extra_mode",
            Effect::DamperHysteresis { .. } => "damper_hysteresis",
            Effect::DamperVoltageLag { .. } => "damper_voltage_lag",
            Effect::ActuatorDynamics { .. } => "actuator_dynamics",
        }
    }

    /// The continuous parameters (what a fit adjusts), in a fixed order.
    pub fn continuous(&self) -> Vec<f64> {
        match self {
            Effect::TimeOffset { seconds } => vec![*seconds],
            Effect::SensorBacklash { width, .. } => vec![*width],
            Effect::SensorHighpass { cutoff_hz, .. } => vec![*cutoff_hz],
            Effect::SensorGain { gain, .. } => vec![*gain],
            Effect::StoryStiffness { factor, .. } | Effect::FloorMass { factor, .. } => {
                vec![*factor]
            }
            Effect::ModalDamping { ratio, .. } => vec![*ratio],
            Effect::Friction {
                force_n,
                smoothing_m_s,
                ..
            } => vec![*force_n, *smoothing_m_s],
            Effect::ExtraMode {
                frequency_hz,
                damping,
                participation,
                ..
            } => vec![*frequency_hz, *damping, *participation],
            Effect::DamperHysteresis { .. } => Vec::new(),
            Effect::DamperVoltageLag { eta } => vec![*eta],
            Effect::ActuatorDynamics { delay_s, gain, .. } => vec![*delay_s, *gain],
        }
    }

    /// The effect with its continuous parameters replaced by `v` (the order
    /// of [`Effect::continuous`]); extra or missing values are ignored.
    pub fn with_continuous(&self, v: &[f64]) -> Effect {
        let mut e = self.clone();
        let at = |i: usize, old: f64| v.get(i).copied().unwrap_or(old);
        match &mut e {
            Effect::TimeOffset { seconds: a }
            | Effect::SensorBacklash { width: a, .. }
            | Effect::SensorHighpass { cutoff_hz: a, .. }
            | Effect::SensorGain { gain: a, .. }
            | Effect::StoryStiffness { factor: a, .. }
            | Effect::FloorMass { factor: a, .. }
            | Effect::ModalDamping { ratio: a, .. }
            | Effect::DamperVoltageLag { eta: a } => *a = at(0, *a),
            Effect::Friction {
                force_n,
                smoothing_m_s,
                ..
            } => {
                *force_n = at(0, *force_n);
                *smoothing_m_s = at(1, *smoothing_m_s);
            }
            Effect::ExtraMode {
                frequency_hz,
                damping,
                participation,
                ..
            } => {
                *frequency_hz = at(0, *frequency_hz);
                *damping = at(1, *damping);
                *participation = at(2, *participation);
            }
            Effect::ActuatorDynamics { delay_s, gain, .. } => {
                *delay_s = at(0, *delay_s);
                *gain = at(1, *gain);
            }
            Effect::DamperHysteresis { .. } => {}
        }
        e
    }

    pub fn place(&self) -> Place {
        match self {
            Effect::StoryStiffness { .. }
            | Effect::FloorMass { .. }
            | Effect::ModalDamping { .. }
            | Effect::Friction { .. } => Place::Structure,
            Effect::DamperHysteresis { .. }
            | Effect::DamperVoltageLag { .. }
            | Effect::ActuatorDynamics { .. } => Place::Plant,
            _ => Place::Sensors,
        }
    }

    /// Rejects values outside the physical range; `field` is the table's
    /// name in the model file (e.g. `effects[2]`).
    pub fn validate(&self, field: &str) -> Result<()> {
        let f = |p: &str| format!("{field}.{p}");
        let finite_pos = |p: &str, v: f64| check(&f(p), v.is_finite() && v > 0.0, "must be > 0", v);
        match self {
            Effect::TimeOffset { seconds } => check(
                &f("seconds"),
                seconds.is_finite() && seconds.abs() <= 1.0,
                "must be a time offset within ±1 s",
                seconds,
            ),
            Effect::SensorBacklash { channel, width } => {
                check_channel(&f("channel"), channel)?;
                check(
                    &f("width"),
                    width.is_finite() && *width >= 0.0,
                    "must be ≥ 0",
                    width,
                )
            }
            Effect::SensorHighpass {
                channels,
                cutoff_hz,
                order,
            } => {
                check(
                    &f("channels"),
                    !channels.is_empty(),
                    "must name channels",
                    "[]",
                )?;
                for (i, c) in channels.iter().enumerate() {
                    check_channel(&f(&format!("channels[{i}]")), c)?;
                }
                finite_pos("cutoff_hz", *cutoff_hz)?;
                check(&f("order"), (1..=8).contains(order), "must be 1..=8", order)
            }
            Effect::SensorGain { channel, gain } => {
                check_channel(&f("channel"), channel)?;
                finite_pos("gain", *gain)
            }
            Effect::StoryStiffness { story, factor } => {
                check_index(&f("story"), *story, "story")?;
                finite_pos("factor", *factor)
            }
            Effect::FloorMass { floor, factor } => {
                check_index(&f("floor"), *floor, "floor")?;
                finite_pos("factor", *factor)
            }
            Effect::ModalDamping { mode, ratio } => {
                check_index(&f("mode"), *mode, "mode")?;
                check(
                    &f("ratio"),
                    ratio.is_finite() && *ratio >= 0.0 && *ratio < 1.0,
                    "must be a damping ratio in [0, 1) (a fraction, not %)",
                    ratio,
                )
            }
            Effect::Friction {
                floor,
                force_n,
                smoothing_m_s,
            } => {
                check_index(&f("floor"), *floor, "floor")?;
                check(
                    &f("force_N"),
                    force_n.is_finite() && *force_n >= 0.0,
                    "must be a force ≥ 0 N",
                    force_n,
                )?;
                finite_pos("smoothing_m_s", *smoothing_m_s)
            }
            Effect::ExtraMode {
                frequency_hz,
                damping,
                floor,
                participation,
            } => {
                finite_pos("frequency_hz", *frequency_hz)?;
                check(
                    &f("damping"),
                    damping.is_finite() && *damping > 0.0 && *damping < 1.0,
                    "must be a damping ratio in (0, 1)",
                    damping,
                )?;
                check_index(&f("floor"), *floor, "floor")?;
                check(
                    &f("participation"),
                    participation.is_finite(),
                    "must be finite",
                    participation,
                )
            }
            Effect::DamperHysteresis { parameters } => parameters.validate(&f("parameters.")),
            Effect::DamperVoltageLag { eta } => finite_pos("eta", *eta),
            Effect::ActuatorDynamics {
                delay_s,
                gain,
                transfer_function,
            } => {
                check(
                    &f("delay_s"),
                    delay_s.is_finite() && (0.0..=1.0).contains(delay_s),
                    "must be a delay in [0, 1] s",
                    delay_s,
                )?;
                finite_pos("gain", *gain)?;
                if let Some(tf) = transfer_function {
                    crate::plant::actuator_by_name(tf).map_err(|_| {
                        Error::invalid(
                            f("transfer_function"),
                            format!("unknown actuator model {tf:?}"),
                        )
                    })?;
                }
                Ok(())
            }
        }
    }
}

/// The measurement-chain effects of a list, in order.
pub fn sensor_effects(effects: &[Effect]) -> Vec<Effect> {
    effects
        .iter()
        .filter(|e| e.place() == Place::Sensors)
        .cloned()
        .collect()
}

/// Story stiffness k_s of a shear frame read off K: k_{s+1} = −K[s][s+1],
/// k_1 = K[0][0] − k_2 (exact for a shear building; for an identified full K
/// the tridiagonal part).
pub fn story_stiffnesses(k: &DMatrix<f64>) -> Vec<f64> {
    let n = k.nrows();
    let mut ks = vec![0.0; n];
    for s in 1..n {
        ks[s] = -k[(s - 1, s)];
    }
    ks[0] = k[(0, 0)] - if n > 1 { ks[1] } else { 0.0 };
    ks
}

/// Adds (factor − 1)·k_s·b bᵀ for story s (b = e_s − e_{s−1}).
fn scale_story(k: &mut DMatrix<f64>, story: usize, factor: f64) {
    let ks = story_stiffnesses(k)[story - 1];
    let d = (factor - 1.0) * ks;
    let i = story - 1;
    k[(i, i)] += d;
    if i > 0 {
        k[(i - 1, i - 1)] += d;
        k[(i - 1, i)] -= d;
        k[(i, i - 1)] -= d;
    }
}

/// Sets the damping ratio of mode `mode` of the undamped eigenproblem: with
/// mass-normalized φ, C' = C + (2ζω − φᵀCφ)·Mφ φᵀM changes that mode's
/// diagonal modal damping only (the others stay, by M-orthogonality).
fn set_modal_damping(s: &Structure, mode: usize, ratio: f64) -> Result<DMatrix<f64>> {
    let n = s.dofs();
    // Symmetric form: L⁻¹ K L⁻ᵀ with M = L Lᵀ.
    let l =
        s.m.clone()
            .cholesky()
            .ok_or_else(|| Error::invalid("mass", "is not positive definite"))?
            .l();
    let l_inv = l
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::invalid("mass", "is singular"))?;
    let ks = &l_inv * &s.k * l_inv.transpose();
    let ks = (&ks + ks.transpose()) * 0.5;
    let eig = ks.symmetric_eigen();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]));
    let j = order[mode - 1];
    let omega = eig.eigenvalues[j].max(0.0).sqrt();
    let phi: DVector<f64> = l_inv.transpose() * eig.eigenvectors.column(j);
    let current = (phi.transpose() * &s.c * &phi)[(0, 0)];
    let mphi = &s.m * &phi;
    Ok(&s.c + (2.0 * ratio * omega - current) * &mphi * mphi.transpose())
}

/// The structure with the structural effects applied in file order.
pub fn apply_structure(structure: &Structure, effects: &[Effect]) -> Result<Structure> {
    let mut s = structure.clone();
    for e in effects {
        match *e {
            Effect::StoryStiffness { story, factor } => {
                check_index("story_stiffness.story", story, "story")?;
                scale_story(&mut s.k, story, factor);
            }
            Effect::FloorMass { floor, factor } => {
                check_index("floor_mass.floor", floor, "floor")?;
                // S M S with S = diag(…, √factor, …): symmetric, definite, and
                // M[i][i]·factor for a lumped mass.
                let i = floor - 1;
                let r = factor.sqrt();
                for j in 0..s.dofs() {
                    s.m[(i, j)] *= r;
                    s.m[(j, i)] *= r;
                }
            }
            Effect::ModalDamping { mode, ratio } => {
                check_index("modal_damping.mode", mode, "mode")?;
                s.c = set_modal_damping(&s, mode, ratio)?;
            }
            _ => {}
        }
    }
    Structure::new(s.m, s.c, s.k)
}

/// One recorded channel as a column; `None` for a name that is not one.
pub fn column(samples: &[Sample], name: &str) -> Option<Vec<f64>> {
    Sample::default().channel(name)?;
    Some(samples.iter().filter_map(|s| s.channel(name)).collect())
}

/// Writes a column back into the samples.
pub fn set_column(samples: &mut [Sample], name: &str, values: &[f64]) {
    for (s, v) in samples.iter_mut().zip(values) {
        if let Some(c) = s.channel_mut(name) {
            *c = *v;
        }
    }
}

/// The backlash (play) operator of total width `w`: the output moves only
/// when the input pushes it from one side of the gap, starting centred.
pub fn backlash(x: &[f64], width: f64) -> Vec<f64> {
    let h = width / 2.0;
    let mut y = x.first().copied().unwrap_or(0.0);
    x.iter()
        .map(|&v| {
            y = y.clamp(v - h, v + h);
            y
        })
        .collect()
}

/// Response of the extra mode q̈ + 2ζωq̇ + ω²q = −Γ·ẍg, exact ZOH at `dt`:
/// returns (q, q̈) per sample.
pub fn extra_mode_response(
    ag: &[f64],
    frequency_hz: f64,
    damping: f64,
    participation: f64,
    dt: f64,
) -> (Vec<f64>, Vec<f64>) {
    let w = 2.0 * std::f64::consts::PI * frequency_hz;
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w * w, -2.0 * damping * w]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, -participation]);
    let (ad, bd) = linalg::zoh(&a, &b, dt);
    let (mut q, mut qd) = (0.0, 0.0);
    let mut xs = Vec::with_capacity(ag.len());
    let mut accs = Vec::with_capacity(ag.len());
    for &g in ag {
        xs.push(q);
        accs.push(-w * w * q - 2.0 * damping * w * qd - participation * g);
        let nq = ad[(0, 0)] * q + ad[(0, 1)] * qd + bd[0] * g;
        qd = ad[(1, 0)] * q + ad[(1, 1)] * qd + bd[1] * g;
        q = nq;
    }
    (xs, accs)
}

/// Cubic (4-point Lagrange) interpolation of a uniformly sampled signal at a
/// fractional index, holding the end values outside.
fn interpolate(y: &[f64], pos: f64) -> f64 {
    let n = y.len();
    if n == 0 {
        return 0.0;
    }
    if pos <= 0.0 {
        return y[0];
    }
    if pos >= (n - 1) as f64 {
        return y[n - 1];
    }
    let i = pos.floor() as isize;
    let t = pos - i as f64;
    let at = |k: isize| y[k.clamp(0, n as isize - 1) as usize];
    let (p0, p1, p2, p3) = (at(i - 1), at(i), at(i + 1), at(i + 2));
    // Lagrange basis on nodes −1, 0, 1, 2.
    p0 * (-t * (t - 1.0) * (t - 2.0) / 6.0)
        + p1 * ((t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0)
        + p2 * (-(t + 1.0) * t * (t - 2.0) / 2.0)
        + p3 * ((t + 1.0) * t * (t - 1.0) / 6.0)
}

/// `y` shifted later by `delay` seconds: y(t − delay), cubic interpolation.
pub fn shift(y: &[f64], delay: f64, dt: f64) -> Vec<f64> {
    let d = delay / dt;
    (0..y.len()).map(|k| interpolate(y, k as f64 - d)).collect()
}

/// Applies the measurement-chain effects to recorded samples (whole run, in
/// place), in the physical order: extra modes (motion the sensors see),
/// backlash (mechanical), high-pass (electronics), gain (calibration), time
/// offset (the DAQ clock). `ag` is never altered: it is the excitation the
/// simulation ran on.
pub fn apply_sensors(effects: &[Effect], dt: f64, samples: &mut [Sample]) -> Result<()> {
    let ag: Vec<f64> = samples.iter().map(|s| s.ag).collect();
    let mut apply = |name: &str, f: &dyn Fn(&[f64]) -> Vec<f64>| {
        if let Some(c) = column(samples, name) {
            set_column(samples, name, &f(&c));
        }
    };
    for e in effects {
        if let Effect::ExtraMode {
            frequency_hz,
            damping,
            floor,
            participation,
        } = *e
        {
            let (q, qdd) = extra_mode_response(&ag, frequency_hz, damping, participation, dt);
            apply(&format!("x{floor}"), &|c| {
                c.iter().zip(&q).map(|(a, b)| a + b).collect()
            });
            apply(&format!("a{floor}"), &|c| {
                c.iter().zip(&qdd).map(|(a, b)| a + b).collect()
            });
        }
    }
    for e in effects {
        if let Effect::SensorBacklash { channel, width } = e {
            apply(channel, &|c| backlash(c, *width));
        }
    }
    for e in effects {
        if let Effect::SensorHighpass {
            channels,
            cutoff_hz,
            order,
        } = e
        {
            let hp = rths_analysis::filter::Butterworth::high_pass(*order, *cutoff_hz, 1.0 / dt)
                .map_err(|err| Error::invalid("sensor_highpass.cutoff_hz", err.to_string()))?;
            for ch in channels {
                apply(ch, &|c| hp.filter(c));
            }
        }
    }
    for e in effects {
        if let Effect::SensorGain { channel, gain } = e {
            apply(channel, &|c| c.iter().map(|v| v * gain).collect());
        }
    }
    let offset: f64 = effects
        .iter()
        .filter_map(|e| match e {
            Effect::TimeOffset { seconds } => Some(*seconds),
            _ => None,
        })
        .sum();
    if offset != 0.0 {
        for ch in SENSOR_CHANNELS {
            apply(ch, &|c| shift(c, offset, dt));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn story_stiffness_of_a_shear_building_scales_that_story_only() {
        let (k1, k2, k3) = (3.0, 2.0, 1.0);
        let k =
            DMatrix::from_row_slice(3, 3, &[k1 + k2, -k2, 0.0, -k2, k2 + k3, -k3, 0.0, -k3, k3]);
        assert_eq!(story_stiffnesses(&k), vec![k1, k2, k3]);
        let mut k2x = k.clone();
        scale_story(&mut k2x, 2, 0.5);
        assert_eq!(story_stiffnesses(&k2x), vec![k1, 1.0, k3]);
    }

    #[test]
    fn modal_damping_sets_the_ratio_of_one_mode() {
        let s = Structure::baseline_eq_3_39();
        let before = s.modes().unwrap();
        let e = [Effect::ModalDamping {
            mode: 1,
            ratio: 0.03,
        }];
        let after = apply_structure(&s, &e).unwrap().modes().unwrap();
        assert!((after[0].damping_ratio - 0.03).abs() < 2e-4, "{after:?}");
        for i in 1..3 {
            assert!((after[i].damping_ratio - before[i].damping_ratio).abs() < 2e-4);
            assert!((after[i].frequency_hz - before[i].frequency_hz).abs() < 1e-3);
        }
    }

    #[test]
    fn floor_mass_lowers_the_frequencies() {
        let s = Structure::mck_eq_3_41();
        let heavier = apply_structure(
            &s,
            &[Effect::FloorMass {
                floor: 3,
                factor: 1.2,
            }],
        )
        .unwrap();
        assert!((heavier.m[(2, 2)] - 1.2 * s.m[(2, 2)]).abs() < 1e-9);
        assert!(heavier.modes().unwrap()[0].frequency_hz < s.modes().unwrap()[0].frequency_hz);
    }

    #[test]
    fn backlash_holds_inside_the_gap_and_follows_outside() {
        let y = backlash(&[0.0, 0.4, 1.0, 0.8, 0.0], 1.0);
        assert_eq!(y, vec![0.0, 0.0, 0.5, 0.5, 0.5]);
    }

    #[test]
    fn shift_by_a_whole_sample_is_exact_and_cubic_is_accurate_between() {
        let dt = 1e-3;
        let y: Vec<f64> = (0..2000)
            .map(|k| (2.0 * 3.0 * k as f64 * dt).sin())
            .collect();
        let s = shift(&y, 3.0 * dt, dt);
        assert_eq!(s[100], y[97]);
        let s = shift(&y, 2.5 * dt, dt);
        let exact = (2.0 * 3.0 * (100.0 - 2.5) * dt).sin();
        assert!((s[100] - exact).abs() < 1e-9, "{}", s[100] - exact);
    }

    #[test]
    fn extra_mode_resonates_at_its_frequency() {
        // Harmonic ground motion at the mode frequency: steady amplitude
        // Γ·|ẍg|/(2ζω²) in q.
        let (f, z, dt) = (20.0, 0.02, 1e-3);
        let w = 2.0 * std::f64::consts::PI * f;
        let ag: Vec<f64> = (0..20000).map(|k| (w * k as f64 * dt).sin()).collect();
        let (q, _) = extra_mode_response(&ag, f, z, 1.0, dt);
        let peak = q[15000..].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let expected = 1.0 / (2.0 * z * w * w);
        assert!((peak / expected - 1.0).abs() < 0.01, "{peak} vs {expected}");
    }

    #[test]
    fn effects_parse_from_toml_by_name() {
        #[derive(Deserialize)]
        struct F {
            effects: Vec<Effect>,
        }
        let f: F = toml::from_str(
            "[[effects]]\neffect = \"time_offset\"\nseconds = 0.006\n\
             [[effects]]\neffect = \"friction\"\nfloor = 1\nforce_N = 30.0\n",
        )
        .unwrap();
        assert_eq!(f.effects[0], Effect::TimeOffset { seconds: 0.006 });
        assert_eq!(f.effects[1].name(), "friction");
        let bad: std::result::Result<F, _> = toml::from_str("[[effects]]\neffect = \"wobble\"\n");
        assert!(bad.is_err());
    }
}
