//! A loop node's life in its process: joining the run, its ports, its
//! backend opened, the start, its steps (on its own thread, or handed to
//! the process's executive), its safe state and final report (bad input →
//! exit 2, a fault → exit 3).

use anyhow::Result;
use rths_app::{
    error::{describe, exit_code},
    fault,
};
use rths_graph::{DynNode, End, Fault, Instance, Stage};
use rths_messages::Mode;

use crate::{
    NodeContext, Pacer, Start,
    context::SiblingFailed,
    process::Process,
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
    fn run_steps(&mut self, start: &Start) -> Result<()> {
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

    /// Its safe state and closing words, however the steps ended.
    fn finish(&mut self, start: &Start, outcome: &Result<()>) {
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

/// Runs node `instance` of the process: joins the run, declares its ports,
/// opens what it drives, waits for the start and runs its steps, in
/// realtime on the process's executive when it has one. Returns the exit
/// code.
pub(crate) fn run_loop_node(instance: Instance, process: &Process) -> i32 {
    let name = instance.spec.name.clone();
    // Held from here, so that on any early end the executive stops waiting.
    let seat = process.seat(&name);
    let stages = instance.stages.len();
    let publisher = |t: &str| process.publisher_of(t);
    let ready = NodeContext::open(&name, process.launch.clone(), &process.run, process.member.clone())
        .and_then(|ctx| {
            let wire = Wire::declare(&ctx, &instance, publisher)?;
            Ok((ctx, wire))
        });
    let (ctx, wire) = match ready {
        Ok(r) => r,
        Err(e) => return report(&name, process, &e),
    };
    let mut node = instance.node;
    if let Err(e) = node.prepare() {
        let code = report(&name, process, &e);
        ctx.finish(&Err(e));
        return code;
    }
    let mut live = LoopNode {
        ctx,
        node,
        wire,
        stages,
    };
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
pub(crate) fn report(name: &str, process: &Process, e: &anyhow::Error) -> i32 {
    if let Some(s) = e.downcast_ref::<SiblingFailed>() {
        return s.code;
    }
    eprintln!("{name}: error: {}", describe(e));
    let code = exit_code(e);
    process.record_failure(name, code);
    code
}
