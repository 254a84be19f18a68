//! A site's node processes: `rths node <name>… --launch <as-run file> --run
//! <id>`, one per process of the launch file, each with its own log.

use std::{
    fs::File,
    path::Path,
    process::{Child, Command, ExitStatus, Stdio},
    thread,
    time::{Duration, Instant},
};

use anyhow::{Context, Result};
use rths_app::{bad_input, fault, launch::process_label};
use rths_node_runtime::session;

use super::Plan;

/// How long `rths launch` waits at most for a logger that is still writing
/// when the run has ended.
const LOG_DRAIN_LIMIT: Duration = Duration::from_secs(60);

/// The site's child processes, each named by its nodes (`actuator+plant`);
/// killed when dropped.
pub(super) struct Children {
    procs: Vec<(String, Child)>,
}

impl Children {
    /// Starts the site's processes, each logging to `<out>/<run>.<name>.log`.
    pub(super) fn spawn(plan: &Plan) -> Result<Self> {
        let exe = std::env::current_exe().context("locating the rths binary")?;
        let mut children = Self { procs: Vec::new() };
        for nodes in plan.launch.processes(&plan.site) {
            let names: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
            let label = process_label(&nodes);
            let log_path = plan.out.join(format!("{}.{label}.log", plan.run));
            let logf = File::create(&log_path)
                .with_context(|| format!("creating {}", log_path.display()))?;
            let mut cmd = Command::new(&exe);
            cmd.arg("node")
                .args(&names)
                .arg("--launch")
                .arg(&plan.launch.path)
                .args(["--run", &plan.run])
                .stdin(Stdio::null())
                .stdout(logf.try_clone()?)
                .stderr(logf);
            if std::env::var_os("ZENOH_RUNTIME").is_none() {
                cmd.env("ZENOH_RUNTIME", session::NODE_ZENOH_RUNTIME);
            }
            let child = cmd.spawn().with_context(|| format!("starting {label}"))?;
            children.procs.push((label, child));
        }
        Ok(children)
    }

    /// The first child that ended other than with code 0, and how it ended.
    pub(super) fn failed(&mut self) -> Option<(String, ExitStatus)> {
        for (n, c) in &mut self.procs {
            if let Ok(Some(st)) = c.try_wait()
                && !st.success()
            {
                return Some((n.clone(), st));
            }
        }
        None
    }

    fn all_exited(&mut self) -> bool {
        self.procs
            .iter_mut()
            .all(|(_, c)| matches!(c.try_wait(), Ok(Some(_))))
    }

    /// Waits up to `limit` for every child to exit, then longer while the
    /// run's `log` still grows (the logger writing out the samples it had
    /// queued; it flushes at least every second), up to [`LOG_DRAIN_LIMIT`].
    /// Kills what is left.
    pub(super) fn wait_all(&mut self, limit: Duration, log: Option<&Path>) {
        let size = || log.and_then(|p| std::fs::metadata(p).ok()).map(|m| m.len());
        let t = Instant::now();
        let (mut last, mut grew) = (size(), t);
        while !self.all_exited() {
            let now = size();
            if now != last {
                (last, grew) = (now, Instant::now());
            }
            let writing = grew.elapsed() < Duration::from_millis(1500);
            if t.elapsed() >= limit && !(writing && t.elapsed() < LOG_DRAIN_LIMIT) {
                break;
            }
            thread::sleep(Duration::from_millis(20));
        }
        self.kill_remaining();
    }

    fn kill_remaining(&mut self) {
        for (_, c) in &mut self.procs {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.kill_remaining();
    }
}

/// How a child process ended, in words: its exit code, or the signal that
/// killed it.
pub(super) fn ended(st: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt as _;
    match (st.code(), st.signal()) {
        (Some(code), _) => format!("exited with code {code}"),
        (None, Some(sig)) => format!("was killed by signal {sig}"),
        (None, None) => "ended".to_string(),
    }
}

/// The error of a process that ended early, with the last lines of its
/// log: bad input when it exited 2, a fault otherwise.
pub(super) fn node_failed(plan: &Plan, node: &str, st: ExitStatus) -> anyhow::Error {
    let log = plan.out.join(format!("{}.{node}.log", plan.run));
    let tail = std::fs::read_to_string(&log).unwrap_or_default();
    let last: Vec<&str> = tail
        .lines()
        .rev()
        .take(3)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    let msg = format!(
        "node {node} {}: {} (log: {})",
        ended(st),
        last.join(" | "),
        log.display()
    );
    if st.code() == Some(2) {
        bad_input(msg)
    } else {
        fault(msg)
    }
}
