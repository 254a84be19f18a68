//! A loop node as its process runs it: its context, its kind's node and
//! its ports on Zenoh; its stages stepped, its steps ended, its safe state.

use anyhow::Result;
use rths_app::{error::describe, fault};
use rths_graph::{DynNode, End, Fault, Stage};
use rths_messages::Mode;

use crate::{
    NodeContext, Pacer, Start,
    wire::{Stepping, Wire},
};

/// How often a node's own counts (a backend's) go into its status [steps].
const COUNTS_EVERY: u64 = 256;

/// A loop node of this process: its context, its kind's node and its ports.
pub(crate) struct LoopNode {
    pub(crate) ctx: NodeContext,
    node: Box<dyn DynNode>,
    wire: Wire,
    /// Its stages, in order.
    pub(crate) stages: usize,
}

impl LoopNode {
    /// Node `node` of `stages` stages on its context and ports.
    pub(crate) fn new(ctx: NodeContext, node: Box<dyn DynNode>, wire: Wire, stages: usize) -> Self {
        Self {
            ctx,
            node,
            wire,
            stages,
        }
    }

    /// A node of `stages` stages without ports (the executive's tests).
    #[cfg(test)]
    pub(crate) fn bare(ctx: NodeContext, node: Box<dyn DynNode>, stages: usize) -> Self {
        Self {
            ctx,
            node,
            wire: Wire::empty(),
            stages,
        }
    }

    /// Stage `stage` of step `k`.
    pub(crate) fn step(&mut self, stage: Stage, start: &Start, k: u64) -> Result<(), Fault> {
        let mut io = Stepping {
            ctx: &self.ctx,
            start,
            info: start.info(),
            k,
            wire: &mut self.wire,
        };
        self.node.step_remote(stage, &mut io)
    }

    /// After the last stage of step `k`: the step counted, its deadline
    /// checked, the node's counts now and then.
    pub(crate) fn end_step(&self, start: &Start, k: u64, pacer: &Pacer) -> Result<()> {
        if k.is_multiple_of(COUNTS_EVERY) {
            self.ctx.set_backend_counts(&self.node.counts());
        }
        self.ctx.end_step(k, start.mode, pacer)
    }

    /// Every stage of the node's steps on its own thread: in realtime each
    /// step after its tick.
    pub(crate) fn run_steps(&mut self, start: &Start) -> Result<()> {
        let pacer = self.ctx.pacer(start);
        for k in 0..start.steps {
            if start.mode == Mode::Realtime {
                pacer.wait(k);
            }
            for s in 0..self.stages {
                self.step(Stage::nth(s), start, k).map_err(fault)?;
            }
            self.end_step(start, k, &pacer)?;
        }
        Ok(())
    }

    /// Opens what the node drives outside the process.
    pub(crate) fn prepare(&mut self) -> Result<()> {
        self.node.prepare()
    }

    /// Its safe state and closing words, however the steps ended.
    pub(crate) fn finish(&mut self, start: &Start, outcome: &Result<()>) {
        let end = End {
            run: start.info(),
            steps: self.ctx.counters().steps,
            outcome: outcome.as_ref().map(|_| ()).map_err(describe),
        };
        if let Some(detail) = self.node.finish(&end) {
            self.ctx.set_detail(detail);
        }
        self.ctx.set_backend_counts(&self.node.counts());
    }
}
