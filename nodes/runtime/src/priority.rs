//! Scheduling of a node process in realtime mode (SPEC §8): the loop's
//! threads run SCHED_FIFO, so on a shared host an ordinary thread (a build,
//! the logger's MCAP writing) never delays a tick, above Zenoh's own, and,
//! with `cpu`, on one core; the logger yields instead.

use crate::{Launch, exit::bad_input, launch::ModeName, launch::NodeEntry};

/// Puts the calling thread, and every thread it starts from now on, in
/// SCHED_FIFO at the launch file's `network_priority` and on the process's
/// `cpu`, when the run is realtime and they are set. Call it before the
/// Zenoh session opens, so Zenoh's threads inherit it; the loop's thread
/// then raises itself to `realtime_priority` ([`enter_loop`]). Without
/// the privilege (CAP_SYS_NICE or an rtprio limit) the run goes on at normal
/// priority, and the node's log says so; a CPU this host does not give is
/// bad input.
pub fn enter_realtime(launch: &Launch, nodes: &[&NodeEntry]) -> anyhow::Result<()> {
    if launch.file.mode != ModeName::Realtime {
        return Ok(());
    }
    let who: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
    if let Some((n, cpu)) = nodes.iter().find_map(|n| n.cpu.map(|c| (n, c))) {
        pin(Some(cpu)).map_err(|e| {
            bad_input(format!(
                "{}: node {}: cpu = {cpu}: not a CPU this process may run on ({e}; online: {})",
                launch.path.display(),
                n.name,
                online_cpus()
            ))
        })?;
    }
    if let Some(prio) = launch.network_fifo_priority()
        && let Err(e) = set_fifo(prio)
    {
        eprintln!(
            "{}: warning: network_priority = {prio}: SCHED_FIFO refused ({e}); running at normal priority",
            who.join("+")
        );
    }
    Ok(())
}

/// Raises the calling thread, a loop's (a process's executive, or a node's
/// own), to `realtime_priority`, above its process's Zenoh threads: those
/// then receive a sample that arrives during the tick when the tick's steps
/// are done, never between two nodes' steps.
/// When the process could not enter SCHED_FIFO at all, [`enter_realtime`]
/// has said so already and this stays silent.
pub fn enter_loop(launch: &Launch, node: &str) {
    if let Some(prio) = launch.fifo_priority()
        // SAFETY: sched_getscheduler takes a thread id and touches no memory.
        && unsafe { libc::sched_getscheduler(0) } == libc::SCHED_FIFO
        && let Err(e) = set_fifo(prio)
    {
        eprintln!(
            "{node}: warning: realtime_priority = {prio}: SCHED_FIFO refused ({e}); running at normal priority"
        );
    }
}

/// Runs the calling thread (and the threads it starts from now on) on `cpu`
/// only, or on every CPU the process may use (`None`).
pub fn pin(cpu: Option<usize>) -> std::io::Result<()> {
    let setsize = libc::CPU_SETSIZE as usize;
    // SAFETY: cpu_set_t is plain data; CPU_SET writes only into the set we
    // own, for CPUs below CPU_SETSIZE; sched_setaffinity reads it; pid 0 is
    // the calling thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in cpu.map_or(0..setsize, |c| c..c + 1) {
            if c < setsize {
                libc::CPU_SET(c, &mut set);
            }
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The host's online CPUs, as the kernel lists them (`0-1`).
fn online_cpus() -> String {
    std::fs::read_to_string("/sys/devices/system/cpu/online")
        .map_or_else(|_| "unknown".to_string(), |s| s.trim().to_string())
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
/// the loop nodes (the normal scheduler at nice +10, on any CPU), so decoding and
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
    let _ = pin(None);
    if rc != 0 {
        eprintln!(
            "logger: could not lower its priority: {}",
            std::io::Error::last_os_error()
        );
    }
}
