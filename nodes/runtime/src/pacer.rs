//! Wall-clock pacing of the realtime loop.

use std::{cell::Cell, thread, time::Duration};

use rths_messages::Ticks;

use crate::wall_ns;

/// Waits for each tick of the run's [`Ticks`]: sleeps until `spin` before
/// the tick, then busy-waits (waking from idle costs ~100 µs on a VM).
pub struct Pacer {
    ticks: Ticks,
    spin: Duration,
    /// When the loop last waited for a tick or rested [wall ns].
    rested_ns: Cell<u64>,
}

/// A loop behind its ticks for this long without a break...
const CATCH_UP_SLICE_NS: u64 = 20_000_000;
/// ...rests this long before the next step, so that its process's other
/// threads, below the loop's SCHED_FIFO priority and on its CPU (Zenoh's
/// receive path, which carries the abort and the other site's samples, and
/// the heartbeats), keep about 5 % of the CPU, as the kernel's RT
/// throttling keeps for ordinary threads. Without it an overloaded site
/// catching up step after step never reads an abort.
const CATCH_UP_REST: Duration = Duration::from_millis(1);

impl Pacer {
    /// Pacing on `ticks`, busy-waiting the last `spin` before each.
    pub fn new(ticks: Ticks, spin: Duration) -> Self {
        Self {
            ticks,
            spin,
            rested_ns: Cell::new(ticks.t0_ns()),
        }
    }

    /// The schedule it paces.
    pub fn ticks(&self) -> &Ticks {
        &self.ticks
    }

    /// Waits for tick k; behind the ticks, rests [`CATCH_UP_REST`] after
    /// each [`CATCH_UP_SLICE_NS`] without a wait.
    pub fn wait(&self, k: u64) {
        let due = self.ticks.due(k);
        let now = wall_ns();
        if now >= due {
            if now.saturating_sub(self.rested_ns.get()) > CATCH_UP_SLICE_NS {
                thread::sleep(CATCH_UP_REST);
                self.rested_ns.set(wall_ns());
            }
            return;
        }
        self.rested_ns.set(now);
        loop {
            let now = wall_ns();
            if now >= due {
                return;
            }
            let left = Duration::from_nanos(due - now);
            if left > self.spin {
                thread::sleep(left - self.spin);
            } else {
                std::hint::spin_loop();
            }
        }
    }
}
