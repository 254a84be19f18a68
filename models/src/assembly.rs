//! Building a run's parts from a model file: the numerical substructure,
//! each physical substructure's tracking compensator and plant with its
//! interlocks, and the damper controller, each with the effects of its
//! place applied. Every node kind builds its part here, so the graph and
//! the in-process simulation step the same objects.

use std::collections::BTreeMap;

use serde::{Serialize, de::DeserializeOwned};

use crate::{
    Error, Result, actuator,
    config::{ControllerSection, ModelFile, Substructure},
    control::{ClippedOptimal, DamperController, LqgDesign, Passive},
    coupling::SpecimenModel,
    damper::{DamperModel, Spencer, Viscous},
    effects::{self, Effect},
    numerical::NumericalSubstructure,
    plant::{CsiPlant, Interlocked, LinearSpecimen, SimPlant},
    structure::Structure,
    tracking::{Design, Tracking, TrackingSpec},
};

/// The damper controller, designed for the model's dampers (the
/// substructures with one, in order).
pub fn controller(model: &ModelFile, structure: &Structure) -> Result<DamperController> {
    let dt = 1.0 / model.run.rate_hz;
    Ok(match &model.controller {
        ControllerSection::Passive { voltage_v } => DamperController::Passive(Passive {
            voltage: *voltage_v,
        }),
        ControllerSection::ClippedOptimal { v_max_v, .. } => {
            let stories: Vec<usize> = dampers(model).iter().map(|s| s.story).collect();
            let weights = model.lqg_weights().unwrap_or_default();
            let design = LqgDesign::for_dampers(structure, &weights, &stories)?;
            DamperController::ClippedOptimal(Box::new(ClippedOptimal::new(&design, *v_max_v, dt)?))
        }
    })
}

/// The substructures the damper controller commands: those with a damper.
pub fn dampers(model: &ModelFile) -> Vec<Substructure<'_>> {
    model
        .substructures()
        .into_iter()
        .filter(Substructure::has_damper)
        .collect()
}

/// The voltage each damper starts in equilibrium with: the controller's.
pub fn initial_voltage(model: &ModelFile) -> f64 {
    match model.controller {
        ControllerSection::Passive { voltage_v } => voltage_v,
        ControllerSection::ClippedOptimal { .. } => 0.0,
    }
}

/// The numerical substructure: the structure (less a linear specimen's
/// part, with the structure effects) coupled to every physical
/// substructure across its story, with the force-feedback delay.
pub fn numerical(model: &ModelFile, structure: &Structure) -> Result<NumericalSubstructure> {
    let dt = 1.0 / model.run.rate_hz;
    let csi = model.csi_plant()?;
    // A linear specimen leaves the numerical substructure M − M_E,
    // C − C_E, K − K_E of the reference structure (the drawn specimen's,
    // as the benchmark partitions its perturbed trials).
    let partitioned;
    let structure = match &csi {
        Some((_, s)) => {
            partitioned = structure.partitioned(s.dof - 1, s.mass, s.damping(), s.stiffness)?;
            &partitioned
        }
        None => structure,
    };
    let structure = &effects::apply_structure(structure, &model.effects)?;
    let stories: Vec<usize> = model.substructures().iter().map(|s| s.story).collect();
    // The force's age at the start of the numerical step: a plant read
    // at the end of the step (the CSI plant's) answers trial k with the
    // force at k + 1.
    let force_delay = model.run.force_delay_steps + usize::from(csi.is_some());
    Ok(NumericalSubstructure::coupled(
        structure,
        dt,
        effects::appendages(&model.effects),
        &stories,
    )?
    .with_explicit_forces(structure, &model.effects)?
    .with_force_delay(force_delay))
}

/// The tracking compensator of substructure `sub`, designed on its
/// nominal actuator model (the first substructure's: the model file's
/// design plant, a `csi` plant's x/u included).
pub fn tracking(model: &ModelFile, sub: &Substructure) -> Result<Tracking> {
    let plant = match sub.index {
        1 => model.design_plant()?,
        _ => sub.actuator_model()?,
    };
    Tracking::new(
        sub.tracking.unwrap_or(&TrackingSpec::NONE),
        &Design {
            dt: 1.0 / model.run.rate_hz,
            plant: plant.as_ref(),
            daq: sub.daq,
            limits: sub.limits.as_ref(),
        },
    )
}

