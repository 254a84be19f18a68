//! The shell every node binary shares: arguments, config loading (bad input
//! → exit 2), session, start, the node's loop, the final report (fault →
//! exit 3).

use std::{
    path::PathBuf,
    sync::{Arc, OnceLock},
};

use anyhow::Result;

use crate::{Launch, NodeContext, exit, launch::NodeEntry, tick_order::TickOrder};

/// What the nodes of one process share ([`run_process`]): the session, the
/// order they run in each realtime tick, and the first of them that failed,
/// so the others do not wait for a start that the launcher will never send.
#[derive(Debug, Clone)]
pub struct Process {
    pub session: zenoh::Session,
    pub order: Arc<TickOrder>,
    failed: Arc<OnceLock<(String, i32)>>,
}

impl Process {
    /// The node of this process that failed first, and its exit code.
    pub fn failed(&self) -> Option<&(String, i32)> {
        self.failed.get()
    }
}

/// A node stopped before the run because another node of its process
/// failed; it exits with that node's code and leaves the report to it.
#[derive(Debug, thiserror::Error)]
#[error("not started: node {node} of this process failed (exit {code})")]
pub struct SiblingFailed {
    pub node: String,
    pub code: i32,
}

/// `rths-<node> --launch FILE --run ID` (also `rths node <name> …`).
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// The process this node shares with other nodes ([`run_process`]);
    /// `None`: the node opens its own session.
    #[arg(skip)]
    pub process: Option<Process>,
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
        if let Some(s) = e.downcast_ref::<SiblingFailed>() {
            return s.code;
        }
        eprintln!("{name}: error: {}", exit::describe(e));
        let code = exit::code(e);
        if let Some(p) = &args.process {
            let _ = p.failed.set((name.to_string(), code));
        }
        code
    };
    let launch = match Launch::load(&args.launch) {
        Ok(l) => l,
        Err(e) => return report(&exit::bad_input(e)),
    };
    let state = match setup(&launch) {
        Ok(s) => s,
        Err(e) => return report(&e),
    };
    if args.process.is_none()
        && name != "logger"
        && let Some(entry) = launch.node(name)
        && let Err(e) = crate::priority::enter_realtime(&launch, &[entry])
    {
        return report(&e);
    }
    let mut ctx = match NodeContext::open(name, launch, &args.run, args.process.clone()) {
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

/// A node's entry point (`rths_node_<kind>::main`).
pub type NodeMain = fn(&NodeArgs) -> i32;

/// Runs the nodes `names` as one process: the nodes of the launch file that
/// share a listen endpoint, each on its own thread, sharing one Zenoh
/// session, so the samples between them are handed over in memory, and
/// running in dataflow order each realtime tick ([`TickOrder`]). The
/// session is opened here, before any node thread starts, so its threads
/// keep this thread's priority whatever a node sets for its own. `main_of`
/// gives each node's entry point. Returns the worst exit code (3 over 2
/// over 1 over 0).
pub fn run_process(names: &[String], args: &NodeArgs, main_of: fn(&str) -> NodeMain) -> i32 {
    let report = |e: &anyhow::Error| {
        eprintln!("{}: error: {}", names.join("+"), exit::describe(e));
        exit::code(e)
    };
    let launch = match Launch::load(&args.launch) {
        Ok(l) => l,
        Err(e) => return report(&exit::bad_input(e)),
    };
    let entries = match process_entries(&launch, names) {
        Ok(e) => e,
        Err(e) => return report(&exit::bad_input(e)),
    };
    if let [only] = names {
        return main_of(only)(args);
    }
    if let Err(e) = crate::priority::enter_realtime(&launch, &entries) {
        return report(&e);
    }
    let session = match launch.open_session(entries[0], &args.run) {
        Ok(s) => s,
        Err(e) => return report(&e.context(format!("process {}", names.join("+")))),
    };
    let process = Process {
        session: session.clone(),
        order: Arc::new(TickOrder::new(if launch.file.ordered_ticks {
            names
        } else {
            &[]
        })),
        failed: Arc::default(),
    };
    let threads: Vec<_> = names
        .iter()
        .map(|name| {
            let args = NodeArgs {
                process: Some(process.clone()),
                ..args.clone()
            };
            let (name, main) = (name.clone(), main_of(name));
            let t = std::thread::Builder::new()
                .name(name.clone())
                .spawn(move || main(&args));
            (name, t)
        })
        .collect();
    let mut worst = 0;
    for (name, t) in threads {
        let code = match t.map(|h| h.join()) {
            Ok(Ok(c)) => c,
            Ok(Err(_)) => {
                eprintln!("{name}: error: the node's thread panicked");
                3
            }
            Err(e) => {
                eprintln!("{name}: error: cannot start its thread: {e}");
                3
            }
        };
        let rank = |c: i32| match c {
            0 => 0,
            3 => 3,
            2 => 2,
            _ => 1,
        };
        if rank(code) > rank(worst) {
            worst = code;
        }
    }
    let _ = zenoh::Wait::wait(session.close());
    worst
}

/// The launch-file entries of `names`, which must be every node of one
/// process (the nodes that share a listen endpoint), each once.
fn process_entries<'a>(launch: &'a Launch, names: &[String]) -> Result<Vec<&'a NodeEntry>> {
    let file = launch.path.display();
    let mut entries = Vec::new();
    for name in names {
        let e = launch
            .node(name)
            .ok_or_else(|| anyhow::anyhow!("{file}: no node {name:?} in [[nodes]]"))?;
        if entries.iter().any(|m: &&NodeEntry| m.name == *name) {
            anyhow::bail!("node {name:?} is named twice");
        }
        entries.push(e);
    }
    let Some(first) = entries.first() else {
        anyhow::bail!("no node named");
    };
    let listen = &first.listen;
    let process: Vec<&str> = launch
        .process_of(first)
        .iter()
        .map(|n| n.name.as_str())
        .collect();
    let mut asked: Vec<&str> = names.iter().map(String::as_str).collect();
    asked.sort_unstable();
    let mut sorted = process.clone();
    sorted.sort_unstable();
    if asked != sorted {
        anyhow::bail!(
            "{file}: the process listening on {listen} is the nodes {}; start them together (rths node {} --launch …)",
            process.join(", "),
            process.join(" ")
        );
    }
    Ok(entries)
}
