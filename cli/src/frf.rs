//! The frequency-domain side of `rths compare`, `rths diagnose` and `rths
//! synth --frf`: measured FRFs (a table or UFF dataset 58) against a model
//! or a structure file. The work is in `rths_validation::frf`; this reads
//! and writes the files.

use std::path::{Path, PathBuf};

use anyhow::Result;
use rths_app::{
    error::{bad_input, print_stdout},
    load,
};
use rths_models::{effects::Effect, structure::Structure};
use rths_validation::frf::{
    self, C64, FrfSet, Pair, Quantity, Reference,
    compare::{FrfComparison, band_of},
    diagnose::FrfDiagnosis,
    table::{ComplexForm, Stated},
};

use crate::{history, svg::Series};

/// How to read a measured FRF file.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct FrfArgs {
    /// FRF band "LO,HI" [Hz] the error and the fits use (default: every
    /// line above 0 Hz).
    #[arg(long, value_parser = parse_band)]
    pub band: Option<(f64, f64)>,
    /// The FRF kind when the file does not say: accelerance, mobility or
    /// receptance.
    #[arg(long)]
    pub kind: Option<String>,
    /// The unit of every FRF column when the file does not say, e.g.
    /// "g/N" (default SI: m/s^2/N, m/s/N, m/N).
    #[arg(long)]
    pub unit: Option<String>,
}

/// `LO,HI` [Hz], 0 ≤ LO < HI.
fn parse_band(s: &str) -> std::result::Result<(f64, f64), String> {
    let (lo, hi) = s.split_once(',').ok_or("expected LO,HI in Hz")?;
    let (lo, hi): (f64, f64) = (
        lo.trim().parse().map_err(|_| "LO is not a number")?,
        hi.trim().parse().map_err(|_| "HI is not a number")?,
    );
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo) {
        return Err("expected 0 ≤ LO < HI".into());
    }
    Ok((lo, hi))
}

/// Whether `path` holds FRFs: a `.uff`/`.unv` file, or a table whose
/// header has a column `f` and response/excitation columns (`a2/f1`).
pub fn is_frf(path: &Path) -> bool {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if matches!(ext.as_deref(), Some("uff" | "unv" | "uf")) {
        return true;
    }
    if ext.as_deref() != Some("csv") {
        return false;
    }
    let Ok(text) = std::fs::read_to_string(path) else {
        return false;
    };
    let Some(header) = text
        .lines()
        .find(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
    else {
        return false;
    };
    let cells: Vec<String> = header
        .split(',')
        .map(|c| c.trim().trim_matches('"').to_ascii_lowercase())
        .collect();
    cells.iter().any(|c| c == "f" || c.starts_with("f [")) && cells.iter().any(|c| c.contains('/'))
}

/// Reads a measured FRF file.
pub fn read(path: &Path, args: &FrfArgs) -> Result<FrfSet> {
    let source = path.display().to_string();
    let bytes =
        std::fs::read(path).map_err(|e| bad_input(format!("{source}: cannot read: {e}")))?;
    let is_uff = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "uff" | "unv" | "uf"));
    let set = if is_uff {
        frf::uff::read_uff(&bytes, &source)
    } else {
        let text =
            String::from_utf8(bytes).map_err(|_| bad_input(format!("{source}: not UTF-8 text")))?;
        frf::table::read_csv(
            &text,
            &source,
            &Stated {
                kind: args.kind.clone(),
                unit: args.unit.clone(),
            },
        )
    };
    set.map_err(bad_input)
}

/// A model or a structure file, as the FRF commands take it: its frame
/// and the effects to add.
pub struct Subject {
    pub path: PathBuf,
    pub name: String,
    pub frame: Structure,
    pub effects: Vec<Effect>,
}

