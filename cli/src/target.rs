//! `rths target <launch.toml>`: an emulator of the lab's real-time target
//! a plant node of the launch file faces (`backend = "udp"`, its
//! `[target]`), on its own host and clock ([`rths_lab_target::emulator`]).

use std::{fs::File, io::BufWriter, path::PathBuf};

use anyhow::Result;
use rths_app::{Launch, bad_input, error::print_stdout, load};
use rths_graph::{BackendConfig, NodeSpec};
use rths_lab_target::{
    backend::{self, UDP},
    emulator::{self, Faults, Options},
};
use rths_models::assembly;

use crate::launch::CliMode;

#[derive(clap::Args)]
pub struct Args {
    /// Launch file with a plant on `backend = "udp"` (e.g.
    /// launch/lab-target.toml).
    launch: PathBuf,
    /// The plant node whose target to emulate (needed when several use
    /// `backend = "udp"`).
    #[arg(long)]
    node: Option<String>,
    /// Answer each command with that step's measurement (for lockstep runs).
    #[arg(long)]
    stepped: bool,
    /// Emulate the rig of this model file (its `[actuator]`: any transfer
    /// function with a transport delay; its `[damper]`, `[sensors]`,
    /// `[limits]`) instead of the launch file's model, at the same rate: a
    /// rig unlike the one the sites' compensators were designed for.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// The run's mode: lockstep is `--stepped`, realtime free-running (as
    /// the sites' `rths launch --mode`, so one setting serves both).
    #[arg(long, value_enum, conflicts_with = "stepped")]
    mode: Option<CliMode>,
    /// Exit once a run is over.
    #[arg(long)]
    once: bool,
    /// Exit after this long [s].
    #[arg(long)]
    duration: Option<f64>,
    /// Where to write every command received (CSV; default:
    /// `<out_dir>/target.csv`).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Fault: the fraction of measurements not sent.
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// Fault: every measurement sent this much later [ms].
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Fault: freeze this many seconds into a run…
    #[arg(long, requires = "freeze_for")]
    freeze_at: Option<f64>,
    /// …for this many seconds.
    #[arg(long, requires = "freeze_at")]
    freeze_for: Option<f64>,
    /// Fault: every N measurements, one more datagram of random bytes.
    #[arg(long, default_value_t = 0)]
    garbage_every: u64,
    /// Fault: every N measurements, one more datagram one byte short.
    #[arg(long, default_value_t = 0)]
    wrong_length_every: u64,
    /// Fault: every N measurements, the one of ten before sent again.
    #[arg(long, default_value_t = 0)]
    stale_every: u64,
    /// Fault: restart this many seconds into a run (clock, specimen, commands).
    #[arg(long)]
    restart_at: Option<f64>,
    /// Seed of the drops and the garbage.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn run(args: &Args) -> Result<()> {
    let launch = Launch::load(&args.launch).map_err(bad_input)?;
    let file = launch.path.display().to_string();
    let specs = crate::registry().specs(&launch)?;
    let udp: Vec<&NodeSpec> = specs
        .iter()
        .filter(|s| s.backend.as_deref() == Some(UDP.name))
        .filter(|s| args.node.as_ref().is_none_or(|n| *n == s.name))
        .collect();
    let spec = match (udp.as_slice(), &args.node) {
        ([one], _) => *one,
        ([], Some(n)) => {
            return Err(bad_input(format!(
                "--node {n}: {file} has no plant node {n:?} with backend = \"udp\""
            )));
        }
        ([], None) => {
            return Err(bad_input(format!(
                "{file}: no plant node has backend = \"udp\": nothing to emulate"
            )));
        }
        (more, _) => {
            let names: Vec<&str> = more.iter().map(|s| s.name.as_str()).collect();
            return Err(bad_input(format!(
                "{file}: the plant nodes {names:?} face targets: pass --node NAME"
            )));
        }
    };
    let model = load::model(&launch.model_path())?;
    let rate = model.file.run.rate_hz;
    let model = match &args.rig {
        Some(rig) => {
            let r = load::model(rig)?;
            if r.file.run.rate_hz != rate {
                return Err(bad_input(format!(
                    "--rig {}: run.rate_hz {} differs from the launch file's model's {rate} Hz",
                    rig.display(),
                    r.file.run.rate_hz
                )));
            }
            r
        }
        None => model,
    };
    let section = backend::section(&BackendConfig {
        section: spec.backend_section.clone(),
        field: format!("{}.target", spec.field),
        mode: launch.file.mode.into(),
        dt: 1.0 / rate,
        max_age_steps: launch.file.max_age_steps,
    })?;
    let section = &section;
    // The specimen: the substructure's actuator (and its perturbation),
    // damper and sensors, at rest; each run starts from a copy.
    let sub = substructure(&model.file, spec)?;
    let limits = sub.limits;
    let specimen = assembly::plant(&model.file, &sub)
        .map_err(|e| bad_input(format!("{}: {e}", model.path.display())))?
        .into_backend();
    let make_plant = move || specimen.clone();
    let stepped = args.stepped || args.mode == Some(CliMode::Lockstep);
    let opts = Options {
        stepped,
        once: args.once,
        duration_s: args.duration,
        faults: Faults {
            drop: args.drop,
            delay_ms: args.delay_ms,
            freeze: args.freeze_at.zip(args.freeze_for),
            garbage_every: args.garbage_every,
            wrong_length_every: args.wrong_length_every,
            stale_every: args.stale_every,
            restart_at: args.restart_at,
            seed: args.seed,
        },
    };
    let record = args
        .record
        .clone()
        .unwrap_or_else(|| launch.out_dir().join("target.csv"));
    if let Some(dir) = record.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| bad_input(format!("--record {}: {e}", record.display())))?;
    }
    let mut out =
        BufWriter::new(File::create(&record).map_err(|e| {
            bad_input(format!("--record {}: cannot create: {e}", record.display()))
        })?);
    eprintln!(
        "rths target: {} at {}, {} at {rate} Hz, answering {}; record {}",
        model.file.name,
        section.address,
        if stepped { "stepped" } else { "free-running" },
        section.listen,
        record.display()
    );
    let report = emulator::run(section, rate, limits, &make_plant, &opts, &mut out)
        .map_err(|e| bad_input(format!("{file}: {e}")))?;
    print_stdout(&format!("{report}\n"));
    Ok(())
}

/// The physical substructure a plant node `spec` serves.
pub(crate) fn substructure<'a>(
    model: &'a rths_models::config::ModelFile,
    spec: &NodeSpec,
) -> Result<rths_models::config::Substructure<'a>> {
    model
        .substructures()
        .into_iter()
        .nth(spec.substructure.unwrap_or(1).saturating_sub(1))
        .ok_or_else(|| bad_input(format!("{}.substructure: not in the model", spec.field)))
}
