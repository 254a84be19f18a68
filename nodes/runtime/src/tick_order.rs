//! The order in which the loop nodes of one process run each realtime tick.
//!
//! Nodes that share a process (one process per site) would otherwise each
//! sleep to the same tick and race: whether the numerical node integrates
//! with ground sample k or k − 1, whether the plant applies command k or
//! k − 1, would change from tick to tick, a loop delay that jitters by a step
//! inside one host, which the tracking compensation cannot lead. Like the
//! single real-time task of a lab's controller, a process runs its nodes in
//! dataflow order: the first sleeps to the tick, each next one starts step k
//! when the one before it has finished step k, and the first starts step
//! k + 1 only when the last has finished step k, so after a late tick the
//! process catches up one whole step at a time. Zenoh hands a sample to a
//! subscriber of the same session inside `put`, so what a node published is
//! in its successor's input when the successor starts. Between processes
//! (sites) the newest sample still wins.

use std::{
    sync::{Condvar, Mutex},
    time::{Duration, Instant},
};

/// The dataflow order of one step (the in-process simulation's): the ground
/// sample, the structure's desired motion, the actuator command, the
/// plant's measurement, then the damper command from that measurement.
pub const LOOP_ORDER: [&str; 5] = ["ground-motion", "numerical", "actuator", "plant", "damper"];

/// The loop nodes of one process, in [`LOOP_ORDER`], and how far each has come.
#[derive(Debug)]
pub struct TickOrder {
    slots: Vec<Slot>,
}

#[derive(Debug)]
struct Slot {
    name: &'static str,
    state: Mutex<SlotState>,
    finished: Condvar,
}

