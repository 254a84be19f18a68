//! The cyclic executive of one process: in realtime, the loop nodes that
//! share a process (one process per site) run each tick on one thread, one
//! after the other in dataflow order, like the single real-time task of a
//! lab's controller (the seed's xPC targets).
//!
//! Each node would otherwise sleep to the same tick on its own thread and
//! race its neighbours: whether the numerical node integrates with ground
//! sample k or k − 1, whether the plant applies command k or k − 1, would
//! change from tick to tick, a loop delay that jitters by a step inside one
//! host, which the tracking compensation cannot lead. On one thread the
//! order is fixed, and a tick costs no hand-over between threads (a futex
//! wake and a context switch each, about five a tick per site when each node
//! had its own thread). Zenoh hands a sample to a subscriber of the same
//! session inside `put`, so what a node published is in its successor's
//! input when the successor's step starts. After a late tick the process
//! catches up one whole step at a time. Between processes (sites) the
//! newest sample still wins.
//!
//! Each loop node sets itself up on its own thread (inputs, outputs, the
//! start), hands its context and its [`LoopNode`] to the executive, and gets
//! them back with the outcome when its steps end, to report its end there.

use std::{
    panic::{AssertUnwindSafe, catch_unwind},
    sync::mpsc,
};

use anyhow::Result;
use rths_app::{Launch, fault};
use rths_messages::NodeKind;

use crate::{
    NodeContext, Pacer, Start, priority,
    step::{LoopNode, Step, run_steps},
};

/// A loop node handed to the executive, and where it goes back.
pub(crate) struct Member {
    kind: NodeKind,
    ctx: NodeContext,
    node: Box<dyn LoopNode>,
    start: Start,
    back: mpsc::Sender<Returned>,
}

/// A member after the run: its context, its node and how its steps ended.
pub(crate) type Returned = (NodeContext, Box<dyn LoopNode>, Result<()>);

enum Arrival {
    Member(Box<Member>),
    /// The node will not come: it stopped before its start, or runs its
    /// steps on its own thread.
    Gone,
}

/// The executive's seats, one per loop node of the process ([`Self::seat`]).
#[derive(Debug, Clone)]
pub struct Seats {
    tx: mpsc::Sender<Arrival>,
    kinds: Vec<NodeKind>,
}

/// A loop node's place in the executive. Dropped without [`Seat::run`], on
/// any path (an error, a panic), it tells the executive not to wait for it.
#[derive(Debug)]
pub struct Seat {
    kind: NodeKind,
    tx: Option<mpsc::Sender<Arrival>>,
}

impl Seats {
    /// The seat of `kind`, if it is one of the process's loop nodes.
    pub fn seat(&self, kind: NodeKind) -> Option<Seat> {
        self.kinds.contains(&kind).then(|| Seat {
            kind,
            tx: Some(self.tx.clone()),
        })
    }
}

impl Seat {
    /// Runs the node's steps on the executive, with the process's other
    /// loop nodes, and returns them when the run is over for it. `None`: the
    /// executive itself failed and the context is lost (a bug; the run's
    /// supervisor sees the node fall silent).
    pub(crate) fn run(
        mut self,
        ctx: NodeContext,
        node: Box<dyn LoopNode>,
        start: Start,
    ) -> Option<Returned> {
        let tx = self.tx.take()?;
        let (back, returned) = mpsc::channel();
        let member = Box::new(Member {
            kind: self.kind,
            ctx,
            node,
            start,
            back,
        });
        match tx.send(Arrival::Member(member)) {
            Ok(()) => returned.recv().ok(),
            // The executive is gone (it cannot be, while the process runs):
            // the node runs its own steps.
            Err(mpsc::SendError(Arrival::Member(m))) => {
                let Member {
                    mut ctx,
                    mut node,
                    start,
                    ..
                } = *m;
                let outcome = run_steps(&mut ctx, &mut *node, &start);
                Some((ctx, node, outcome))
            }
            Err(_) => None,
        }
    }
}

impl Drop for Seat {
    fn drop(&mut self) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Arrival::Gone);
        }
    }
}

/// The seats of the loop nodes `kinds` and the executive that runs them:
/// call `run` on the executive's thread.
pub fn executive(kinds: Vec<NodeKind>) -> (Seats, impl FnOnce(&Launch)) {
    let (tx, rx) = mpsc::channel();
    let order = kinds.clone();
    (Seats { tx, kinds }, move |launch: &Launch| {
        run(&rx, &order, launch)
    })
}

