//! `rths simulate`: the in-process run of a model file.

use std::{
    collections::BTreeMap,
    fs::File,
    io::{BufWriter, Write},
    path::{Path, PathBuf},
    time::Instant,
};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rths_models::sample::Sample;
use rths_nodes::sim::Simulation;
use rths_recording::{
    mat,
    table::{CsvWriter, McapTableWriter, SIMULATE_TOPIC, Table},
};

use rths_app::{bad_input, fault, load};

#[derive(clap::Args)]
pub struct Args {
    /// Model file (e.g. configs/models/shake-table-sa.toml).
    #[arg(long)]
    model: PathBuf,
    /// Ground motion: elcentro, kobe, morgan-hill, or an AT2 / two-column file.
    /// Overrides the model's record; a named record takes the seed's scale
    /// (El Centro 0.5, Kobe 0.35, Morgan Hill 1.0) unless --scale is given.
    #[arg(long)]
    record: Option<String>,
    /// Amplitude factor applied to the record.
    #[arg(long)]
    scale: Option<f64>,
    /// Acceleration unit of a two-column --record file: g, m/s^2 or cm/s^2.
    #[arg(long)]
    units: Option<String>,
    /// Run length [s] (default: the model's run.duration_s, else the record's).
    /// Past the record's end the ground is at rest (free vibration).
    #[arg(long)]
    duration: Option<f64>,
    /// Output table: .csv, .mcap or .mat (MATLAB). Columns t, ag, x1..x3, v1..v3, a1..a3, fd, xd, v_cmd.
    #[arg(long)]
    out: Option<PathBuf>,
}

enum Sink {
    Csv(CsvWriter<BufWriter<File>>),
    Mcap(Box<McapTableWriter<BufWriter<File>>>),
    /// A MAT-file is written whole at the end: the rows are kept.
    Mat {
        out: BufWriter<File>,
        table: Table,
        metadata: BTreeMap<String, String>,
    },
}

impl Sink {
    fn write(&mut self, values: &[f64]) -> Result<()> {
        match self {
            Sink::Csv(w) => w.write_row(values)?,
            Sink::Mcap(w) => w.write_row(values)?,
            Sink::Mat { table, .. } => {
                for (c, v) in table.columns.iter_mut().zip(values) {
                    c.push(*v);
                }
            }
        }
        Ok(())
    }
    fn finish(self) -> Result<()> {
        let mut f = match self {
            Sink::Csv(w) => w.finish()?,
            Sink::Mcap(w) => w.finish()?,
            Sink::Mat {
                out,
                table,
                metadata,
            } => {
                let fs = metadata
                    .get("rate_hz")
                    .and_then(|r| r.parse().ok())
                    .unwrap_or(f64::NAN);
                let meta = mat::metadata(&table.names, fs, &metadata);
                mat::write(out, &table, &meta)?
            }
        };
        f.flush()?;
        Ok(())
    }
}

/// The output file is written under a `.partial` name and renamed when
/// complete, so an interrupted run never leaves a table that looks finished.
fn open_sink(
    out: &Path,
    columns: &[&str],
    metadata: BTreeMap<String, String>,
) -> Result<(Sink, PathBuf)> {
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let mut partial = out.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let open = || {
        File::create(&partial)
            .map(BufWriter::new)
            .map_err(|e| bad_input(format!("--out {}: cannot create: {e}", out.display())))
    };
    let sink = match ext.as_deref() {
        Some("csv") => Sink::Csv(CsvWriter::new(open()?, columns)?),
        Some("mcap") => Sink::Mcap(Box::new(McapTableWriter::new(
            open()?,
            SIMULATE_TOPIC,
            columns,
            metadata,
        )?)),
        Some("mat") => Sink::Mat {
            out: open()?,
            table: Table {
                names: columns.iter().map(|c| c.to_string()).collect(),
                columns: vec![Vec::new(); columns.len()],
            },
            metadata,
        },
        _ => {
            return Err(bad_input(format!(
                "--out {}: unknown output format; expected a .csv, .mcap or .mat file name",
                out.display()
            )));
        }
    };
    Ok((sink, partial))
}

/// Peak |value| and sum of squares of every column, row by row, so a run
/// without measurement-chain effects needs no buffer of its rows.
struct Stats {
    names: Vec<String>,
    peak: Vec<f64>,
    squares: Vec<f64>,
    rows: usize,
}

