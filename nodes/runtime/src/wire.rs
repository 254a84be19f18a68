//! A node's ports on Zenoh ([`Wire`]), declared from its kind's
//! declaration, and the transport its steps run through ([`Stepping`],
//! [`rths_graph::RemoteIo`]).

use anyhow::Result;
use rths_app::error::describe;
use rths_graph::{Direction, Fault, Instance, RemoteIo, Role, RunInfo};
use rths_messages::Body;

use crate::{NodeContext, Start, input::RemoteInput, output::RemoteOutput};

/// One port of a node on Zenoh.
enum Port {
    In(RemoteInput),
    Out(RemoteOutput),
}

/// A node's ports, by their index in its declaration.
pub(crate) struct Wire {
    ports: Vec<Port>,
}

impl Wire {
    /// No ports.
    #[cfg(test)]
    pub(crate) fn empty() -> Self {
        Self { ports: Vec::new() }
    }

    /// Subscribes to the node's inputs and declares its outputs;
    /// `publisher` names each input's publisher (for messages).
    pub(crate) fn declare(
        ctx: &NodeContext,
        node: &Instance,
        publisher: impl Fn(&str) -> String,
    ) -> Result<Self> {
        let ports = node
            .ports
            .iter()
            .map(|p| {
                Ok(match p.direction {
                    Direction::Input => Port::In(RemoteInput::declare(
                        &ctx.session,
                        &ctx.run,
                        ctx.shared.clone(),
                        p,
                        &publisher(&p.topic),
                    )?),
                    Direction::Output => Port::Out(RemoteOutput::declare(
                        &ctx.session,
                        &ctx.run,
                        &ctx.name,
                        &p.topic,
                        ctx.shared.clone(),
                        ctx.start.clone(),
                        ctx.launch.file.mode.into(),
                    )?),
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self { ports })
    }
}

/// Step `k` of a node: its context, the run's start and its ports.
pub(crate) struct Stepping<'a> {
    pub(crate) ctx: &'a NodeContext,
    pub(crate) start: &'a Start,
    pub(crate) info: RunInfo,
    pub(crate) k: u64,
    pub(crate) wire: &'a mut Wire,
}

fn fault(e: anyhow::Error) -> Fault {
    Fault::new(describe(&e))
}

impl RemoteIo for Stepping<'_> {
    fn k(&self) -> u64 {
        self.k
    }

    fn run(&self) -> &RunInfo {
        &self.info
    }

    fn read_port(&mut self, port: usize, role: Role) -> Result<Option<(u64, &Body)>, Fault> {
        match self.wire.ports.get_mut(port) {
            Some(Port::In(input)) => input
                .read(self.ctx, self.start, self.k, role)
                .map_err(fault),
            _ => Err(Fault::new(format!(
                "node {}: port {port} is no input",
                self.ctx.name
            ))),
        }
    }

    fn publish_port(&mut self, port: usize, body: Body) -> Result<(), Fault> {
        match self.wire.ports.get_mut(port) {
            Some(Port::Out(output)) => output.publish(self.k, body).map_err(fault),
            _ => Err(Fault::new(format!(
                "node {}: port {port} is no output",
                self.ctx.name
            ))),
        }
    }
}
