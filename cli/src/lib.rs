//! `rths`: the real-time hybrid simulation command, as a library so that a
//! build with node kinds or plant backends of its own runs the same command
//! on its registry ([`main_with`]; `src/main.rs` is the stock one).

mod apply;
mod benchmark;
mod compare;
mod diagnose;
mod excite;
mod frf;
mod history;
mod identify;
mod launch;
mod live;
mod log;
mod relay;
mod report;
mod simulate;
mod structure_id;
mod study;
mod svg;
mod synth;
mod target;

use std::sync::OnceLock;

use clap::{Parser, Subcommand};
use rths_app::error::{describe, exit_code};
use rths_graph::Registry;
use rths_node_runtime::NodeArgs;

/// Real-time hybrid simulation of a three-story frame with an MR damper
/// (seed: HIT–Purdue RTHS verification). SI units throughout.
#[derive(Parser)]
#[command(name = "rths", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a model in-process (no middleware): structure + damper + controller
    /// under a ground motion, written as a measurement table.
    Simulate(simulate::Args),
    /// The RTHS benchmark problem (Silva et al. 2020): J1–J9 of a tracking
    /// controller on the nominal and perturbed plants.
    Benchmark(benchmark::Args),
    /// Compare two responses with the seed's criteria (Table 3.1, J1–J8).
    Compare(compare::Args),
    /// Which physical effect is the model missing? Fit, rank, explain.
    Diagnose(diagnose::Args),
    /// Fit a model to open-loop test data (actuator transfer function, Spencer damper).
    #[command(subcommand)]
    Identify(identify::Command),
    /// The virtual lab: a model plus effects plus sensor noise as a measurement table.
    Synth(synth::Args),
    /// Update a structure from a modal table (CK or MCK, seed Sec. 3.3).
    #[command(subcommand)]
    Update(UpdateCommand),
    /// The error across model revisions (the ledger diagnose and compare write).
    History(history::Args),
    /// The Ch. 6 study: RTHS against the virtual shake table for POFF, PON and SA.
    Study(study::Args),
    /// Run a node graph over Zenoh from a launch file (all sites, or one).
    Launch(launch::Args),
    /// Relay another site's endpoints with delay, jitter and loss (a site with `via`).
    Relay(relay::Args),
    /// Emulate the lab's real-time target a plant with `backend = "udp"` faces.
    Target(target::Args),
    /// The open-loop tests of a physical substructure through its plant's
    /// backend (the simulated plant or a lab's target), interlocks live,
    /// before any RTHS: the tables `identify actuator|damper` read.
    Excite(excite::Args),
    /// Run one node of a launch file by hand (what `rths launch` starts),
    /// or the nodes of one process (those sharing a listen endpoint)
    /// together, by their names in the file.
    Node {
        #[arg(required = true, num_args = 1..)]
        names: Vec<String>,
        #[command(flatten)]
        args: NodeArgs,
    },
    /// Inspect, export or recover a run's MCAP log.
    #[command(subcommand)]
    Log(log::Command),
    #[command(subcommand)]
    Live(live::Command),
}

#[derive(Subcommand)]
enum UpdateCommand {
    /// A structure file with the given modes (frequencies, damping, shapes).
    Structure(structure_id::UpdateArgs),
}

/// The node kinds and plant backends this `rths` runs.
static REGISTRY: OnceLock<Registry> = OnceLock::new();

/// This build's registry ([`main_with`]'s; the stock one before it).
pub(crate) fn registry() -> &'static Registry {
    REGISTRY.get_or_init(rths_nodes::registry)
}

/// The `rths` command with `registry`'s node kinds and plant backends: what
/// `rths launch` starts as `rths node` runs this same binary, so a launch
/// file may name them all.
pub fn main_with(build: Registry) {
    let _ = REGISTRY.set(build);
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(&args),
        Command::Launch(args) => launch::run(&args),
        Command::Benchmark(args) => benchmark::run(&args),
        Command::Compare(args) => compare::run(&args),
        Command::Diagnose(args) => diagnose::run(&args),
        Command::Synth(args) => synth::run(&args),
        Command::Identify(cmd) => identify::run(&cmd),
        Command::Update(UpdateCommand::Structure(args)) => structure_id::update_structure(&args),
        Command::Study(args) => study::run(&args),
        Command::History(args) => history::run(&args),
        Command::Log(cmd) => log::run(&cmd),
        Command::Live(cmd) => live::run(&cmd),
        Command::Relay(args) => relay::run(&args),
        Command::Target(args) => target::run(&args),
        Command::Excite(args) => excite::run(&args),
        Command::Node { names, args } => std::process::exit(
            rths_node_runtime::process::run_process(&names, &args, registry()),
        ),
    };
    if let Err(e) = result {
        eprintln!("error: {}", describe(&e));
        std::process::exit(exit_code(&e));
    }
}