impl Slot {
    /// Waits until this node has finished `steps` steps (`Some(true)`), has
    /// stopped (`Some(false)`), or `deadline` passes (`None`).
    fn wait_for(&self, steps: u64, deadline: Instant) -> Option<bool> {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if st.steps >= steps {
                return Some(true);
            }
            if st.gone {
                return Some(false);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            st = self
                .finished
                .wait_timeout(st, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

#[derive(Debug, Default)]
struct SlotState {
    /// Steps finished (step k done: k + 1).
    steps: u64,
    /// The node has stopped (its last step, a fault, or its thread is gone).
    gone: bool,
}

/// When a node may run its step.
#[derive(Debug, PartialEq, Eq)]
pub enum Turn {
    /// Now: the node before it has finished this step.
    After(&'static str),
    /// At the tick: no node runs before it (or all before it have stopped).
    Pace,
    /// The node it waits on (the one before it; for the first, the last)
    /// has not handed it the step within the timeout.
    TimedOut(&'static str),
}

impl TickOrder {
    /// The loop nodes among `names`, in [`LOOP_ORDER`]; others (the logger)
    /// are not paced.
    pub fn new(names: &[String]) -> Self {
        let slots = LOOP_ORDER
            .iter()
            .filter(|n| names.iter().any(|m| m == *n))
            .map(|&name| Slot {
                name,
                state: Mutex::default(),
                finished: Condvar::new(),
            })
            .collect();
        Self { slots }
    }

    /// The nodes in the order they run.
    pub fn names(&self) -> Vec<&'static str> {
        self.slots.iter().map(|s| s.name).collect()
    }

    fn index(&self, name: &str) -> Option<usize> {
        self.slots.iter().position(|s| s.name == name)
    }

    /// Waits until `name` may run step `k`: the nearest node before it that
    /// is still running has finished step k. The first node waits until the
    /// last has finished step k − 1 (then sleeps to the tick), so that after
    /// a late tick no node runs ahead of the others: the process catches up
    /// one whole step at a time, as a cyclic executive would. At most
    /// `timeout`.
    pub fn wait_turn(&self, name: &str, k: u64, timeout: Duration) -> Turn {
        let Some(i) = self.index(name) else {
            return Turn::Pace;
        };
        let deadline = Instant::now() + timeout;
        if i == 0 {
            if k > 0 {
                for last in self.slots[1..].iter().rev() {
                    match last.wait_for(k, deadline) {
                        Some(true) => break,
                        Some(false) => {} // stopped: the one before it
                        None => return Turn::TimedOut(last.name),
                    }
                }
            }
            return Turn::Pace;
        }
        for before in self.slots[..i].iter().rev() {
            match before.wait_for(k + 1, deadline) {
                Some(true) => return Turn::After(before.name),
                Some(false) => {}
                None => return Turn::TimedOut(before.name),
            }
        }
        Turn::Pace
    }

    /// `name` has finished step `k`.
    pub fn done(&self, name: &str, k: u64) {
        self.update(name, |st| st.steps = st.steps.max(k + 1));
    }

    /// `name` has stopped: the nodes after it no longer wait on it.
    pub fn leave(&self, name: &str) {
        self.update(name, |st| st.gone = true);
    }

    fn update(&self, name: &str, f: impl FnOnce(&mut SlotState)) {
        if let Some(slot) = self.index(name).map(|i| &self.slots[i]) {
            f(&mut slot.state.lock().unwrap_or_else(|p| p.into_inner()));
            slot.finished.notify_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::{
        sync::{Arc, Mutex},
        thread,
    };

    use super::*;

    fn order(names: &[&str]) -> TickOrder {
        TickOrder::new(&names.iter().map(|n| n.to_string()).collect::<Vec<_>>())
    }

    #[test]
    fn a_process_runs_its_loop_nodes_in_dataflow_order() {
        let site = order(&["logger", "damper", "numerical", "ground-motion"]);
        assert_eq!(site.names(), ["ground-motion", "numerical", "damper"]);
        let physical = order(&["plant", "actuator"]);
        assert_eq!(physical.names(), ["actuator", "plant"]);
        assert_eq!(
            site.wait_turn("ground-motion", 0, Duration::ZERO),
            Turn::Pace
        );
        assert_eq!(site.wait_turn("logger", 0, Duration::ZERO), Turn::Pace);
    }

    /// Three threads that each would run at once: the steps run one whole
    /// step at a time, each in order, 2000 times, with no sleeps to hide a
    /// race.
    #[test]
    fn each_step_runs_after_the_one_before_it_finished() {
        let names = ["ground-motion", "numerical", "damper"];
        let chain = Arc::new(order(&names));
        let trace = Arc::new(Mutex::new(Vec::new()));
        let steps = 2000u64;
        let threads: Vec<_> = names
            .iter()
            .map(|&name| {
                let (chain, trace) = (chain.clone(), trace.clone());
                thread::spawn(move || {
                    for k in 0..steps {
                        let turn = chain.wait_turn(name, k, Duration::from_secs(10));
                        assert_ne!(turn, Turn::TimedOut("ground-motion"));
                        trace.lock().unwrap().push((k, name));
                        chain.done(name, k);
                    }
                    chain.leave(name);
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        let trace = trace.lock().unwrap();
        let want: Vec<(u64, &str)> = (0..steps)
            .flat_map(|k| names.iter().map(move |n| (k, *n)))
            .collect();
        assert_eq!(*trace, want);
    }

    #[test]
    fn a_stopped_node_is_skipped_and_a_stuck_one_times_out() {
        let chain = order(&["ground-motion", "numerical", "damper"]);
        chain.done("ground-motion", 0);
        // numerical is stuck in step 0: damper gives up after the timeout.
        let t = Instant::now();
        assert_eq!(
            chain.wait_turn("damper", 0, Duration::from_millis(50)),
            Turn::TimedOut("numerical")
        );
        assert!(t.elapsed() >= Duration::from_millis(50));
        // numerical stopped: damper follows ground-motion, then paces itself.
        chain.leave("numerical");
        assert_eq!(
            chain.wait_turn("damper", 0, Duration::ZERO),
            Turn::After("ground-motion")
        );
        // The first node waits for the last to finish the step before.
        assert_eq!(
            chain.wait_turn("ground-motion", 1, Duration::ZERO),
            Turn::TimedOut("damper")
        );
        chain.done("damper", 0);
        assert_eq!(
            chain.wait_turn("ground-motion", 1, Duration::ZERO),
            Turn::Pace
        );
        chain.leave("ground-motion");
        assert_eq!(chain.wait_turn("damper", 1, Duration::ZERO), Turn::Pace);
    }
}
