//! A loop node and one step of it: what a node's own crate implements, and
//! how its steps run on the node's own thread.

use anyhow::Result;
use rths_messages::{Mode, Payload};

use crate::{Input, NodeContext, Output, Start};

/// One step of the run as a loop node sees it: its context, the start, and
/// the step index k.
pub struct Step<'a> {
    pub ctx: &'a NodeContext,
    pub start: &'a Start,
    pub k: u64,
}

impl Step<'_> {
    /// The input at this step ([`Input::read`]).
    pub fn read<'i, T: Payload>(&self, input: &'i mut Input<T>) -> Result<&'i T> {
        input.read(self.ctx, self.start, self.k)
    }

    /// Publishes `value` as this step's sample.
    pub fn publish<T: Payload>(&self, output: &mut Output<T>, value: T) -> Result<()> {
        output.publish(self.k, value)
    }

    /// Simulation time of the step, k · dt [s].
    pub fn t(&self) -> f64 {
        self.k as f64 * (1.0 / self.start.rate_hz)
    }
}

/// A node that runs the run's steps ([`crate::run_loop_node`]): one call per step,
/// so that the nodes of one process can run on one thread in realtime.
pub trait LoopNode: Send {
    /// Step k: read the inputs, compute, publish.
    fn step(&mut self, step: &Step) -> Result<()>;

    /// After the last step or the fault that stopped the steps (`outcome`):
    /// a safe state, the node's closing detail.
    fn finish(&mut self, _ctx: &NodeContext, _start: &Start, _outcome: &Result<()>) {}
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
        node.step(&Step { ctx, start, k })?;
        ctx.end_step(k, start.mode, &pacer)?;
    }
    Ok(())
}
