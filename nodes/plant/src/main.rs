//! `rths-plant`: the thin binary of the plant node.

use clap::Parser;

#[derive(Parser)]
#[command(name = "rths-plant", version, about = rths_node_plant::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: rths_node_runtime::NodeArgs,
}

fn main() {
    let cli = Cli::parse();
    std::process::exit(rths_node_plant::main(&cli.args));
}
