//! A process of the graph: the nodes of a launch file that share a listen
//! endpoint run as threads of one process, with one Zenoh session and, in
//! realtime, one loop thread (the cyclic executive). Every process builds
//! the whole graph from the launch file (its wiring checked, the access
//! policy made from every node's outputs) and runs its own nodes.

use std::{collections::BTreeMap, path::PathBuf, sync::Arc};

use anyhow::Result;
use rths_app::{
    Launch,
    error::{bad_input, describe, exit_code},
    launch::{LOGGER, ModeName, NodeEntry},
    load,
};
use rths_graph::{Context, Graph, Instance, Registry};
use rths_messages::Mode;

use crate::{
    NodeContext,
    context::{Membership, SiblingFailed},
    executive::{self, Seat, Seats},
    live::LoopNode,
    logger,
    wire::Wire,
};

/// What the nodes of one process share ([`run_process`]): the launch file,
/// the session, the executive that runs their realtime ticks, the topics'
/// publishers, and the first of them that failed, so the others do not
/// wait for a start that the launcher will never send.
#[derive(Clone)]
pub struct Process {
    pub(crate) launch: Launch,
    pub(crate) run: String,
    /// The session and the first failure, which each node's context sees.
    pub(crate) member: Membership,
    /// Realtime with `ordered_ticks`: the loop nodes' seats in the process's
    /// cyclic executive ([`executive`]).
    seats: Option<Seats>,
    /// Every topic of the graph and its publisher's node name.
    publishers: Arc<BTreeMap<String, String>>,
}

impl Process {
    /// Records that node `name` failed with `code`, if none did before.
    pub(crate) fn record_failure(&self, name: &str, code: i32) {
        let _ = self.member.failed.set((name.to_string(), code));
    }

    /// The seat of loop node `name` in the process's executive, if it runs one.
    pub(crate) fn seat(&self, name: &str) -> Option<Seat> {
        self.seats.as_ref()?.seat(name)
    }

    /// Node `name`'s connection to the run, on the process's session.
    fn context(&self, name: &str) -> Result<NodeContext> {
        NodeContext::open(name, self.launch.clone(), &self.run, self.member.clone())
    }

    /// The node that publishes `topic`.
    pub(crate) fn publisher_of(&self, topic: &str) -> String {
        self.publishers
            .get(topic)
            .cloned()
            .unwrap_or_else(|| "(none)".to_string())
    }
}

/// `rths node <name>… --launch FILE --run ID`.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Launch file describing the deployment (endpoints, model, mode).
    #[arg(long)]
    pub launch: PathBuf,
    /// Run id shared by every node of the run (the `<run>` of the keys).
    #[arg(long)]
    pub run: String,
}

/// The graph of a launch file: every node but the logger built by its kind
/// from the launch file's model, the wiring checked. Bad input names the
/// file and field.
pub fn graph(launch: &Launch, registry: &Registry) -> Result<Graph> {
    let path = launch.model_path();
    let model = load::model(&path)?;
    let source = path.display().to_string();
    let record = || {
        let r = load::model_record(&model)?;
        let rate = model.file.run.rate_hz;
        if (1.0 / r.dt - rate).abs() > 1e-6 * rate {
            return Err(bad_input(format!(
                "{source}: the record's rate differs from run.rate_hz after resampling"
            )));
        }
        Ok(r.accel)
    };
    let specs = registry.specs(launch)?;
    Graph::build(
        registry,
        &specs,
        &Context {
            model: &model.file,
            structure: &model.structure,
            source: &source,
            mode: launch.file.mode.into(),
            max_age_steps: launch.file.max_age_steps,
            record: &record,
        },
    )
}

