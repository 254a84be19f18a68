//! The shell every node shares: config loading (bad input → exit 2),
//! session, start, the node's steps, the final report (fault → exit 3). A
//! node's own crate gives its setup and its [`LoopNode`].

use anyhow::Result;
use rths_app::{
    Launch,
    error::{bad_input, describe, exit_code},
};
use rths_messages::{Mode, NodeKind};

use crate::{LoopNode, NodeContext, context::SiblingFailed, process::NodeArgs, step::run_steps};

/// Runs node `kind`: `setup` loads its configuration before it joins the
/// run, `body` declares its inputs and outputs, calls
/// [`NodeContext::wait_start`] (which announces Ready) and does its work.
/// Returns the process exit code.
pub fn run_node<T>(
    kind: NodeKind,
    args: &NodeArgs,
    setup: impl FnOnce(&Launch) -> Result<T>,
    body: impl FnOnce(&mut NodeContext, T) -> Result<()>,
) -> i32 {
    let (mut ctx, state) = match open_node(kind, args, setup) {
        Ok(o) => o,
        Err(code) => return code,
    };
    let outcome = body(&mut ctx, state);
    conclude(kind, args, ctx, &outcome)
}

/// Runs loop node `kind`: `setup` loads its configuration, `build` declares
/// its inputs and outputs and makes the [`LoopNode`]; then the node waits for
/// the start and runs its steps, in realtime paced by the wall clock, on the
/// process's executive when it shares one. Returns the exit code.
pub fn run_loop_node<T, N: LoopNode + 'static>(
    kind: NodeKind,
    args: &NodeArgs,
    setup: impl FnOnce(&Launch) -> Result<T>,
    build: impl FnOnce(&mut NodeContext, T) -> Result<N>,
) -> i32 {
    // Held from here, so that on any early end the executive stops waiting.
    let seat = args.process.as_ref().and_then(|p| p.seat(kind));
    let (mut ctx, state) = match open_node(kind, args, setup) {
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
                        eprintln!("{kind}: error: the process's executive failed");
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
    conclude(kind, args, ctx, &outcome)
}

/// Reports a node's error and returns its exit code; a node of a shared
/// process also records it for its siblings.
fn report(kind: NodeKind, args: &NodeArgs, e: &anyhow::Error) -> i32 {
    if let Some(s) = e.downcast_ref::<SiblingFailed>() {
        return s.code;
    }
    eprintln!("{kind}: error: {}", describe(e));
    let code = exit_code(e);
    if let Some(p) = &args.process {
        p.record_failure(kind, code);
    }
    code
}

/// Loads the launch file and the node's configuration, enters realtime
/// scheduling (a node on its own) and joins the run; or the exit code.
fn open_node<T>(
    kind: NodeKind,
    args: &NodeArgs,
    setup: impl FnOnce(&Launch) -> Result<T>,
) -> Result<(NodeContext, T), i32> {
    let launch = Launch::load(&args.launch).map_err(|e| report(kind, args, &bad_input(e)))?;
    let state = setup(&launch).map_err(|e| report(kind, args, &e))?;
    if args.process.is_none()
        && kind.is_loop()
        && let Some(entry) = launch.node(kind.name())
        && let Err(e) = crate::priority::enter_realtime(&launch, &[entry])
    {
        return Err(report(kind, args, &e));
    }
    let member = args.process.as_ref().map(|p| p.member.clone());
    let ctx =
        NodeContext::open(kind, launch, &args.run, member).map_err(|e| report(kind, args, &e))?;
    Ok((ctx, state))
}

/// The node's final report: its exit code, and its last status.
fn conclude(kind: NodeKind, args: &NodeArgs, ctx: NodeContext, outcome: &Result<()>) -> i32 {
    let code = match outcome {
        Ok(()) => 0,
        Err(e) => report(kind, args, e),
    };
    ctx.finish(outcome);
    code
}
