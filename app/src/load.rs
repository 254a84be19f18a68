//! Reading model, structure and record files; every failure is bad input
//! (exit 2) naming the file and field.

use std::path::{Path, PathBuf};

use anyhow::Result;
use rths_models::{
    config::{ModelFile, StructureFile},
    ground_motion::{self, AccelUnit, Record},
    structure::Structure,
};

use crate::error::bad_input;

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("{}: cannot read: {e}", path.display())))
}

/// A model file with its structure loaded.
pub struct Model {
    pub path: PathBuf,
    pub file: ModelFile,
    pub structure: Structure,
}

pub fn model(path: &Path) -> Result<Model> {
    let source = path.display().to_string();
    let text = with_identified_models(path, read(path)?)?;
    let file = ModelFile::from_toml(&text, &source).map_err(bad_input)?;
    let structure = structure(&relative_to(path, &file.structure.file))?;
    Ok(Model {
        path: path.to_path_buf(),
        file,
        structure,
    })
}

/// The model file's text with each `model` that names a file (`*.toml`,
/// relative to the model file) replaced by that file's table:
/// - `[actuator] model` and `[tracking] model` (also under
///   `[[substructures]]`): the file's `[actuator]` transfer function
///   (`model = "transfer-function"`, `num`, `den`, `delay_s`), as `rths
///   identify actuator --out` writes it;
/// - `[damper] model`: the file's `[damper]` (its model and parameters),
///   as `rths identify damper --out` writes it.
fn with_identified_models(path: &Path, text: String) -> Result<String> {
    // A file that does not parse is reported by the model loader, with
    // its position.
    let Ok(mut doc) = text.parse::<toml::Table>() else {
        return Ok(text);
    };
    let mut changed = false;
    let mut resolve = |table: Option<&mut toml::Value>, field: String, from: &str| -> Result<()> {
        let Some(table) = table.and_then(toml::Value::as_table_mut) else {
            return Ok(());
        };
        let Some(file) = table
            .get("model")
            .and_then(toml::Value::as_str)
            .filter(|m| m.ends_with(".toml"))
            .map(str::to_string)
        else {
            return Ok(());
        };
        let named = relative_to(path, &file);
        let at =
            |m: String| bad_input(format!("{}: {field}.model = {file:?}: {m}", path.display()));
        let other = std::fs::read_to_string(&named)
            .map_err(|e| at(format!("cannot read {}: {e}", named.display())))?;
        let other: toml::Table = other
            .parse()
            .map_err(|e| at(format!("{}: {e}", named.display())))?;
        let identified = other
            .get(from)
            .and_then(toml::Value::as_table)
            .ok_or_else(|| {
                at(format!(
                    "{} has no [{from}] table (the file `rths identify {from} --out` writes)",
                    named.display()
                ))
            })?;
        let model = identified.get("model").and_then(toml::Value::as_str);
        // A compensator takes the actuator's transfer function only.
        let keys: Vec<&str> = if field.ends_with("tracking") {
            if model != Some("transfer-function") {
                return Err(at(format!(
                    "{}: its [actuator] must be model = \"transfer-function\" with num, den and delay_s",
                    named.display()
                )));
            }
            vec!["num", "den", "delay_s"]
        } else {
            identified
                .keys()
                .map(String::as_str)
                .filter(|k| *k != "model")
                .collect()
        };
        for key in keys {
            if table.contains_key(key) {
                return Err(at(format!(
                    "{field}.{key} is given beside it: the file holds the model"
                )));
            }
            if let Some(v) = identified.get(key) {
                table.insert(key.to_string(), v.clone());
            }
        }
        let model =
            model.ok_or_else(|| at(format!("{}: its [{from}] has no model", named.display())))?;
        table.insert("model".to_string(), model.into());
        changed = true;
        Ok(())
    };
    // Each section that may name a file, and the file's table it takes.
    const SECTIONS: [(&str, &str); 3] = [
        ("actuator", "actuator"),
        ("tracking", "actuator"),
        ("damper", "damper"),
    ];
    for (section, from) in SECTIONS {
        resolve(doc.get_mut(section), section.to_string(), from)?;
    }
    if let Some(subs) = doc
        .get_mut("substructures")
        .and_then(toml::Value::as_array_mut)
    {
        for (i, sub) in subs.iter_mut().enumerate() {
            for (section, from) in SECTIONS {
                resolve(
                    sub.get_mut(section),
                    format!("substructures[{i}].{section}"),
                    from,
                )?;
            }
        }
    }
    if !changed {
        return Ok(text);
    }
    toml::to_string(&doc).map_err(|e| bad_input(format!("{}: {e}", path.display())))
}

/// A structure file and its frame before the file's effects.
pub fn structure_file(path: &Path) -> Result<(StructureFile, Structure)> {
    let source = path.display().to_string();
    let file = StructureFile::from_toml(&read(path)?, &source).map_err(bad_input)?;
    let frame = file.frame(&source).map_err(bad_input)?;
    Ok((file, frame))
}

/// A structure file (`configs/structures/*.toml`).
pub fn structure(path: &Path) -> Result<Structure> {
    let source = path.display().to_string();
    StructureFile::from_toml(&read(path)?, &source)
        .and_then(|s| s.structure(&source))
        .map_err(bad_input)
}

