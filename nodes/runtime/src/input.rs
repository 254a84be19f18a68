//! A node's input on one topic over Zenoh, read once per step with the same
//! call in both modes ([`RemoteInput::read`]): lockstep waits for the
//! step's sample, realtime takes the newest. What it returns is never made
//! up: none until the first sample (the node reads its initial value, the
//! system at rest), and when samples stop or come late the last one, held,
//! and counted.

use std::{
    collections::BTreeMap,
    thread,
    time::{Duration, Instant},
};

use anyhow::{Result, anyhow};
use rths_app::fault;
use rths_graph::{PortDecl, Role};
use rths_messages::{Body, Mode, decode, keys};
use zenoh::{Session, Wait, handlers::RingChannelHandler, pubsub::Subscriber, sample::Sample};

use crate::{
    NodeContext, Start,
    counters::{SharedRef, lock},
    wall_ns,
};

/// How many samples of later steps a lockstep input holds before it calls
/// the stream broken.
const MAX_EARLY: usize = 65_536;

/// The input of one declared port.
///
/// Its samples queue in a ring of 16 384 that drops the oldest when full, so
/// Zenoh's receive path never blocks on it. A blocked receive would stall
/// every delivery of the process, and with Zenoh's low-latency transport,
/// whose runtime thread also completes the process's sends, its publishing
/// too: a realtime consumer behind its producer by a full queue, across
/// sites, deadlocked both. In realtime the newest sample wins and a dropped
/// one counts as missing; in lockstep the ground window keeps every queue
/// far below the ring's size, and a sample lost anyway stops the run as
/// lost, never misread.
pub(crate) struct RemoteInput {
    sub: Subscriber<RingChannelHandler<Sample>>,
    run: String,
    shared: SharedRef,
    topic: String,
    /// The payload type it carries ([`rths_messages::Payload::NAME`]).
    payload: &'static str,
    /// The node that publishes it, for messages.
    publisher: String,
    next_seq: u64,
    /// The newest sample and its step; `None` while none has come.
    current: Option<(u64, Body)>,
    /// Lockstep: samples of later steps that arrived before the one awaited
    /// (Zenoh can reorder while a peer's direct link replaces a brokered path).
    early: BTreeMap<u64, Body>,
}

impl RemoteInput {
    pub(crate) fn declare(
        session: &Session,
        run: &str,
        shared: SharedRef,
        decl: &PortDecl,
        publisher: &str,
    ) -> Result<Self> {
        let sub = session
            .declare_subscriber(keys::topic(run, &decl.topic))
            .with(zenoh::handlers::RingChannel::new(16_384))
            .wait()
            .map_err(|e| anyhow!("declaring subscriber {}: {e}", decl.topic))?;
        Ok(Self {
            sub,
            run: run.to_string(),
            shared,
            topic: decl.topic.clone(),
            payload: decl.payload,
            publisher: publisher.to_string(),
            next_seq: 0,
            current: None,
            early: BTreeMap::new(),
        })
    }

    /// The input at step `k` as `role` reads it: lockstep, the sample of
    /// step k − lag, waiting for it up to `input_timeout_s` (a flow input:
    /// k − `ground_window`); realtime, the newest sample, counting it stale
    /// when it is more than `max_age_steps` old (a flow input is not read).
    /// A sample of another run, another wire version or another payload
    /// type is rejected and counted in both modes.
    pub(crate) fn read(
        &mut self,
        ctx: &NodeContext,
        start: &Start,
        k: u64,
        role: Role,
    ) -> Result<Option<(u64, &Body)>> {
        let wanted = match role {
            Role::Data { lag } => k.checked_sub(lag),
            Role::Flow => k.checked_sub(start.params.ground_window.max(1)),
        };
        match (start.mode, role) {
            (Mode::Lockstep, _) => {
                if let Some(step) = wanted {
                    self.wait_for(ctx, step)?;
                }
                Ok(self.held())
            }
            (Mode::Realtime, Role::Data { lag }) => {
                self.newest(k, start.params.max_age_steps, lag);
                Ok(self.held())
            }
            (Mode::Realtime, Role::Flow) => Ok(None),
        }
    }

