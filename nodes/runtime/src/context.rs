//! A node's connection to the run: its session, its status heartbeats, the
//! start and abort from the coordinator, and the counters every input and
//! output updates.

use std::{
    sync::{
        Arc, Mutex, OnceLock,
        atomic::{AtomicBool, Ordering},
    },
    thread,
    time::{Duration, Instant},
};

use anyhow::{Result, anyhow, bail};
use rths_app::{Launch, fault};
use rths_graph::RunInfo;
use rths_messages::{
    Body, Control, Counters, Envelope, Header, Mode, NodeState, RunParams, Status, Ticks, decode,
    encode_into, keys,
};
use zenoh::{
    Session, Wait,
    handlers::FifoChannelHandler,
    pubsub::{Publisher, Subscriber},
    qos::{CongestionControl, Priority},
    sample::Sample,
};

use crate::{
    Pacer,
    counters::{Shared, SharedRef, lock},
    priority, wall_ns,
};

/// The start command as a node sees it.
#[derive(Debug, Clone, Copy)]
pub struct Start {
    pub steps: u64,
    pub rate_hz: f64,
    pub mode: Mode,
    pub t0_wall_ns: u64,
    /// What the nodes' own code needs of the launch file.
    pub params: RunParams,
}

impl Start {
    /// The realtime schedule it sets.
    pub fn ticks(&self) -> Ticks {
        Ticks::new(self.t0_wall_ns, self.rate_hz)
    }

    /// What a node's step sees of it.
    pub fn info(&self) -> RunInfo {
        RunInfo {
            steps: self.steps,
            rate_hz: self.rate_hz,
            mode: self.mode,
            params: self.params,
        }
    }
}

/// What the nodes of one process share with each node's context: their
/// session, and the first of them that failed (its name and exit code), so
/// the others do not wait for a start the launcher will never send.
#[derive(Debug, Clone)]
pub struct Membership {
    pub session: Session,
    pub failed: Arc<OnceLock<(String, i32)>>,
}

/// A node stopped (before the run, or in realtime at the tick) because
/// another node of its process failed; it exits with that node's code and
/// leaves the report to it.
#[derive(Debug, thiserror::Error)]
#[error("stopped: node {node} of this process failed (exit {code})")]
pub struct SiblingFailed {
    pub node: String,
    pub code: i32,
}

impl SiblingFailed {
    /// The node whose failure a status's `detail` says stopped this one,
    /// if it says so: a supervisor reports that node's own fault instead.
    pub fn cause_in(detail: &str) -> Option<&str> {
        detail
            .strip_prefix("stopped: node ")?
            .split_once(" of this process failed")
            .map(|(node, _)| node)
    }
}

/// A node's connection to the run.
pub struct NodeContext {
    pub name: String,
    pub run: String,
    pub launch: Launch,
    pub(crate) session: Session,
    /// The process it runs in, whose session it shares.
    process: Membership,
    status: Publisher<'static>,
    control: Subscriber<FifoChannelHandler<Sample>>,
    pub(crate) shared: SharedRef,
    state: Arc<Mutex<NodeState>>,
    heartbeat_stop: Arc<AtomicBool>,
    heartbeat: Option<thread::JoinHandle<()>>,
    pub(crate) spin: Duration,
    /// The start, once it came (a sample's `t` is k · dt).
    pub(crate) start: Arc<OnceLock<Start>>,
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
            backend: shared.backend.clone(),
        }),
    }
}

impl NodeContext {
    /// Joins the run as node `name` of the launch file, on its process's
    /// session.
    pub fn open(name: &str, launch: Launch, run: &str, process: Membership) -> Result<Self> {
        if !keys::valid_run_id(run) {
            bail!("--run {run:?}: a run id is 1–64 letters, digits, '-', '_' or '.'");
        }
        if launch.node(name).is_none() {
            bail!("{}: no node {name:?} in [[nodes]]", launch.path.display());
        }
        let session = process.session.clone();
        let status = session
            .declare_publisher(keys::status(run, name))
            // The final report: sent once the loop has ended and the
            // plant is safe, so waiting for a congested link holds up
            // nothing, and a launcher that missed it would call the run
            // stalled.
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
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
        Ok(Self {
            name: name.to_string(),
            run: run.to_string(),
            launch,
            session,
            process,
            status,
            control,
            shared: SharedRef::default(),
            state: Arc::new(Mutex::new(NodeState::Ready)),
            heartbeat_stop: Arc::new(AtomicBool::new(false)),
            heartbeat: None,
            spin,
            start: Arc::default(),
        })
    }

