//! The model's own effects refitted together with the winner: an effect
//! fitted alone absorbs part of one still missing.

use rths_models::{config::ModelFile, effects::Effect, structure::Structure};

use super::{
    Options,
    evaluator::Evaluator,
    report::{Refined, params_json},
};
use crate::{fit, measured::Measured};

/// Refits the model's own effects together with `winner` (Nelder–Mead on
/// all continuous parameters, each scaled by its value); returns them when
/// that beats `winner_error` [%].
pub(super) fn refine(
    model: &ModelFile,
    structure: &Structure,
    data: &Measured,
    opts: &Options,
    compared: &[&'static str],
    winner: &Effect,
    winner_error: f64,
) -> Option<Refined> {
    let mut list = model.effects.clone();
    if list.iter().all(|e| e.continuous().is_empty()) {
        return None;
    }
    list.push(winner.clone());
    let mut bare = model.clone();
    bare.effects.clear();
    let ev = Evaluator::new(&bare, structure, data, opts, compared.to_vec()).ok()?;
    let x0: Vec<f64> = list.iter().flat_map(|e| e.continuous()).collect();
    let scale: Vec<f64> = x0.iter().map(|v| v.abs().max(1e-6)).collect();
    let rebuild = |p: &[f64]| -> Option<Vec<Effect>> {
        let mut i = 0;
        list.iter()
            .map(|e| {
                let n = e.continuous().len();
                let v: Vec<f64> = (i..i + n).map(|j| p[j] * scale[j]).collect();
                i += n;
                let e = e.with_continuous(&v);
                e.validate("refine").ok().map(|_| e)
            })
            .collect()
    };
    let start = vec![1.0; x0.len()];
    let (p, _) = fit::nelder_mead(
        |p| rebuild(p).map_or(f64::INFINITY, |l| ev.eval(&l)),
        &start,
        &vec![0.05; x0.len()],
        40 * x0.len(),
    );
    let fitted = rebuild(&p)?;
    let y = ev.model_channels(&ev.sensed(&fitted)?);
    let error = ev.criteria_of(&y);
    (error < winner_error).then(|| Refined {
        error,
        effects: fitted
            .iter()
            .map(|e| serde_json::json!({"effect": e.name(), "params": params_json(e)}))
            .collect(),
        fitted,
    })
}
