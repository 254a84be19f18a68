//! A node's input on one topic over Zenoh, read once per step with the same
//! call in both modes ([`RemoteInput::read`]): lockstep waits for the
//! step's sample, realtime takes the newest (a stream: the next in the
//! order they came). What it returns is never made up: none until the
//! first sample (the node reads its initial value, the system at rest), and
//! when samples stop or come late the last one, held, and counted. An
//! input silent for `input_timeout_s` stops the node in either mode, so a
//! cut link takes the physical site to its safe state by itself.

use std::{
    collections::{BTreeMap, VecDeque},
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
    /// Realtime stream: the samples come and not yet read, oldest first.
    queue: VecDeque<(u64, Body)>,
    /// Realtime: when the last sample came (or the first read, before one
    /// came), for the silence watchdog.
    heard: Option<Instant>,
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
            queue: VecDeque::new(),
            heard: None,
        })
    }

    /// The input at step `k` as `role` reads it: lockstep, the sample of
    /// step k − lag, waiting for it up to `input_timeout_s` (a flow input:
    /// k − `ground_window`; a stream: k); realtime, the newest sample,
    /// counting it stale when it is more than `max_age_steps` old (a
    /// stream: the next one not yet read; a flow input is not read), and a
    /// fault once no sample has come for `input_timeout_s`. A sample of
    /// another run, another wire version or another payload type is
    /// rejected and counted in both modes.
    pub(crate) fn read(
        &mut self,
        ctx: &NodeContext,
        start: &Start,
        k: u64,
        role: Role,
    ) -> Result<Option<(u64, &Body)>> {
        let wanted = match role {
            Role::Data { lag } => k.checked_sub(lag),
            Role::Stream => Some(k),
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
                self.watch(ctx)?;
                Ok(self.held())
            }
            (Mode::Realtime, Role::Stream) => {
                self.next_in_order();
                self.watch(ctx)?;
                Ok(self.held())
            }
            (Mode::Realtime, Role::Flow) => Ok(None),
        }
    }

    /// Realtime: a fault once no sample has come for `input_timeout_s`
    /// (counted from the first read while none has come), naming the topic
    /// and its publisher. No coordinator is needed to notice: across a cut
    /// link the site's own nodes stop, and the plant with them.
    fn watch(&mut self, ctx: &NodeContext) -> Result<()> {
        let heard = *self.heard.get_or_insert_with(Instant::now);
        let timeout = ctx.launch.file.input_timeout_s;
        let silent = heard.elapsed().as_secs_f64();
        if silent > timeout {
            return Err(fault(format!(
                "node {}: no {} sample for {silent:.2} s (input_timeout_s {timeout:.2}): publisher {} silent",
                ctx.name, self.topic, self.publisher
            )));
        }
        Ok(())
    }

    /// Realtime stream: queues what came, then makes the oldest sample not
    /// yet read current (the last one stays when none is left).
    fn next_in_order(&mut self) {
        while let Ok(Some(s)) = self.sub.try_recv() {
            if let Some(sample) = self.accept(&s) {
                self.queue.push_back(sample);
            }
        }
        if let Some(next) = self.queue.pop_front() {
            self.current = Some(next);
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
        self.heard = Some(Instant::now());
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
        if expected && self.current.as_ref().is_none_or(|(nk, _)| nk + max_age < k) {
            lock(&self.shared).counters.stale += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use rths_app::Launch;
    use rths_graph::{Direction, Stage};
    use rths_messages::{
        Envelope, GroundSample, Header, Payload, PlantMeasurement, RunParams, encode, keys::topics,
    };

    use super::*;
    use crate::{context::Membership, session};

    /// A realtime input whose samples are lost and then stop holds the last
    /// one (never 0) and counts it; a sample of another payload type is
    /// rejected and counted in both modes.
    #[test]
    fn a_lost_or_late_sample_is_held_and_counted_never_zero() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch");
        let mut launch = Launch::load(&root.join("all-simulated-by-site.toml")).unwrap();
        launch.file.input_timeout_s = 0.3;
        let session = session::open(&[], &[], None, Mode::Realtime).unwrap();
        let member = Membership {
            session: session.clone(),
            failed: Default::default(),
        };
        let ctx = NodeContext::open("numerical", launch, "held", member).unwrap();
        let decl = PortDecl {
            topic: topics::GROUND.to_string(),
            payload: GroundSample::NAME,
            stage: Stage::nth(0),
            direction: Direction::Input,
            role: Role::Data { lag: 0 },
            port: 0,
        };
        let mut ground =
            RemoteInput::declare(&session, "held", ctx.shared.clone(), &decl, "ground-motion")
                .unwrap();
        let publisher = session
            .declare_publisher(keys::topic("held", topics::GROUND))
            .wait()
            .unwrap();
        // A sample of the same session reaches its subscriber inside put.
        let send = |seq: u64, k: u64, body: Body| {
            let header = Header {
                run: "held".into(),
                publisher: "ground-motion".into(),
                seq,
                k,
                t: 0.0,
                wall_ns: wall_ns(),
            };
            publisher
                .put(encode(&Envelope { header, body }))
                .wait()
                .unwrap();
        };
        let ag = |a: f64| Body::Ground(GroundSample { ag: a });
        let start = |mode| Start {
            steps: 100,
            rate_hz: 1000.0,
            mode,
            t0_wall_ns: 0,
            params: RunParams {
                max_age_steps: 2,
                ground_window: 64,
                lead_loop_delay: false,
            },
        };
        let (realtime, lockstep) = (start(Mode::Realtime), start(Mode::Lockstep));
        let data = Role::Data { lag: 0 };
        let read = |ground: &mut RemoteInput, start: &Start, k: u64| {
            ground
                .read(&ctx, start, k, data)
                .unwrap()
                .map(|(k, b)| (k, GroundSample::from_body(b).unwrap().ag))
        };

        // Before any sample: none (the node reads its initial value), counted stale.
        assert_eq!(read(&mut ground, &realtime, 0), None);
        assert_eq!(ctx.counters().stale, 1);
        for k in 0..=4 {
            send(k, k, ag(1.0 + k as f64));
        }
        assert_eq!(read(&mut ground, &realtime, 4), Some((4, 5.0)));
        // Sample 5 is lost on the way; 6 and 7 come.
        send(6, 6, ag(7.0));
        send(7, 7, ag(8.0));
        assert_eq!(read(&mut ground, &realtime, 7), Some((7, 8.0)));
        assert_eq!(ctx.counters().missing, 1);
        // Then the samples stop: step 10 reads sample 7, held and stale.
        assert_eq!(read(&mut ground, &realtime, 10), Some((7, 8.0)));
        let c = ctx.counters();
        assert_eq!((c.received, c.stale, c.rejected), (7, 2, 0));
        // A measurement on the ground key is rejected, not read as ground.
        let wrong = Body::Measurement(PlantMeasurement { fd: 1e3, xm: 1.0 });
        send(8, 11, wrong.clone());
        assert_eq!(read(&mut ground, &realtime, 11), Some((7, 8.0)));
        assert_eq!(ctx.counters().rejected, 1);
        // Lockstep waits for its step's sample and rejects the wrong type too.
        send(9, 12, wrong);
        send(10, 12, ag(13.0));
        assert_eq!(read(&mut ground, &lockstep, 12), Some((12, 13.0)));
        assert_eq!(ctx.counters().rejected, 2);

        // A stream gives every sample in the order it came, one a read,
        // then holds the last.
        let stream = |ground: &mut RemoteInput, k: u64| {
            ground
                .read(&ctx, &realtime, k, Role::Stream)
                .unwrap()
                .map(|(k, b)| (k, GroundSample::from_body(b).unwrap().ag))
        };
        for (seq, k) in [(11, 13), (12, 14), (13, 15)] {
            send(seq, k, ag(k as f64 + 1.0));
        }
        let read3: Vec<_> = (0..4).map(|i| stream(&mut ground, 20 + i)).collect();
        assert_eq!(
            read3,
            [
                Some((13, 14.0)),
                Some((14, 15.0)),
                Some((15, 16.0)),
                Some((15, 16.0))
            ]
        );
        // Silent past input_timeout_s: a fault naming the topic and publisher.
        thread::sleep(Duration::from_millis(350));
        let err = ground.read(&ctx, &realtime, 30, data).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("no ground/accel sample for 0.3")
                && msg.contains("publisher ground-motion silent"),
            "{msg}"
        );
    }
}