/// Waits until each of the loop nodes `order` has arrived or gone, then runs
/// the arrived ones' steps, tick after tick, in that order. Each goes back with
/// its outcome as soon as its steps end: a node whose step fails or panics
/// leaves the schedule at once, so that it reports its fault (and the
/// plant reaches its safe state) while the others go on until the run's
/// supervisor aborts them.
fn run(rx: &mpsc::Receiver<Arrival>, order: &[NodeKind], launch: &Launch) {
    let mut members: Vec<Member> = Vec::new();
    for _ in order {
        match rx.recv() {
            Ok(Arrival::Member(m)) => members.push(*m),
            Ok(Arrival::Gone) => {}
            Err(_) => break,
        }
    }
    let Some(first) = members.first() else {
        return;
    };
    let pacer = Pacer::new(first.start.ticks(), first.ctx.spin);
    members.sort_by_key(|m| m.kind.loop_position());
    priority::enter_loop(launch, "loop");
    let mut live: Vec<Option<Member>> = members.into_iter().map(Some).collect();
    let mut k = 0;
    while live.iter().any(Option::is_some) {
        pacer.wait(k);
        for slot in &mut live {
            let Some(m) = slot else { continue };
            let ended = if k >= m.start.steps {
                Some(Ok(()))
            } else {
                match step(m, k, &pacer) {
                    Ok(()) if k + 1 < m.start.steps => None,
                    outcome => Some(outcome),
                }
            };
            if let Some(outcome) = ended
                && let Some(m) = slot.take()
            {
                let _ = m.back.send((m.ctx, m.node, outcome));
            }
        }
        k += 1;
    }
}

/// Step k of member `m`, and its end ([`NodeContext::end_step`]); a panic
/// is the node's fault.
fn step(m: &mut Member, k: u64, pacer: &Pacer) -> Result<()> {
    let step = Step {
        ctx: &m.ctx,
        start: &m.start,
        k,
    };
    catch_unwind(AssertUnwindSafe(|| m.node.step(&step)))
        .unwrap_or_else(|panic| {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            Err(fault(format!(
                "node {}: panicked at step {k}: {what}",
                m.kind
            )))
        })
        .and_then(|()| m.ctx.end_step(k, m.start.mode, pacer))
}

#[cfg(test)]
mod tests {
    use std::{
        path::Path,
        sync::{Arc, Mutex},
        thread,
    };

    use rths_messages::Mode;

    use super::*;
    use crate::{context::Membership, session, wall_ns};

    #[test]
    fn only_the_process_loop_nodes_have_a_seat() {
        let (seats, _run) = executive(vec![NodeKind::Actuator, NodeKind::Plant]);
        assert!(seats.seat(NodeKind::Plant).is_some());
        assert!(seats.seat(NodeKind::Damper).is_none());
        assert!(seats.seat(NodeKind::Logger).is_none());
    }

    type Trace = Arc<Mutex<Vec<(u64, NodeKind)>>>;
    /// A probe's outcome, its step count and when it came back.
    type Ended = (Result<()>, u64, std::time::Instant);

    /// A loop node that records its steps, and fails or panics at a step.
    struct Probe {
        kind: NodeKind,
        trace: Trace,
        fail_at: Option<u64>,
        panic_at: Option<u64>,
    }

    impl LoopNode for Probe {
        fn step(&mut self, step: &Step) -> Result<()> {
            let k = step.k;
            if self.panic_at == Some(k) {
                panic!("probe {} panics", self.kind);
            }
            if self.fail_at == Some(k) {
                anyhow::bail!("probe {} fails", self.kind);
            }
            self.trace.lock().unwrap().push((k, self.kind));
            Ok(())
        }
    }

