//! The shell every node binary shares: arguments, config loading (bad input
//! → exit 2), session, start, the node's loop, the final report (fault →
//! exit 3).

use std::path::PathBuf;

use anyhow::Result;

use crate::{Launch, NodeContext, exit};

/// `rths-<node> --launch FILE --run ID` (also `rths node <name> …`).
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Launch file describing the deployment (endpoints, model, mode).
    #[arg(long)]
    pub launch: PathBuf,
    /// Run id shared by every node of the run (the `<run>` of the keys).
    #[arg(long)]
    pub run: String,
}

/// Runs node `name`: `setup` loads its configuration before it joins the
/// run, `body` declares its inputs and outputs, calls
/// [`NodeContext::wait_start`] (which announces Ready) and runs its steps.
/// Returns the process exit code.
pub fn run_node<T>(
    name: &str,
    args: &NodeArgs,
    setup: impl FnOnce(&Launch) -> Result<T>,
    body: impl FnOnce(&mut NodeContext, T) -> Result<()>,
) -> i32 {
    let report = |e: &anyhow::Error| {
        eprintln!("{name}: error: {}", exit::describe(e));
        exit::code(e)
    };
    let launch = match Launch::load(&args.launch) {
        Ok(l) => l,
        Err(e) => return report(&exit::bad_input(e)),
    };
    let state = match setup(&launch) {
        Ok(s) => s,
        Err(e) => return report(&e),
    };
    let mut ctx = match NodeContext::open(name, launch, &args.run) {
        Ok(c) => c,
        Err(e) => return report(&e),
    };
    let outcome = body(&mut ctx, state);
    let code = match &outcome {
        Ok(()) => 0,
        Err(e) => report(e),
    };
    ctx.finish(&outcome);
    code
}
