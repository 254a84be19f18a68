//! `rths diagnose <measured> --model M`: which physical effect is the model
//! missing? The work is in `rths_validation::diagnose`; this
//! reads the files, prints the explanation, writes the JSON, the fitted
//! model (`--apply`) and the history ledger.

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
};

use anyhow::Result;
use rths_app::{
    error::{bad_input, print_stdout},
    load,
};
use rths_validation::{
    diagnose::{Diagnosis, Options, diagnose},
    measured::Measured,
};

use crate::{compare::read_table, history};

#[derive(clap::Args)]
pub struct Args {
    /// Measured record: a measurement table (.csv) or a run log (.mcap);
    /// or measured FRFs (a table with a column f and pairs like a2/f1, or
    /// a .uff).
    measured: PathBuf,
    /// The model to diagnose (against FRFs, a structure file will do).
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    frf: crate::frf::FrfArgs,
    /// Write the diagnosis as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write an HTML report with SVG plots (measured, nominal model, model
    /// with the winning effect) into this directory.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the model with the winning effect (fitted) added.
    #[arg(long)]
    apply: Option<PathBuf>,
    #[command(flatten)]
    post: crate::compare::PostProcessing,
    /// Only these candidate effects (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Do not append to the history ledger beside the model.
    #[arg(long)]
    no_history: bool,
}

/// A measurement table as the diagnosis reads it.
pub fn measured(path: &Path) -> Result<Measured> {
    let table = read_table(path)?;
    // read_table made the axis uniform (fitted if it was rounded).
    let fs = table.rate_hz().unwrap_or(f64::NAN);
    let channels: BTreeMap<String, Vec<f64>> = table
        .names
        .iter()
        .zip(&table.columns)
        .filter(|(n, _)| n.as_str() != "t")
        .map(|(n, c)| (n.clone(), c.clone()))
        .collect();
    Measured::new(fs, channels, &path.display().to_string()).map_err(bad_input)
}

fn print(d: &Diagnosis, args: &Args) {
    use std::fmt::Write as _;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "rths diagnose: {} against model {} ({} mode, {} model runs)",
        args.measured.display(),
        args.model.display(),
        d.mode,
        d.simulations
    );
    for line in &d.explanation {
        let _ = writeln!(t, "- {line}");
    }
    let _ = writeln!(
        t,
        "\nrank  effect               error [%]   ΔBIC  fitted parameters"
    );
    let _ = writeln!(
        t,
        "   -  (nominal model)     {:9.3}      -",
        d.baseline_error
    );
    for (i, c) in d.candidates.iter().enumerate() {
        let _ = writeln!(
            t,
            "{:>4}  {:<20} {:9.3} {:6.0}  {}",
            i + 1,
            c.effect,
            c.error,
            c.score,
            c.params
        );
    }
    let _ = writeln!(t, "verdict: {}", d.verdict);
    print_stdout(&t);
}

/// The summary card: the data and the model, the model's error as it is
/// and with the verdict's effect against the data's own scatter, the
/// verdict and the next step.
fn card(d: &Diagnosis, args: &Args) -> crate::report::Card {
    let bound = Some(1.5 * d.noise_floor);
    let mut criteria = vec![crate::report::Criterion {
        name: "error of the model as it is".into(),
        values: vec![d.baseline_error],
        bound,
    }];
    if let Some(c) = d.candidates.iter().find(|c| c.effect == d.verdict) {
        criteria.push(crate::report::Criterion {
            name: format!("error with {} ({})", c.effect, c.params),
            values: vec![c.error],
            bound,
        });
    }
    let next = crate::report::next_step(
        &d.verdict,
        format!(
            "none: the model explains the data to within its own scatter ({:.3} %); try another record or a wider band before adding an effect",
            d.noise_floor
        ),
    );
    crate::report::Card {
        compared: vec![
            ("measured".into(), args.measured.display().to_string()),
            ("model".into(), args.model.display().to_string()),
            (
                "search".into(),
                format!("{} mode, {} model runs", d.mode, d.simulations),
            ),
        ],
        columns: vec!["value".into()],
        unit: "%".into(),
        bounds_from: crate::report::NOISE_FLOOR_BOUND.into(),
        criteria,
        verdict: Some((d.verdict.clone(), next)),
    }
}

/// A channel: measured, nominal model, model with the winning effect.
type Columns<'a> = (&'a str, Vec<f64>, Vec<f64>, Option<Vec<f64>>);

