//! `rths launch`: starts a site's nodes as child processes, waits until every
//! node of every site is ready, starts the run (coordinator site), supervises
//! it (a failing node aborts the run and the others stop cleanly) and writes
//! the run summary next to the MCAP log, with the comparison against the
//! virtual shake table of the same case when the launch file names one.
//!
//! - [`children`]: the site's node processes;
//! - [`every_site`]: every site of a multi-site file on this host, behind
//!   the emulated link of its `[link]`;
//! - [`coordinator`]: the launcher's statuses, start, abort and supervision;
//! - [`summary`]: the run summary and what the run printed.

mod children;
mod coordinator;
mod every_site;
mod summary;

use std::{
    path::{Path, PathBuf},
    thread,
    time::{Duration, Instant},
};

use anyhow::{Context, Result};
use rths_app::{
    Launch, bad_input,
    error::print_stdout,
    fault,
    launch::{LOGGER, ModeName, process_label},
    load,
};
use rths_graph::Graph;
use rths_host::steal;
use rths_messages::{Control, Mode, keys};
use rths_models::{effects::Place, ground_motion::Record};
use rths_node_runtime::{session, wall_ns};

use children::Children;
use coordinator::Coordinator;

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
    /// Every site on this host (no --site) behind the file's `[link]`: the
    /// mean round trip of the emulated link [ms], keeping its jitter.
    #[arg(long)]
    rtt_ms: Option<f64>,
    /// Serve the live view (Foxglove WebSocket) on this host:port instead
    /// of the launch file's `[live] addr` (default 127.0.0.1:8765).
    #[arg(long, value_name = "ADDR", conflicts_with = "no_live")]
    live: Option<String>,
    /// No live view.
    #[arg(long)]
    no_live: bool,
}

/// A run's mode on the command line (`rths launch --mode`, `rths target --mode`).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum CliMode {
    Lockstep,
    Realtime,
}

impl CliMode {
    /// Its name in a launch file and on the command line.
    fn name(self) -> &'static str {
        match self {
            CliMode::Lockstep => "lockstep",
            CliMode::Realtime => "realtime",
        }
    }
}

/// A site's run, decided before any process starts.
pub(super) struct Plan {
    /// The launch file as run ([`effective_launch`]).
    launch: Launch,
    site: String,
    run: String,
    coordinator: bool,
    model: load::Model,
    record: Record,
    steps: u64,
    out: PathBuf,
    /// The graph the launch file describes (every site builds it alike).
    graph: Graph,
}

/// The virtual shake table the run is compared with.
pub(super) struct ShakeTable {
    model: PathBuf,
    window_s: Option<(f64, f64)>,
}

impl Plan {
    fn startup(&self) -> Duration {
        Duration::from_secs_f64(self.launch.file.startup_timeout_s)
    }

    fn rate_hz(&self) -> f64 {
        self.model.file.run.rate_hz
    }

    fn mode(&self) -> Mode {
        self.launch.file.mode.into()
    }

    /// The name of this site's log and summary files, if it runs a logger
    /// ([`rths_recording::runlog::stem`]).
    fn log_stem(&self) -> Option<String> {
        self.launch
            .file
            .nodes
            .iter()
            .find(|n| n.kind() == LOGGER && n.site == self.site)
            .map(|n| rths_recording::runlog::stem(&self.run, &n.name))
    }

    fn log_path(&self) -> Option<PathBuf> {
        let stem = self.log_stem()?;
        Some(rths_recording::runlog::path(&self.out, &stem))
    }

    /// Every node of the run, by name.
    fn nodes(&self) -> impl Iterator<Item = &str> {
        self.launch.file.nodes.iter().map(|n| n.name.as_str())
    }

    /// The node whose steps are the run's: the numerical substructure's.
    fn structure_node(&self) -> Option<&str> {
        self.launch
            .file
            .nodes
            .iter()
            .find(|n| n.kind() == "numerical")
            .map(|n| n.name.as_str())
    }

    fn shake_table(&self) -> Option<ShakeTable> {
        let f = &self.launch.file;
        let model = self.launch.relative(f.shake_table.as_deref()?);
        Some(ShakeTable {
            model: model.canonicalize().unwrap_or(model),
            window_s: f.shake_table_window_s.map(|[a, b]| (a, b)),
        })
    }
}

/// The run's id: `--run`, required with `--site` (every site must use the
/// same), or a new one.
fn run_id(args: &Args, launch: &Launch) -> Result<String> {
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
    Ok(run)
}

