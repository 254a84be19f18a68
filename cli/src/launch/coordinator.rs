//! The site launcher's own place in the mesh: it follows every node's
//! status, and on the coordinator site starts and aborts the run.

use std::{
    collections::BTreeMap,
    sync::mpsc,
    thread,
    time::{Duration, Instant},
};

use anyhow::{Result, anyhow};
use indicatif::{ProgressBar, ProgressStyle};
use rths_app::fault;
use rths_messages::{Body, Control, Envelope, Header, NodeState, Status, decode, encode, keys};
use rths_node_runtime::{context::SiblingFailed, session, wall_ns};
use zenoh::{
    Wait,
    handlers::FifoChannelHandler,
    pubsub::{Publisher, Subscriber},
    sample::Sample,
};

use super::{
    Plan,
    children::{Children, ended, node_failed},
};

/// The launcher's session, the statuses it has seen and the control it sends.
pub(super) struct Coordinator {
    run: String,
    _session: zenoh::Session,
    status_sub: Subscriber<FifoChannelHandler<Sample>>,
    control: Publisher<'static>,
    seq: u64,
    /// Each node's newest status; a final one (Done, Failed) is kept.
    pub(super) statuses: BTreeMap<String, Status>,
    last_seen: BTreeMap<String, Instant>,
    /// When the first failed node that another one stopped was seen.
    stopped_since: Option<Instant>,
}

impl Coordinator {
    /// Joins the mesh once every process the site connects to answers;
    /// a child that fails first, or the startup timeout, ends it.
    pub(super) fn open(plan: &Plan, children: &mut Children) -> Result<Self> {
        let eff = &plan.launch;
        let me = eff.file.sites[&plan.site].launcher.clone();
        let others = eff.connect_endpoints(&plan.site, &me);
        let identity = session::identity(eff, &format!("launcher-{}", plan.site), &plan.graph);
        let (tx, rx) = mpsc::channel();
        let run_id = plan.run.clone();
        let mode = plan.mode();
        thread::spawn(move || {
            let _ = tx.send(session::open(
                &[me],
                &others,
                identity.as_ref().map(|i| (i, run_id.as_str())),
                mode,
            ));
        });
        let t_open = Instant::now();
        let session = loop {
            if let Ok(s) = rx.recv_timeout(Duration::from_millis(50)) {
                break s?;
            }
            if let Some((n, st)) = children.failed() {
                return Err(node_failed(plan, &n, st));
            }
            if t_open.elapsed() > plan.startup() {
                return Err(fault(format!(
                    "not every process of the run answered within {} s (is every site started?)",
                    eff.file.startup_timeout_s
                )));
            }
        };
        let status_sub = session
            .declare_subscriber(keys::all_status(&plan.run))
            .with(zenoh::handlers::FifoChannel::new(4096))
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        // The start and the abort must arrive; the launcher is no part of
        // a loop, and every site stops by itself if the abort cannot.
        let control = session
            .declare_publisher(keys::control(&plan.run))
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        Ok(Self {
            run: plan.run.clone(),
            _session: session,
            status_sub,
            control,
            seq: 0,
            statuses: BTreeMap::new(),
            last_seen: BTreeMap::new(),
            stopped_since: None,
        })
    }

    /// Sends `c` three times (a node that missed one still gets it).
    pub(super) fn publish(&mut self, c: Control) {
        for _ in 0..3 {
            let env = Envelope {
                header: Header {
                    run: self.run.clone(),
                    publisher: "launcher".into(),
                    seq: self.seq,
                    k: 0,
                    t: 0.0,
                    wall_ns: wall_ns(),
                },
                body: Body::Control(c.clone()),
            };
            let _ = self.control.put(encode(&env)).wait();
            self.seq += 1;
            thread::sleep(Duration::from_millis(30));
        }
    }