fn relative_to(model: &Path, reference: &str) -> PathBuf {
    let p = Path::new(reference);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        model.parent().unwrap_or(Path::new(".")).join(p)
    }
}

/// How to obtain the run's ground acceleration.
pub struct RecordRequest<'a> {
    /// A known name or a file path.
    pub record: &'a str,
    /// Unit of a two-column file.
    pub units: Option<&'a str>,
    pub scale: Option<f64>,
    pub target_pga_g: Option<f64>,
    pub baseline_correction: bool,
    /// Zeros appended after the record [s] (its free vibration).
    pub pad_s: f64,
}

/// The directories searched for a named record that is not bundled:
/// `$RTHS_RECORDS`, `configs/records/` beside the model's `configs/`, and
/// `./configs/records`.
fn record_dirs(model: &Path) -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = std::env::var_os("RTHS_RECORDS") {
        dirs.push(PathBuf::from(d));
    }
    if let Some(configs) = model.parent().and_then(Path::parent) {
        dirs.push(configs.join("records"));
    }
    dirs.push(PathBuf::from("configs/records"));
    let mut unique: Vec<PathBuf> = Vec::new();
    for d in dirs {
        if !unique.iter().any(|u| u == &d) {
            unique.push(d);
        }
    }
    unique
}

/// Loads, scales, resamples to `rate_hz` and baseline-corrects a record.
pub fn record(req: &RecordRequest, model: &Path, rate_hz: f64) -> Result<Record> {
    let raw = match ground_motion::known(req.record) {
        Some(k) if k.download.is_none() => ground_motion::elcentro(),
        Some(k) => {
            let dirs = record_dirs(model);
            let found = dirs
                .iter()
                .flat_map(|d| ["AT2", "at2", "csv"].map(|ext| d.join(format!("{}.{ext}", k.name))))
                .find(|p| p.is_file());
            match found {
                Some(p) => record_file(&p, req.units)?,
                None => {
                    let where_ = dirs
                        .iter()
                        .map(|d| d.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ");
                    return Err(bad_input(format!(
                        "record {:?} ({}) is not bundled: download {} from the PEER NGA-West2 ground-motion database \
                         and save it as {}.AT2 in one of: {where_} (or pass --record <path to the AT2 file>)",
                        k.name,
                        k.description,
                        k.download.unwrap_or(""),
                        k.name
                    )));
                }
            }
        }
        None => {
            let p = relative_to(model, req.record);
            let p = if p.is_file() {
                p
            } else {
                PathBuf::from(req.record)
            };
            if !p.is_file() {
                let names: Vec<&str> = ground_motion::KNOWN_RECORDS
                    .iter()
                    .map(|k| k.name)
                    .collect();
                return Err(bad_input(format!(
                    "ground_motion.record: unknown record {:?}: expected one of {} or the path of an AT2 or two-column (t, a) file",
                    req.record,
                    names.join(", ")
                )));
            }
            record_file(&p, req.units)?
        }
    };
    let scaled = match (req.scale, req.target_pga_g) {
        (_, Some(pga)) => raw.scaled_to_pga(pga * ground_motion::G),
        (Some(s), None) => raw.scaled(s),
        (None, None) => Ok(raw),
    }
    .map_err(bad_input)?;
    let resampled = scaled.resampled(rate_hz).map_err(bad_input)?;
    let mut r = if req.baseline_correction {
        resampled.baseline_corrected()
    } else {
        resampled
    };
    r.accel.extend(std::iter::repeat_n(
        0.0,
        (req.pad_s * rate_hz).round() as usize,
    ));
    Ok(r)
}

fn record_file(path: &Path, units: Option<&str>) -> Result<Record> {
    let source = path.display().to_string();
    let text = read(path)?;
    let is_at2 = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("at2"));
    if is_at2 {
        return ground_motion::parse_at2(&text, &source).map_err(bad_input);
    }
    let units = units.ok_or_else(|| {
        bad_input(format!(
            "{source}: ground_motion.units is required for a two-column record (\"g\", \"m/s^2\" or \"cm/s^2\")"
        ))
    })?;
    let unit = AccelUnit::parse(units, "ground_motion.units").map_err(bad_input)?;
    ground_motion::parse_two_column(&text, &source, unit).map_err(bad_input)
}

/// The record a model file names, with its scale, at the model's rate.
pub fn model_record(m: &Model) -> Result<Record> {
    let gm = &m.file.ground_motion;
    record(
        &RecordRequest {
            record: &gm.record,
            units: gm.units.as_deref(),
            scale: gm.scale,
            target_pga_g: gm.target_pga_g,
            baseline_correction: gm.baseline_correction,
            pad_s: gm.pad_s,
        },
        &m.path,
        m.file.run.rate_hz,
    )
}

/// Steps of a run: `duration_s` (launch file, else model file) at the
/// model's rate, else the whole record.
pub fn run_steps(m: &Model, record: &Record, launch_duration_s: Option<f64>) -> u64 {
    match launch_duration_s.or(m.file.run.duration_s) {
        Some(d) => (d * m.file.run.rate_hz).round() as u64 + 1,
        None => record.accel.len() as u64,
    }
}
