//! `rths-numerical`: the thin binary of the numerical node.

use clap::Parser;

#[derive(Parser)]
#[command(name = "rths-numerical", version, about = rths_node_numerical::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: rths_node_runtime::NodeArgs,
}

fn main() {
    let cli = Cli::parse();
    // Through `run_process`: it refuses a node that shares its process.
    std::process::exit(rths_node_runtime::process::run_process(
        &[rths_messages::NodeKind::Numerical],
        &cli.args,
        |_| rths_node_numerical::main,
    ));
}