impl Stats {
    fn new(names: Vec<String>) -> Self {
        let n = names.len();
        Self {
            names,
            peak: vec![0.0; n],
            squares: vec![0.0; n],
            rows: 0,
        }
    }

    fn add(&mut self, values: &[f64]) {
        for ((p, q), v) in self.peak.iter_mut().zip(&mut self.squares).zip(values) {
            *p = p.max(v.abs());
            *q += v * v;
        }
        self.rows += 1;
    }

    /// Peak and RMS of column `name`.
    fn peak_rms(&self, name: &str) -> (f64, f64) {
        let j = self.names.iter().position(|c| c == name).unwrap_or(0);
        (
            self.peak[j],
            (self.squares[j] / self.rows.max(1) as f64).sqrt(),
        )
    }
}

/// The excitation of a run: the model's record or `record`, scaled, at
/// `rate` Hz, `duration` s long (the record's length when `None`; zeros past
/// its end).
pub struct Excitation {
    pub record: rths_models::ground_motion::Record,
    pub scale: Option<f64>,
    pub ground: Vec<f64>,
}

pub fn excitation(
    model: &load::Model,
    record: Option<&str>,
    scale: Option<f64>,
    units: Option<&str>,
    rate: f64,
    duration: Option<f64>,
) -> Result<Excitation> {
    let gm = &model.file.ground_motion;
    let (record_name, scale, target) = match record {
        Some(r) => {
            let seed = rths_models::ground_motion::known(r).map(|k| k.seed_scale);
            (r, scale.or(seed), None)
        }
        None => (
            gm.record.as_str(),
            scale.or(gm.scale),
            if scale.is_some() {
                None
            } else {
                gm.target_pga_g
            },
        ),
    };
    let record = load::record(
        &load::RecordRequest {
            record: record_name,
            units: units.or(gm.units.as_deref()),
            scale,
            target_pga_g: target,
            baseline_correction: gm.baseline_correction,
            pad_s: gm.pad_s,
        },
        &model.path,
        rate,
    )?;
    let duration = duration.or(model.file.run.duration_s);
    if let Some(d) = duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(bad_input(format!(
            "--duration: must be a positive time in s, got {d}"
        )));
    }
    let steps = match duration {
        Some(d) => (d * rate).round() as usize + 1,
        None => record.accel.len(),
    };
    let mut ground = record.accel.clone();
    ground.resize(steps, 0.0);
    Ok(Excitation {
        record,
        scale,
        ground,
    })
}

