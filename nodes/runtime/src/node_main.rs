//! The shell every node binary shares: arguments, config loading (bad input
//! → exit 2), session, start, the node's loop, the final report (fault →
//! exit 3).

use std::{
    path::PathBuf,
    sync::{Arc, OnceLock},
};

use anyhow::Result;
use rths_messages::Mode;

use crate::{
    Launch, NodeContext, Start,
    executive::{self, Seats},
    exit,
    launch::NodeEntry,
};

/// What the nodes of one process share ([`run_process`]): the session, the
/// executive that runs their realtime ticks, and the first of them that
/// failed, so the others do not wait for a start that the launcher will
/// never send.
#[derive(Debug, Clone)]
pub struct Process {
    pub session: zenoh::Session,
    /// Realtime with `ordered_ticks`: the loop nodes' seats in the process's
    /// cyclic executive ([`executive`]).
    seats: Option<Seats>,
    failed: Arc<OnceLock<(String, i32)>>,
}

impl Process {
    /// The nodes of one process: their session and, in realtime with
    /// `ordered_ticks`, their seats in its executive.
    pub fn new(session: zenoh::Session, seats: Option<Seats>) -> Self {
        Self {
            session,
            seats,
            failed: Arc::default(),
        }
    }

    /// The node of this process that failed first, and its exit code.
    pub fn failed(&self) -> Option<&(String, i32)> {
        self.failed.get()
    }
}

/// A node that runs the run's steps ([`run_loop_node`]): one call per step,
/// so that the nodes of one process can run on one thread in realtime.
pub trait LoopNode: Send {
    /// Step k: read the inputs (lockstep: wait for step k's; realtime: the
    /// newest), compute, publish.
    fn step(&mut self, ctx: &NodeContext, start: &Start, k: u64) -> Result<()>;

    /// After the last step or the fault that stopped the steps (`outcome`):
    /// a safe state, the node's closing detail.
    fn finish(&mut self, _ctx: &NodeContext, _start: &Start, _outcome: &Result<()>) {}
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
    let (mut ctx, state) = match open_node(name, args, setup) {
        Ok(o) => o,
        Err(code) => return code,
    };
    let outcome = body(&mut ctx, state);
    conclude(name, args, ctx, &outcome)
}

/// Runs loop node `name`: `setup` loads its configuration, `build` declares
/// its inputs and outputs and makes the [`LoopNode`]; then the node waits for
/// the start and runs its steps, in realtime paced by the wall clock, on the
/// process's executive when it shares one. Returns the exit code.
pub fn run_loop_node<T, N: LoopNode + 'static>(
    name: &str,
    args: &NodeArgs,
    setup: impl FnOnce(&Launch) -> Result<T>,
    build: impl FnOnce(&mut NodeContext, T) -> Result<N>,
) -> i32 {
    // Held from here, so that on any early end the executive stops waiting.
    let seat = args
        .process
        .as_ref()
        .and_then(|p| p.seats.as_ref())
        .and_then(|s| s.seat(name));
    let (mut ctx, state) = match open_node(name, args, setup) {
        Ok(o) => o,
        Err(code) => return code,
    };
    let ready = build(&mut ctx, state).and_then(|node| Ok((node, ctx.wait_start()?)));
    let (ctx, outcome) = match ready {
        Err(e) => (ctx, Err(e)),
        Ok((node, start)) => {
            let mut node: Box<dyn LoopNode> = Box::new(node);
            // Lockstep: every node steps on its own thread, waiting for its
            // inputs.
            let seat = seat.filter(|_| start.mode == Mode::Realtime);
            let (ctx, mut node, outcome) = match seat {
                Some(seat) => match seat.run(ctx, node, start) {
                    Some(r) => r,
                    None => {
                        eprintln!("{name}: error: the process's executive failed");
                        return 3;
                    }
                },
                None => {
                    let outcome = run_steps(&mut ctx, &mut *node, &start);
                    (ctx, node, outcome)
                }
            };
            node.finish(&ctx, &start, &outcome);
            (ctx, outcome)
        }
    };
    conclude(name, args, ctx, &outcome)
}

/// A node's steps on its own thread: in realtime each after its tick.
pub(crate) fn run_steps(
    ctx: &mut NodeContext,
    node: &mut dyn LoopNode,
    start: &Start,
) -> Result<()> {
    let pacer = ctx.pacer(start);
    for k in 0..start.steps {
        if start.mode == Mode::Realtime {
            pacer.wait(k);
        }
        node.step(ctx, start, k)?;
        ctx.end_step(k, start.mode, &pacer)?;
    }
    Ok(())
}

/// Reports a node's error and returns its exit code; a node of a shared
/// process also records it for its siblings.
fn report(name: &str, args: &NodeArgs, e: &anyhow::Error) -> i32 {
    if let Some(s) = e.downcast_ref::<SiblingFailed>() {
        return s.code;
    }
    eprintln!("{name}: error: {}", exit::describe(e));
    let code = exit::code(e);
    if let Some(p) = &args.process {
        let _ = p.failed.set((name.to_string(), code));
    }
    code
}

/// Loads the launch file and the node's configuration, enters realtime
/// scheduling (a node on its own) and joins the run; or the exit code.
fn open_node<T>(
    name: &str,
    args: &NodeArgs,
    setup: impl FnOnce(&Launch) -> Result<T>,
) -> Result<(NodeContext, T), i32> {
    let launch = Launch::load(&args.launch).map_err(|e| report(name, args, &exit::bad_input(e)))?;
    let state = setup(&launch).map_err(|e| report(name, args, &e))?;
    if args.process.is_none()
        && name != "logger"
        && let Some(entry) = launch.node(name)
        && let Err(e) = crate::priority::enter_realtime(&launch, &[entry])
    {
        return Err(report(name, args, &e));
    }
    let ctx = NodeContext::open(name, launch, &args.run, args.process.clone())
        .map_err(|e| report(name, args, &e))?;
    Ok((ctx, state))
}

/// The node's final report: its exit code, and its last status.
fn conclude(name: &str, args: &NodeArgs, ctx: NodeContext, outcome: &Result<()>) -> i32 {
    let code = match outcome {
        Ok(()) => 0,
        Err(e) => report(name, args, e),
    };
    ctx.finish(outcome);
    code
}

/// A node's entry point (`rths_node_<kind>::main`).
pub type NodeMain = fn(&NodeArgs) -> i32;

/// Runs the nodes `names` as one process: the nodes of the launch file that
/// share a listen endpoint, each on its own thread, sharing one Zenoh
/// session, so the samples between them are handed over in memory; in
/// realtime with `ordered_ticks`, their steps run on one thread, the
/// process's cyclic executive ([`executive`]). The session is opened here,
/// before any node thread starts, so its threads keep this thread's
/// priority whatever a node sets for its own. `main_of` gives each node's
/// entry point. Returns the worst exit code (3 over 2 over 1 over 0).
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
    let loop_nodes = executive::loop_nodes(names);
    let (seats, executive) = if launch.file.ordered_ticks
        && launch.file.mode == crate::launch::ModeName::Realtime
        && !loop_nodes.is_empty()
    {
        let (seats, run) = executive::executive(loop_nodes);
        let launch = launch.clone();
        let t = std::thread::Builder::new()
            .name("loop".into())
            .spawn(move || {
                run(&launch);
                0
            });
        (Some(seats), Some(("loop".to_string(), t)))
    } else {
        (None, None)
    };
    let process = Process::new(session.clone(), seats);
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
        .collect::<Vec<_>>();
    let mut worst = 0;
    for (name, t) in threads.into_iter().chain(executive) {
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
