//! What every rths node shares, so that a node's own code is "load config →
//! build the library object → loop over steps": the Zenoh session (peer mode,
//! explicit endpoints, multicast scouting off), typed publishers with
//! per-topic sequence numbers, inputs that wait for step k (lockstep) or give
//! the newest sample (realtime), wall-clock pacing, status heartbeats with
//! counters and latency, and abort handling.

pub mod executive;
pub mod exit;
pub mod launch;
pub mod load;
pub mod node_main;
pub mod priority;
pub mod relay;
pub mod session;
pub mod stats;
pub mod steal;

use std::{
    cell::Cell,
    collections::BTreeMap,
    sync::{
        Arc, Mutex, OnceLock,
        atomic::{AtomicBool, Ordering},
    },
    thread,
    time::{Duration, Instant, SystemTime, UNIX_EPOCH},
};

use anyhow::{Context as _, Result, anyhow, bail};
use rths_messages::{
    Body, Control, Counters, Envelope, Header, Mode, NodeState, Status,
    batch::Batch,
    decode, encode_into,
    keys::{self, Topic},
};
use zenoh::{
    Session, Wait,
    handlers::{FifoChannelHandler, RingChannelHandler},
    pubsub::{Publisher, Subscriber},
    qos::{CongestionControl, Priority},
    sample::Sample,
};

pub use launch::Launch;
pub use node_main::{LoopNode, NodeArgs, run_loop_node, run_node};
use stats::Latency;

/// Wall-clock time [ns since the Unix epoch].
pub fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Why a node stopped before its last step: exit code 3.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RunFault(pub String);

/// The start command as a node sees it.
#[derive(Debug, Clone, Copy)]
pub struct Start {
    pub steps: u64,
    pub rate_hz: f64,
    pub mode: Mode,
    pub t0_wall_ns: u64,
}

/// Shared counters, updated by inputs and publishers, reported in status.
#[derive(Debug, Default)]
struct Shared {
    counters: Counters,
    latency: BTreeMap<String, Latency>,
    detail: String,
}

/// A node's connection to the run.
pub struct NodeContext {
    pub name: String,
    pub run: String,
    pub launch: Launch,
    session: Session,
    /// The process this node shares, if any; `None`: it opened `session`
    /// (and closes it when it finishes).
    process: Option<node_main::Process>,
    status: Publisher<'static>,
    control: Subscriber<FifoChannelHandler<Sample>>,
    shared: Arc<Mutex<Shared>>,
    state: Arc<Mutex<NodeState>>,
    heartbeat_stop: Arc<AtomicBool>,
    heartbeat: Option<thread::JoinHandle<()>>,
    pub(crate) spin: Duration,
    /// The run's step period [s], set by the start (a sample's `t` = k·dt).
    dt_s: Arc<OnceLock<f64>>,
}

fn status_envelope(name: &str, run: &str, state: NodeState, shared: &Shared, seq: u64) -> Envelope {
    Envelope {
        header: Header {
            run: run.to_string(),
            publisher: name.to_string(),
            seq,
            k: shared.counters.steps,
            t: 0.0,
            wall_ns: wall_ns(),
        },
        body: Body::Status(Status {
            node: name.to_string(),
            state,
            detail: shared.detail.clone(),
            counters: shared.counters,
            latency: shared.latency.iter().map(|(t, l)| l.summary(t)).collect(),
        }),
    }
}

