//! Scheduling of a node process in realtime mode: the loop's threads run
//! SCHED_FIFO, above Zenoh's own, so on a shared host an ordinary thread (a
//! build, the logger's MCAP writing) never delays a tick, and with `cpu` on
//! one core; the logger yields instead. The OS calls are
//! [`rths_host::sched`]'s.

use rths_app::{Launch, bad_input, launch::ModeName, launch::NodeEntry};
use rths_host::sched;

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
        sched::pin(Some(cpu)).map_err(|e| {
            bad_input(format!(
                "{}: node {}: cpu = {cpu}: not a CPU this process may run on ({e}; online: {})",
                launch.path.display(),
                n.name,
                sched::online_cpus()
            ))
        })?;
    }
    if let Some(prio) = launch.network_fifo_priority()
        && let Err(e) = sched::set_fifo(prio)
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
        && sched::is_fifo()
        && let Err(e) = sched::set_fifo(prio)
    {
        eprintln!(
            "{node}: warning: realtime_priority = {prio}: SCHED_FIFO refused ({e}); running at normal priority"
        );
    }
}

/// The logger is not in the loop: on a shared host it yields the cores to
/// the loop nodes, so decoding and writing a burst of batches never delays
/// a step. Its queue is unbounded, so it only finishes later. Called before
/// the logger's own Zenoh session opens, Zenoh's threads inherit it; in a
/// process shared with loop nodes the session is the process's and keeps
/// its priority.
pub fn yield_to_the_loop() {
    if let Err(e) = sched::yield_to_the_loop() {
        eprintln!("logger: could not lower its priority: {e}");
    }
}
