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

use crate::{Pacer, Start, node::LoopNode, priority};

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
/// back with its outcome as soon as its steps end: a node whose step fails
/// or panics leaves the schedule at once, so that it reports its fault (and
/// the plant reaches its safe state) while the others go on until the
/// run's supervisor aborts them.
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
                let _ = m.back.send((m.live, outcome));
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
