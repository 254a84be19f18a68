//! Effects: named, parameterised model augmentations (docs/validation.md) that a model
//! file lists as `[[effects]]` tables and the diagnosis proposes. Each one is
//! a physical effect the seed names as a likely cause of model error
//! (Ch. 3.5, 5.3, 6.3): damper model error, LVDT sticking at small amplitude,
//! unmodelled higher or torsional modes, actuator dynamics, clock offsets.
//!
//! Where they act:
//! - structure (`story_stiffness`, `floor_mass`, `modal_damping`,
//!   `appendage`, `sensor_mass`, `base_flexibility`), `friction` and
//!   `story_restoring_force`: the numerical substructure;
//! - `damper_hysteresis`, `damper_voltage_lag`, `actuator_dynamics`: the
//!   plant (physical side);
//! - `time_offset`, `sensor_backlash`, `sensor_highpass`, `sensor_gain`,
//!   `extra_mode`: the measurement chain, applied to the recorded channels
//!   ([`apply_sensors`]) and never fed back.
//!
//! `appendage` and `extra_mode` both add a resonance. An appendage is a mass
//! on a spring coupled into M and K (equipment, a non-structural element, a
//! tuned mass): it takes force from its floor, shifts and splits the
//! frame's modes and feeds back into the damper's motion. An extra mode is
//! only seen by the sensors (a torsional mode a planar model lacks, a
//! sensor mount resonance) and changes nothing else.
//!
//! This module holds the effects and their parameters; [`structure`] and
//! [`sensors`] apply them where they act.
//!
//! ```toml
//! [[effects]]
//! effect = "story_stiffness"
//! story = 2
//! factor = 0.9
//! ```

use serde::{Deserialize, Serialize};

use crate::{Error, Result, damper::SpencerParams, floors::MAX_FLOORS};

pub mod restoring;
mod sensors;
mod structure;

pub use sensors::{apply_sensors, backlash, column, extra_mode_response, set_column, shift};
pub use structure::{appendages, apply_structure, story_stiffnesses};

/// The kinds of effect, without their parameters: what a model file names
/// (`effect = "…"`) and the diagnosis registers its searches by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    TimeOffset,
    SensorBacklash,
    SensorHighpass,
    SensorGain,
    StoryStiffness,
    FloorMass,
    ModalDamping,
    Friction,
    Appendage,
    StoryRestoringForce,
    ExtraMode,
    DamperHysteresis,
    DamperVoltageLag,
    ActuatorDynamics,
    SensorMass,
    BaseFlexibility,
}

impl Kind {
    /// Every kind, in the order the diagnosis tries them.
    pub const ALL: [Kind; 16] = [
        Kind::TimeOffset,
        Kind::SensorBacklash,
        Kind::SensorHighpass,
        Kind::SensorGain,
        Kind::StoryStiffness,
        Kind::FloorMass,
        Kind::ModalDamping,
        Kind::Friction,
        Kind::Appendage,
        Kind::SensorMass,
        Kind::BaseFlexibility,
        Kind::StoryRestoringForce,
        Kind::ExtraMode,
        Kind::DamperHysteresis,
        Kind::DamperVoltageLag,
        Kind::ActuatorDynamics,
    ];

    /// The name, part of the interface (`effect = "time_offset"`).
    pub const fn name(self) -> &'static str {
        match self {
            Kind::TimeOffset => "time_offset",
            Kind::SensorBacklash => "sensor_backlash",
            Kind::SensorHighpass => "sensor_highpass",
            Kind::SensorGain => "sensor_gain",
            Kind::StoryStiffness => "story_stiffness",
            Kind::FloorMass => "floor_mass",
            Kind::ModalDamping => "modal_damping",
            Kind::Friction => "friction",
            Kind::Appendage => "appendage",
            Kind::StoryRestoringForce => "story_restoring_force",
            Kind::ExtraMode => "extra_mode",
            Kind::DamperHysteresis => "damper_hysteresis",
            Kind::DamperVoltageLag => "damper_voltage_lag",
            Kind::ActuatorDynamics => "actuator_dynamics",
            Kind::SensorMass => "sensor_mass",
            Kind::BaseFlexibility => "base_flexibility",
        }
    }

    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// The effect names, in [`Kind::ALL`]'s order.