/// Writes the launch file as run: overrides applied, paths absolute.
fn effective_launch(l: &Launch, args: &Args, out: &Path, run: &str) -> Result<PathBuf> {
    let text = std::fs::read_to_string(&l.path)?;
    let mut v: toml::Table = toml::from_str(&text).map_err(bad_input)?;
    let abs = |p: PathBuf| std::path::absolute(&p).unwrap_or(p).display().to_string();
    v.insert("model".into(), abs(l.model_path()).into());
    v.insert("out_dir".into(), abs(out.to_path_buf()).into());
    if let Some(s) = &l.file.shake_table {
        v.insert("shake_table".into(), abs(l.relative(s)).into());
    }
    if let (Some(sec), Some(toml::Value::Table(t))) = (&l.file.security, v.get_mut("security")) {
        t.insert("ca".into(), abs(l.relative(&sec.ca)).into());
        t.insert("certs".into(), abs(l.relative(&sec.certs)).into());
    }
    if let Some(m) = args.mode {
        v.insert("mode".into(), m.name().into());
    }
    if let Some(d) = args.duration {
        v.insert("duration_s".into(), d.into());
    }
    let live = v.entry("live").or_insert_with(|| toml::Table::new().into());
    if let toml::Value::Table(t) = live {
        for key in ["cert", "key"] {
            if let Some(toml::Value::String(p)) = t.get(key) {
                let p = abs(l.relative(p));
                t.insert(key.into(), p.into());
            }
        }
        if let Some(a) = &args.live {
            let a = a.trim_start_matches("ws://");
            rths_app::launch::Live::parse_addr(a)
                .map_err(|e| bad_input(format!("--live {a}: {e}")))?;
            t.insert("addr".into(), a.into());
            t.insert("enabled".into(), true.into());
        }
        if args.no_live {
            t.insert("enabled".into(), false.into());
        }
    }
    // Each site its own file: sites sharing one out folder (on one host)
    // never read another's half-written one.
    let name = match &args.site {
        Some(site) if l.file.sites.len() > 1 => format!("{run}.{site}.launch.toml"),
        _ => format!("{run}.launch.toml"),
    };
    let path = out.join(name);
    let partial = path.with_extension("toml.partial");
    std::fs::write(&partial, toml::to_string(&v)?)
        .and_then(|()| std::fs::rename(&partial, &path))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Reads and checks everything the run needs: the site, the run id, the
/// model and its record, the out folder and the launch file as run.
fn plan(args: &Args) -> Result<Plan> {
    let launch = Launch::load(&args.launch).map_err(bad_input)?;
    let site = match &args.site {
        Some(s) if !launch.file.sites.contains_key(s) => {
            return Err(bad_input(format!(
                "--site {s:?}: {} has no such site",
                launch.path.display()
            )));
        }
        Some(s) => s.clone(),
        None => launch.coordinator_site().to_string(),
    };
    let run = run_id(args, &launch)?;
    let model = load::model(&launch.model_path())?;
    if let Some(e) = model
        .file
        .effects
        .iter()
        .find(|e| e.place() == Place::Sensors)
    {
        return Err(bad_input(format!(
            "{}: effect {:?} acts on the recorded channels, which the graph logs as measured; \
             apply it offline (rths simulate / rths synth) or remove it for a graph run",
            model.path.display(),
            e.name()
        )));
    }
    if let Some(s) = &launch.file.shake_table {
        load::model(&launch.relative(s))
            .map_err(|e| e.context(format!("{}: shake_table", launch.path.display())))?;
    }
    let record = load::model_record(&model)?;
    let duration = args.duration.or(launch.file.duration_s);
    let steps = load::run_steps(&model, &record, duration);
    let out = args.out.clone().unwrap_or_else(|| launch.out_dir());
    std::fs::create_dir_all(&out)
        .map_err(|e| bad_input(format!("out dir {}: {e}", out.display())))?;
    let out = out.canonicalize().unwrap_or(out);
    // The graph as the user's file describes it, so that a mistake names
    // that file.
    let graph = rths_node_runtime::process::graph(&launch, crate::registry())?;
    let eff_path = effective_launch(&launch, args, &out, &run)?;
    let eff = Launch::load(&eff_path).map_err(bad_input)?;
    if !eff.file.nodes.iter().any(|n| n.kind() == LOGGER) {
        return Err(bad_input(format!(
            "{}: nodes: no logger node: a run keeps its log (add a node of kind \"logger\")",
            launch.path.display()
        )));
    }
    Ok(Plan {
        coordinator: eff.coordinator_site() == site,
        launch: eff,
        site,
        run,
        model,
        record,
        steps,
        out,
        graph,
    })
}

/// Warns when the site runs more SCHED_FIFO loops than it has CPUs: they
/// leave Zenoh's threads, one priority below them, only what the loops do
/// not use, so samples wait in the kernel and every loop misses.
fn warn_fifo_loops(plan: &Plan) {
    let loops = plan.launch.fifo_loop_threads(&plan.site);
    let cpus = thread::available_parallelism().map_or(1, |n| n.get());
    if loops > cpus {
        eprintln!(
            "rths launch: warning: site {} runs {loops} SCHED_FIFO loop threads on {cpus} CPUs; \
             put a site's loop nodes in one process (one `listen` endpoint, as in \
             launch/all-simulated-by-site.toml) so that each CPU has at most one",
            plan.site
        );
    }
}

/// This site's TLS identities exist, before anything starts.
fn check_identities(plan: &Plan) -> Result<()> {
    let site = &plan.site;
    let processes = plan
        .launch
        .processes(site)
        .into_iter()
        .map(|p| process_label(&p));
    for name in processes.chain([format!("launcher-{site}")]) {
        if let Some(id) = session::identity(&plan.launch, &name, &plan.graph) {
            id.check().map_err(bad_input)?;
        }
    }
    Ok(())
}

/// Closes the launcher's session, waiting at most `limit`. A session whose
/// peer vanished (a killed or partitioned site) takes its lease, ~20 s, to
/// close; the run's results must not wait for it, and the process's exit
/// closes the sockets anyway.
fn close_within(coord: Coordinator, limit: Duration) {
    let (tx, rx) = std::sync::mpsc::channel();
    thread::spawn(move || {
        drop(coord);
        let _ = tx.send(());
    });
    let _ = rx.recv_timeout(limit);
}

pub fn run(args: &Args) -> Result<()> {
    if args.site.is_none() {
        let launch = Launch::load(&args.launch).map_err(bad_input)?;
        if launch.file.sites.len() > 1 {
            return every_site::run(args, &launch);
        }
    }
    if args.rtt_ms.is_some() {
        return Err(bad_input(
            "--rtt-ms sets the emulated link of a launch of every site (no --site) of a file with [link]",
        ));
    }
    let plan = plan(args)?;
    warn_fifo_loops(&plan);
    check_identities(&plan)?;
    let mut children = Children::spawn(&plan)?;
    let mut coord = Coordinator::open(&plan, &mut children)?;
    coord.wait_ready(&plan, &mut children)?;
    if plan.coordinator {
        coord.start(&plan);
    }
    let started = Instant::now();
    let steal_before = steal::read();
    eprintln!(
        "rths launch: run {}, site {}{}, {} steps at {} Hz, {:?}",
        plan.run,
        plan.site,
        if plan.coordinator {
            " (coordinator)"
        } else {
            ""
        },
        plan.steps,
        plan.rate_hz(),
        plan.launch.file.mode
    );
    let live = &plan.launch.file.live;
    let serves = plan
        .launch
        .node(LOGGER)
        .is_some_and(|n| n.site == plan.site);
    if live.enabled && serves {
        let scheme = if live.cert.is_some() { "wss" } else { "ws" };
        eprintln!(
            "live view: {scheme}://{} for Foxglove (layout docs/foxglove/rths-live.json; --no-live: off)",
            live.addr
        );
    }
    let fault_reason = coord.supervise(&plan, &mut children);
    let elapsed = started.elapsed();
    let host_steal = steal_before
        .zip(steal::read())
        .map(|(before, after)| steal::since(&before, &after));
    if let Some(reason) = &fault_reason {
        coord.publish(Control::Abort {
            reason: reason.clone(),
        });
    }
    // A clean finish lets the logger close its file; after a fault, nodes
    // get 3 s to reach their safe state before they are killed. Either way
    // a logger still writing its backlog (an overloaded run queues samples
    // faster than it writes them) gets the time to finish the file.
    let log = plan.log_path();
    children.wait_all(
        Duration::from_secs(if fault_reason.is_some() { 3 } else { 10 }),
        log.as_deref(),
    );
    coord.drain();
    let statuses = std::mem::take(&mut coord.statuses);
    close_within(coord, Duration::from_secs(1));

    if log.is_some() {
        let text = summary::write(
            &plan,
            &summary::Outcome {
                statuses: &statuses,
                fault: fault_reason.as_deref(),
                elapsed,
                host_steal: host_steal.as_deref(),
            },
        )?;
        print_stdout(&text);
    } else if let (Some(s), ModeName::Realtime) = (&host_steal, plan.launch.file.mode) {
        // This site writes no summary: its host's steal goes to its
        // operator, as the coordinator reports its own.
        eprintln!(
            "site {}: {}",
            plan.site,
            steal::describe(s, plan.rate_hz(), plan.steps)
        );
    }
    match fault_reason {
        Some(reason) => Err(fault(format!("run {} aborted: {reason}", plan.run))),
        None => Ok(()),
    }
}