pub fn run(args: &Args) -> Result<()> {
    let model = load::model(&args.model)?;
    let rate = model.file.run.rate_hz;
    let Excitation {
        record,
        scale,
        ground,
    } = excitation(
        &model,
        args.record.as_deref(),
        args.scale,
        args.units.as_deref(),
        rate,
        args.duration,
    )?;
    let steps = ground.len();

    let mut sim = Simulation::from_model(&model.file, &model.structure, ground)
        .map_err(|e| e.context(model.path.display().to_string()))?;

    let columns = Sample::columns(sim.floors(), sim.substructures());
    let metadata = BTreeMap::from([
        ("model".to_string(), model.path.display().to_string()),
        ("model_name".to_string(), model.file.name.clone()),
        ("record".to_string(), record.name.clone()),
        ("rate_hz".to_string(), rate.to_string()),
        (
            "scale".to_string(),
            scale.map_or("1".into(), |s| s.to_string()),
        ),
    ]);
    let mut sink = match &args.out {
        Some(out) => Some(open_sink(
            out,
            &columns.iter().map(String::as_str).collect::<Vec<_>>(),
            metadata,
        )?),
        None => None,
    };

    let bar = ProgressBar::new(steps as u64).with_style(
        ProgressStyle::with_template("{spinner} simulating {bar:40} {pos}/{len} steps ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    // Measurement-chain effects need the whole run (a time offset may shift
    // responses earlier): buffer, apply, then write. Without them each row
    // is written and counted as it comes.
    let sensors = rths_models::effects::sensor_effects(&model.file.effects);
    let mut samples: Vec<Sample> = Vec::with_capacity(if sensors.is_empty() { 0 } else { steps });
    let mut stats = Stats::new(columns.clone());
    let mut stepped = 0;
    let started = Instant::now();
    let mut write_error = None;
    let mut tripped = None;
    // One row buffer for the whole run.
    let mut values = Vec::with_capacity(columns.len());
    for k in 0..steps {
        let s = match sim.step() {
            Ok(s) => s,
            Err(e) => {
                tripped = Some(format!("{e} at t = {:.4} s", k as f64 / rate));
                break;
            }
        };
        s.values_into(&mut values);
        if values.iter().any(|v| !v.is_finite()) {
            return Err(fault(format!(
                "the simulation diverged at t = {:.4} s (non-finite response); nothing was written as complete",
                s.t
            )));
        }
        stepped += 1;
        if !sensors.is_empty() {
            samples.push(*s);
        } else {
            stats.add(&values);
            if let Some((w, _)) = sink.as_mut()
                && write_error.is_none()
                && let Err(e) = w.write(&values)
            {
                write_error = Some(e);
            }
        }
        if k.is_multiple_of(10_000) {
            bar.set_position(k as u64);
        }
    }
    let elapsed = started.elapsed();
    bar.finish_and_clear();
    // The nodes' closing words: what a compensator learnt, a guard's
    // fallback.
    let outcome = match &tripped {
        Some(reason) => Err(rths_graph::Fault::new(reason.clone())),
        None => Ok(()),
    };
    let closing: Vec<String> = sim
        .finish(&outcome)
        .into_iter()
        .filter_map(|(name, detail)| Some(format!("{name}: {}", detail?)))
        .collect();
    if !sensors.is_empty() {
        rths_models::effects::apply_sensors(&sensors, 1.0 / rate, &mut samples)
            .map_err(|e| bad_input(format!("{}: {e}", model.path.display())))?;
        for s in &samples {
            stats.add(&s.values());
            if let Some((w, _)) = sink.as_mut()
                && write_error.is_none()
                && let Err(e) = w.write(&s.values())
            {
                write_error = Some(e);
            }
        }
    }
    if let Some(e) = write_error {
        return Err(e.context("writing the output table"));
    }
    if let Some(reason) = tripped {
        // Keep every sample before the trip, under the .partial name: the
        // table is not presented as a complete run.
        let kept = stepped;
        let where_ = match sink {
            Some((w, partial)) => {
                w.finish().context("finishing the partial table")?;
                format!(
                    "; the {kept} samples before it are in {}",
                    partial.display()
                )
            }
            None => String::new(),
        };
        return Err(fault(format!("run aborted by the {reason}{where_}")));
    }
    if let (Some((w, partial)), Some(out)) = (sink, &args.out) {
        w.finish().context("finishing the output table")?;
        std::fs::rename(&partial, out)
            .with_context(|| format!("renaming {} to {}", partial.display(), out.display()))?;
    }

    let sim_time = steps.saturating_sub(1) as f64 / rate;
    use std::fmt::Write as _;
    let mut text = String::new();
    let _ = writeln!(
        text,
        "rths simulate: {} ({}) on {} scaled {}, {} steps at {} Hz = {:.2} s simulated in {:.1} ms ({:.0}× real time)",
        model.file.name,
        model.path.display(),
        record.name,
        scale.map_or("1".to_string(), |s| format!("{s}")),
        steps,
        rate,
        sim_time,
        elapsed.as_secs_f64() * 1e3,
        sim_time / elapsed.as_secs_f64().max(1e-12),
    );
    let _ = writeln!(
        text,
        "floor  peak|x| [mm]  rms x [mm]  peak|a| [m/s²]  rms a [m/s²]"
    );
    for f in 1..=sim.floors() {
        let (xp, xr) = stats.peak_rms(&format!("x{f}"));
        let (ap, ar) = stats.peak_rms(&format!("a{f}"));
        let _ = writeln!(
            text,
            "{f:>5}  {:>13.3}  {:>10.3}  {:>14.3}  {:>12.3}",
            xp * 1e3,
            xr * 1e3,
            ap,
            ar
        );
    }
    let (fp, fr) = stats.peak_rms("fd");
    let (gp, _) = stats.peak_rms("ag");
    let _ = writeln!(
        text,
        "peak |ag| {gp:.3} m/s²; damper force peak {fp:.1} N, rms {fr:.1} N"
    );
    for line in &closing {
        let _ = writeln!(text, "{line}");
    }
    if let Some(out) = &args.out {
        let _ = writeln!(text, "wrote {}", out.display());
    }
    rths_app::error::print_stdout(&text);
    Ok(())
}