/// Loads a model file (one with a `[structure]` table) or a structure file.
pub fn subject(path: &Path) -> Result<Subject> {
    if path.extension().is_none_or(|e| e != "toml") {
        return Err(bad_input(format!(
            "{}: against measured FRFs the model is a model or structure file (.toml)",
            path.display()
        )));
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("{}: cannot read: {e}", path.display())))?;
    let is_model = text
        .parse::<toml::Table>()
        .map(|t| t.contains_key("structure"))
        .unwrap_or(false);
    if is_model {
        let m = load::model(path)?;
        Ok(Subject {
            path: path.to_path_buf(),
            name: m.file.name.clone(),
            frame: m.structure,
            effects: m.file.effects,
        })
    } else {
        let (file, frame) = load::structure_file(path)?;
        Ok(Subject {
            path: path.to_path_buf(),
            name: file.name.clone(),
            frame,
            effects: file.effects,
        })
    }
}

fn check_floors(set: &FrfSet, s: &Subject) -> Result<()> {
    let n = s.frame.dofs();
    if set.floors() > n {
        return Err(bad_input(format!(
            "{}: the FRFs name floor {}, the structure of {} has floors 1…{n}",
            set.source,
            set.floors(),
            s.path.display()
        )));
    }
    Ok(())
}

fn comparison_table(c: &FrfComparison) -> String {
    use std::fmt::Write as _;
    let mut t = format!(
        "band {:.3}–{:.3} Hz, {} lines: RMS log-magnitude error {:.3} dB\n\npair      error [dB]\n",
        c.band_hz.0, c.band_hz.1, c.lines, c.band_rms_log_error_db
    );
    for (name, e) in &c.pairs {
        let _ = writeln!(t, "{name:<9} {e:10.3}");
    }
    let _ = writeln!(
        t,
        "\nmode  measured [Hz]  model [Hz]  error [%]  ζ measured [%]  ζ model [%]  peak model/measured  pair"
    );
    for (i, m) in c.modes.iter().enumerate() {
        let model = m.model_hz.map_or("-".to_string(), |f| format!("{f:.4}"));
        let err = m.model_hz.map_or("-".to_string(), |f| {
            format!("{:+.2}", 100.0 * (f / m.measured_hz - 1.0))
        });
        let zm = m
            .model_damping
            .map_or("-".to_string(), |z| format!("{:.3}", 100.0 * z));
        let _ = writeln!(
            t,
            "{:>4}  {:13.4}  {model:>10}  {err:>9}  {:14.3}  {zm:>11}  {:19.3}  {}",
            i + 1,
            m.measured_hz,
            100.0 * m.measured_damping,
            m.model_peak / m.measured_peak.max(1e-300),
            m.pair
        );
    }
    t
}

/// The JSON both commands write: `modes` and `band_rms_log_error_db`.
fn comparison_json(c: &FrfComparison) -> serde_json::Value {
    serde_json::json!({
        "band_hz": [c.band_hz.0, c.band_hz.1],
        "lines": c.lines,
        "band_rms_log_error_db": c.band_rms_log_error_db,
        "pairs": c.pairs.iter().map(|(n, e)| serde_json::json!({"pair": n, "rms_log_error_db": e})).collect::<Vec<_>>(),
        "modes": c.modes,
    })
}

