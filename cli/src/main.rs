//! `rths`: the real-time hybrid simulation command.

mod exit;
mod load;
mod simulate;

use clap::{Parser, Subcommand};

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
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(&args),
    };
    if let Err(e) = result {
        eprintln!("error: {}", exit::describe(&e));
        std::process::exit(exit::code(&e));
    }
}