/// The simulated plant of substructure `sub` with its interlocks: its
/// actuator moving its damper (the plant effects on the first one), or the
/// `csi` plant with the linear specimen.
pub fn plant(model: &ModelFile, sub: &Substructure) -> Result<Interlocked<SimPlant>> {
    let plant = sim_plant(model, sub, &BTreeMap::new(), "")?;
    Interlocked::new(plant, sub.limits, 1.0 / model.run.rate_hz)
}

/// The specimen's damper (`None` for the `csi` plant's linear specimen)
/// and the linear specimen, each parameter named in `factors` multiplied.
fn specimens(
    model: &ModelFile,
    sub: &Substructure,
    factors: &BTreeMap<String, f64>,
    field: &str,
) -> Result<(Option<DamperModel>, Option<LinearSpecimen>)> {
    let first = sub.index == 1;
    if let Some((_, s)) = if first { model.csi_plant()? } else { None } {
        return Ok((None, Some(scaled(&s, factors, field, "linear specimen")?)));
    }
    let u0 = if sub.has_damper() {
        initial_voltage(model)
    } else {
        0.0
    };
    let effects: &[Effect] = if first { &model.effects } else { &[] };
    let damper = match damper_of(sub, effects, u0)? {
        Some(DamperModel::Spencer(d)) => Some(DamperModel::Spencer(Spencer::new(
            scaled(&d.params, factors, field, "Spencer damper")?,
            sub.damper.substeps,
            u0,
        )?)),
        Some(DamperModel::Viscous(v)) => Some(DamperModel::Viscous(Viscous {
            params: scaled(&v.params, factors, field, "viscous damper")?,
            u: u0,
        })),
        None => None,
    };
    Ok((damper, None))
}

/// The simulated plant of `sub`, its specimen's parameters scaled by
/// `factors` ([`specimens`]).
fn sim_plant(
    model: &ModelFile,
    sub: &Substructure,
    factors: &BTreeMap<String, f64>,
    field: &str,
) -> Result<SimPlant> {
    let dt = 1.0 / model.run.rate_hz;
    let first = sub.index == 1;
    let csi = if first { model.csi_plant()? } else { None };
    let (damper, specimen) = specimens(model, sub, factors, field)?;
    let effects: &[Effect] = if first { &model.effects } else { &[] };
    let (mut actuator, own_delay_s) = match (&csi, sub.actuator) {
        (Some(_), _) | (None, None) => (None, 0.0),
        (None, Some(a)) => (a.transfer_function(&sub.field("actuator"))?, a.delay_s),
    };
    // The rig's own transport delay, and an actuator-dynamics effect's on
    // top (its transfer function, when it names one, replaces the model's).
    let mut lag = (own_delay_s > 0.0).then_some((own_delay_s, 1.0));
    for e in effects {
        if let Effect::ActuatorDynamics {
            delay_s,
            gain,
            transfer_function,
        } = e
        {
            if let Some(tf) = transfer_function {
                actuator = actuator::by_name(tf)?;
            }
            lag = Some((own_delay_s + *delay_s, *gain));
        }
    }
    if let (Some(tf), Some(a)) = (actuator.as_mut(), sub.actuator) {
        *tf = tf.perturbed(a.perturbation, a.perturbation_seed)?;
    }
    let mut plant = match (&csi, specimen) {
        (Some((p, _)), Some(s)) => SimPlant::csi(CsiPlant::new(p, &s, dt)?, sub.sensors, dt)?,
        _ => SimPlant::new(actuator.as_ref(), damper, sub.sensors, dt)?,
    };
    if let Some((delay, gain)) = lag {
        plant = plant.with_actuator_lag(delay, gain)?;
    }
    Ok(plant)
}