    fn start_heartbeat(&mut self) -> Result<()> {
        // A second publisher on the status key for the heartbeat thread; the
        // final report goes through `self.status`. A heartbeat is dropped,
        // never waited for, when a peer's queue is full: one that vanished
        // (a killed or partitioned site) must not silence this node's
        // heartbeats to its own site, and the next one replaces it anyway.
        let hb = self
            .session
            .declare_publisher(keys::status(&self.run, &self.name))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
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
                let env = status_envelope(&name, &run, st, &lock(&shared), seq);
                seq += 1;
                encode_into(&env, &mut buf);
                let _ = hb.put(buf.clone()).wait();
                thread::sleep(Duration::from_millis(200));
            }
        })?);
        Ok(())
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
            if let Some((node, code)) = self.process.failed.get() {
                return Err(SiblingFailed {
                    node: node.clone(),
                    code: *code,
                }
                .into());
            }
            if left.is_zero() {
                return Err(fault(format!(
                    "node {}: no start within {} s (startup_timeout_s)",
                    self.name, self.launch.file.startup_timeout_s
                )));
            }
            let Ok(Some(s)) = self
                .control
                .recv_timeout(left.min(Duration::from_millis(100)))
            else {
                continue;
            };
            match decode(&s.payload().to_bytes()) {
                Ok(Envelope {
                    body:
                        Body::Control(Control::Start {
                            steps,
                            rate_hz,
                            mode,
                            t0_wall_ns,
                            params,
                        }),
                    ..
                }) => {
                    self.set_state(NodeState::Running);
                    let start = Start {
                        steps,
                        rate_hz,
                        mode,
                        t0_wall_ns,
                        params,
                    };
                    let _ = self.start.set(start);
                    return Ok(start);
                }
                Ok(Envelope {
                    body: Body::Control(Control::Abort { reason }),
                    ..
                }) => return Err(fault(format!("aborted before start: {reason}"))),
                Ok(_) | Err(_) => self.count_rejected(),
            }
        }
    }

    /// The mode the launch file runs, known before the start.
    pub fn mode(&self) -> Mode {
        self.launch.file.mode.into()
    }

    /// Fails with the coordinator's reason if the run was aborted.
    pub fn check_abort(&self) -> Result<()> {
        while let Ok(Some(s)) = self.control.try_recv() {
            if let Ok(Envelope {
                body: Body::Control(Control::Abort { reason }),
                ..
            }) = decode(&s.payload().to_bytes())
            {
                return Err(fault(format!("run aborted: {reason}")));
            }
        }
        Ok(())
    }

    fn shared(&self) -> std::sync::MutexGuard<'_, Shared> {
        lock(&self.shared)
    }

    fn set_state(&self, s: NodeState) {
        *self.state.lock().unwrap_or_else(|p| p.into_inner()) = s;
    }

    /// Ends step k: counts it (and, in realtime, a deadline miss when the
    /// work ran past the next tick) and looks for an abort every 256 steps
    /// (lockstep inputs check while they wait). In realtime, a step that ends
    /// more than `max_lag_s` after its deadline is a fault: the host cannot
    /// hold the rate.
    pub fn end_step(&self, k: u64, mode: Mode, pacer: &Pacer) -> Result<()> {
        let realtime = mode == Mode::Realtime;
        let now = wall_ns();
        {
            let mut s = self.shared();
            s.counters.steps += 1;
            if realtime && pacer.ticks().past_deadline(k, now) {
                s.counters.deadline_misses += 1;
            }
        }
        if realtime {
            let lag_s = now.saturating_sub(pacer.ticks().due(k + 1)) as f64 * 1e-9;
            if lag_s > self.launch.file.max_lag_s {
                return Err(fault(format!(
                    "node {}: overrun: step {k} ended {:.0} ms after its deadline \
                     (max_lag_s = {} s): this host cannot hold {:.0} Hz, or its clock \
                     runs ahead of the coordinator's",
                    self.name,
                    lag_s * 1e3,
                    self.launch.file.max_lag_s,
                    pacer.ticks().rate_hz()
                )));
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
        Pacer::new(start.ticks(), self.spin)
    }

    /// Publishes the final status (Done, or Failed with the reason).
    pub fn finish(mut self, outcome: &Result<()>) {
        let state = match outcome {
            Ok(()) => NodeState::Done,
            Err(e) => {
                let mut sh = self.shared();
                let why = rths_app::error::describe(e);
                sh.detail = if sh.detail.is_empty() {
                    why
                } else {
                    format!("{why}; {}", sh.detail)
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

    /// The node's closing detail in its last status.
    pub fn set_detail(&self, d: String) {
        self.shared().detail = d;
    }

    /// The plant backend's counts, reported with the status.
    pub fn set_backend_counts(&self, counts: &[(&'static str, u64)]) {
        let mut sh = self.shared();
        for (name, n) in counts {
            match sh.backend.get_mut(*name) {
                Some(v) => *v = *n,
                None => {
                    sh.backend.insert((*name).to_string(), *n);
                }
            }
        }
    }
}

/// A context dropped without [`NodeContext::finish`] (a panic) stops its
/// heartbeats, so the run's supervisor sees the node fall silent.
impl Drop for NodeContext {
    fn drop(&mut self) {
        self.heartbeat_stop.store(true, Ordering::Relaxed);
    }
}