/// Magnitude and phase of every pair: measured against each candidate,
/// under `card`.
fn write_report(
    dir: &Path,
    title: &str,
    card: &crate::report::Card,
    text: &[String],
    table: &str,
    set: &FrfSet,
    candidates: &[(&str, &[Vec<C64>])],
) -> Result<usize> {
    let mut figs = Vec::new();
    for (p, pair) in set.pairs.iter().enumerate() {
        let name = pair.name();
        let unit = match (pair.quantity, pair.reference) {
            (_, Reference::Ground) => format!("{}/(m/s²)", si(pair.quantity)),
            (q, Reference::Force(_)) => format!("{}/N", si(q)),
        };
        let curves = |f: &dyn Fn(C64) -> f64| -> Vec<Series> {
            let mut s = vec![Series {
                label: "measured".into(),
                x: set.f_hz.clone(),
                y: pair.h.iter().map(|h| f(*h)).collect(),
            }];
            s.extend(candidates.iter().map(|(label, m)| Series {
                label: label.to_string(),
                x: set.f_hz.clone(),
                y: m[p].iter().map(|h| f(*h)).collect(),
            }));
            s
        };
        let id = name.replace('/', "-per-");
        figs.push(
            crate::report::Figure::new(
                &format!("{id}-magnitude"),
                &format!("{name}: magnitude"),
                "f [Hz]",
                &format!("|{name}| [{unit}]"),
                curves(&|h| h.norm()),
                false,
            )
            .log_y(),
        );
        figs.push(crate::report::Figure::new(
            &format!("{id}-phase"),
            &format!("{name}: phase"),
            "f [Hz]",
            &format!("∠{name} [°]"),
            curves(&|h| h.arg().to_degrees()),
            false,
        ));
    }
    crate::report::write_page(dir, title, card, text, table, &figs)
}

/// The card of an FRF comparison: the files, the band and its error (in
/// dB, against `bound` when there is one), each mode's measured and model
/// frequency.
fn card(
    compared: [(&str, &Path); 2],
    c: &FrfComparison,
    bound: Option<f64>,
    verdict: Option<(String, String)>,
) -> crate::report::Card {
    use crate::report::Criterion;
    let mut criteria = vec![Criterion {
        name: "band RMS log-magnitude error [dB]".into(),
        values: vec![c.band_rms_log_error_db],
        bound,
    }];
    for (i, m) in c.modes.iter().enumerate() {
        criteria.push(Criterion {
            name: format!(
                "mode {}: measured {:.3} Hz, model [Hz]",
                i + 1,
                m.measured_hz
            ),
            values: vec![m.model_hz.unwrap_or(f64::NAN)],
            bound: None,
        });
    }
    crate::report::Card {
        compared: compared
            .iter()
            .map(|(r, p)| (r.to_string(), p.display().to_string()))
            .chain([(
                "band".to_string(),
                format!(
                    "{:.2}–{:.2} Hz, {} lines",
                    c.band_hz.0, c.band_hz.1, c.lines
                ),
            )])
            .collect(),
        columns: vec!["value".into()],
        unit: "dB".into(),
        bounds_from: if bound.is_some() {
            crate::report::NOISE_FLOOR_BOUND.into()
        } else {
            String::new()
        },
        criteria,
        verdict,
    }
}

fn si(q: Quantity) -> &'static str {
    match q {
        Quantity::Acceleration => "m/s²",
        Quantity::Velocity => "m/s",
        Quantity::Displacement => "m",
    }
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(v)?)
        .map_err(|e| bad_input(format!("--json {}: {e}", path.display())))?;
    Ok(())
}

/// `rths compare FRF MODEL`: the model's FRFs of the measured pairs.
pub fn compare(
    reference: &Path,
    candidate: &Path,
    args: &FrfArgs,
    json: Option<&Path>,
    report: Option<&Path>,
) -> Result<()> {
    let set = read(reference, args)?;
    let s = subject(candidate)?;
    check_floors(&set, &s)?;
    let band = band_of(&set, args.band).map_err(bad_input)?;
    let c = frf::compare::compare(&set, &s.frame, &s.effects, band).map_err(bad_input)?;
    let table = comparison_table(&c);
    print_stdout(&format!(
        "rths compare: {} (measured FRFs) against {} ({})\n{table}",
        reference.display(),
        candidate.display(),
        s.name
    ));
    if let Some(p) = json {
        write_json(p, &comparison_json(&c))?;
    }
    if let Some(dir) = report {
        let n = write_report(
            dir,
            &format!(
                "rths compare: {} vs {}",
                reference.display(),
                candidate.display()
            ),
            &card(
                [("measured", reference), ("model", candidate)],
                &c,
                None,
                None,
            ),
            &[],
            &table,
            &set,
            &[("model", &c.model)],
        )?;
        print_stdout(&format!(
            "report: {} ({n} plots)\n",
            dir.join("index.html").display()
        ));
    }
    Ok(())
}

