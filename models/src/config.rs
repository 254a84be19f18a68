//! Model and structure files (TOML). Parsing is pure: the caller reads the
//! text and resolves file references; every error names the file and field.
//!
//! A model file (`configs/models/*.toml`) lists every setting explicitly:
//!
//! ```toml
//! name = "shake-table-poff"
//! [run]
//! rate_hz = 5000.0
//! [ground_motion]
//! record = "elcentro"   # a known name or a file path (relative to this file)
//! scale = 0.5
//! [structure]
//! file = "../structures/mck-eq-3.41.toml"
//! [damper]
//! model = "spencer"
//! substeps = 2
//! [damper.parameters]   # Table 4.1
//! alpha_a = 2740.734
//! # …
//! [controller]
//! kind = "passive"
//! voltage_V = 0.0
//! ```

use nalgebra::DMatrix;
use serde::Deserialize;

use crate::{
    Error, Result,
    control::LqgWeights,
    damper::{DEFAULT_SUBSTEPS, SpencerParams, ViscousParams},
    effects::Effect,
    pi_lead::Daq,
    plant::{CsiParams, CsiUncertainty, Limits, LinearSpecimen, SensorNoise},
    structure::Structure,
    tracking::TrackingSpec,
};

fn parse<T: for<'de> Deserialize<'de>>(text: &str, source: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| Error::Parse {
        source_name: source.to_string(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// A whole model file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub run: RunSection,
    pub ground_motion: GroundMotionSection,
    pub structure: StructureRef,
    pub damper: DamperSection,
    pub controller: ControllerSection,
    /// The actuator between the tracking command and the damper (the plant's);
    /// absent: ideal tracking.
    pub actuator: Option<ActuatorSection>,
    /// Tracking compensation (the actuator node's); absent: none.
    pub tracking: Option<TrackingSpec>,
    /// Sensor noise of the physical side; absent: noise-free.
    pub sensors: Option<SensorNoise>,
    /// Interlock limits of the physical side; absent: none.
    pub limits: Option<Limits>,
    /// Effects (docs/validation.md) added to the nominal model, in order.
    #[serde(default)]
    pub effects: Vec<Effect>,
    /// A linear physical substructure taken out of the structure (the
    /// structure file is then the reference structure); absent: the damper.
    pub specimen: Option<SpecimenSection>,
    /// The tracking controller's converters; absent: ideal.
    pub daq: Option<Daq>,
    /// Physical substructures beyond the first (which the tables above
    /// describe, across story 1): each an MR damper on its own actuator
    /// across its own story, coupled to the same numerical substructure.
    #[serde(default)]
    pub substructures: Vec<SubstructureSection>,
}

/// `[[substructures]]`: one more physical substructure, an MR damper
/// across story `story` driven by its own actuator, tracking compensator,
/// sensors and interlocks (the same tables as the first one's).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubstructureSection {
    /// The story it spans (1: the ground and floor 1; s: floors s − 1 and s).
    pub story: usize,
    pub damper: DamperSection,
    pub actuator: Option<ActuatorSection>,
    pub tracking: Option<TrackingSpec>,
    pub sensors: Option<SensorNoise>,
    pub limits: Option<Limits>,
    pub daq: Option<Daq>,
}

/// One physical substructure of a model, the first or one of
/// `[[substructures]]`, as the plant and actuator nodes build it.
#[derive(Debug, Clone, Copy)]
pub struct Substructure<'a> {
    /// 1-based: the first is the model file's top-level tables.
    pub index: usize,
    /// The story it spans (1-based).
    pub story: usize,
    pub damper: &'a DamperSection,
    pub actuator: Option<&'a ActuatorSection>,
    pub tracking: Option<&'a TrackingSpec>,
    pub sensors: Option<SensorNoise>,
    pub limits: Option<Limits>,
    pub daq: Option<Daq>,
}

impl Substructure<'_> {
    /// Whether it holds an MR damper (which the damper controller commands).
    pub fn has_damper(&self) -> bool {
        self.damper.model != "none"
    }

    /// The field prefix of its tables in messages (`substructures[0].` for
    /// the second; none for the first).
    pub fn field(&self, name: &str) -> String {
        match self.index {
            1 => name.to_string(),
            i => format!("substructures[{}].{name}", i - 2),
        }
    }

    /// The nominal actuator model a model-based compensator is designed on
    /// (the first substructure's is [`ModelFile::design_plant`]).
    pub fn actuator_model(&self) -> Result<Option<crate::actuator::TransferFunction>> {
        match self.actuator {
            Some(a) => a.transfer_function(&self.field("actuator")),
            None => Ok(None),
        }
    }
}