impl NodeContext {
    /// Opens the session of node `name` as the launch file describes it, or
    /// joins its `process`'s one.
    pub fn open(
        name: &str,
        launch: Launch,
        run: &str,
        process: Option<node_main::Process>,
    ) -> Result<Self> {
        if !keys::valid_run_id(run) {
            bail!("--run {run:?}: a run id is 1–64 letters, digits, '-', '_' or '.'");
        }
        let entry = launch
            .node(name)
            .ok_or_else(|| anyhow!("{}: no node {name:?} in [[nodes]]", launch.path.display()))?
            .clone();
        let session = match &process {
            Some(p) => p.session.clone(),
            None => launch
                .open_session(&entry, run)
                .with_context(|| format!("node {name}: opening the Zenoh session"))?,
        };
        let status = session
            .declare_publisher(keys::status(run, name))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(|e| anyhow!("declaring the status publisher: {e}"))?;
        let control = session
            .declare_subscriber(keys::control(run))
            .with(zenoh::handlers::FifoChannel::new(64))
            .wait()
            .map_err(|e| anyhow!("declaring the control subscriber: {e}"))?;
        // A SCHED_FIFO thread sleeps to its tick instead of spinning: its
        // wake-up is prompt, and spinning at that priority takes the core
        // from every normal thread until the kernel's RT throttling stops
        // the whole class (for up to 50 ms a second).
        let spin = match launch.fifo_priority() {
            Some(_) => Duration::ZERO,
            None => Duration::from_micros(launch.file.spin_us),
        };
        let ctx = Self {
            name: name.to_string(),
            run: run.to_string(),
            launch,
            session,
            process,
            status,
            control,
            shared: Arc::new(Mutex::new(Shared::default())),
            state: Arc::new(Mutex::new(NodeState::Ready)),
            heartbeat_stop: Arc::new(AtomicBool::new(false)),
            heartbeat: None,
            spin,
            dt_s: Arc::default(),
        };
        Ok(ctx)
    }

    fn start_heartbeat(&mut self) -> Result<()> {
        // A second publisher on the status key for the heartbeat thread; the
        // final report goes through `self.status`.
        let hb = self
            .session
            .declare_publisher(keys::status(&self.run, &self.name))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(|e| anyhow!("declaring the heartbeat publisher: {e}"))?;
        let (stop, shared, state) = (
            self.heartbeat_stop.clone(),
            self.shared.clone(),
            self.state.clone(),
        );
        let (name, run) = (self.name.clone(), self.run.clone());
        let thread = thread::Builder::new().name(format!("{}-status", self.name));
        self.heartbeat = Some(thread.spawn(move || {
            let mut buf = Vec::new();
            let mut seq = 0;
            while !stop.load(Ordering::Relaxed) {
                let st = *state.lock().unwrap_or_else(|p| p.into_inner());
                let env = {
                    let sh = shared.lock().unwrap_or_else(|p| p.into_inner());
                    status_envelope(&name, &run, st, &sh, seq)
                };
                seq += 1;
                encode_into(&env, &mut buf);
                let _ = hb.put(buf.clone()).wait();
                thread::sleep(Duration::from_millis(200));
            }
        })?);
        Ok(())
    }

    /// A publisher for one of this node's topics, with its log batches.
    pub fn publisher(&self, topic: Topic) -> Result<TopicPublisher> {
        let declare = |key: String, express: bool| {
            self.session
                .declare_publisher(key)
                .congestion_control(CongestionControl::Block)
                .priority(if express {
                    Priority::RealTime
                } else {
                    Priority::DataLow
                })
                .express(express)
                .wait()
                .map_err(|e| anyhow!("declaring publisher {}: {e}", topic.suffix()))
        };
        Ok(TopicPublisher {
            publisher: declare(keys::topic(&self.run, topic), true)?,
            log: declare(keys::log(&self.run, topic), false)?,
            batch: Batch::default(),
            batch_since_ns: 0,
            header: Header {
                run: self.run.clone(),
                publisher: self.name.clone(),
                seq: 0,
                k: 0,
                t: 0.0,
                wall_ns: 0,
            },
            buf: Vec::with_capacity(256),
            shared: self.shared.clone(),
            dt_s: self.dt_s.clone(),
        })
    }