/// What `rths diagnose` on FRFs writes besides the print.
pub struct DiagnoseOutputs<'a> {
    pub json: Option<&'a Path>,
    pub report: Option<&'a Path>,
    pub apply: Option<&'a Path>,
    pub history: bool,
}

/// `rths diagnose FRF --model MODEL`.
pub fn diagnose(
    measured: &Path,
    model: &Path,
    args: &FrfArgs,
    only: &[String],
    out: DiagnoseOutputs,
) -> Result<()> {
    let set = read(measured, args)?;
    let s = subject(model)?;
    check_floors(&set, &s)?;
    let band = band_of(&set, args.band).map_err(bad_input)?;
    let d = frf::diagnose::diagnose(&set, &s.frame, &s.effects, band, only).map_err(bad_input)?;
    let table = print_diagnosis(&d, measured, model);
    if let Some(p) = out.json {
        let mut v = comparison_json(&d.nominal);
        v["baseline_error"] = serde_json::json!(d.baseline_error);
        v["noise_floor"] = serde_json::json!(d.noise_floor);
        v["verdict"] = serde_json::json!(d.verdict);
        v["candidates"] = serde_json::to_value(&d.candidates)?;
        v["explanation"] = serde_json::json!(d.explanation);
        v["mode"] = serde_json::json!(d.mode);
        if let Some(b) = &d.best {
            v["after"] = comparison_json(b);
        }
        write_json(p, &v)?;
    }
    if let Some(dir) = out.report {
        let mut candidates: Vec<(&str, &[Vec<C64>])> = vec![("nominal model", &d.nominal.model)];
        if let Some(b) = &d.best {
            candidates.push(("with the verdict", &b.model));
        }
        let n = write_report(
            dir,
            &format!(
                "rths diagnose: {} against {}",
                measured.display(),
                model.display()
            ),
            &card(
                [("measured", measured), ("model", model)],
                d.best.as_ref().unwrap_or(&d.nominal),
                Some(1.5 * d.noise_floor),
                Some((
                    d.verdict.clone(),
                    crate::report::next_step(
                        &d.verdict,
                        "none: the model explains the FRFs to within their own scatter; try a wider band or another test before adding an effect".into(),
                    ),
                )),
            ),
            &d.explanation,
            &table,
            &set,
            &candidates,
        )?;
        print_stdout(&format!(
            "report: {} ({n} plots)\n",
            dir.join("index.html").display()
        ));
    }
    if let Some(path) = out.apply {
        match d.candidates.iter().find(|c| c.effect == d.verdict) {
            Some(w) => {
                let note = format!(
                    "added by rths diagnose from {}: band RMS log-magnitude error {:.3} dB -> {:.3} dB",
                    measured.display(),
                    d.baseline_error,
                    w.error
                );
                let text = crate::apply::applied_model_text(model, path, &w.fitted, false, &note)?;
                std::fs::write(path, text)
                    .map_err(|e| bad_input(format!("--apply {}: {e}", path.display())))?;
                print_stdout(&format!("wrote {} (with {})\n", path.display(), w.effect));
            }
            None => print_stdout(&format!(
                "verdict none: {} not written (nothing to add)\n",
                path.display()
            )),
        }
    }
    if out.history {
        history::append_named(
            model,
            &s.name,
            s.effects.iter().map(|e| e.name().to_string()).collect(),
            history::Measurement {
                data: measured,
                command: "diagnose",
                error: d.baseline_error,
                unit: "dB",
                verdict: Some(&d.verdict),
            },
        )?;
    }
    Ok(())
}