/// The physical substructure when it is not the MR damper, tagged by `kind`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum SpecimenSection {
    /// Mass, damping and stiffness at one DOF, driven by the `csi` actuator.
    Linear(LinearSpecimen),
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSection {
    /// `none`, `hit-eq-6.1`, `purdue-off-eq-6.2a`, `purdue-on-eq-6.2b`,
    /// `purdue-avg-eq-6.2c`, `csi`, or `transfer-function` (a lab's own
    /// actuator: `num` and `den`).
    pub model: String,
    /// `model = "transfer-function"`: G(s) = num(s)/den(s), command →
    /// measured displacement, coefficients highest power of s first.
    pub num: Option<Vec<f64>>,
    pub den: Option<Vec<f64>>,
    /// A transport delay [s] after the transfer function (a rig's
    /// communication and valve delay); default 0. Compensators are
    /// designed on the rational part only.
    #[serde(default)]
    pub delay_s: f64,
    /// Plant uncertainty: every coefficient scaled by 1 + p·u, u uniform in
    /// [−1, 1] (seeded), e.g. 0.2 for ±20 %, so a tracking controller designed
    /// on the nominal model is tested on a different one.
    #[serde(default)]
    pub perturbation: f64,
    #[serde(default)]
    pub perturbation_seed: u64,
    /// The servo-hydraulic parameters of `model = "csi"`.
    pub csi: Option<CsiParams>,
    /// The spread of the `csi` plant's parameters (normal distributions).
    pub uncertainty: Option<CsiUncertainty>,
    /// Draw the `csi` plant and the specimen's stiffness from
    /// `uncertainty` with this seed; absent: the nominal plant.
    pub draw_seed: Option<u64>,
}