fn report(dir: &Path, d: &Diagnosis, data: &Measured, opts: &Options, args: &Args) -> Result<()> {
    let filter = opts.filter(data.fs_hz).map_err(bad_input)?;
    let prep = |x: &[f64]| filter.as_ref().map_or(x.to_vec(), |f| f.filtfilt(x));
    let model_col = |runs: &[rths_models::sample::Sample], c: &str| -> Vec<f64> {
        prep(&runs.iter().filter_map(|s| s.channel(c)).collect::<Vec<_>>())
    };
    let names: Vec<&str> = if d.mode == "damper" {
        vec!["fd"]
    } else {
        data.floor_channels()
    };
    let winner_label = format!("with {}", d.verdict);
    let cols: Vec<Columns> = names
        .iter()
        .map(|c| {
            (
                *c,
                prep(data.get(c).unwrap_or_default()),
                model_col(&d.nominal, c),
                d.best.as_ref().map(|b| model_col(b, c)),
            )
        })
        .collect();
    let damper_cols = match (data.get("xd"), data.get("fd")) {
        (Some(x), Some(f)) => Some((
            (prep(x), prep(f)),
            (model_col(&d.nominal, "xd"), model_col(&d.nominal, "fd")),
        )),
        _ => None,
    };
    let mut damper = Vec::new();
    if let Some(((xm, fm), (xn, fnom))) = &damper_cols {
        damper.push(("measured", xm.as_slice(), fm.as_slice()));
        damper.push(("model", xn.as_slice(), fnom.as_slice()));
    }
    let v1: Vec<f64> = d.nominal.iter().map(|s| s.v[0]).collect();
    let mut table = String::from("rank  effect               error [%]   ΔBIC\n");
    table.push_str(&format!(
        "   -  (nominal model)     {:9.3}      -\n",
        d.baseline_error
    ));
    for (i, c) in d.candidates.iter().enumerate() {
        table.push_str(&format!(
            "{:>4}  {:<20} {:9.3} {:6.0}  {}\n",
            i + 1,
            c.effect,
            c.error,
            c.score,
            c.params
        ));
    }
    let plots = crate::report::write(
        dir,
        &crate::report::Report {
            title: &format!(
                "rths diagnose: {} against {}",
                args.measured.display(),
                args.model.display()
            ),
            reference_label: "measured",
            card: card(d, args),
            text: d.explanation.clone(),
            table,
            fs_hz: data.fs_hz,
            f_max_hz: args.post.f_max_hz(data.fs_hz),
            t0_s: 0.0,
            channels: cols
                .iter()
                .map(|(n, m, y, b)| {
                    let mut candidates = vec![("model", y.as_slice())];
                    if let Some(b) = b {
                        candidates.push((winner_label.as_str(), b.as_slice()));
                    }
                    crate::report::Channel {
                        name: n,
                        unit: crate::report::unit(n),
                        reference: m,
                        candidates,
                    }
                })
                .collect(),
            damper,
            velocity: (d.mode != "damper").then_some(v1.as_slice()),
        },
    )?;
    print_stdout(&format!(
        "report: {} ({plots} plots)\n",
        dir.join("index.html").display()
    ));
    Ok(())
}

pub fn run(args: &Args) -> Result<()> {
    for name in &args.only {
        if !rths_models::effects::NAMES.contains(&name.as_str()) {
            return Err(bad_input(format!(
                "--only {name}: unknown effect; expected {}",
                rths_models::effects::NAMES.join(", ")
            )));
        }
    }
    if crate::frf::is_frf(&args.measured) {
        return crate::frf::diagnose(
            &args.measured,
            &args.model,
            &args.frf,
            &args.only,
            crate::frf::DiagnoseOutputs {
                json: args.json.as_deref(),
                report: args.report.as_deref(),
                apply: args.apply.as_deref(),
                history: !args.no_history,
            },
        );
    }
    let model = load::model(&args.model)?;
    let data = measured(&args.measured)?;
    let opts = Options {
        lowpass: args.post.lowpass(),
        window_s: args.post.window,
        only: args.only.clone(),
    };
    let d = diagnose(&model.file, &model.structure, &data, &opts).map_err(|e| match e {
        rths_validation::Error::Run(m) => rths_app::fault(m),
        other => bad_input(other),
    })?;
    print(&d, args);
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&d)?)
            .map_err(|e| bad_input(format!("--json {}: {e}", p.display())))?;
    }
    if let Some(dir) = &args.report {
        report(dir, &d, &data, &opts, args)?;
    }
    if let Some(out) = &args.apply {
        match d.winner() {
            Some(w) => {
                let (effects, replace, error) = match &d.refined {
                    Some(r) => (r.fitted.clone(), true, r.error),
                    None => (vec![w.fitted.clone()], false, w.error),
                };
                let text = crate::apply::applied_model_text(
                    &args.model,
                    out,
                    &effects,
                    replace,
                    &format!(
                        "{} by rths diagnose from {}: error {:.3} % -> {:.3} %",
                        if replace {
                            "effects refitted with the new one"
                        } else {
                            "added"
                        },
                        args.measured.display(),
                        d.baseline_error,
                        error
                    ),
                )?;
                std::fs::write(out, text)
                    .map_err(|e| bad_input(format!("--apply {}: {e}", out.display())))?;
                print_stdout(&format!("wrote {} (with {})\n", out.display(), w.effect));
            }
            None => print_stdout(&format!(
                "verdict none: {} not written (nothing to add)\n",
                out.display()
            )),
        }
    }
    if !args.no_history {
        history::append(
            &args.model,
            &model.file,
            history::Measurement {
                data: &args.measured,
                command: "diagnose",
                error: d.baseline_error,
                unit: "%",
                verdict: Some(&d.verdict),
            },
        )?;
    }
    Ok(())
}