    fn held(&self) -> Option<(u64, &Body)> {
        self.current.as_ref().map(|(k, b)| (*k, b))
    }

    /// Decodes and accounts one raw sample; `None` when rejected.
    fn accept(&mut self, s: &Sample) -> Option<(u64, Body)> {
        let now = wall_ns();
        let mut sh = lock(&self.shared);
        let decoded = decode(&s.payload().to_bytes())
            .ok()
            .filter(|env| env.header.run == self.run && env.body.kind() == self.payload);
        let Some(env) = decoded else {
            sh.counters.rejected += 1;
            return None;
        };
        let header = env.header;
        sh.counters.received += 1;
        if header.seq > self.next_seq {
            sh.counters.missing += header.seq - self.next_seq;
        }
        self.next_seq = header.seq + 1;
        let latency = now.saturating_sub(header.wall_ns);
        match sh.latency.get_mut(&self.topic) {
            Some(l) => l.record(latency),
            None => sh
                .latency
                .entry(self.topic.clone())
                .or_default()
                .record(latency),
        }
        Some((header.k, env.body))
    }

    /// Lockstep: the sample of step `k`. Waits (spinning `spin_us`, then
    /// blocking) up to the launch file's `input_timeout_s`; checks for
    /// aborts. Samples of later steps that come first are kept for their
    /// turn, and repeats of earlier steps are ignored, so only a sample that
    /// never comes stops the run.
    fn wait_for(&mut self, ctx: &NodeContext, k: u64) -> Result<()> {
        if self.current.as_ref().is_some_and(|(ck, _)| *ck == k) {
            return Ok(());
        }
        while let Some(e) = self.early.first_entry() {
            match e.key().cmp(&k) {
                std::cmp::Ordering::Less => drop(e.remove()),
                std::cmp::Ordering::Equal => {
                    self.current = Some((k, e.remove()));
                    return Ok(());
                }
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
                    None => format!("publisher {} silent", self.publisher),
                };
                return Err(fault(format!(
                    "node {}: no {} sample for step {k} within {:.1} s ({why})",
                    ctx.name,
                    self.topic,
                    timeout.as_secs_f64(),
                )));
            }
            let got = if start.elapsed() < ctx.spin {
                self.sub.try_recv().ok().flatten()
            } else {
                self.sub
                    .recv_timeout(Duration::from_millis(20))
                    .ok()
                    .flatten()
            };
            let Some(s) = got else {
                if start.elapsed() >= ctx.spin {
                    ctx.check_abort()?;
                } else {
                    // Stay runnable but let the process that owes us the
                    // sample have the core (2 cores, 7 processes).
                    thread::yield_now();
                }
                continue;
            };
            let Some((sk, value)) = self.accept(&s) else {
                continue;
            };
            match sk.cmp(&k) {
                std::cmp::Ordering::Equal => {
                    self.current = Some((k, value));
                    return Ok(());
                }
                std::cmp::Ordering::Less => continue, // a repeat of an older step
                std::cmp::Ordering::Greater => {
                    if self.early.len() >= MAX_EARLY {
                        return Err(fault(format!(
                            "node {}: input {} is {MAX_EARLY} samples past step {k}, which never came",
                            ctx.name, self.topic
                        )));
                    }
                    self.early.insert(sk, value);
                }
            }
        }
    }

    /// Realtime: drains the queue and keeps the newest sample, counting
    /// samples that arrive more than `max_age` steps after their step
    /// (late) and steps that read a sample older than that, or none yet
    /// (stale), from step `lag` on (an input that lags is not expected
    /// before).
    fn newest(&mut self, k: u64, max_age: u64, lag: u64) {
        while let Ok(Some(s)) = self.sub.try_recv() {
            let Some((sk, value)) = self.accept(&s) else {
                continue;
            };
            if sk + max_age < k {
                lock(&self.shared).counters.late += 1;
            }
            if self.current.as_ref().is_none_or(|(nk, _)| sk >= *nk) {
                self.current = Some((sk, value));
            }
        }
        let expected = k >= lag;
        if expected
            && self
                .current
                .as_ref()
                .is_none_or(|(nk, _)| nk + max_age < k)
        {
            lock(&self.shared).counters.stale += 1;
        }
    }
}