impl ActuatorSection {
    /// The actuator's transfer function: the named model's, or the inline
    /// `num`/`den` of `model = "transfer-function"`; `None` for `none`.
    /// `field` is the section's name in messages (`actuator`,
    /// `substructures[2].actuator`).
    pub fn transfer_function(
        &self,
        field: &str,
    ) -> Result<Option<crate::actuator::TransferFunction>> {
        let f = |k: &str| format!("{field}.{k}");
        if !(self.delay_s.is_finite() && (0.0..=1.0).contains(&self.delay_s)) {
            return Err(Error::invalid(
                f("delay_s"),
                format!("a transport delay in [0, 1] s, got {}", self.delay_s),
            ));
        }
        if self.model != "transfer-function" {
            if self.num.is_some() || self.den.is_some() {
                return Err(Error::invalid(
                    f("num"),
                    format!(
                        "num and den belong to model = \"transfer-function\", not {:?}",
                        self.model
                    ),
                ));
            }
            if self.model == "csi" {
                return Ok(None);
            }
            let tf = crate::actuator::by_name(&self.model).map_err(|e| {
                Error::invalid(
                    f("model"),
                    format!("{e}; or \"csi\", or \"transfer-function\" with num and den"),
                )
            })?;
            if tf.is_none() && self.delay_s > 0.0 {
                return Err(Error::invalid(
                    f("delay_s"),
                    "a delay needs an actuator model, not \"none\"",
                ));
            }
            return Ok(tf);
        }
        let (Some(num), Some(den)) = (&self.num, &self.den) else {
            return Err(Error::invalid(
                f("num"),
                "model = \"transfer-function\" needs num and den (coefficients, highest power of s first)",
            ));
        };
        let tf = crate::actuator::TransferFunction::new(num.clone(), den.clone())
            .map_err(|e| Error::invalid(f("den"), e.to_string()))?;
        // An actuator that diverges on its own is no rig a run can drive.
        if !crate::linalg::is_hurwitz(&tf.state_space()?.a) {
            return Err(Error::invalid(
                f("den"),
                format!("{:?} has a root with Re ≥ 0: an unstable actuator", tf.den),
            ));
        }
        Ok(Some(tf))
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Run (integration and logging) rate [Hz]; the seed runs at 5000.
    pub rate_hz: f64,
    /// Length of the run [s]; the whole record when absent.
    pub duration_s: Option<f64>,
    /// Age [steps] of the measured force at the start of the numerical
    /// step that uses it (the RTHS benchmark: 1); default 0.
    #[serde(default)]
    pub force_delay_steps: usize,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundMotionSection {
    /// `elcentro`, `kobe`, `morgan-hill`, or a path to an AT2 or two-column file.
    pub record: String,
    /// Amplitude factor (the seed: El Centro 0.5, Kobe 0.35, Morgan Hill 1.0).
    pub scale: Option<f64>,
    /// Alternative to `scale`: the peak ground acceleration to scale to [g].
    pub target_pga_g: Option<f64>,
    /// Acceleration unit of a two-column file (`g`, `m/s^2`, `cm/s^2`).
    pub units: Option<String>,
    /// Remove the parabolic displacement drift (default true).
    #[serde(default = "yes")]
    pub baseline_correction: bool,
    /// Zeros appended after the record [s], for its free vibration (the
    /// RTHS benchmark appends 5 s); default none.
    #[serde(default)]
    pub pad_s: f64,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StructureRef {
    /// Path of a structure file, relative to the model file.
    pub file: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DamperSection {
    /// `spencer` (Eq. 4.1–4.2), `viscous` or `none` (bare structure).
    pub model: String,
    #[serde(default = "default_substeps")]
    pub substeps: u32,
    /// The Spencer model's parameters (Table 4.1).
    pub parameters: Option<SpencerParams>,
    /// The viscous model's parameters.
    pub viscous: Option<ViscousParams>,
}

fn default_substeps() -> u32 {
    DEFAULT_SUBSTEPS
}

/// The damper controller, tagged by `kind`.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ControllerSection {
    /// Constant voltage (passive-off 0 V, passive-on 1.7 V).
    Passive {
        #[serde(rename = "voltage_V")]
        voltage_v: f64,
    },
    /// Clipped-optimal (Eq. 4.4) with H2/LQG (Eq. 4.5–4.15).
    ClippedOptimal {
        #[serde(rename = "v_max_V")]
        v_max_v: f64,
        q_accel: f64,
        r_force: f64,
        process_noise: f64,
        accel_noise: f64,
        displacement_noise: f64,
    },
}

impl DamperSection {
    /// The model names a known damper with its parameters; `field` is the
    /// table's name in messages (`damper`, `substructures[0].damper`).
    fn validate(&self, field: &str) -> Result<()> {
        match (self.model.as_str(), &self.parameters) {
            ("spencer", Some(p)) => p.validate(&format!("{field}.parameters."))?,
            ("spencer", None) => {
                return Err(Error::invalid(
                    format!("{field}.parameters"),
                    format!("the spencer model needs its [{field}.parameters] table (Table 4.1)"),
                ));
            }
            ("viscous", _) => match &self.viscous {
                Some(v) => v.validate(&format!("{field}.viscous."))?,
                None => {
                    return Err(Error::invalid(
                        format!("{field}.viscous"),
                        format!(
                            "the viscous model needs its [{field}.viscous] table (c_a, c_b, eta)"
                        ),
                    ));
                }
            },
            ("none", _) => {}
            (other, _) => {
                return Err(Error::invalid(
                    format!("{field}.model"),
                    format!(
                        "unknown model {other:?}; expected \"spencer\", \"viscous\" or \"none\""
                    ),
                ));
            }
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(Error::invalid(
                format!("{field}.substeps"),
                format!("must be 1..=1000, got {}", self.substeps),
            ));
        }
        Ok(())
    }
}

impl ModelFile {
    /// Every physical substructure: the first (the top-level tables, across
    /// story 1, or the linear specimen's DOF) and `[[substructures]]`.
    pub fn substructures(&self) -> Vec<Substructure<'_>> {
        let first = Substructure {
            index: 1,
            story: self.linear_specimen().map_or(1, |s| s.dof),
            damper: &self.damper,
            actuator: self.actuator.as_ref(),
            tracking: self.tracking.as_ref(),
            sensors: self.sensors,
            limits: self.limits,
            daq: self.daq,
        };
        let others = self
            .substructures
            .iter()
            .enumerate()
            .map(|(i, s)| Substructure {
                index: i + 2,
                story: s.story,
                damper: &s.damper,
                actuator: s.actuator.as_ref(),
                tracking: s.tracking.as_ref(),
                sensors: s.sensors,
                limits: s.limits,
                daq: s.daq,
            });
        std::iter::once(first).chain(others).collect()
    }

    /// `[[substructures]]`: each a damper with a valid actuator, tracking,
    /// limits and converters, beside a first substructure that is a damper
    /// too (a linear specimen's partitioned structure couples one).
    fn validate_substructures(&self) -> Result<()> {
        let max = crate::sample::MAX_SUBSTRUCTURES;
        if self.substructures.len() + 1 > max {
            return Err(Error::invalid(
                "substructures",
                format!(
                    "{} substructures in all; a run couples at most {max}",
                    self.substructures.len() + 1
                ),
            ));
        }
        if !self.substructures.is_empty() && self.specimen.is_some() {
            return Err(Error::invalid(
                "substructures",
                "a model with a linear [specimen] couples that one substructure only",
            ));
        }
        for sub in self.substructures().into_iter().skip(1) {
            if sub.story == 0 {
                return Err(Error::invalid(
                    sub.field("story"),
                    "stories count from 1 (the ground to floor 1)",
                ));
            }
            sub.damper.validate(&sub.field("damper"))?;
            if sub.damper.model == "none" {
                return Err(Error::invalid(
                    sub.field("damper.model"),
                    "a further substructure is a damper: \"spencer\" or \"viscous\"",
                ));
            }
            let plant = match sub.actuator {
                Some(a) => {
                    if a.csi.is_some() || a.uncertainty.is_some() || a.draw_seed.is_some() {
                        return Err(Error::invalid(
                            sub.field("actuator.model"),
                            "the csi actuator drives the first substructure's linear specimen only",
                        ));
                    }
                    let tf = a.transfer_function(&sub.field("actuator"))?;
                    if let Some(tf) = &tf {
                        tf.perturbed(a.perturbation, a.perturbation_seed)?;
                    }
                    tf
                }
                None => None,
            };
            if let Some(l) = &sub.limits {
                l.validate()?;
            }
            if let Some(d) = &sub.daq {
                d.validate()?;
            }
            if let Some(t) = sub.tracking {
                crate::tracking::Tracking::new(
                    t,
                    &crate::tracking::Design {
                        dt: 1.0 / self.run.rate_hz,
                        plant: plant.as_ref(),
                        daq: sub.daq,
                        limits: sub.limits.as_ref(),
                    },
                )
                .map_err(|e| Error::invalid(sub.field("tracking"), e.to_string()))?;
            }
        }
        Ok(())
    }

    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        let m: ModelFile = parse(text, source)?;
        m.validate().map_err(|e| Error::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        Ok(m)
    }

    fn validate(&self) -> Result<()> {
        let r = &self.run;
        if !(r.rate_hz.is_finite() && r.rate_hz > 0.0) {
            return Err(Error::invalid(
                "run.rate_hz",
                format!("must be a positive rate in Hz, got {}", r.rate_hz),
            ));
        }
        if let Some(d) = r.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            return Err(Error::invalid(
                "run.duration_s",
                format!("must be a positive time in s, got {d}"),
            ));
        }
        let g = &self.ground_motion;
        match (g.scale, g.target_pga_g) {
            (Some(_), Some(_)) => {
                return Err(Error::invalid(
                    "ground_motion",
                    "give either scale or target_pga_g, not both",
                ));
            }
            (Some(s), None) if !(s.is_finite() && s >= 0.0) => {
                return Err(Error::invalid(
                    "ground_motion.scale",
                    format!("must be a non-negative factor, got {s}"),
                ));
            }
            (None, Some(p)) if !(p.is_finite() && p >= 0.0) => {
                return Err(Error::invalid(
                    "ground_motion.target_pga_g",
                    format!("must be a non-negative PGA in g, got {p}"),
                ));
            }
            _ => {}
        }
        if !(g.pad_s.is_finite() && (0.0..=3600.0).contains(&g.pad_s)) {
            return Err(Error::invalid(
                "ground_motion.pad_s",
                format!("must be a time in [0, 3600] s, got {}", g.pad_s),
            ));
        }
        if let Some(u) = &g.units {
            crate::ground_motion::AccelUnit::parse(u, "ground_motion.units")?;
        }
        let d = &self.damper;
        d.validate("damper")?;
        for (i, e) in self.effects.iter().enumerate() {
            e.validate(&format!("effects[{i}] ({})", e.name()))?;
        }
        self.physical()?;
        self.validate_substructures()?;
        if let Some(d) = &self.daq {
            d.validate()?;
        }
        if r.force_delay_steps > 64 {
            return Err(Error::invalid(
                "run.force_delay_steps",
                format!("must be 0..=64, got {}", r.force_delay_steps),
            ));
        }
        if let Some(l) = &self.limits {
            l.validate()?;
        }
        if let Some(t) = &self.tracking {
            let plant = self.design_plant()?;
            crate::tracking::Tracking::new(
                t,
                &crate::tracking::Design {
                    dt: 1.0 / r.rate_hz,
                    plant: plant.as_ref(),
                    daq: self.daq,
                    limits: self.limits.as_ref(),
                },
            )?;
        }
        match &self.controller {
            ControllerSection::Passive { voltage_v }
                if !(voltage_v.is_finite() && *voltage_v >= 0.0) =>
            {
                Err(Error::invalid(
                    "controller.voltage_V",
                    format!("must be a non-negative voltage, got {voltage_v}"),
                ))
            }
            ControllerSection::ClippedOptimal { v_max_v, .. }
                if !(v_max_v.is_finite() && *v_max_v > 0.0) =>
            {
                Err(Error::invalid(
                    "controller.v_max_V",
                    format!("must be a positive voltage, got {v_max_v}"),
                ))
            }
            ControllerSection::ClippedOptimal { .. } if d.model == "none" => Err(Error::invalid(
                "controller.kind",
                "clipped-optimal needs a damper (damper.model = \"spencer\" or \"viscous\")",
            )),
            _ => Ok(()),
        }
    }

    /// The linear specimen, if the model has one.
    pub fn linear_specimen(&self) -> Option<LinearSpecimen> {
        self.specimen.map(|SpecimenSection::Linear(s)| s)
    }

    /// The `csi` plant and specimen as run: drawn from the uncertainty when
    /// `actuator.draw_seed` is set, else nominal; `None` without them. The
    /// specimen and the `csi` actuator come together, and without a damper.
    pub fn csi_plant(&self) -> Result<Option<(CsiParams, LinearSpecimen)>> {
        let Some((p, s)) = self.physical()? else {
            return Ok(None);
        };
        let a = self.actuator.as_ref();
        match (a.and_then(|a| a.draw_seed), a.and_then(|a| a.uncertainty)) {
            (Some(seed), Some(u)) => p.perturbed(&s, &u, seed).map(Some),
            (Some(_), None) => Err(Error::invalid(
                "actuator.draw_seed",
                "needs the [actuator.uncertainty] it draws from",
            )),
            (None, _) => Ok(Some((p, s))),
        }
    }

    /// The nominal plant a model-based compensator is designed on: the
    /// `csi` plant's x/u, or the named actuator's model.
    pub fn design_plant(&self) -> Result<Option<crate::actuator::TransferFunction>> {
        if let Some((p, s)) = self.physical()? {
            return p.transfer_function(&s).map(Some);
        }
        match &self.actuator {
            Some(a) => a.transfer_function("actuator"),
            None => Ok(None),
        }
    }

    /// The nominal `csi` plant and specimen, checked together with the
    /// actuator section.
    fn physical(&self) -> Result<Option<(CsiParams, LinearSpecimen)>> {
        let spec = self.linear_specimen();
        let a = self.actuator.as_ref();
        let csi = a.filter(|a| a.model == "csi");
        match (spec, csi) {
            (None, None) => {
                if let Some(a) = a {
                    if a.csi.is_some() || a.uncertainty.is_some() || a.draw_seed.is_some() {
                        return Err(Error::invalid(
                            "actuator.model",
                            format!(
                                "[actuator.csi], [actuator.uncertainty] and draw_seed belong to model = \"csi\", not {:?}",
                                a.model
                            ),
                        ));
                    }
                    if let Some(tf) = a.transfer_function("actuator")? {
                        tf.perturbed(a.perturbation, a.perturbation_seed)?;
                    }
                }
                Ok(None)
            }
            (Some(_), None) => Err(Error::invalid(
                "actuator.model",
                "a linear specimen is driven by the \"csi\" actuator ([actuator] model = \"csi\" with [actuator.csi])",
            )),
            (None, Some(_)) => Err(Error::invalid(
                "specimen",
                "the \"csi\" actuator drives a linear specimen: add [specimen] kind = \"linear\"",
            )),
            (Some(s), Some(a)) => {
                s.validate()?;
                if self.damper.model != "none" {
                    return Err(Error::invalid(
                        "damper.model",
                        "a model with a linear specimen has no damper: set it to \"none\"",
                    ));
                }
                if a.perturbation != 0.0 {
                    return Err(Error::invalid(
                        "actuator.perturbation",
                        "the csi plant is perturbed by [actuator.uncertainty] and draw_seed, not by a uniform fraction",
                    ));
                }
                let p = a.csi.ok_or_else(|| {
                    Error::invalid(
                        "actuator.csi",
                        "model = \"csi\" needs its [actuator.csi] table",
                    )
                })?;
                p.validate()?;
                Ok(Some((p, s)))
            }
        }
    }

    /// The LQG weights of a clipped-optimal controller.
    pub fn lqg_weights(&self) -> Option<LqgWeights> {
        match self.controller {
            ControllerSection::ClippedOptimal {
                q_accel,
                r_force,
                process_noise,
                accel_noise,
                displacement_noise,
                ..
            } => Some(LqgWeights {
                q_accel,
                r_force,
                process_noise,
                accel_noise,
                displacement_noise,
            }),
            ControllerSection::Passive { .. } => None,
        }
    }
}

/// A structure file (`configs/structures/*.toml`): either M, C, K row by
/// row with their units, and whether to symmetrize (Eq. 3.41 as printed
/// needs it), or a shear frame from its drawings, one `[[stories]]` table
/// per story ([`crate::shear_frame`]). Any number of DOFs n; the damping
/// is either a matrix or one modal damping ratio per mode
/// (`modal_damping`, classical damping; the only choice for drawings).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StructureFile {
    pub name: String,
    #[serde(default)]
    pub source: String,
    #[serde(default)]
    pub symmetrize: bool,
    #[serde(default)]
    pub mass_unit: Option<String>,
    #[serde(default)]
    pub damping_unit: Option<String>,
    #[serde(default)]
    pub stiffness_unit: Option<String>,
    #[serde(default)]
    pub mass: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub damping: Option<Vec<Vec<f64>>>,
    /// Modal damping ratios [-], lowest mode first, instead of `damping`.
    #[serde(default)]
    pub modal_damping: Option<Vec<f64>>,
    #[serde(default)]
    pub stiffness: Option<Vec<Vec<f64>>>,
    /// The frame from its drawings, story 1 first, instead of the matrices.
    #[serde(default)]
    pub stories: Option<Vec<crate::shear_frame::StoryPart>>,
    /// Linear structural effects (what `rths diagnose --apply` writes into
    /// a structure file), applied in [`StructureFile::structure`]; and the
    /// measurement chain's `sensor_gain` and `time_offset` of the test the
    /// structure was updated on, which only the FRF comparison applies.
    #[serde(default)]
    pub effects: Vec<Effect>,
}