/// The model of substructure `sub` that the numerical site predicts the
/// specimen's force with across a long link: a twin of the physical
/// site, its tracking compensator and simulated plant without sensor
/// noise, with the specimen's force split into the parts that enter it
/// linearly (its damper with the model file's damper effects, or the
/// `csi` plant's linear specimen); each specimen parameter named in
/// `factors` multiplied by its factor (a deliberately wrong model, to
/// check that the coupling learns it). `field` names `factors` in
/// messages.
pub fn specimen_model(
    model: &ModelFile,
    sub: &Substructure,
    factors: &BTreeMap<String, f64>,
    field: &str,
) -> Result<SpecimenModel> {
    let dt = 1.0 / model.run.rate_hz;
    let parts = match specimens(model, sub, factors, field)? {
        (_, Some(s)) => SpecimenModel::linear(s, dt),
        (Some(d), None) => SpecimenModel::damper(d, dt),
        (None, None) => {
            return Err(Error::invalid(
                sub.field("damper.model"),
                "\"none\": this substructure has no specimen whose force the coupling could predict",
            ));
        }
    };
    let quiet = Substructure {
        sensors: None,
        ..*sub
    };
    Ok(SpecimenModel::twin(
        tracking(model, sub)?,
        sim_plant(model, &quiet, factors, field)?,
        parts,
        dt,
    ))
}

/// `params` with each parameter named in `factors` multiplied by its
/// factor; a name it does not have is an error naming `field`.
fn scaled<T: Serialize + DeserializeOwned>(
    params: &T,
    factors: &BTreeMap<String, f64>,
    field: &str,
    what: &str,
) -> Result<T> {
    let bad = |m: String| Error::invalid(field, m);
    let mut table = match toml::Value::try_from(params) {
        Ok(toml::Value::Table(t)) => t,
        _ => return Err(bad(format!("the {what}'s parameters are no table"))),
    };
    for (name, factor) in factors {
        if !(factor.is_finite() && *factor > 0.0) {
            return Err(bad(format!("{name}: a positive factor, got {factor}")));
        }
        match table.get_mut(name) {
            Some(toml::Value::Float(x)) => *x *= factor,
            _ => {
                let names: Vec<&str> = table.keys().map(String::as_str).collect();
                return Err(bad(format!(
                    "{name}: the {what} has no such parameter; it has {names:?}"
                )));
            }
        }
    }
    toml::Value::Table(table)
        .try_into()
        .map_err(|e| bad(format!("the {what}'s parameters after scaling: {e}")))
}

/// The damper of the model's first substructure, with its damper effects
/// (`damper_hysteresis`, `damper_voltage_lag`) applied; `None` for a bare
/// structure. `u0` is the initial (filtered) voltage.
pub fn damper_from_model(model: &ModelFile, u0: f64) -> Result<Option<DamperModel>> {
    let first = model.substructures()[0];
    damper_of(&first, &model.effects, u0)
}

/// The damper of `sub` with the damper effects of `effects` applied.
fn damper_of(sub: &Substructure, effects: &[Effect], u0: f64) -> Result<Option<DamperModel>> {
    let d = sub.damper;
    let mut damper = match (d.model.as_str(), d.parameters, d.viscous) {
        ("spencer", Some(p), _) => Some(DamperModel::Spencer(Spencer::new(p, d.substeps, u0)?)),
        ("viscous", _, Some(p)) => Some(DamperModel::Viscous(Viscous { params: p, u: u0 })),
        _ => None,
    };
    for e in effects {
        match e {
            Effect::DamperHysteresis { parameters } => {
                damper = Some(DamperModel::Spencer(Spencer::new(
                    *parameters,
                    d.substeps,
                    u0,
                )?));
            }
            Effect::DamperVoltageLag { eta } => match damper.as_mut() {
                Some(DamperModel::Spencer(s)) => s.params.eta = *eta,
                Some(DamperModel::Viscous(v)) => v.params.eta = *eta,
                None => {
                    return Err(crate::Error::invalid(
                        "damper_voltage_lag",
                        "the model has no damper (damper.model = \"none\")",
                    ));
                }
            },
            _ => {}
        }
    }
    Ok(damper)
}
