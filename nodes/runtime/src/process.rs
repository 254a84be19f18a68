//! A process of the graph: the nodes of a launch file that share a listen
//! endpoint run as threads of one process, with one Zenoh session and, in
//! realtime, one loop thread (the cyclic executive).

use anyhow::Result;
use rths_app::{
    Launch,
    error::{bad_input, describe, exit_code},
    launch::{ModeName, NodeEntry},
};
use rths_messages::NodeKind;

use std::path::PathBuf;

use crate::{
    context::Membership,
    executive::{self, Seat, Seats},
};

/// What the nodes of one process share ([`run_process`]): the session, the
/// executive that runs their realtime ticks, and the first of them that
/// failed, so the others do not wait for a start that the launcher will
/// never send.
#[derive(Debug, Clone)]
pub struct Process {
    /// The session and the first failure, which each node's context sees.
    pub(crate) member: Membership,
    /// Realtime with `ordered_ticks`: the loop nodes' seats in the process's
    /// cyclic executive ([`executive`]).
    seats: Option<Seats>,
}

impl Process {
    /// The nodes of one process: their session and, in realtime with
    /// `ordered_ticks`, their seats in its executive.
    pub fn new(session: zenoh::Session, seats: Option<Seats>) -> Self {
        Self {
            member: Membership {
                session,
                failed: Default::default(),
            },
            seats,
        }
    }

    /// Records that node `kind` failed with `code`, if none did before.
    pub(crate) fn record_failure(&self, kind: NodeKind, code: i32) {
        let _ = self.member.failed.set((kind.name().to_string(), code));
    }

    /// The seat of loop node `kind` in the process's executive, if it runs one.
    pub(crate) fn seat(&self, kind: NodeKind) -> Option<Seat> {
        self.seats.as_ref()?.seat(kind)
    }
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

/// A node's entry point (`rths_node_<kind>::main`).
pub type NodeMain = fn(&NodeArgs) -> i32;

/// Runs the nodes `kinds` as one process: the nodes of the launch file that
/// share a listen endpoint, each on its own thread, sharing one Zenoh
/// session, so the samples between them are handed over in memory; in
/// realtime with `ordered_ticks`, their steps run on one thread, the
/// process's cyclic executive ([`executive`]). The session is opened here,
/// before any node thread starts, so its threads keep this thread's
/// priority whatever a node sets for its own. `main_of` gives each node's
/// entry point. Returns the worst exit code (3 over 2 over 1 over 0).
pub fn run_process(kinds: &[NodeKind], args: &NodeArgs, main_of: fn(NodeKind) -> NodeMain) -> i32 {
    let label = kinds.iter().map(|k| k.name()).collect::<Vec<_>>().join("+");
    let report = |e: &anyhow::Error| {
        eprintln!("{label}: error: {}", describe(e));
        exit_code(e)
    };
    let launch = match Launch::load(&args.launch) {
        Ok(l) => l,
        Err(e) => return report(&bad_input(e)),
    };
    let entries = match process_entries(&launch, kinds) {
        Ok(e) => e,
        Err(e) => return report(&bad_input(e)),
    };
    if let [only] = kinds {
        return main_of(*only)(args);
    }
    if let Err(e) = crate::priority::enter_realtime(&launch, &entries) {
        return report(&e);
    }
    let session = match crate::session::open_for(&launch, entries[0], &args.run) {
        Ok(s) => s,
        Err(e) => return report(&e.context(format!("process {label}"))),
    };
    let loop_nodes: Vec<NodeKind> = NodeKind::LOOP
        .into_iter()
        .filter(|k| kinds.contains(k))
        .collect();
    let (seats, executive) = if launch.file.ordered_ticks
        && launch.file.mode == ModeName::Realtime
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
    let threads: Vec<_> = kinds
        .iter()
        .map(|&kind| {
            let args = NodeArgs {
                process: Some(process.clone()),
                ..args.clone()
            };
            let main = main_of(kind);
            let t = std::thread::Builder::new()
                .name(kind.name().to_string())
                .spawn(move || main(&args));
            (kind.name().to_string(), t)
        })
        .collect();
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

/// The launch-file entries of `kinds`, which must be every node of one
/// process (the nodes that share a listen endpoint), each once.
fn process_entries<'a>(launch: &'a Launch, kinds: &[NodeKind]) -> Result<Vec<&'a NodeEntry>> {
    let file = launch.path.display();
    let mut entries: Vec<&NodeEntry> = Vec::new();
    for kind in kinds {
        let name = kind.name();
        let e = launch
            .node(name)
            .ok_or_else(|| anyhow::anyhow!("{file}: no node {name:?} in [[nodes]]"))?;
        if entries.iter().any(|m| m.name == name) {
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
    let mut asked: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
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
