//! `rths-actuator`: the thin binary of the actuator node.

use clap::Parser;

#[derive(Parser)]
#[command(name = "rths-actuator", version, about = rths_node_actuator::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: rths_node_runtime::NodeArgs,
}

fn main() {
    let cli = Cli::parse();
    std::process::exit(rths_node_actuator::main(&cli.args));
}