fn unit_factor(field: &str, unit: &str, allowed: &[(&str, f64)]) -> Result<f64> {
    allowed
        .iter()
        .find(|(u, _)| *u == unit.trim())
        .map(|(_, f)| *f)
        .ok_or_else(|| {
            let names: Vec<String> = allowed.iter().map(|(u, _)| format!("\"{u}\"")).collect();
            Error::invalid(
                field,
                format!(
                    "unknown unit {unit:?}; expected one of {}",
                    names.join(", ")
                ),
            )
        })
}

fn matrix(field: &str, rows: &[Vec<f64>], factor: f64) -> Result<DMatrix<f64>> {
    let n = rows.len();
    if n == 0 {
        return Err(Error::invalid(field, "must have at least one row"));
    }
    for (i, r) in rows.iter().enumerate() {
        if r.len() != n {
            return Err(Error::invalid(
                format!("{field}[{i}]"),
                format!("has {} entries; a {n}×{n} matrix needs {n}", r.len()),
            ));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                format!("{field}[{i}][{j}]"),
                "must be finite",
            ));
        }
    }
    Ok(DMatrix::from_fn(n, n, |i, j| rows[i][j] * factor))
}

/// `a` must be the size of the mass matrix `m`.
fn same_size(field: &str, a: &DMatrix<f64>, m: &DMatrix<f64>) -> Result<()> {
    if a.nrows() == m.nrows() {
        return Ok(());
    }
    Err(Error::invalid(
        field,
        format!(
            "is {0}×{0}; the mass matrix is {1}×{1}",
            a.nrows(),
            m.nrows()
        ),
    ))
}