fn print_diagnosis(d: &FrfDiagnosis, measured: &Path, model: &Path) -> String {
    use std::fmt::Write as _;
    let mut t = format!(
        "rths diagnose: {} against model {} (frf mode)\n",
        measured.display(),
        model.display()
    );
    for line in &d.explanation {
        let _ = writeln!(t, "- {line}");
    }
    let _ = writeln!(
        t,
        "\nrank  effect               error [dB]    ΔBIC  fitted parameters"
    );
    let _ = writeln!(
        t,
        "   -  (nominal model)     {:10.3}       -",
        d.baseline_error
    );
    for (i, c) in d.candidates.iter().enumerate() {
        let _ = writeln!(
            t,
            "{:>4}  {:<20} {:10.3} {:7.0}  {}",
            i + 1,
            c.effect,
            c.error,
            c.score,
            c.params
        );
    }
    let _ = writeln!(t, "\nverdict: {}", d.verdict);
    let table = comparison_table(&d.nominal);
    print_stdout(&format!("{t}\n{table}"));
    table
}

/// What `rths synth --frf` measures: the pairs, the lines, the noise.
pub struct SynthFrf<'a> {
    /// Pairs as `a2/f1,a3/ag,…`.
    pub pairs: &'a [String],
    pub df_hz: f64,
    pub f_max_hz: f64,
    /// Relative complex noise on each line (a fraction of |H|).
    pub noise: f64,
    pub seed: u64,
    pub form: Option<&'a str>,
}

/// The virtual lab's FRFs of `frame` with `effects`, written as a table
/// (`.csv`: re/im columns, or numpy's a+bj with form `numpy`) or a UFF
/// (`.uff`).
pub fn synth(frame: &Structure, effects: &[Effect], out: &Path, plan: &SynthFrf) -> Result<String> {
    if !(plan.df_hz.is_finite() && plan.df_hz > 0.0 && plan.f_max_hz > 8.0 * plan.df_hz) {
        return Err(bad_input(format!(
            "--df {} and --f-max {}: give a line spacing > 0 and at least 8 lines",
            plan.df_hz, plan.f_max_hz
        )));
    }
    let pairs: Vec<(Quantity, usize, Reference)> = plan
        .pairs
        .iter()
        .map(|p| frf::table::parse_pair(p, None, "--pairs"))
        .collect::<std::result::Result<_, _>>()
        .map_err(bad_input)?;
    let lines = (plan.f_max_hz / plan.df_hz).floor() as usize;
    let f: Vec<f64> = (1..=lines).map(|k| k as f64 * plan.df_hz).collect();
    let set = frf::virtual_test(
        frame,
        effects,
        &f,
        &pairs,
        plan.noise,
        plan.seed,
        &out.display().to_string(),
    )
    .map_err(|e| bad_input(format!("--pairs: {e}")))?;
    let is_uff = out
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "uff" | "unv"));
    let text = if is_uff {
        frf::uff::write_uff(&set, "rths synth --frf")
    } else {
        let form = match plan.form {
            None | Some("re-im") => ComplexForm::ReIm,
            Some("numpy") => ComplexForm::Numpy,
            Some(other) => {
                return Err(bad_input(format!(
                    "--complex {other:?}: expected re-im or numpy"
                )));
            }
        };
        frf::table::write_csv(&set, form)
    };
    std::fs::write(out, text).map_err(|e| bad_input(format!("--out {}: {e}", out.display())))?;
    Ok(format!(
        "{} FRFs ({}) on {lines} lines of {} Hz up to {} Hz, noise {} % of |H| (seed {})",
        set.pairs.len(),
        set.pairs
            .iter()
            .map(Pair::name)
            .collect::<Vec<_>>()
            .join(", "),
        plan.df_hz,
        plan.f_max_hz,
        100.0 * plan.noise,
        plan.seed
    ))
}