pub const NAMES: [&str; Kind::ALL.len()] = {
    let mut names = [""; Kind::ALL.len()];
    let mut i = 0;
    while i < Kind::ALL.len() {
        names[i] = Kind::ALL[i].name();
        i += 1;
    }
    names
};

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
    /// A secondary oscillator coupled to floor `floor`: a mass of
    /// `mass_ratio` × the floor's mass M[i][i] on a spring and dashpot with
    /// its own fixed-base frequency `frequency_hz` and damping ratio
    /// `damping`, appended to the numerical substructure as a DOF.
    Appendage {
        floor: usize,
        mass_ratio: f64,
        frequency_hz: f64,
        damping: f64,
    },
    /// The accelerometers' own mass: `mass_kg` added to each of `floors`
    /// (the instrumented ones), as a hammer or shaker test carries them.
    SensorMass { floors: Vec<usize>, mass_kg: f64 },
    /// The frame stands on a flexible base: a base mass of `mass_ratio` ×
    /// floor 1's mass on a spring of `stiffness_ratio` × story 1's
    /// stiffness to the ground, with damping ratio `damping` of that base
    /// oscillator; appended below story 1 as a DOF (its motion is not
    /// measured).
    BaseFlexibility {
        mass_ratio: f64,
        stiffness_ratio: f64,
        damping: f64,
    },
    /// A force Σ c·φ(d, v) resisting story `story`'s drift d and drift
    /// velocity v beside the linear frame ([`restoring`]): what the
    /// diagnosis writes when it discovers a story law outside the library.
    StoryRestoringForce {
        story: usize,
        terms: Vec<restoring::ForceTerm>,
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

/// A floor, story or mode index of a frame of up to `n` of them.
pub(crate) fn check_index(field: &str, i: usize, what: &str, n: usize) -> Result<()> {
    check(
        field,
        (1..=n).contains(&i),
        &format!("must be a {what} 1..={n}"),
        i,
    )
}

/// An index before the structure is known: up to [`MAX_FLOORS`]
/// ([`structure::apply_structure`] checks it against the frame).
fn check_any_index(field: &str, i: usize, what: &str) -> Result<()> {
    check_index(field, i, what, MAX_FLOORS)
}

fn check_channel(field: &str, c: &str) -> Result<()> {
    check(
        field,
        crate::sample::Sample::is_channel(c),
        "must be a recorded channel: x1, x2, … or a1, a2, … (one per floor), fd or xd",
        format!("{c:?}"),
    )
}

impl Effect {
    /// The effect's kind.
    pub fn kind(&self) -> Kind {
        match self {
            Effect::TimeOffset { .. } => Kind::TimeOffset,
            Effect::SensorBacklash { .. } => Kind::SensorBacklash,
            Effect::SensorHighpass { .. } => Kind::SensorHighpass,
            Effect::SensorGain { .. } => Kind::SensorGain,
            Effect::StoryStiffness { .. } => Kind::StoryStiffness,
            Effect::FloorMass { .. } => Kind::FloorMass,
            Effect::ModalDamping { .. } => Kind::ModalDamping,
            Effect::Friction { .. } => Kind::Friction,
            Effect::Appendage { .. } => Kind::Appendage,
            Effect::StoryRestoringForce { .. } => Kind::StoryRestoringForce,
            Effect::ExtraMode { .. } => Kind::ExtraMode,
            Effect::DamperHysteresis { .. } => Kind::DamperHysteresis,
            Effect::DamperVoltageLag { .. } => Kind::DamperVoltageLag,
            Effect::ActuatorDynamics { .. } => Kind::ActuatorDynamics,
            Effect::SensorMass { .. } => Kind::SensorMass,
            Effect::BaseFlexibility { .. } => Kind::BaseFlexibility,
        }
    }

    /// The effect's name, as model files and the diagnosis spell it.
    pub fn name(&self) -> &'static str {
        self.kind().name()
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
            Effect::Appendage {
                mass_ratio,
                frequency_hz,
                damping,
                ..
            } => vec![*mass_ratio, *frequency_hz, *damping],
            Effect::StoryRestoringForce { terms, .. } => {
                terms.iter().map(|t| t.coefficient).collect()
            }
            Effect::ExtraMode {
                frequency_hz,
                damping,
                participation,
                ..
            } => vec![*frequency_hz, *damping, *participation],
            Effect::DamperHysteresis { .. } => Vec::new(),
            Effect::DamperVoltageLag { eta } => vec![*eta],
            Effect::ActuatorDynamics { delay_s, gain, .. } => vec![*delay_s, *gain],
            Effect::SensorMass { mass_kg, .. } => vec![*mass_kg],
            Effect::BaseFlexibility {
                mass_ratio,
                stiffness_ratio,
                damping,
            } => vec![*mass_ratio, *stiffness_ratio, *damping],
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
            | Effect::SensorMass { mass_kg: a, .. }
            | Effect::DamperVoltageLag { eta: a } => *a = at(0, *a),
            Effect::Friction {
                force_n,
                smoothing_m_s,
                ..
            } => {
                *force_n = at(0, *force_n);
                *smoothing_m_s = at(1, *smoothing_m_s);
            }
            Effect::Appendage {
                mass_ratio,
                frequency_hz,
                damping,
                ..
            } => {
                *mass_ratio = at(0, *mass_ratio);
                *frequency_hz = at(1, *frequency_hz);
                *damping = at(2, *damping);
            }
            Effect::StoryRestoringForce { terms, .. } => {
                for (i, t) in terms.iter_mut().enumerate() {
                    t.coefficient = at(i, t.coefficient);
                }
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
            Effect::BaseFlexibility {
                mass_ratio,
                stiffness_ratio,
                damping,
            } => {
                *mass_ratio = at(0, *mass_ratio);
                *stiffness_ratio = at(1, *stiffness_ratio);
                *damping = at(2, *damping);
            }
            Effect::DamperHysteresis { .. } => {}
        }
        e
    }

    /// Whether the effect is a linear change of M, C and K or a linear
    /// measurement-chain factor: what a structure file may hold and what a
    /// frame's FRF can show.
    pub fn is_linear(&self) -> bool {
        matches!(
            self,
            Effect::StoryStiffness { .. }
                | Effect::FloorMass { .. }
                | Effect::ModalDamping { .. }
                | Effect::Appendage { .. }
                | Effect::SensorMass { .. }
                | Effect::BaseFlexibility { .. }
                | Effect::SensorGain { .. }
                | Effect::TimeOffset { .. }
        )
    }

    pub fn place(&self) -> Place {
        match self {
            Effect::StoryStiffness { .. }
            | Effect::FloorMass { .. }
            | Effect::ModalDamping { .. }
            | Effect::Appendage { .. }
            | Effect::SensorMass { .. }
            | Effect::BaseFlexibility { .. }
            | Effect::StoryRestoringForce { .. }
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
                check_any_index(&f("story"), *story, "story")?;
                finite_pos("factor", *factor)
            }
            Effect::FloorMass { floor, factor } => {
                check_any_index(&f("floor"), *floor, "floor")?;
                finite_pos("factor", *factor)
            }
            Effect::ModalDamping { mode, ratio } => {
                check_any_index(&f("mode"), *mode, "mode")?;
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
                check_any_index(&f("floor"), *floor, "floor")?;
                check(
                    &f("force_N"),
                    force_n.is_finite() && *force_n >= 0.0,
                    "must be a force ≥ 0 N",
                    force_n,
                )?;
                finite_pos("smoothing_m_s", *smoothing_m_s)
            }
            Effect::Appendage {
                floor,
                mass_ratio,
                frequency_hz,
                damping,
            } => {
                check_any_index(&f("floor"), *floor, "floor")?;
                check(
                    &f("mass_ratio"),
                    mass_ratio.is_finite() && *mass_ratio > 0.0 && *mass_ratio <= 1.0,
                    "must be a fraction of the floor's mass in (0, 1]",
                    mass_ratio,
                )?;
                finite_pos("frequency_hz", *frequency_hz)?;
                check(
                    &f("damping"),
                    damping.is_finite() && *damping >= 0.0 && *damping < 1.0,
                    "must be a damping ratio in [0, 1) (a fraction, not %)",
                    damping,
                )
            }
            Effect::StoryRestoringForce { story, terms } => {
                check_any_index(&f("story"), *story, "story")?;
                check(
                    &f("terms"),
                    !terms.is_empty(),
                    "must list at least one term",
                    "[]",
                )?;
                for (i, t) in terms.iter().enumerate() {
                    t.validate(&f(&format!("terms[{i}]")))?;
                }
                Ok(())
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
                check_any_index(&f("floor"), *floor, "floor")?;
                check(
                    &f("participation"),
                    participation.is_finite(),
                    "must be finite",
                    participation,
                )
            }
            Effect::SensorMass { floors, mass_kg } => {
                check(&f("floors"), !floors.is_empty(), "must name floors", "[]")?;
                for (i, fl) in floors.iter().enumerate() {
                    check_any_index(&f(&format!("floors[{i}]")), *fl, "floor")?;
                }
                check(
                    &f("mass_kg"),
                    mass_kg.is_finite() && *mass_kg >= 0.0,
                    "must be a mass ≥ 0 kg",
                    mass_kg,
                )
            }
            Effect::BaseFlexibility {
                mass_ratio,
                stiffness_ratio,
                damping,
            } => {
                finite_pos("mass_ratio", *mass_ratio)?;
                finite_pos("stiffness_ratio", *stiffness_ratio)?;
                check(
                    &f("damping"),
                    damping.is_finite() && *damping >= 0.0 && *damping < 1.0,
                    "must be a damping ratio in [0, 1) (a fraction, not %)",
                    damping,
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
                    crate::actuator::by_name(tf).map_err(|_| {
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

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    use super::*;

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