impl StructureFile {
    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        parse(text, source)
    }

    /// M and K in SI units: from the drawings, or the matrices and their
    /// units; never both.
    fn mass_and_stiffness(&self) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
        fn given<T: Clone>(field: &str, v: &Option<T>) -> Result<T> {
            v.clone().ok_or_else(|| {
                Error::invalid(
                    field,
                    "missing: give mass, stiffness and their units, or the frame's [[stories]]",
                )
            })
        }
        if let Some(stories) = &self.stories {
            if let Some(field) = [
                ("mass", self.mass.is_some()),
                ("stiffness", self.stiffness.is_some()),
                ("damping", self.damping.is_some()),
            ]
            .iter()
            .find_map(|(f, given)| given.then_some(*f))
            {
                return Err(Error::invalid(
                    field,
                    "a structure from [[stories]] takes its matrices from them: remove this key (damping as modal_damping)",
                ));
            }
            return crate::shear_frame::matrices(stories, "stories");
        }
        let fm = unit_factor(
            "mass_unit",
            &given("mass_unit", &self.mass_unit)?,
            &[("kg", 1.0), ("t", 1e3)],
        )?;
        let fk = unit_factor(
            "stiffness_unit",
            &given("stiffness_unit", &self.stiffness_unit)?,
            &[("N/m", 1.0), ("kN/m", 1e3), ("N/mm", 1e3), ("MN/m", 1e6)],
        )?;
        let (m, k) = (
            matrix("mass", &given("mass", &self.mass)?, fm)?,
            matrix("stiffness", &given("stiffness", &self.stiffness)?, fk)?,
        );
        same_size("stiffness", &k, &m)?;
        Ok((m, k))
    }

    /// M, C, K in SI units, symmetrized when the file asks, validated, with
    /// the file's structural effects applied.
    pub fn structure(&self, source: &str) -> Result<Structure> {
        let frame = self.frame(source)?;
        crate::effects::apply_structure(&frame, &self.effects).map_err(|e| Error::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })
    }

    /// M, C, K of the file's matrices or drawings alone, before its
    /// effects; checks that each effect is one a structure file may hold.
    pub fn frame(&self, source: &str) -> Result<Structure> {
        for (i, e) in self.effects.iter().enumerate() {
            let field = format!("effects[{i}]");
            e.validate(&field).map_err(|e| Error::Parse {
                source_name: source.to_string(),
                message: e.to_string(),
            })?;
            if !e.is_linear() {
                return Err(Error::Parse {
                    source_name: source.to_string(),
                    message: format!(
                        "{field}: {} belongs in a model file; a structure file holds linear structural effects (story_stiffness, floor_mass, modal_damping, appendage, sensor_mass, base_flexibility) and the test's sensor_gain and time_offset",
                        e.name()
                    ),
                });
            }
        }
        let wrap = |e: Error| Error::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        };
        let build = || -> Result<Structure> {
            let (m, k) = self.mass_and_stiffness()?;
            match (&self.damping, &self.modal_damping) {
                (Some(rows), None) => {
                    let unit = self.damping_unit.as_deref().ok_or_else(|| {
                        Error::invalid("damping_unit", "a damping matrix needs its unit")
                    })?;
                    let fc = unit_factor(
                        "damping_unit",
                        unit,
                        &[
                            ("N*s/m", 1.0),
                            ("N·s/m", 1.0),
                            ("Ns/m", 1.0),
                            ("kN*s/m", 1e3),
                            ("kN·s/m", 1e3),
                        ],
                    )?;
                    let c = matrix("damping", rows, fc)?;
                    same_size("damping", &c, &m)?;
                    let s = Structure {
                        m,
                        c,
                        k,
                        ground_mass: None,
                    };
                    let s = if self.symmetrize { s.symmetrized() } else { s };
                    Structure::new(s.m, s.c, s.k)
                }
                (None, Some(ratios)) => {
                    let sym = |a: DMatrix<f64>| {
                        if self.symmetrize {
                            (&a + a.transpose()) * 0.5
                        } else {
                            a
                        }
                    };
                    Structure::with_modal_damping(sym(m), sym(k), ratios)
                }
                (Some(_), Some(_)) => Err(Error::invalid(
                    "damping",
                    "give either a damping matrix or modal_damping ratios, not both",
                )),
                (None, None) => Err(Error::invalid(
                    "damping",
                    "missing: give a damping matrix (with damping_unit) or modal_damping ratios",
                )),
            }
        };
        build().map_err(wrap)
    }
}