    /// Takes in the statuses that came.
    pub(super) fn drain(&mut self) {
        while let Ok(Some(s)) = self.status_sub.try_recv() {
            if let Ok(Envelope {
                body: Body::Status(st),
                ..
            }) = decode(&s.payload().to_bytes())
            {
                self.last_seen.insert(st.node.clone(), Instant::now());
                let keep = self
                    .statuses
                    .get(&st.node)
                    .is_none_or(|old| !matches!(old.state, NodeState::Done | NodeState::Failed));
                if keep {
                    self.statuses.insert(st.node.clone(), st);
                }
            }
        }
    }

    /// Waits until every node of every site is Ready; a child that fails or
    /// the startup timeout aborts the run.
    pub(super) fn wait_ready(&mut self, plan: &Plan, children: &mut Children) -> Result<()> {
        let t_ready = Instant::now();
        loop {
            self.drain();
            if plan.nodes().all(|n| self.statuses.contains_key(n)) {
                return Ok(());
            }
            if let Some((n, st)) = children.failed() {
                self.publish(Control::Abort {
                    reason: format!("node {n} {} during start-up", ended(st)),
                });
                return Err(node_failed(plan, &n, st));
            }
            if t_ready.elapsed() > plan.startup() {
                let missing: Vec<&str> = plan
                    .nodes()
                    .filter(|n| !self.statuses.contains_key(*n))
                    .collect();
                self.publish(Control::Abort {
                    reason: format!("nodes not ready: {missing:?}"),
                });
                return Err(fault(format!(
                    "nodes not ready within start-up timeout: {missing:?}"
                )));
            }
            thread::sleep(Duration::from_millis(20));
        }
    }

    /// Starts the run half a second from now, once the declarations have
    /// settled (every node announced Ready with its inputs declared).
    pub(super) fn start(&mut self, plan: &Plan) {
        thread::sleep(Duration::from_millis(300));
        self.publish(Control::Start {
            steps: plan.steps,
            rate_hz: plan.rate_hz(),
            mode: plan.launch.file.mode.into(),
            t0_wall_ns: wall_ns() + 500_000_000,
            params: plan.launch.run_params(),
        });
    }

    /// The failed node whose fault stopped the run. A node that a failed
    /// node of its process stopped names that one, whose report follows
    /// once its safe state is reached (a plant returning a frozen target's
    /// actuator to zero takes seconds): while that node still runs (its
    /// heartbeats, which the silence watchdog follows, say so) the
    /// launcher waits for its report; the stopped node stands for the
    /// cause only when the named one is not running, after 3 s.
    fn fault_cause(&mut self) -> Option<(&String, &Status)> {
        let failed = || {
            self.statuses
                .iter()
                .filter(|(_, s)| s.state == NodeState::Failed)
        };
        let cause = |s: &Status| SiblingFailed::cause_in(&s.detail).map(str::to_string);
        if let Some(own) = failed().find(|(_, s)| cause(s).is_none()) {
            return Some(own);
        }
        let (_, first) = failed().next()?;
        let named = cause(first).unwrap_or_default();
        let running = self
            .statuses
            .get(&named)
            .is_some_and(|s| !matches!(s.state, NodeState::Done | NodeState::Failed));
        if running {
            return None;
        }
        let since = *self.stopped_since.get_or_insert_with(Instant::now);
        if since.elapsed() > Duration::from_secs(3) {
            failed().next()
        } else {
            None
        }
    }