    /// An input on one topic, queued in a ring of 16 384 samples that drops
    /// the oldest when full, so Zenoh's receive path never blocks on it. A
    /// blocked receive would stall every delivery of the process, and with
    /// Zenoh's low-latency transport, whose runtime thread also completes
    /// the process's sends, its publishing too: a realtime consumer behind
    /// its producer by a full queue, across sites, deadlocked both. In
    /// realtime the newest sample wins and a dropped one counts as missing;
    /// in lockstep the ground window keeps every queue far below the ring's
    /// size, and a sample lost anyway stops the run as lost, never misread.
    pub fn input(&self, topic: Topic) -> Result<Input> {
        let sub = self
            .session
            .declare_subscriber(keys::topic(&self.run, topic))
            .with(zenoh::handlers::RingChannel::new(16_384))
            .wait()
            .map_err(|e| anyhow!("declaring subscriber {}: {e}", topic.suffix()))?;
        Ok(Input {
            topic,
            sub,
            run: self.run.clone(),
            shared: self.shared.clone(),
            next_seq: 0,
            newest: None,
            early: BTreeMap::new(),
        })
    }

    /// Announces Ready (heartbeats start) and blocks until the coordinator's
    /// start, an abort, the failure of another node of its process, or the
    /// startup timeout. Declare every input before: samples flow as soon as
    /// the run starts.
    pub fn wait_start(&mut self) -> Result<Start> {
        if self.heartbeat.is_none() {
            self.start_heartbeat()?;
        }
        let deadline = Instant::now() + Duration::from_secs_f64(self.launch.file.startup_timeout_s);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if let Some((node, code)) = self.process.as_ref().and_then(|p| p.failed()) {
                return Err(node_main::SiblingFailed {
                    node: node.clone(),
                    code: *code,
                }
                .into());
            }
            if left.is_zero() {
                return Err(RunFault(format!(
                    "node {}: no start within {} s (startup_timeout_s)",
                    self.name, self.launch.file.startup_timeout_s
                ))
                .into());
            }
            if let Ok(Some(s)) = self
                .control
                .recv_timeout(left.min(Duration::from_millis(100)))
            {
                match decode(&s.payload().to_bytes()) {
                    Ok(Envelope {
                        body:
                            Body::Control(Control::Start {
                                steps,
                                rate_hz,
                                mode,
                                t0_wall_ns,
                            }),
                        ..
                    }) => {
                        self.set_state(NodeState::Running);
                        let _ = self.dt_s.set(1.0 / rate_hz);
                        return Ok(Start {
                            steps,
                            rate_hz,
                            mode,
                            t0_wall_ns,
                        });
                    }
                    Ok(Envelope {
                        body: Body::Control(Control::Abort { reason }),
                        ..
                    }) => return Err(RunFault(format!("aborted before start: {reason}")).into()),
                    Ok(_) | Err(_) => self.shared().counters.rejected += 1,
                }
            }
        }
    }

    /// Fails with the coordinator's reason if the run was aborted.
    pub fn check_abort(&self) -> Result<()> {
        while let Ok(Some(s)) = self.control.try_recv() {
            if let Ok(Envelope {
                body: Body::Control(Control::Abort { reason }),
                ..
            }) = decode(&s.payload().to_bytes())
            {
                return Err(RunFault(format!("run aborted: {reason}")).into());
            }
        }
        Ok(())
    }

    fn shared(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn set_state(&self, s: NodeState) {
        *self.state.lock().unwrap_or_else(|p| p.into_inner()) = s;
    }

    /// Counts a finished step (and a deadline miss in realtime).
    pub fn step_done(&self, deadline_missed: bool) {
        let mut s = self.shared();
        s.counters.steps += 1;
        if deadline_missed {
            s.counters.deadline_misses += 1;
        }
    }

    /// Ends step k: counts it (and, in realtime, a deadline miss when the
    /// work ran past the next tick) and looks for an abort every 256 steps
    /// (lockstep inputs check while they wait). In realtime, a step that ends more than
    /// `max_lag_s` after its deadline is a fault: the host cannot hold the
    /// rate.
    pub fn end_step(&self, k: u64, mode: Mode, pacer: &Pacer) -> Result<()> {
        let realtime = mode == Mode::Realtime;
        let now = wall_ns();
        self.step_done(realtime && pacer.past_deadline(k, now));
        if realtime {
            let lag_s = now.saturating_sub(pacer.due(k + 1)) as f64 * 1e-9;
            if lag_s > self.launch.file.max_lag_s {
                return Err(RunFault(format!(
                    "node {}: overrun: step {k} ended {:.0} ms after its deadline \
                     (max_lag_s = {} s): this host cannot hold {:.0} Hz, or its clock \
                     runs ahead of the coordinator's",
                    self.name,
                    lag_s * 1e3,
                    self.launch.file.max_lag_s,
                    pacer.rate_hz()
                ))
                .into());
            }
            if k.is_multiple_of(256) {
                self.check_abort()?;
            }
        }
        Ok(())
    }

    /// A copy of the counters so far.
    pub fn counters(&self) -> Counters {
        self.shared().counters
    }

    /// The pacing of a run that starts with `start`. In realtime it also
    /// raises the calling thread, the node's loop, to `realtime_priority`
    /// ([`priority::enter_loop`]): call it from the loop's thread, after
    /// [`Self::wait_start`], whose heartbeat thread keeps the lower one.
    pub fn pacer(&self, start: &Start) -> Pacer {
        if start.mode == Mode::Realtime {
            priority::enter_loop(&self.launch, &self.name);
        }
        Pacer::new(start, self.spin)
    }

    /// Publishes the final status (Done, or Failed with the reason) and
    /// closes the session if it is the node's own.
    pub fn finish(mut self, outcome: &Result<()>) {
        let state = match outcome {
            Ok(()) => NodeState::Done,
            Err(e) => {
                let mut sh = self.shared();
                sh.detail = if sh.detail.is_empty() {
                    format!("{e:#}")
                } else {
                    format!("{e:#}; {}", sh.detail)
                };
                NodeState::Failed
            }
        };
        self.set_state(state);
        self.heartbeat_stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.heartbeat.take() {
            let _ = h.join();
        }
        let env = status_envelope(&self.name, &self.run, state, &self.shared(), u64::MAX);
        let mut buf = Vec::new();
        encode_into(&env, &mut buf);
        // Repeat the final report: a launcher that missed one still gets it.
        for _ in 0..3 {
            let _ = self.status.put(buf.clone()).wait();
            thread::sleep(Duration::from_millis(20));
        }
        if self.process.is_none() {
            let _ = self.session.close().wait();
        }
    }

    /// The raw session (the logger subscribes to everything).
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Counts a rejected sample (wrong version, garbage, wrong run).
    pub fn count_rejected(&self) {
        self.shared().counters.rejected += 1;
    }

    pub fn count_received(&self) {
        self.shared().counters.received += 1;
    }

    pub fn set_detail(&self, d: String) {
        self.shared().detail = d;
    }
}

