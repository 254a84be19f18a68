//! Which subsystem causes the error: the structure driven by the measured
//! damper force, the damper model driven by the measured displacement and
//! command, and the model's damper command against the measured one.

use rths_analysis::criteria::rms;
use rths_models::{
    assembly::damper_from_model, config::ModelFile, effects, numerical::NumericalSubstructure,
    sample::Sample, structure::Structure,
};

use super::{evaluator::Evaluator, report::Attribution};
use crate::damper_fit::{command_of, damper_replay};

pub(super) fn attribute(
    ev: &Evaluator,
    model: &ModelFile,
    structure: &Structure,
    nominal: &[Sample],
    e0: f64,
) -> Attribution {
    let data = ev.data;
    let dt = ev.dt;
    let mut structure_error = None;
    if let Some(fd) = data.get("fd")
        && let Ok(s) = effects::apply_structure(structure, &model.effects)
        && let Ok(num) = NumericalSubstructure::new(&s, dt, effects::appendages(&model.effects))
        && let Ok(mut num) = num.with_explicit_forces(&s, &model.effects)
    {
        let mut samples: Vec<Sample> = fd
            .iter()
            .zip(&ev.ag)
            .map(|(&f, &g)| {
                let r = num.respond(&[f], g);
                Sample {
                    ag: g,
                    x: r.x,
                    v: r.v,
                    a: r.a,
                    fd: f,
                    ..Sample::default()
                }
            })
            .collect();
        if effects::apply_sensors(&ev.base_sensors, dt, &mut samples).is_ok() {
            structure_error = Some(ev.criteria_of(&ev.model_channels(&samples)));
        }
    }
    let mut damper_force_error = None;
    if let (Some(xd), Some(fd), Some(cmd)) =
        (data.get("xd"), data.get("fd"), command_of(model, data))
        && let Ok(Some(mut d)) = damper_from_model(model, cmd[0])
    {
        let kin = ev.damper_kinematics(xd);
        let f = damper_replay(&mut d, &kin, &cmd, dt);
        let (m, y) = (ev.prepare(fd), ev.prepare(&f));
        damper_force_error = Some(
            100.0 * rms(&m.iter().zip(&y).map(|(a, b)| a - b).collect::<Vec<_>>())
                / rms(&m).max(1e-300),
        );
    }
    // The model's damper command against the measured one.
    // (Root mean square, not about the mean: a constant offset counts.)
    let command_error = ev.data.get("v_cmd").map(|m| {
        let sq: f64 = m
            .iter()
            .zip(nominal)
            .map(|(a, s)| (s.v_cmd - a).powi(2))
            .sum();
        (sq / m.len().max(1) as f64).sqrt()
    });
    let mut statement = match (structure_error, damper_force_error) {
        (Some(s), Some(d)) if s.max(d) < 0.5 * e0 => format!(
            "Replays: the structure driven by the measured damper force is off by only {s:.2} % and the damper model driven by the measured displacement and command by only {d:.2} % in force, against {e0:.2} % for the coupled model: both subsystems are right, the error is in what couples them (the damper command or the actuator path)."
        ),
        (Some(s), Some(d)) => format!(
            "Replays: the structure driven by the measured damper force is off by {s:.2} %; the damper model driven by the measured displacement is off by {d:.2} % in force — the error is mainly in the {}.",
            if d > s {
                "damper (physical side)"
            } else {
                "structure or the sensors (numerical side)"
            }
        ),
        (Some(s), None) => {
            format!("Replay: the structure driven by the measured damper force is off by {s:.2} %.")
        }
        (None, Some(d)) => format!(
            "Replay: the damper model driven by the measured displacement is off by {d:.2} % in force."
        ),
        (None, None) => "No subsystem replay: the data has neither fd nor xd.".into(),
    };
    if let Some(c) = command_error
        && c > 0.05
    {
        statement.push_str(&format!(
            " The model's damper command differs from the measured v_cmd by {c:.3} V RMS: check the controller (kind, voltage, gains) before any effect."
        ));
    }
    Attribution {
        structure_error,
        damper_force_error,
        command_error_v: command_error,
        statement,
    }
}
