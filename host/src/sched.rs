//! The scheduling calls of the realtime loop: SCHED_FIFO priorities and
//! CPU affinity, for the calling thread and the threads it starts from
//! then on (Linux threads inherit both).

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
pub fn online_cpus() -> String {
    std::fs::read_to_string("/sys/devices/system/cpu/online")
        .map_or_else(|_| "unknown".to_string(), |s| s.trim().to_string())
}

/// Puts the calling thread (and the threads it starts from now on) in
/// SCHED_FIFO at priority `prio` (1–99). Refused for want of the privilege,
/// it raises CAP_SYS_NICE into the thread's effective set when the
/// permitted set holds it, and tries once more: the image's binary carries
/// the file capability `cap_sys_nice+p`, which gives an unprivileged user
/// the capability only where the container was granted it (`cap_add`), and
/// without the effective bit the binary starts everywhere else too.
pub fn set_fifo(prio: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(prio),
    };
    let set = || {
        // SAFETY: sched_setscheduler reads the parameter struct we pass and
        // nothing else; pid 0 is the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    };
    match set() {
        Err(e) if e.raw_os_error() == Some(libc::EPERM) && raise_nice() => set(),
        r => r,
    }
}

/// Raises CAP_SYS_NICE from the calling thread's permitted set into its
/// effective set (threads it starts later inherit it); whether it did. The
/// kernel refuses it when the permitted set lacks it.
fn raise_nice() -> bool {
    use caps::{CapSet, Capability};
    caps::raise(None, CapSet::Effective, Capability::CAP_SYS_NICE).is_ok()
}

/// Whether the calling thread runs SCHED_FIFO.
pub fn is_fifo() -> bool {
    // SAFETY: sched_getscheduler takes a thread id and touches no memory.
    unsafe { libc::sched_getscheduler(0) == libc::SCHED_FIFO }
}

/// Puts the calling thread (and the threads it starts from now on) back on
/// the normal scheduler at nice +10 on any CPU, so that on a shared host it
/// yields the cores to the realtime loop; it still has every idle cycle.
pub fn yield_to_the_loop() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both calls take plain integers or a struct we own and touch no
    // other memory; pid 0 is the calling thread.
    let rc = unsafe {
        let _ = libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        libc::setpriority(libc::PRIO_PROCESS as _, 0, 10)
    };
    let err = (rc != 0).then(std::io::Error::last_os_error);
    pin(None)?;
    err.map_or(Ok(()), Err)
}
