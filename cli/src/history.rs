//! The history ledger: every `rths diagnose` (and `rths compare --model`)
//! appends one line — model hash, effects, data, error — to
//! `rths-history.jsonl` beside the model, and `rths history` shows the error
//! across model revisions: the "watch the error fall" view.

use std::{
    io::Write as _,
    path::{Path, PathBuf},
};

use anyhow::Result;
use rths_app::error::{bad_input, print_stdout};
use rths_models::config::ModelFile;
use serde::{Deserialize, Serialize};

pub const LEDGER: &str = "rths-history.jsonl";

#[derive(clap::Args)]
pub struct Args {
    /// A model file or a directory holding a ledger (default: .).
    #[arg(default_value = ".")]
    path: PathBuf,
    /// Write the error across revisions as an SVG plot.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the entries as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Entry {
    pub unix_time_s: u64,
    pub command: String,
    pub model: String,
    pub model_name: String,
    /// FNV-1a 64 of the model file's bytes: a revision identifier.
    pub model_hash: String,
    pub effects: Vec<String>,
    pub data: String,
    pub data_hash: String,
    /// Criteria-average error [%], or an FRF set's band RMS log-magnitude
    /// error [dB] (`unit`).
    pub error: f64,
    #[serde(default)]
    pub verdict: Option<String>,
    /// The error's unit: `%` (absent in older ledgers) or `dB`.
    #[serde(default = "percent")]
    pub unit: String,
}

fn percent() -> String {
    "%".into()
}

fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn hash_file(p: &Path) -> String {
    std::fs::read(p).map_or_else(|_| "unreadable".into(), |b| fnv1a(&b))
}

/// What one command measured of a model against one data set.
pub struct Measurement<'a> {
    pub data: &'a Path,
    pub command: &'a str,
    pub error: f64,
    /// `%` or `dB`.
    pub unit: &'a str,
    pub verdict: Option<&'a str>,
}

/// Appends an entry to the ledger in the model's directory.
pub fn append(model_path: &Path, model: &ModelFile, m: Measurement) -> Result<()> {
    let effects = model.effects.iter().map(|e| e.name().to_string()).collect();
    append_named(model_path, &model.name, effects, m)
}

/// [`append`] for a model known by its name and effects' names (a
/// structure file).
pub fn append_named(
    model_path: &Path,
    name: &str,
    effects: Vec<String>,
    m: Measurement,
) -> Result<()> {
    let dir = model_path.parent().unwrap_or(Path::new("."));
    let ledger = dir.join(LEDGER);
    let e = Entry {
        unix_time_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        command: m.command.into(),
        model: model_path.display().to_string(),
        model_name: name.to_string(),
        model_hash: hash_file(model_path),
        effects,
        data: std::path::absolute(m.data)
            .unwrap_or_else(|_| m.data.to_path_buf())
            .display()
            .to_string(),
        data_hash: hash_file(m.data),
        error: m.error,
        verdict: m.verdict.map(str::to_string),
        unit: m.unit.to_string(),
    };
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&ledger)
        .map_err(|err| bad_input(format!("{}: cannot append: {err}", ledger.display())))?;
    writeln!(f, "{}", serde_json::to_string(&e)?)?;
    Ok(())
}

/// Reads a ledger; a malformed line is an error naming it.
pub fn read(ledger: &Path) -> Result<Vec<Entry>> {
    let text = std::fs::read_to_string(ledger)
        .map_err(|e| bad_input(format!("{}: cannot read: {e}", ledger.display())))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| bad_input(format!("{}:{}: {e}", ledger.display(), i + 1)))
        })
        .collect()
}

/// Revisions per data set: (data, the error's unit, [(model hash, model,
/// effects, latest error)]) in order of first appearance.
pub type Revisions = Vec<(String, String, Vec<(String, String, Vec<String>, f64)>)>;

pub fn revisions(entries: &[Entry]) -> Revisions {
    let mut out: Revisions = Vec::new();
    for e in entries {
        let key = format!("{} ({})", e.data, &e.data_hash[..8.min(e.data_hash.len())]);
        let i = match out.iter().position(|(d, _, _)| *d == key) {
            Some(i) => i,
            None => {
                out.push((key, e.unit.clone(), Vec::new()));
                out.len() - 1
            }
        };
        let revs = &mut out[i].2;
        match revs.iter_mut().find(|r| r.0 == e.model_hash) {
            Some(r) => r.3 = e.error,
            None => revs.push((
                e.model_hash.clone(),
                e.model.clone(),
                e.effects.clone(),
                e.error,
            )),
        }
    }
    out
}

pub fn run(args: &Args) -> Result<()> {
    let dir = if args.path.is_dir() {
        args.path.clone()
    } else {
        args.path.parent().unwrap_or(Path::new(".")).to_path_buf()
    };
    let ledger = dir.join(LEDGER);
    let entries = read(&ledger)?;
    if args.json {
        print_stdout(&format!("{}\n", serde_json::to_string_pretty(&entries)?));
        return Ok(());
    }
    use std::fmt::Write as _;
    let revs = revisions(&entries);
    let mut t = format!(
        "rths history: {} ({} entries)\n",
        ledger.display(),
        entries.len()
    );
    for (data, unit, list) in &revs {
        let _ = writeln!(t, "\ndata {data}");
        let _ = writeln!(
            t,
            "rev  {:<9}  change    model (effects)",
            format!("error [{unit}]")
        );
        let mut prev: Option<f64> = None;
        for (i, (hash, model, effects, err)) in list.iter().enumerate() {
            let change = prev.map_or("".to_string(), |p| format!("{:+.2}", err - p));
            let _ = writeln!(
                t,
                "{:>3}  {:9.3}  {:>7}   {} [{}] ({})",
                i + 1,
                err,
                change,
                model,
                &hash[..8.min(hash.len())],
                if effects.is_empty() {
                    "nominal".to_string()
                } else {
                    effects.join(", ")
                }
            );
            prev = Some(*err);
        }
    }
    print_stdout(&t);
    if let Some(p) = &args.plot {
        let series: Vec<crate::svg::Series> = revs
            .iter()
            .map(|(data, _, list)| crate::svg::Series {
                label: data.clone(),
                x: (1..=list.len()).map(|i| i as f64).collect(),
                y: list.iter().map(|r| r.3).collect(),
            })
            .collect();
        let svg = crate::svg::line_plot(
            "Error across model revisions",
            "revision",
            &match revs.first().map(|r| r.1.as_str()) {
                Some("dB") => "band RMS log-magnitude error [dB]".to_string(),
                _ => "criteria-average error [%]".to_string(),
            },
            &series,
            true,
        );
        std::fs::write(p, svg).map_err(|e| bad_input(format!("--plot {}: {e}", p.display())))?;
    }
    Ok(())
}