/// Runs the nodes `names` of the launch file as one process: the nodes that
/// share a listen endpoint, each on its own thread, sharing one Zenoh
/// session, so the samples between them are handed over in memory; in
/// realtime with `ordered_ticks`, their steps run on one thread, the
/// process's cyclic executive ([`executive`]). The session is opened here,
/// before any node thread starts, so its threads keep this thread's
/// priority whatever a node sets for its own. Returns the worst exit code
/// (3 over 2 over 1 over 0).
pub fn run_process(names: &[String], args: &NodeArgs, registry: &Registry) -> i32 {
    let label = names.join("+");
    let report = |e: &anyhow::Error| {
        eprintln!("{label}: error: {}", describe(e));
        exit_code(e)
    };
    let launch = match Launch::load(&args.launch) {
        Ok(l) => l,
        Err(e) => return report(&bad_input(e)),
    };
    let entries = match process_entries(&launch, names) {
        Ok(e) => e,
        Err(e) => return report(&bad_input(e)),
    };
    let graph = match graph(&launch, registry) {
        Ok(g) => g,
        Err(e) => return report(&e),
    };
    if let Err(e) = crate::priority::enter_realtime(&launch, &entries) {
        return report(&e);
    }
    let session = match crate::session::open_for(&launch, entries[0], &args.run, &graph) {
        Ok(s) => s,
        Err(e) => return report(&e.context(format!("process {label}"))),
    };
    let loop_nodes: Vec<String> = entries
        .iter()
        .filter(|n| n.is_loop())
        .map(|n| n.name.clone())
        .collect();
    let order: Vec<(String, rths_graph::Stage)> = graph
        .order
        .iter()
        .map(|(i, s)| (graph.nodes[*i].spec.name.clone(), *s))
        .filter(|(n, _)| loop_nodes.contains(n))
        .collect();
    let (seats, executive) = if launch.file.ordered_ticks
        && launch.file.mode == ModeName::Realtime
        && !loop_nodes.is_empty()
    {
        let (seats, run) = executive::executive(loop_nodes.clone(), order);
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
    let publishers = graph
        .publishers()
        .into_iter()
        .map(|(t, n)| (t.to_string(), n.to_string()))
        .collect();
    let process = Process {
        launch: launch.clone(),
        run: args.run.clone(),
        member: Membership {
            session: session.clone(),
            failed: Default::default(),
        },
        seats,
        publishers: Arc::new(publishers),
    };
    let mut instances: BTreeMap<String, rths_graph::Instance> = graph
        .nodes
        .into_iter()
        .map(|n| (n.spec.name.clone(), n))
        .collect();
    let threads: Vec<_> = entries
        .iter()
        .map(|entry| {
            let process = process.clone();
            let name = entry.name.clone();
            let instance = instances.remove(&name);
            let logger = entry.kind() == LOGGER;
            let t = std::thread::Builder::new()
                .name(name.clone())
                .spawn(move || match instance {
                    Some(instance) if !logger => run_loop_node(instance, &process),
                    _ => run_logger(&name, &process),
                });
            (entry.name.clone(), t)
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

/// The launch-file entries of `names`, which must be every node of one
/// process (the nodes that share a listen endpoint), each once.
fn process_entries<'a>(launch: &'a Launch, names: &[String]) -> Result<Vec<&'a NodeEntry>> {
    let file = launch.path.display();
    let mut entries: Vec<&NodeEntry> = Vec::new();
    for name in names {
        let e = launch
            .node(name)
            .ok_or_else(|| anyhow::anyhow!("{file}: no node {name:?} in [[nodes]]"))?;
        if entries.iter().any(|m| &m.name == name) {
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

/// Runs node `instance` of the process: joins the run, declares its ports,
/// opens what it drives, waits for the start and runs its steps, in
/// realtime on the process's executive when it has one. Returns the exit
/// code.
fn run_loop_node(instance: Instance, process: &Process) -> i32 {
    let name = instance.spec.name.clone();
    // Held from here, so that on any early end the executive stops waiting.
    let seat = process.seat(&name);
    let stages = instance.stages.len();
    let publisher = |t: &str| process.publisher_of(t);
    let ready = process.context(&name).and_then(|ctx| {
        let wire = Wire::declare(&ctx, &instance, publisher)?;
        Ok((ctx, wire))
    });
    let (ctx, wire) = match ready {
        Ok(r) => r,
        Err(e) => return report(&name, process, &e),
    };
    let mut live = LoopNode::new(ctx, instance.node, wire, stages);
    if let Err(e) = live.prepare() {
        let code = report(&name, process, &e);
        live.ctx.finish(&Err(e));
        return code;
    }
    let start = match live.ctx.wait_start() {
        Ok(s) => s,
        Err(e) => {
            let code = report(&name, process, &e);
            live.ctx.finish(&Err(e));
            return code;
        }
    };
    // Lockstep: every node steps on its own thread, waiting for its inputs.
    let seat = seat.filter(|_| start.mode == Mode::Realtime);
    let (mut live, outcome) = match seat {
        Some(seat) => match seat.run(live, start) {
            Some(r) => r,
            None => {
                eprintln!("{name}: error: the process's executive failed");
                return 3;
            }
        },
        None => {
            let outcome = live.run_steps(&start);
            (live, outcome)
        }
    };
    live.finish(&start, &outcome);
    let code = match &outcome {
        Ok(()) => 0,
        Err(e) => report(&name, process, e),
    };
    live.ctx.finish(&outcome);
    code
}

/// Reports a node's error and returns its exit code, recording it for the
/// other nodes of its process.
fn report(name: &str, process: &Process, e: &anyhow::Error) -> i32 {
    if let Some(s) = e.downcast_ref::<SiblingFailed>() {
        return s.code;
    }
    eprintln!("{name}: error: {}", describe(e));
    let code = exit_code(e);
    process.record_failure(name, code);
    code
}

/// Runs the logger node `name` of the process; returns its exit code.
fn run_logger(name: &str, process: &Process) -> i32 {
    crate::priority::yield_to_the_loop();
    let mut ctx = match process.context(name) {
        Ok(c) => c,
        Err(e) => return report(name, process, &e),
    };
    let outcome = logger::record(&mut ctx, &process.publishers);
    let code = match &outcome {
        Ok(()) => 0,
        Err(e) => report(name, process, e),
    };
    ctx.finish(&outcome);
    code
}
