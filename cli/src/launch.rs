//! `rths launch`: starts a site's nodes as child processes, waits until every
//! node of every site is ready, starts the run (coordinator site), supervises
//! it (a failing node aborts the run and the others stop cleanly) and writes
//! the run summary next to the MCAP log.

use std::{
    collections::BTreeMap,
    fs::File,
    path::{Path, PathBuf},
    process::{Child, Command, ExitStatus, Stdio},
    sync::mpsc,
    thread,
    time::{Duration, Instant},
};

use anyhow::{Context, Result, anyhow};
use rths_messages::{Body, Control, Envelope, Header, NodeState, Status, decode, encode, keys};
use rths_models::sim::{Sample, Simulation};
use rths_node_runtime::{
    Launch,
    exit::{Fault, bad_input, print_stdout},
    launch::{ModeName, NODE_NAMES, process_label},
    load, session, steal, wall_ns,
};
use zenoh::Wait;

use crate::log;

#[derive(clap::Args)]
pub struct Args {
    /// Launch file (e.g. launch/all-simulated.toml).
    launch: PathBuf,
    /// Start only this site's nodes (multi-host deployments).
    #[arg(long)]
    site: Option<String>,
    /// Override the launch file's mode.
    #[arg(long, value_enum)]
    mode: Option<CliMode>,
    /// Output folder (default: the launch file's out_dir).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run id; required with --site (every site must use the same).
    #[arg(long)]
    run: Option<String>,
    /// Override the run length [s].
    #[arg(long)]
    duration: Option<f64>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum CliMode {
    Lockstep,
    Realtime,
}

/// Writes the launch file as run: overrides applied, paths absolute.
fn effective_launch(l: &Launch, args: &Args, out: &Path, run: &str) -> Result<PathBuf> {
    let text = std::fs::read_to_string(&l.path)?;
    let mut v: toml::Table = toml::from_str(&text).map_err(bad_input)?;
    let abs = |p: PathBuf| std::path::absolute(&p).unwrap_or(p).display().to_string();
    v.insert("model".into(), abs(l.model_path()).into());
    v.insert("out_dir".into(), abs(out.to_path_buf()).into());
    if let (Some(sec), Some(toml::Value::Table(t))) = (&l.file.security, v.get_mut("security")) {
        t.insert("ca".into(), abs(l.relative(&sec.ca)).into());
        t.insert("certs".into(), abs(l.relative(&sec.certs)).into());
    }
    if let Some(m) = args.mode {
        v.insert(
            "mode".into(),
            match m {
                CliMode::Lockstep => "lockstep",
                CliMode::Realtime => "realtime",
            }
            .into(),
        );
    }
    if let Some(d) = args.duration {
        v.insert("duration_s".into(), d.into());
    }
    let path = out.join(format!("{run}.launch.toml"));
    std::fs::write(&path, toml::to_string(&v)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// How long `rths launch` waits at most for a logger that is still writing
/// when the run has ended.
const LOG_DRAIN_LIMIT: Duration = Duration::from_secs(60);

struct Children {
    procs: Vec<(String, Child)>,
}

impl Children {
    /// The first child that ended other than with code 0, and how it ended.
    fn failed(&mut self) -> Option<(String, ExitStatus)> {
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
    fn wait_all(&mut self, limit: Duration, log: Option<&Path>) {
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

fn control_envelope(run: &str, seq: u64, c: Control) -> Vec<u8> {
    encode(&Envelope {
        header: Header {
            run: run.to_string(),
            publisher: "launcher".into(),
            seq,
            k: 0,
            t: 0.0,
            wall_ns: wall_ns(),
        },
        body: Body::Control(c),
    })
}

pub fn run(args: &Args) -> Result<()> {
    let launch = Launch::load(&args.launch).map_err(bad_input)?;
    let site = match &args.site {
        Some(s) if !launch.file.sites.contains_key(s) => {
            return Err(bad_input(format!(
                "--site {s:?}: {} has no such site",
                launch.path.display()
            )));
        }
        Some(s) => s.clone(),
        None if launch.file.sites.len() == 1 => launch.coordinator_site().to_string(),
        None => {
            return Err(bad_input(
                "this launch file has several sites: pass --site NAME on each host",
            ));
        }
    };
    let run = match (&args.run, &args.site) {
        (Some(r), _) => r.clone(),
        (None, Some(_)) => {
            return Err(bad_input(
                "--run ID is required with --site (the same id on every site)",
            ));
        }
        (None, None) => format!(
            "{}-{}-{}",
            launch.file.name,
            wall_ns() / 1_000_000_000,
            std::process::id()
        ),
    };
    if !keys::valid_run_id(&run) {
        return Err(bad_input(format!(
            "--run {run:?}: use letters, digits, '-', '_', '.'"
        )));
    }
    let model = load::model(&launch.model_path())?;
    if let Some(e) = model
        .file
        .effects
        .iter()
        .find(|e| e.place() == rths_models::effects::Place::Sensors)
    {
        return Err(bad_input(format!(
            "{}: effect {:?} acts on the recorded channels, which the graph logs as measured; \
             apply it offline (rths simulate / rths synth) or remove it for a graph run",
            model.path.display(),
            e.name()
        )));
    }
    let record = load::model_record(&model)?;
    let duration = args.duration.or(launch.file.duration_s);
    let steps = load::run_steps(&model, &record, duration);
    let out = args.out.clone().unwrap_or_else(|| launch.out_dir());
    std::fs::create_dir_all(&out)
        .map_err(|e| bad_input(format!("out dir {}: {e}", out.display())))?;
    let out = out.canonicalize().unwrap_or(out);
    let eff_path = effective_launch(&launch, args, &out, &run)?;
    let eff = Launch::load(&eff_path).map_err(bad_input)?;
    let mode = eff.file.mode;
    let coordinator = eff.coordinator_site() == site;
    let local: Vec<String> = eff
        .file
        .nodes
        .iter()
        .filter(|n| n.site == site)
        .map(|n| n.name.clone())
        .collect();

    // More SCHED_FIFO loops than CPUs leave Zenoh's threads, one priority
    // below them, only what the loops do not use: samples wait in the
    // kernel, and every loop misses (BENCHMARKS.md, session 13's per node).
    let loops = eff.fifo_loop_threads(&site);
    let cpus = thread::available_parallelism().map_or(1, |n| n.get());
    if loops > cpus {
        eprintln!(
            "rths launch: warning: site {site} runs {loops} SCHED_FIFO loop threads on {cpus} CPUs; \
             put a site's loop nodes in one process (one `listen` endpoint, as in \
             launch/all-simulated-by-site.toml) so that each CPU has at most one"
        );
    }

    // This site's TLS identities, checked before anything starts.
    let identities = eff.processes(&site).into_iter().map(|p| process_label(&p));
    for name in identities.chain([format!("launcher-{site}")]) {
        if let Some(id) = eff.identity(&name) {
            id.check().map_err(bad_input)?;
        }
    }

    // Children, one per process: `rths node <name>… --launch <as-run file>
    // --run <id>`, named by their nodes (`actuator+plant`).
    let exe = std::env::current_exe().context("locating the rths binary")?;
    let mut children = Children { procs: Vec::new() };
    for nodes in eff.processes(&site) {
        let names: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
        let label = process_label(&nodes);
        let log_path = out.join(format!("{run}.{label}.log"));
        let logf =
            File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
        let mut cmd = Command::new(&exe);
        cmd.arg("node")
            .args(&names)
            .arg("--launch")
            .arg(&eff_path)
            .args(["--run", &run])
            .stdin(Stdio::null())
            .stdout(logf.try_clone()?)
            .stderr(logf);
        if std::env::var_os("ZENOH_RUNTIME").is_none() {
            cmd.env("ZENOH_RUNTIME", session::NODE_ZENOH_RUNTIME);
        }
        let child = cmd.spawn().with_context(|| format!("starting {label}"))?;
        children.procs.push((label, child));
    }

    // The launcher's own session, in the mesh like every node.
    let me = eff.file.sites[&site].launcher.clone();
    let others = eff.connect_endpoints(&site, &me);
    let identity = eff.identity(&format!("launcher-{site}"));
    let (tx, rx) = mpsc::channel();
    let run_id = run.clone();
    thread::spawn(move || {
        let _ = tx.send(session::open(
            &[me],
            &others,
            identity.as_ref().map(|i| (i, run_id.as_str())),
        ));
    });
    let startup = Duration::from_secs_f64(eff.file.startup_timeout_s);
    let t_open = Instant::now();
    let session = loop {
        if let Ok(s) = rx.recv_timeout(Duration::from_millis(50)) {
            break s?;
        }
        if let Some((n, st)) = children.failed() {
            return Err(node_failed(&out, &run, &n, st));
        }
        if t_open.elapsed() > startup {
            return Err(anyhow::Error::new(Fault(format!(
                "not every process of the run answered within {} s (is every site started?)",
                eff.file.startup_timeout_s
            ))));
        }
    };
    let status_sub = session
        .declare_subscriber(keys::all_status(&run))
        .with(zenoh::handlers::FifoChannel::new(4096))
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let control = session
        .declare_publisher(keys::control(&run))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let mut statuses: BTreeMap<String, Status> = BTreeMap::new();
    let mut seq = 0u64;
    let mut publish = |c: Control| {
        for _ in 0..3 {
            let _ = control.put(control_envelope(&run, seq, c.clone())).wait();
            seq += 1;
            thread::sleep(Duration::from_millis(30));
        }
    };

    let mut last_seen: BTreeMap<String, Instant> = BTreeMap::new();
    let drain = |statuses: &mut BTreeMap<String, Status>,
                 last_seen: &mut BTreeMap<String, Instant>| {
        while let Ok(Some(s)) = status_sub.try_recv() {
            if let Ok(Envelope {
                body: Body::Status(st),
                ..
            }) = decode(&s.payload().to_bytes())
            {
                last_seen.insert(st.node.clone(), Instant::now());
                let keep = statuses
                    .get(&st.node)
                    .is_none_or(|old| !matches!(old.state, NodeState::Done | NodeState::Failed));
                if keep {
                    statuses.insert(st.node.clone(), st);
                }
            }
        }
    };

    // Wait until every node of every site is Ready, then start.
    let t_ready = Instant::now();
    loop {
        drain(&mut statuses, &mut last_seen);
        if NODE_NAMES.iter().all(|n| statuses.contains_key(*n)) {
            break;
        }
        if let Some((n, st)) = children.failed() {
            publish(Control::Abort {
                reason: format!("node {n} {} during start-up", ended(st)),
            });
            return Err(node_failed(&out, &run, &n, st));
        }
        if t_ready.elapsed() > startup {
            let missing: Vec<&str> = NODE_NAMES
                .iter()
                .copied()
                .filter(|n| !statuses.contains_key(*n))
                .collect();
            publish(Control::Abort {
                reason: format!("nodes not ready: {missing:?}"),
            });
            return Err(anyhow::Error::new(Fault(format!(
                "nodes not ready within start-up timeout: {missing:?}"
            ))));
        }
        thread::sleep(Duration::from_millis(20));
    }
    let rate = model.file.run.rate_hz;
    if coordinator {
        // Declarations settle before the first sample (SPEC §3 Ready → Start).
        thread::sleep(Duration::from_millis(300));
        publish(Control::Start {
            steps,
            rate_hz: rate,
            mode: mode.into(),
            t0_wall_ns: wall_ns() + 500_000_000,
        });
    }
    let started = Instant::now();
    let steal_before = steal::read();
    eprintln!(
        "rths launch: run {run}, site {site}{}, {steps} steps at {rate} Hz, {:?}",
        if coordinator { " (coordinator)" } else { "" },
        mode
    );

    // Supervise. A node whose heartbeat (every 200 ms) stops for half the
    // input watchdog is named as the cause before its peers' watchdogs fire.
    let silent_limit = Duration::from_secs_f64(eff.file.input_timeout_s * 2.0 + 2.0);
    let heartbeat_limit = Duration::from_secs_f64((eff.file.input_timeout_s * 0.5).max(1.0));
    let mut last_progress = (Instant::now(), 0u64);
    let fault: Option<String> = loop {
        drain(&mut statuses, &mut last_seen);
        if let Some((n, st)) = statuses.iter().find(|(_, s)| s.state == NodeState::Failed) {
            break Some(format!("node {n} failed: {}", st.detail));
        }
        if let Some((n, st)) = children.failed() {
            break Some(format!("node {n} {}", ended(st)));
        }
        if NODE_NAMES
            .iter()
            .all(|n| statuses.get(*n).is_some_and(|s| s.state == NodeState::Done))
        {
            break None;
        }
        if let Some(n) = NODE_NAMES.iter().find(|n| {
            let finished = statuses
                .get(**n)
                .is_some_and(|s| matches!(s.state, NodeState::Done | NodeState::Failed));
            !finished
                && last_seen
                    .get(**n)
                    .is_some_and(|t| t.elapsed() > heartbeat_limit)
        }) {
            break Some(format!(
                "node {n} is silent: no heartbeat for {:.1} s (stopped, hung or cut off)",
                heartbeat_limit.as_secs_f64()
            ));
        }
        let progress: u64 = statuses.values().map(|s| s.counters.steps).sum();
        if progress != last_progress.1 {
            last_progress = (Instant::now(), progress);
        } else if last_progress.0.elapsed() > silent_limit {
            let silent: Vec<&String> = statuses.keys().collect();
            break Some(format!(
                "no progress for {:.1} s (statuses from {silent:?})",
                silent_limit.as_secs_f64()
            ));
        }
        thread::sleep(Duration::from_millis(10));
    };
    let elapsed = started.elapsed();
    let host_steal = steal_before
        .zip(steal::read())
        .map(|(before, after)| steal::since(&before, &after));
    if let Some(reason) = &fault {
        publish(Control::Abort {
            reason: reason.clone(),
        });
    }
    // A clean finish lets the logger close its file; after a fault, nodes
    // get 3 s to reach their safe state before they are killed. Either way
    // a logger still writing its backlog (an overloaded run queues samples
    // faster than it writes them) gets the time to finish the file.
    let mcap = out.join(format!("{run}.mcap"));
    let log = local
        .iter()
        .any(|n| n == "logger")
        .then_some(mcap.as_path());
    children.wait_all(
        Duration::from_secs(if fault.is_some() { 3 } else { 10 }),
        log,
    );
    drain(&mut statuses, &mut last_seen);
    drop(session);

    let summary = if log.is_some() {
        Some(write_summary(
            &out,
            &run,
            &mcap,
            &statuses,
            fault.as_deref(),
            elapsed,
            steps,
            rate,
            mode,
            &model,
            &record,
            host_steal.as_deref(),
        )?)
    } else {
        // This site writes no summary: its host's steal goes to its
        // operator, as the coordinator reports its own.
        if let (Some(s), ModeName::Realtime) = (&host_steal, mode) {
            eprintln!("site {site}: {}", steal::describe(s, rate, steps));
        }
        None
    };
    if let Some(text) = &summary {
        print_stdout(text);
    }
    match fault {
        Some(reason) => Err(anyhow::Error::new(Fault(format!(
            "run {run} aborted: {reason}"
        )))),
        None => Ok(()),
    }
}

/// How a child process ended, in words: its exit code, or the signal that
/// killed it.
fn ended(st: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt as _;
    match (st.code(), st.signal()) {
        (Some(code), _) => format!("exited with code {code}"),
        (None, Some(sig)) => format!("was killed by signal {sig}"),
        (None, None) => "ended".to_string(),
    }
}

fn node_failed(out: &Path, run: &str, node: &str, st: ExitStatus) -> anyhow::Error {
    let log = out.join(format!("{run}.{node}.log"));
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
        anyhow::Error::new(Fault(msg))
    }
}

/// Per-topic counts and gaps from the MCAP, per-node counters and latency
/// from the final statuses, and (lockstep) the comparison against the
/// in-process run of the same model.
#[allow(clippy::too_many_arguments)]
fn write_summary(
    out: &Path,
    run: &str,
    mcap: &Path,
    statuses: &BTreeMap<String, Status>,
    fault: Option<&str>,
    elapsed: Duration,
    steps: u64,
    rate: f64,
    mode: ModeName,
    model: &load::Model,
    record: &rths_models::ground_motion::Record,
    host_steal: Option<&[steal::CpuSteal]>,
) -> Result<String> {
    use std::fmt::Write as _;
    let bytes = std::fs::read(mcap).with_context(|| format!("reading {}", mcap.display()))?;
    let logged = log::read(&bytes, &mcap.display().to_string())?;
    let mut topics = serde_json::Map::new();
    let mut text = String::new();
    let _ = writeln!(
        text,
        "run {run}: {} in {:.2} s ({:.0} steps/s), log {}",
        fault.map_or("completed".to_string(), |f| format!("ABORTED ({f})")),
        elapsed.as_secs_f64(),
        steps as f64 / elapsed.as_secs_f64().max(1e-9),
        mcap.display()
    );
    let _ = writeln!(text, "{:<36} {:>8} {:>5}", "topic", "samples", "gaps");
    for (k, c) in &logged.channels {
        let short = keys::strip_run(k, run).unwrap_or(k);
        let n = c.messages.len();
        let gaps = log::seq_gaps(k, c);
        topics.insert(
            k.clone(),
            match gaps {
                Some(g) => serde_json::json!({"samples": n, "gaps": g}),
                None => serde_json::json!({"samples": n}),
            },
        );
        let gaps = gaps.map_or("-".to_string(), |g| g.to_string());
        let _ = writeln!(text, "{short:<36} {n:>8} {gaps:>5}");
    }
    let mut nodes = serde_json::Map::new();
    let _ = writeln!(
        text,
        "{:<14} {:>7} {:>6} {:>6} {:>6} {:>6} {:>8}  input latency p50/p99/max [µs]",
        "node", "steps", "late", "stale", "miss", "rej", "deadline"
    );
    for (n, s) in statuses {
        let c = &s.counters;
        let lat: Vec<String> = s
            .latency
            .iter()
            .map(|l| {
                format!(
                    "{} {:.0}/{:.0}/{:.0}",
                    l.topic,
                    l.p50_ns as f64 / 1e3,
                    l.p99_ns as f64 / 1e3,
                    l.max_ns as f64 / 1e3
                )
            })
            .collect();
        let _ = writeln!(
            text,
            "{n:<14} {:>7} {:>6} {:>6} {:>6} {:>6} {:>8}  {}",
            c.steps,
            c.late,
            c.stale,
            c.missing,
            c.rejected,
            c.deadline_misses,
            lat.join("; ")
        );
        nodes.insert(n.clone(), serde_json::to_value(s)?);
    }
    // Loop latencies from the publishers' wall clocks in the log:
    // desired(k) → measurement(k) is the physical side's answer (two hops),
    // desired(k) → desired(k+1) the whole step round trip (lockstep period).
    let loops = loop_latencies(&logged);
    for (name, l) in &loops {
        let _ = writeln!(
            text,
            "loop {name}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} steps)",
            l.p50_ns as f64 / 1e3,
            l.p99_ns as f64 / 1e3,
            l.max_ns as f64 / 1e3,
            l.count
        );
    }
    // Realtime: each publisher's lateness against its own tick.
    let pacing = log::tick_lateness(&logged);
    for p in &pacing {
        let _ = writeln!(text, "{p}");
    }
    // The host's part in the misses: a vCPU its hypervisor held ran nothing.
    if let (Some(s), ModeName::Realtime) = (host_steal, mode) {
        let _ = writeln!(text, "{}", steal::describe(s, rate, steps));
    }
    // The in-process run of the same model, for the comparison.
    let mut comparison = serde_json::Map::new();
    if let Ok(table) = log::table(&logged, "log") {
        let mut sim = Simulation::from_model(&model.file, &model.structure).map_err(bad_input)?;
        let n = table.rows();
        let mut want = vec![Vec::with_capacity(n); Sample::COLUMNS.len()];
        for k in 0..n {
            // An interlock ends the in-process run where it ended the RTHS run.
            let Ok(s) = sim.step(record.accel.get(k).copied().unwrap_or(0.0)) else {
                break;
            };
            for (c, v) in want.iter_mut().zip(s.values()) {
                c.push(v);
            }
        }
        let _ = writeln!(
            text,
            "RTHS run vs in-process `rths simulate` of the same model ({n} steps):"
        );
        let (mut worst, mut worst_name, mut structure) = (0.0f64, String::new(), 0.0f64);
        for (j, name) in Sample::COLUMNS.iter().enumerate().skip(1) {
            let peak = want[j].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let diff = want[j]
                .iter()
                .zip(&table.columns[j])
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            let rel = if peak > 0.0 { diff / peak } else { diff };
            if rel > worst {
                (worst, worst_name) = (rel, format!(" ({name})"));
            }
            if name.starts_with(['x', 'v', 'a']) && name[1..].parse::<u32>().is_ok() {
                structure = structure.max(rel);
            }
            comparison.insert(name.to_string(), rel.into());
        }
        let _ = writeln!(
            text,
            "  max |difference| / peak over all channels: {worst:.3e}{worst_name}; floor responses x, v, a: {structure:.3e}"
        );
        if mode == ModeName::Realtime {
            let _ = writeln!(
                text,
                "  (realtime is not expected to be equal: the loop's delay shifts every channel, and a switched command such as v_cmd differs by its peak wherever a switch moves)"
            );
        }
        comparison.insert("max_relative".into(), worst.into());
    }
    let summary = serde_json::json!({
        "run": run,
        "mode": format!("{mode:?}").to_lowercase(),
        "steps": steps,
        "rate_hz": rate,
        "outcome": fault.map_or("completed".to_string(), |f| format!("aborted: {f}")),
        "elapsed_s": elapsed.as_secs_f64(),
        "steps_per_s": steps as f64 / elapsed.as_secs_f64().max(1e-9),
        "log_complete": logged.complete,
        "topics": topics,
        "nodes": nodes,
        "vs_in_process": comparison,
        "loops": loops.iter().map(|(n, l)| (n.clone(), serde_json::to_value(l).unwrap_or_default())).collect::<serde_json::Map<_, _>>(),
        "host_steal_ms": host_steal.map(|s| s.iter().map(|c| (format!("cpu{}", c.cpu), serde_json::json!(c.ns as f64 / 1e6))).collect::<serde_json::Map<_, _>>()),
        "host_steal_resolution_ms": steal::tick_ns() as f64 / 1e6,
        "pacing": "realtime: sleep to each tick (busy-waiting its last spin_us unless realtime_priority is set), the loop nodes of one process on one thread in dataflow order (ordered_ticks); lockstep: spin spin_us, then block",
        "tick_lateness": pacing.iter().map(|p| (p.lateness.topic.clone(), serde_json::json!({
            "samples": p.lateness.count,
            "p50_ns": p.lateness.p50_ns,
            "p99_ns": p.lateness.p99_ns,
            "max_ns": p.lateness.max_ns,
            "late": p.late,
            "bursts": p.bursts,
        }))).collect::<serde_json::Map<_, _>>(),
    });
    let path = out.join(format!("{run}.summary.json"));
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)?;
    let _ = writeln!(text, "summary: {}", path.display());
    Ok(text)
}

/// Per-loop latency distributions from the logged publish wall times.
fn loop_latencies(logged: &log::Log) -> Vec<(String, rths_messages::HopLatency)> {
    let wall_by_k = |suffix: &str| -> BTreeMap<u64, u64> {
        logged
            .channels
            .iter()
            .find(|(k, _)| k.ends_with(suffix))
            .map(|(_, c)| {
                c.messages
                    .iter()
                    .filter_map(|m| Some((m.get("k")?.as_u64()?, m.get("wall_ns")?.as_u64()?)))
                    .collect()
            })
            .unwrap_or_default()
    };
    let desired = wall_by_k(keys::Topic::Desired.suffix());
    let measured = wall_by_k(keys::Topic::Measurement.suffix());
    let mut answer = rths_node_runtime::stats::Latency::default();
    let mut step = rths_node_runtime::stats::Latency::default();
    for (k, t) in &desired {
        if let Some(m) = measured.get(k) {
            answer.record(m.saturating_sub(*t));
        }
        if let Some(n) = desired.get(&(k + 1)) {
            step.record(n.saturating_sub(*t));
        }
    }
    vec![
        (
            "desired→measurement".to_string(),
            answer.summary("desired→measurement"),
        ),
        (
            "step round trip".to_string(),
            step.summary("step round trip"),
        ),
    ]
}
