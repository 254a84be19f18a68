//! Building a run's parts from a model file: the numerical substructure,
//! each physical substructure's tracking compensator and plant with its
//! interlocks, and the damper controller, each with the effects of its
//! place applied. Every node kind builds its part here, so the graph and
//! the in-process simulation step the same objects.

use crate::{
    Result, actuator,
    config::{ControllerSection, ModelFile, Substructure},
    control::{ClippedOptimal, DamperController, LqgDesign, Passive},
    damper::{DamperModel, Spencer, Viscous},
    effects::{self, Effect},
    numerical::NumericalSubstructure,
    plant::{CsiPlant, Interlocked, SimPlant},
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
        sub.tracking.unwrap_or(&TrackingSpec::None),
        &Design {
            dt: 1.0 / model.run.rate_hz,
            plant: plant.as_ref(),
            daq: sub.daq,
        },
    )
}

/// The simulated plant of substructure `sub` with its interlocks: its
/// actuator moving its damper (the plant effects on the first one), or the
/// `csi` plant with the linear specimen.
pub fn plant(model: &ModelFile, sub: &Substructure) -> Result<Interlocked<SimPlant>> {
    let dt = 1.0 / model.run.rate_hz;
    let first = sub.index == 1;
    let csi = if first { model.csi_plant()? } else { None };
    let u0 = if sub.has_damper() {
        initial_voltage(model)
    } else {
        0.0
    };
    let effects: &[Effect] = if first { &model.effects } else { &[] };
    let damper = damper_of(sub, effects, u0)?;
    let mut name = match (&csi, sub.actuator) {
        (Some(_), _) | (None, None) => "none",
        (None, Some(a)) => a.model.as_str(),
    };
    let mut lag = None;
    for e in effects {
        if let Effect::ActuatorDynamics {
            delay_s,
            gain,
            transfer_function,
        } = e
        {
            if let Some(tf) = transfer_function {
                name = tf.as_str();
            }
            lag = Some((*delay_s, *gain));
        }
    }
    let mut actuator = actuator::by_name(name)?;
    if let (Some(tf), Some(a)) = (actuator.as_mut(), sub.actuator) {
        *tf = tf.perturbed(a.perturbation, a.perturbation_seed)?;
    }
    let mut plant = match &csi {
        Some((p, s)) => SimPlant::csi(CsiPlant::new(p, s, dt)?, sub.sensors, dt)?,
        None => SimPlant::new(actuator.as_ref(), damper, sub.sensors, dt)?,
    };
    if let Some((delay, gain)) = lag {
        plant = plant.with_actuator_lag(delay, gain)?;
    }
    Interlocked::new(plant, sub.limits, dt)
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
