//! The Zenoh runtime of the rths graph: it runs a launch file's nodes, each
//! its kind's [`rths_graph::Node`], with their samples on the wire. A
//! process builds the graph from the launch file, opens its session (peer
//! mode, explicit endpoints, multicast scouting off), declares its nodes'
//! ports from their declarations, waits for the start and runs their
//! steps: in lockstep each node on its own thread, waiting for its inputs;
//! in realtime paced by the wall clock, the process's loop nodes on one
//! thread (its cyclic executive). Status heartbeats with counters and
//! latency, the abort, and the logger, which records the run.
//!
//! - [`process`]: a process of the graph ([`process::run_process`]);
//! - [`context`]: a node's connection to the run ([`NodeContext`], [`Start`]);
//! - `live`, `wire`, `input`, `output`: a loop node, its ports on Zenoh;
//! - [`executive`]: one process's loop nodes on one thread in realtime;
//! - [`pacer`]: wall-clock ticks; [`priority`]: realtime scheduling;
//! - [`session`]: Zenoh sessions, TLS and access control;
//! - `logger`: the run log.

pub mod context;
mod counters;
pub mod executive;
mod input;
mod live;
mod logger;
mod output;
pub mod pacer;
pub mod priority;
pub mod process;
pub mod session;
mod wire;

use std::time::{SystemTime, UNIX_EPOCH};

pub use context::{NodeContext, Start};
pub use output::LOG_BATCH_PERIOD_NS;
pub use pacer::Pacer;
pub use process::NodeArgs;

/// Wall-clock time [ns since the Unix epoch].
pub fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}
