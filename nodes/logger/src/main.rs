//! `rths-logger`: the thin binary of the logger node.

use clap::Parser;

#[derive(Parser)]
#[command(name = "rths-logger", version, about = rths_node_logger::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: rths_node_runtime::NodeArgs,
}

fn main() {
    let cli = Cli::parse();
    std::process::exit(rths_node_logger::main(&cli.args));
}
