//! `rths log info|export|recover`: reading run logs
//! ([`rths_recording::runlog`]).

use std::path::{Path, PathBuf};

use anyhow::Result;
use rths_app::error::{bad_input, print_stdout};
use rths_recording::{
    mat,
    runlog::{self, RunLog, analysis::tick_lateness, reader::seq_gaps},
    table::{CsvWriter, Table},
};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Topics, message counts, sequence gaps and duration; for a realtime run,
    /// each topic's publish lateness against its tick.
    Info { mcap: PathBuf },
    /// Export the measurement-table columns (t, ag, x1..xn, v1..vn, a1..an, fd, xd, v_cmd).
    Export {
        mcap: PathBuf,
        /// Write CSV (the same as `--format csv`).
        #[arg(long, conflicts_with = "format")]
        csv: bool,
        /// csv, or mat: a MATLAB MAT-file (Level 5), one N×1 variable per
        /// column and the struct `rths` with the run's metadata (needs --out).
        #[arg(long, value_enum)]
        format: Option<Format>,
        /// Output file (default: standard output; a .mat name means --format mat).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Read what a crashed logger left (no summary, cut chunk) and write a
    /// complete MCAP with every message that can be read.
    Recover {
        mcap: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
}

/// What `rths log export` writes.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Csv,
    Mat,
}

/// Reads a run log; a file that is not one is bad input naming it.
pub fn read(bytes: &[u8], source: &str) -> Result<RunLog> {
    runlog::read(bytes, source).map_err(bad_input)
}

/// The measurement table of a run log (a cut log is refused: bad input).
pub fn table(log: &RunLog, source: &str) -> Result<Table> {
    log.table(source).map_err(bad_input)
}

fn load(path: &Path) -> Result<(Vec<u8>, String)> {
    let source = path.display().to_string();
    let bytes =
        std::fs::read(path).map_err(|e| bad_input(format!("{source}: cannot read: {e}")))?;
    Ok((bytes, source))
}

pub fn run(cmd: &Command) -> Result<()> {
    use std::fmt::Write as _;
    match cmd {
        Command::Info { mcap } => {
            let (bytes, source) = load(mcap)?;
            let log = read(&bytes, &source)?;
            let mut t = String::new();
            let _ = writeln!(
                t,
                "{source}: {} channels{}",
                log.channels.len(),
                if log.complete {
                    ""
                } else {
                    " (file ends early: run `rths log recover`)"
                }
            );
            if let Some(p) = &log.problem {
                let _ = writeln!(t, "  stopped reading at: {p}");
            }
            let _ = writeln!(
                t,
                "{:<40} {:>9} {:>6} {:>10}",
                "topic", "messages", "gaps", "duration s"
            );
            for (k, c) in &log.channels {
                let _ = writeln!(
                    t,
                    "{k:<40} {:>9} {:>6} {:>10.3}",
                    c.messages.len(),
                    seq_gaps(k, c).map_or("-".to_string(), |g| g.to_string()),
                    (c.last_ns - c.first_ns) as f64 * 1e-9
                );
            }
            for p in tick_lateness(&log) {
                let _ = writeln!(t, "{p}");
            }
            print_stdout(&t);
            if log.complete {
                Ok(())
            } else {
                Err(bad_input(log.truncated(&source)))
            }
        }
        Command::Export {
            mcap,
            csv,
            format,
            out,
        } => {
            let by_name = out
                .as_ref()
                .is_some_and(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("mat")));
            let format = match (format, csv) {
                (Some(f), _) => *f,
                (None, true) => Format::Csv,
                (None, false) if by_name => Format::Mat,
                (None, false) => Format::Csv,
            };
            if format == Format::Mat && out.is_none() {
                return Err(bad_input(
                    "--format mat writes a binary file: give it --out FILE.mat",
                ));
            }
            let (bytes, source) = load(mcap)?;
            let log = read(&bytes, &source)?;
            let table = table(&log, &source)?;
            let bytes = match format {
                Format::Csv => {
                    let names: Vec<&str> = table.names.iter().map(String::as_str).collect();
                    let mut w = CsvWriter::new(Vec::new(), &names)?;
                    for i in 0..table.rows() {
                        let row: Vec<f64> = table.columns.iter().map(|c| c[i]).collect();
                        w.write_row(&row)?;
                    }
                    w.finish()?
                }
                Format::Mat => {
                    mat::write(Vec::new(), &table, &export_metadata(&log, &table, &source))
                        .map_err(bad_input)?
                }
            };
            match out {
                Some(p) => std::fs::write(p, bytes)
                    .map_err(|e| bad_input(format!("--out {}: {e}", p.display())))?,
                None => print_stdout(&String::from_utf8_lossy(&bytes)),
            }
            Ok(())
        }
        Command::Recover { mcap, out } => {
            let (bytes, source) = load(mcap)?;
            let file = std::fs::File::create(out)
                .map_err(|e| bad_input(format!("--out {}: {e}", out.display())))?;
            let (n, mut w) =
                runlog::reader::recover(&bytes, &source, std::io::BufWriter::new(file))
                    .map_err(bad_input)?;
            std::io::Write::flush(&mut w)?;
            print_stdout(&format!(
                "recovered {n} messages from {source} into {}\n",
                out.display()
            ));
            Ok(())
        }
    }
}

/// A run log's metadata for its MAT export: the run, its source file and
/// the rate of its table.
fn export_metadata(log: &RunLog, table: &Table, source: &str) -> Vec<(String, mat::Meta)> {
    let mut fields = std::collections::BTreeMap::new();
    if let Some(run) = (log.channels.keys().next()).and_then(|k| k.split('/').nth(1)) {
        fields.insert("run".to_string(), run.to_string());
    }
    fields.insert("source".into(), source.into());
    fields.insert(
        "exported_by".into(),
        concat!("rths ", env!("CARGO_PKG_VERSION")).into(),
    );
    mat::metadata(&table.names, table.rate_hz().unwrap_or(f64::NAN), &fields)
}