    /// Follows the run to its end, showing its progress (on a terminal);
    /// returns the fault that stopped it, if one did. A node whose
    /// heartbeat (every 200 ms) stops for half the input watchdog is named
    /// as the cause before its peers' watchdogs fire.
    pub(super) fn supervise(&mut self, plan: &Plan, children: &mut Children) -> Option<String> {
        let timeout = plan.launch.file.input_timeout_s;
        let silent_limit = Duration::from_secs_f64(timeout * 2.0 + 2.0);
        let heartbeat_limit = Duration::from_secs_f64((timeout * 0.5).max(1.0));
        let progress = ProgressBar::new(plan.steps).with_style(
            ProgressStyle::with_template(
                "{spinner} run {msg} {bar:40} {pos}/{len} steps ({eta} left)",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        progress.set_message(plan.run.clone());
        let mut last_progress = (Instant::now(), 0u64);
        let fault = loop {
            self.drain();
            if let Some((n, st)) = self.fault_cause() {
                break Some(format!("node {n} failed: {}", st.detail));
            }
            if let Some((n, st)) = children.failed() {
                break Some(format!("node {n} {}", ended(st)));
            }
            if plan.nodes().all(|n| {
                self.statuses
                    .get(n)
                    .is_some_and(|s| s.state == NodeState::Done)
            }) {
                break None;
            }
            // Each unfinished node: how long since its last heartbeat.
            let quiet: Vec<(&str, Duration)> = plan
                .nodes()
                .filter(|n| {
                    !self
                        .statuses
                        .get(*n)
                        .is_some_and(|s| matches!(s.state, NodeState::Done | NodeState::Failed))
                })
                .filter_map(|n| Some((n, self.last_seen.get(n)?.elapsed())))
                .collect();
            if let Some((n, _)) = quiet.iter().find(|(_, d)| *d > heartbeat_limit) {
                break Some(silence(plan, &quiet, n, heartbeat_limit));
            }
            // Progress: steps taken, and samples taken in (a logger still
            // writing out its backlog after the last step is making some).
            let steps: u64 = self
                .statuses
                .values()
                .map(|s| s.counters.steps + s.counters.received)
                .sum();
            if steps != last_progress.1 {
                last_progress = (Instant::now(), steps);
            } else if last_progress.0.elapsed() > silent_limit {
                let silent: Vec<&String> = self.statuses.keys().collect();
                break Some(format!(
                    "no progress for {:.1} s (statuses from {silent:?})",
                    silent_limit.as_secs_f64()
                ));
            }
            // The structure's steps are the run's.
            if let Some(s) = plan.structure_node().and_then(|n| self.statuses.get(n)) {
                progress.set_position(s.counters.steps);
            }
            thread::sleep(Duration::from_millis(10));
        };
        progress.finish_and_clear();
        fault
    }
}

/// Why the run stops when node `first` sent no heartbeat for `limit`
/// (`quiet`: each unfinished node and the time since its last one). A
/// remote site none of whose nodes was heard for two heartbeats (400 ms),
/// one of them for `limit`, is named as lost (killed, cut off or
/// partitioned); otherwise the node.
fn silence(plan: &Plan, quiet: &[(&str, Duration)], first: &str, limit: Duration) -> String {
    let site_of = |n: &str| plan.launch.node(n).map_or("?", |e| e.site.as_str());
    let unheard_for = |n: &str| quiet.iter().find(|(q, _)| *q == n).map(|(_, d)| *d);
    let lost = plan
        .launch
        .file
        .sites
        .keys()
        .filter(|s| **s != plan.site)
        .find_map(|site| {
            let nodes: Vec<&str> = plan.nodes().filter(|n| site_of(n) == site).collect();
            let quiet_all = nodes
                .iter()
                .all(|n| unheard_for(n).is_some_and(|d| d > Duration::from_millis(400)));
            let one_past = nodes
                .iter()
                .any(|n| unheard_for(n).is_some_and(|d| d > limit));
            (quiet_all && one_past).then_some((site, nodes))
        });
    let secs = limit.as_secs_f64();
    match lost {
        Some((site, nodes)) => format!(
            "site {site} lost: no heartbeat from its nodes ({}) for {secs:.1} s \
             (stopped, killed or cut off from this site)",
            nodes.join(", ")
        ),
        None => format!(
            "node {first} of site {} is silent: no heartbeat for {secs:.1} s \
             (stopped, hung or cut off)",
            site_of(first)
        ),
    }
}
