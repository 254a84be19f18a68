//! Scheduling of a node process in realtime mode (SPEC §8): the loop's
//! threads run SCHED_FIFO, so on a shared host an ordinary thread (a build,
//! the logger's MCAP writing) never delays a tick; the logger yields instead.

use crate::Launch;

/// Puts the calling thread, and every thread it starts from now on, in
/// SCHED_FIFO at the launch file's `realtime_priority`, when the run is
/// realtime and the priority is set. Call it before the Zenoh session opens,
/// so Zenoh's threads inherit it. Without the privilege (CAP_SYS_NICE or an
/// rtprio limit) the run goes on at normal priority, and the node's log
/// says so.
pub fn enter_realtime(launch: &Launch, who: &str) {
    let Some(prio) = launch.fifo_priority() else {
        return;
    };
    if let Err(e) = set_fifo(prio) {
        eprintln!(
            "{who}: warning: realtime_priority = {prio}: SCHED_FIFO refused ({e}); running at normal priority"
        );
    }
}

/// Puts the calling thread (and the threads it starts from now on) in
/// SCHED_FIFO at priority `prio` (1–99).
pub fn set_fifo(prio: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(prio),
    };
    // SAFETY: sched_setscheduler reads the parameter struct we pass and
    // nothing else; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The logger is not in the loop: on a shared host it yields the cores to
/// the loop nodes (the normal scheduler at nice +10), so decoding and
/// writing a burst of batches never delays a step. It still has every idle
/// cycle, and its queue is unbounded, so it only finishes later. It applies
/// to the calling thread and the threads it starts: called before the
/// logger's own Zenoh session opens, Zenoh's threads inherit it; in a
/// process shared with loop nodes the session is the process's and keeps
/// its priority.
pub fn yield_to_the_loop() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both calls take plain integers or a struct we own and touch no
    // other memory; pid 0 is the calling thread.
    let rc = unsafe {
        let _ = libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        libc::setpriority(libc::PRIO_PROCESS as _, 0, 10)
    };
    if rc != 0 {
        eprintln!(
            "logger: could not lower its priority: {}",
            std::io::Error::last_os_error()
        );
    }
}
