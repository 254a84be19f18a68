//! What every rths node shares, so that a node's own code is "load config →
//! build the library object → loop over steps" (the STYLE of dora-rs
//! nodes): the Zenoh session (peer mode, explicit endpoints, multicast
//! scouting off), typed inputs and outputs, the start and abort, wall-clock
//! pacing, status heartbeats with counters and latency, and the process
//! that runs several nodes on one session and, in realtime, one loop thread.
//!
//! - [`context`]: a node's connection to the run ([`NodeContext`], [`Start`]);
//! - [`input`], [`output`]: typed topics ([`Input`], [`Output`]);
//! - [`step`]: what a node implements ([`LoopNode`], [`Step`]);
//! - [`node`]: the node shell ([`run_loop_node`]);
//! - [`process`]: nodes sharing a process ([`process::run_process`]);
//! - [`executive`]: one process's loop nodes on one thread in realtime;
//! - [`pacer`]: wall-clock ticks; [`priority`]: realtime scheduling;
//! - [`session`]: Zenoh sessions, TLS and access control.

pub mod context;
mod counters;
pub mod executive;
pub mod input;
pub mod node;
pub mod output;
pub mod pacer;
pub mod priority;
pub mod process;
pub mod session;
pub mod step;

use std::time::{SystemTime, UNIX_EPOCH};

pub use context::{NodeContext, Start};
pub use input::Input;
pub use node::{run_loop_node, run_node};
pub use output::Output;
pub use pacer::Pacer;
pub use process::NodeArgs;
pub use step::{LoopNode, Step};

/// Wall-clock time [ns since the Unix epoch].
pub fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}
