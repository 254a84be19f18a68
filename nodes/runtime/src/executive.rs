//! The cyclic executive of one process: in realtime, the loop nodes that
//! share a process (one process per site) run each tick on one thread, their
//! stages one after the other in the graph's loop order, like the single real-time task of a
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
//! Each loop node sets itself up on its own thread (its ports, its backend,
//! the start), hands itself to the executive, and gets itself back with the
//! outcome when its steps end, to report its end there.

use std::{
    panic::{AssertUnwindSafe, catch_unwind},
    sync::mpsc,
};

use anyhow::Result;
use rths_app::{Launch, fault};
use rths_graph::Stage;

use crate::{Pacer, Start, context::SiblingFailed, live::LoopNode, priority};

/// A loop node handed to the executive, and where it goes back.
pub(crate) struct Member {
    live: LoopNode,
    start: Start,
    back: mpsc::Sender<Returned>,
}

/// A member after the run: the node and how its steps ended.
pub(crate) type Returned = (LoopNode, Result<()>);

enum Arrival {
    Member(String, Box<Member>),
    /// The node will not come: it stopped before its start, or runs its
    /// steps on its own thread.
    Gone,
}

/// The executive's seats, one per loop node of the process ([`Self::seat`]).
#[derive(Debug, Clone)]
pub struct Seats {
    tx: mpsc::Sender<Arrival>,
    names: Vec<String>,
}

/// A loop node's place in the executive. Dropped without [`Seat::run`], on
/// any path (an error, a panic), it tells the executive not to wait for it.
#[derive(Debug)]
pub struct Seat {
    name: String,
    tx: Option<mpsc::Sender<Arrival>>,
}

impl Seats {
    /// The seat of node `name`, if it is one of the process's loop nodes.
    pub fn seat(&self, name: &str) -> Option<Seat> {
        self.names.iter().any(|n| n == name).then(|| Seat {
            name: name.to_string(),
            tx: Some(self.tx.clone()),
        })
    }
}

