//! The rths node graph as data.
//!
//! A node kind ([`Kind`]) builds a node and declares, as it does, the
//! node's stages and the topics each stage reads and publishes
//! ([`Ports`]). From a node list (a launch file's `[[nodes]]`) and a
//! [`Registry`] of kinds and plant backends, [`Graph::build`] builds every
//! node, checks the wiring and derives the loop's order. Every transport
//! steps the same [`Node`] code through [`Io`]:
//!
//! - in-process ([`InProcess`]): the stages in the loop's order on one
//!   thread, the samples in memory;
//! - the Zenoh runtime (`nodes/runtime`): each process's nodes, their
//!   samples on the wire, through [`RemoteIo`].
//!
//! ```text
//!  ground-motion ──ground/accel──▶ numerical ──numerical/desired/i──▶ actuator i
//!        ▲                          │   ▲                                  │
//!        └──numerical/response──────┤   └──────plant/measurement/i──┐      │ actuator/command/i
//!            (lockstep window)      ▼                               │      ▼
//!                                 damper ──damper/command/i──────▶ plant i
//! ```
//!
//! No Zenoh here, and no I/O of its own: a kind's builder loads what it
//! needs through `rths-app`, and opens hardware only in [`Node::prepare`].

mod build;
mod kind;
mod local;
mod node;
mod ports;

pub use build::{Graph, Instance};
pub use kind::{Backend, BackendConfig, Context, Kind, LOGGER, NodeSpec, Registry, Setup};
pub use local::{InProcess, LocalNode};
pub use node::{DynNode, End, Fault, Io, Local, Node, RemoteIo, RunInfo};
pub use ports::{Direction, Input, Output, PortDecl, Ports, Role, Stage, Topics};