/// A context dropped without [`NodeContext::finish`] (a panic) stops its
/// heartbeats, so the run's supervisor sees the node fall silent.
impl Drop for NodeContext {
    fn drop(&mut self) {
        self.heartbeat_stop.store(true, Ordering::Relaxed);
    }
}

/// How long a sample waits in its log batch at most [ns]: the samples a
/// killed node had not yet sent to the logger.
pub const LOG_BATCH_PERIOD_NS: u64 = 20_000_000;

/// A topic publisher that stamps headers and sends every sample to its
/// consumers at once and to the logger in batches ([`rths_messages::batch`]).
pub struct TopicPublisher {
    publisher: Publisher<'static>,
    log: Publisher<'static>,
    batch: Batch,
    /// Publish time of the batch's first sample.
    batch_since_ns: u64,
    header: Header,
    buf: Vec<u8>,
    shared: Arc<Mutex<Shared>>,
    dt_s: Arc<OnceLock<f64>>,
}

impl TopicPublisher {
    /// Publishes `body` as the sample of step `k` (at t = k·dt of the run).
    pub fn publish(&mut self, k: u64, body: Body) -> Result<()> {
        self.header.k = k;
        self.header.t = k as f64 * self.dt_s.get().copied().unwrap_or(0.0);
        let now = wall_ns();
        self.header.wall_ns = now;
        let env = Envelope {
            header: self.header.clone(),
            body,
        };
        encode_into(&env, &mut self.buf);
        self.publisher
            .put(self.buf.clone())
            .wait()
            .map_err(|e| anyhow!("publishing {}: {e}", self.publisher.key_expr()))?;
        self.header.seq += 1;
        self.shared
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .counters
            .published += 1;
        if self.batch.is_empty() {
            self.batch_since_ns = now;
        }
        self.batch.push(&self.buf);
        if self.batch.is_full() || now.saturating_sub(self.batch_since_ns) >= LOG_BATCH_PERIOD_NS {
            self.flush_log()?;
        }
        Ok(())
    }