impl Seat {
    /// Runs the node's steps on the executive, with the process's other
    /// loop nodes, and returns it when the run is over for it. `None`: the
    /// executive itself failed and the node is lost (a bug; the run's
    /// supervisor sees the node fall silent).
    pub(crate) fn run(mut self, live: LoopNode, start: Start) -> Option<Returned> {
        let tx = self.tx.take()?;
        let (back, returned) = mpsc::channel();
        let member = Box::new(Member { live, start, back });
        match tx.send(Arrival::Member(self.name.clone(), member)) {
            Ok(()) => returned.recv().ok(),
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

/// The seats of the loop nodes `names` and the executive that runs their
/// stages in `order` (the graph's loop order, this process's nodes): call
/// `run` on the executive's thread.
pub fn executive(names: Vec<String>, order: Vec<(String, Stage)>) -> (Seats, impl FnOnce(&Launch)) {
    let (tx, rx) = mpsc::channel();
    let expected = names.len();
    (Seats { tx, names }, move |launch: &Launch| {
        run(&rx, expected, &order, launch)
    })
}

/// Waits until each of the `expected` loop nodes has arrived or gone, then
/// runs the arrived ones' stages, tick after tick, in `order`. Each goes
/// back with its outcome as soon as its steps end. A node whose step fails
/// or panics stops the whole loop at that tick, as one fault stops a lab's
/// real-time target: every other node goes back at once too, so the plant
/// reaches its safe state without waiting for the run's supervisor, which
/// may be a cut link away.
fn run(rx: &mpsc::Receiver<Arrival>, expected: usize, order: &[(String, Stage)], launch: &Launch) {
    let mut members: Vec<(String, Member)> = Vec::new();
    for _ in 0..expected {
        match rx.recv() {
            Ok(Arrival::Member(name, m)) => members.push((name, *m)),
            Ok(Arrival::Gone) => {}
            Err(_) => break,
        }
    }
    let Some((_, first)) = members.first() else {
        return;
    };
    let pacer = Pacer::new(first.start.ticks(), first.live.ctx.spin);
    // The schedule: (member, stage, whether it is the member's last).
    let schedule: Vec<(usize, Stage, bool)> = order
        .iter()
        .filter_map(|(name, stage)| {
            let i = members.iter().position(|(n, _)| n == name)?;
            Some((i, *stage, stage.index() + 1 == members[i].1.live.stages))
        })
        .collect();
    priority::enter_loop(launch, "loop");
    let mut live: Vec<Option<Member>> = members.into_iter().map(|(_, m)| Some(m)).collect();
    let mut k = 0;
    while live.iter().any(Option::is_some) {
        pacer.wait(k);
        for &(i, stage, last) in &schedule {
            let Some(m) = &mut live[i] else { continue };
            let ended = if k >= m.start.steps {
                Some(Ok(()))
            } else {
                match step(m, stage, last, k, &pacer) {
                    Ok(()) if !(last && k + 1 >= m.start.steps) => None,
                    outcome => Some(outcome),
                }
            };
            if let Some(outcome) = ended
                && let Some(m) = live[i].take()
            {
                let failed = outcome.is_err().then(|| m.live.ctx.name.clone());
                let _ = m.back.send((m.live, outcome));
                if let Some(node) = failed {
                    for slot in &mut live {
                        if let Some(m) = slot.take() {
                            let stop = SiblingFailed {
                                node: node.clone(),
                                code: 3,
                            };
                            let _ = m.back.send((m.live, Err(stop.into())));
                        }
                    }
                    return;
                }
            }
        }
        // A member with no stage in the order (none) would never end.
        for slot in &mut live {
            if slot.as_ref().is_some_and(|m| m.live.stages == 0)
                && let Some(m) = slot.take()
            {
                let _ = m.back.send((m.live, Ok(())));
            }
        }
        k += 1;
    }
}

/// Stage `stage` of step k of member `m`, and after its last stage the
/// step's end; a panic is the node's fault.
fn step(m: &mut Member, stage: Stage, last: bool, k: u64, pacer: &Pacer) -> Result<()> {
    catch_unwind(AssertUnwindSafe(|| m.live.step(stage, &m.start, k)))
        .unwrap_or_else(|panic| {
            let name = &m.live.ctx.name;
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            Err(rths_graph::Fault::new(format!(
                "node {name}: panicked at step {k}: {what}"
            )))
        })
        .map_err(fault)?;
    if last {
        m.live.end_step(&m.start, k, pacer)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::{
        path::Path,
        sync::{Arc, Mutex},
        thread,
    };

    use rths_graph::{Fault, Io, Node};
    use rths_messages::Mode;

    use super::*;
    use crate::{NodeContext, context::Membership, live::LoopNode, session, wall_ns};

    type Trace = Arc<Mutex<Vec<(u64, String, usize)>>>;
    /// A probe's outcome, its step count and when it came back.
    type Ended = (Result<()>, u64, std::time::Instant);

    /// A node of two stages that records them, and fails or panics at a
    /// step.
    struct Probe {
        name: String,
        trace: Trace,
        fail_at: Option<u64>,
        panic_at: Option<u64>,
    }

    impl Node for Probe {
        fn step<I: Io + ?Sized>(&mut self, stage: Stage, io: &mut I) -> Result<(), Fault> {
            let k = io.k();
            if self.panic_at == Some(k) {
                panic!("probe {} panics", self.name);
            }
            if self.fail_at == Some(k) {
                return Err(Fault::new(format!("probe {} fails", self.name)));
            }
            self.trace
                .lock()
                .unwrap()
                .push((k, self.name.clone(), stage.index()));
            Ok(())
        }
    }

    /// Runs the probes `(name, fail_at, panic_at)` of one process on its
    /// executive, each of two stages, handed over from its own thread,
    /// started in reverse order, in the schedule `order`; `absent` have a
    /// seat but never come. Returns the trace and each probe's outcome and
    /// step count.
    fn run_probes(
        probes: &[(&str, Option<u64>, Option<u64>)],
        absent: &[&str],
        order: &[(&str, usize)],
        steps: u64,
    ) -> (Vec<(u64, String, usize)>, Vec<Ended>) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch");
        let mut launch = Launch::load(&root.join("all-simulated-by-site.toml")).unwrap();
        // A panic's report (a backtrace, in a debug build) takes longer than
        // the default: the nodes after it would stop on the overrun.
        launch.file.max_lag_s = 30.0;
        let names: Vec<String> = probes
            .iter()
            .map(|p| p.0)
            .chain(absent.iter().copied())
            .map(String::from)
            .collect();
        let order = order
            .iter()
            .map(|(n, s)| (n.to_string(), Stage::nth(*s)))
            .collect();
        let (seats, exec) = executive(names, order);
        let exec = {
            let launch = launch.clone();
            thread::spawn(move || exec(&launch))
        };
        let member = Membership {
            session: session::open(&[], &[], None, rths_messages::Mode::Lockstep).unwrap(),
            failed: Default::default(),
        };
        drop(absent.iter().map(|n| seats.seat(n)).collect::<Vec<_>>());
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
            .map(|&(name, fail_at, panic_at)| {
                let (launch, member, trace) = (launch.clone(), member.clone(), trace.clone());
                let seat = seats.seat(name).unwrap();
                let name = name.to_string();
                thread::spawn(move || {
                    let ctx = NodeContext::open(&name, launch, "probe", member).unwrap();
                    let probe = Probe {
                        name,
                        trace,
                        fail_at,
                        panic_at,
                    };
                    let live = LoopNode::bare(ctx, Box::new(probe), 2);
                    let (live, outcome) = seat.run(live, start).unwrap();
                    (
                        outcome,
                        live.ctx.counters().steps,
                        std::time::Instant::now(),
                    )
                })
            })
            .collect();
        let mut outcomes: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
        outcomes.reverse();
        exec.join().unwrap();
        let trace = trace.lock().unwrap().clone();
        (trace, outcomes)
    }

    /// Three nodes of two stages each, handed over from three threads:
    /// each tick runs their stages in the loop's order (interleaved across
    /// the nodes, as the numerical node's two stages bracket the others'),
    /// 400 times, and each counts its 400 steps.
    #[test]
    fn the_executive_runs_each_tick_in_the_loops_order() {
        let order = [
            ("ground-motion", 0),
            ("numerical", 0),
            ("damper", 0),
            ("numerical", 1),
            ("ground-motion", 1),
            ("damper", 1),
        ];
        let (trace, outcomes) = run_probes(
            &[
                ("ground-motion", None, None),
                ("numerical", None, None),
                ("damper", None, None),
            ],
            &[],
            &order,
            400,
        );
        let want: Vec<(u64, String, usize)> = (0..400)
            .flat_map(|k| order.iter().map(move |(n, s)| (k, n.to_string(), *s)))
            .collect();
        assert_eq!(trace, want);
        for (outcome, steps, _) in outcomes {
            assert!(outcome.is_ok());
            assert_eq!(steps, 400);
        }
    }

    /// A node that fails stops the loop with its fault, at once, and every
    /// other node with it; one that never comes holds nobody up.
    #[test]
    fn a_failed_node_stops_the_loop_and_every_node_ends_with_it() {
        let order = [
            ("ground-motion", 0),
            ("ground-motion", 1),
            ("numerical", 0),
            ("numerical", 1),
            ("damper", 0),
            ("damper", 1),
            ("actuator", 0),
            ("actuator", 1),
        ];
        let count = |trace: &[(u64, String, usize)], n: &str| {
            trace.iter().filter(|(_, m, s)| m == n && *s == 0).count()
        };
        let fault = |o: &Ended| format!("{:#}", o.0.as_ref().unwrap_err());
        // The numerical node fails at step 5: the ground motion (before it
        // in the order) has run step 5, the damper (after it) has not.
        let (trace, outcomes) = run_probes(
            &[
                ("ground-motion", None, None),
                ("numerical", Some(5), None),
                ("damper", None, None),
            ],
            &["actuator"],
            &order,
            50,
        );
        let counts = ["ground-motion", "numerical", "damper"].map(|n| count(&trace, n));
        assert_eq!(counts, [6, 5, 5]);
        assert_eq!(fault(&outcomes[1]), "probe numerical fails");
        for i in [0, 2] {
            assert!(
                fault(&outcomes[i]).contains("node numerical of this process failed"),
                "{}",
                fault(&outcomes[i])
            );
        }
        // A panic is the node's fault, naming the step; the others stop too.
        let (trace, outcomes) = run_probes(
            &[
                ("ground-motion", None, None),
                ("numerical", None, None),
                ("damper", None, Some(7)),
            ],
            &[],
            &order,
            50,
        );
        let counts = ["ground-motion", "numerical", "damper"].map(|n| count(&trace, n));
        assert_eq!(counts, [8, 8, 7]);
        assert!(
            fault(&outcomes[2]).contains("node damper: panicked at step 7: probe damper panics"),
            "{}",
            fault(&outcomes[2])
        );
        assert!(outcomes[0].0.is_err() && outcomes[1].0.is_err());
    }
}
