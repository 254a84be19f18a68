//! `rths`: the real-time hybrid simulation command, with this build's node
//! kinds and plant backends ([`rths_nodes::registry`]).

fn main() {
    rths_cli::main_with(rths_nodes::registry());
}