    /// Sends the log batch now.
    fn flush_log(&mut self) -> Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        self.log
            .put(self.batch.bytes().to_vec())
            .wait()
            .map_err(|e| anyhow!("publishing {}: {e}", self.log.key_expr()))?;
        self.batch.clear();
        Ok(())
    }
}

/// The node's loop has ended, by its last step or by a fault: what it
/// published goes to the logger before the node's final status.
impl Drop for TopicPublisher {
    fn drop(&mut self) {
        let _ = self.flush_log();
    }
}

/// One input topic.
pub struct Input {
    pub topic: Topic,
    sub: Subscriber<RingChannelHandler<Sample>>,
    run: String,
    shared: Arc<Mutex<Shared>>,
    next_seq: u64,
    newest: Option<(u64, Body)>,
    /// Lockstep: samples of later steps that arrived before the one awaited
    /// (Zenoh can reorder while a peer's direct link replaces a brokered path).
    early: BTreeMap<u64, Body>,
}

/// How many early samples an input holds before it calls the stream broken.
const MAX_EARLY: usize = 65_536;

impl Input {
    /// Decodes and accounts one raw sample; `None` when rejected.
    fn accept(&mut self, s: &Sample) -> Option<(u64, Body)> {
        let now = wall_ns();
        let mut sh = self.shared.lock().unwrap_or_else(|p| p.into_inner());
        match decode(&s.payload().to_bytes()) {
            Ok(env) if env.header.run == self.run => {
                sh.counters.received += 1;
                if env.header.seq > self.next_seq {
                    sh.counters.missing += env.header.seq - self.next_seq;
                }
                self.next_seq = env.header.seq + 1;
                sh.latency
                    .entry(self.topic.suffix().to_string())
                    .or_default()
                    .record(now.saturating_sub(env.header.wall_ns));
                Some((env.header.k, env.body))
            }
            Ok(_) | Err(_) => {
                sh.counters.rejected += 1;
                None
            }
        }
    }

    /// Lockstep: the sample of step `k`. Waits (spinning `spin_us`, then
    /// blocking) up to the launch file's input timeout; checks for aborts.
    /// Samples of later steps that come first are kept for their turn, and
    /// repeats of earlier steps are ignored, so only a sample that never
    /// comes stops the run.
    pub fn wait_step(&mut self, k: u64, ctx: &NodeContext) -> Result<Body> {
        while let Some(e) = self.early.first_entry() {
            match e.key().cmp(&k) {
                std::cmp::Ordering::Less => drop(e.remove()),
                std::cmp::Ordering::Equal => return Ok(e.remove()),
                std::cmp::Ordering::Greater => break,
            }
        }
        let timeout = Duration::from_secs_f64(ctx.launch.file.input_timeout_s);
        let start = Instant::now();
        loop {
            // Checked on every pass, so a flood of rejected samples cannot
            // keep a node waiting past the watchdog.
            if start.elapsed() > timeout {
                let why = match self.early.keys().next() {
                    Some(first) => format!(
                        "lost on the way: step {first} and {} later ones arrived",
                        self.early.len() - 1
                    ),
                    None => format!("publisher {} silent", self.topic.publisher()),
                };
                return Err(RunFault(format!(
                    "node {}: no {} sample for step {k} within {:.1} s ({why})",
                    ctx.name,
                    self.topic.suffix(),
                    timeout.as_secs_f64(),
                ))
                .into());
            }
            let got = if start.elapsed() < ctx.spin {
                self.sub.try_recv().ok().flatten()
            } else {
                self.sub
                    .recv_timeout(Duration::from_millis(20))
                    .ok()
                    .flatten()
            };
            match got {
                Some(s) => {
                    if let Some((sk, body)) = self.accept(&s) {
                        match sk.cmp(&k) {
                            std::cmp::Ordering::Equal => return Ok(body),
                            std::cmp::Ordering::Less => continue, // a repeat of an older step
                            std::cmp::Ordering::Greater => {
                                if self.early.len() >= MAX_EARLY {
                                    bail!(RunFault(format!(
                                        "node {}: input {} is {MAX_EARLY} samples past step {k}, which never came",
                                        ctx.name,
                                        self.topic.suffix()
                                    )));
                                }
                                self.early.insert(sk, body);
                            }
                        }
                    }
                }
                None => {
                    if start.elapsed() >= ctx.spin {
                        ctx.check_abort()?;
                    } else {
                        // Stay runnable but let the process that owes us the
                        // sample have the core (2 cores, 7 processes).
                        thread::yield_now();
                    }
                }
            }
        }
    }