    /// Runs the probes `(name, fail_at, panic_at)` of one process on its
    /// executive, each handed over from its own thread, started in reverse
    /// order; `absent` have a seat but never come. Returns the trace and
    /// each probe's outcome and step count.
    fn run_probes(
        probes: &[(NodeKind, Option<u64>, Option<u64>)],
        absent: &[NodeKind],
        steps: u64,
    ) -> (Vec<(u64, NodeKind)>, Vec<Ended>) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch");
        let mut launch = Launch::load(&root.join("all-simulated-by-site.toml")).unwrap();
        // A panic's report (a backtrace, in a debug build) takes longer than
        // the default: the nodes after it would stop on the overrun.
        launch.file.max_lag_s = 30.0;
        let kinds: Vec<NodeKind> = probes.iter().map(|p| p.0).chain(absent.to_vec()).collect();
        let (seats, exec) = executive(
            NodeKind::LOOP
                .into_iter()
                .filter(|n| kinds.contains(n))
                .collect(),
        );
        let exec = {
            let launch = launch.clone();
            thread::spawn(move || exec(&launch))
        };
        let member = Membership {
            session: session::open(&[], &[], None).unwrap(),
            failed: Default::default(),
        };
        drop(absent.iter().map(|n| seats.seat(*n)).collect::<Vec<_>>());
        // Far enough ahead that the threads have joined (an overrun of
        // max_lag_s would fault every node).
        let start = Start {
            steps,
            rate_hz: 2_000.0,
            mode: Mode::Realtime,
            t0_wall_ns: wall_ns() + 300_000_000,
            params: launch.run_params(),
        };
        let trace = Trace::default();
        let threads: Vec<_> = probes
            .iter()
            .rev()
            .map(|&(kind, fail_at, panic_at)| {
                let (launch, member, trace) = (launch.clone(), member.clone(), trace.clone());
                let seat = seats.seat(kind).unwrap();
                thread::spawn(move || {
                    let ctx = NodeContext::open(kind, launch, "probe", Some(member)).unwrap();
                    let probe = Probe {
                        kind,
                        trace,
                        fail_at,
                        panic_at,
                    };
                    let (ctx, _, outcome) = seat.run(ctx, Box::new(probe), start).unwrap();
                    (outcome, ctx.counters().steps, std::time::Instant::now())
                })
            })
            .collect();
        let mut outcomes: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
        outcomes.reverse();
        exec.join().unwrap();
        let trace = trace.lock().unwrap().clone();
        (trace, outcomes)
    }

    /// Three nodes handed over from three threads: each tick runs them one
    /// after the other in dataflow order, 400 times, and each counts its
    /// 400 steps.
    #[test]
    fn the_executive_runs_each_tick_in_dataflow_order() {
        let (trace, outcomes) = run_probes(
            &[
                (NodeKind::GroundMotion, None, None),
                (NodeKind::Numerical, None, None),
                (NodeKind::Damper, None, None),
            ],
            &[],
            400,
        );
        let order = [
            NodeKind::GroundMotion,
            NodeKind::Numerical,
            NodeKind::Damper,
        ];
        let want: Vec<(u64, NodeKind)> = (0..400)
            .flat_map(|k| order.iter().map(move |n| (k, *n)))
            .collect();
        assert_eq!(trace, want);
        for (outcome, steps, _) in outcomes {
            assert!(outcome.is_ok());
            assert_eq!(steps, 400);
        }
    }

    /// A node that fails leaves the schedule with its fault, at once, one
    /// that panics with a fault naming the step, one that never comes holds
    /// nobody up, and the others run every step.
    #[test]
    fn a_failed_or_panicked_node_leaves_and_the_others_go_on() {
        let (trace, outcomes) = run_probes(
            &[
                (NodeKind::GroundMotion, None, None),
                (NodeKind::Numerical, Some(5), None),
                (NodeKind::Damper, None, Some(7)),
            ],
            &[NodeKind::Actuator],
            50,
        );
        let count = |n: NodeKind| trace.iter().filter(|(_, m)| *m == n).count();
        assert_eq!(
            (
                count(NodeKind::GroundMotion),
                count(NodeKind::Numerical),
                count(NodeKind::Damper)
            ),
            (50, 5, 7)
        );
        assert!(outcomes[0].0.is_ok() && outcomes[0].1 == 50);
        let fault = |i: usize| format!("{:#}", outcomes[i].0.as_ref().unwrap_err());
        assert_eq!(fault(1), "probe numerical fails");
        assert!(
            fault(2).contains("node damper: panicked at step 7: probe damper panics"),
            "{}",
            fault(2)
        );
        assert_eq!((outcomes[1].1, outcomes[2].1), (5, 7));
        // Each stopped node came back when it stopped, to report at once.
        assert!(outcomes[1].2 < outcomes[2].2 && outcomes[2].2 < outcomes[0].2);
    }
}
