//! `rths-ground-motion`: the thin binary of the ground-motion node.

use clap::Parser;

#[derive(Parser)]
#[command(name = "rths-ground-motion", version, about = rths_node_ground_motion::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: rths_node_runtime::NodeArgs,
}

fn main() {
    let cli = Cli::parse();
    std::process::exit(rths_node_ground_motion::main(&cli.args));
}