    /// Realtime: drains the queue and returns the newest sample and its step,
    /// counting stale use (newest older than `k − max_age`) and late arrivals.
    pub fn newest(&mut self, k: u64, max_age: u64) -> Option<(u64, &Body)> {
        while let Ok(Some(s)) = self.sub.try_recv() {
            if let Some((sk, body)) = self.accept(&s) {
                if sk + max_age < k {
                    self.shared
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .counters
                        .late += 1;
                }
                if self.newest.as_ref().is_none_or(|(nk, _)| sk >= *nk) {
                    self.newest = Some((sk, body));
                }
            }
        }
        if let Some((nk, _)) = &self.newest
            && nk + max_age < k
        {
            self.shared
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .counters
                .stale += 1;
        }
        self.newest.as_ref().map(|(nk, b)| (*nk, b))
    }
}

/// Wall-clock pacing for realtime mode: step k is due at t0 + k/rate.
/// Sleeps until `spin` before the tick, then busy-waits (SPEC §8).
pub struct Pacer {
    t0_ns: u64,
    period_ns: f64,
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
    pub fn new(start: &Start, spin: Duration) -> Self {
        Self {
            spin,
            ..Self::ticks(start.t0_wall_ns, start.rate_hz)
        }
    }

    /// The ticks of a run that started at `t0_wall_ns` at `rate_hz`, without
    /// waiting on them: what a log's analysis measures lateness against.
    pub fn ticks(t0_wall_ns: u64, rate_hz: f64) -> Self {
        Self {
            t0_ns: t0_wall_ns,
            period_ns: 1e9 / rate_hz,
            spin: Duration::ZERO,
            rested_ns: Cell::new(t0_wall_ns),
        }
    }

    /// When step k is due [wall ns].
    pub fn due(&self, k: u64) -> u64 {
        self.t0_ns + (k as f64 * self.period_ns) as u64
    }

    /// Waits for tick k; behind the ticks, rests [`CATCH_UP_REST`] after
    /// each [`CATCH_UP_SLICE_NS`] without a wait.
    pub fn wait(&self, k: u64) {
        let due = self.due(k);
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

    /// Whether the work of step k ended after step k+1 was due.
    pub fn missed(&self, k: u64) -> bool {
        self.past_deadline(k, wall_ns())
    }

    /// The tick rate [Hz].
    pub fn rate_hz(&self) -> f64 {
        1e9 / self.period_ns
    }

    /// Whether `wall_ns` is after step k's deadline (step k+1 due).
    pub fn past_deadline(&self, k: u64, wall_ns: u64) -> bool {
        wall_ns > self.due(k + 1)
    }
}

/// Reads a decoded body as the expected variant, or a fault naming the topic.
#[macro_export]
macro_rules! expect_body {
    ($body:expr, $variant:path, $topic:expr) => {
        match $body {
            $variant(v) => Ok(v),
            other => Err($crate::RunFault(format!(
                "topic {} carried a {} sample instead of {}",
                $topic.suffix(),
                other.kind(),
                stringify!($variant)
            ))),
        }
    };
}
