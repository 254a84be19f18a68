//! A node's typed input on one topic, read once per step with the same call
//! in both modes ([`Input::read`]): lockstep waits for the step's sample,
//! realtime takes the newest. What it returns is never made up: until the
//! first sample it is the input's initial value (the system at rest), and
//! when samples stop or come late it is the last one, held, and counted.

use std::{
    collections::BTreeMap,
    thread,
    time::{Duration, Instant},
};

use anyhow::{Result, anyhow, ensure};
use rths_app::fault;
use rths_messages::{Mode, Payload, decode, keys};
use zenoh::{Session, Wait, handlers::RingChannelHandler, pubsub::Subscriber, sample::Sample};

use crate::{
    NodeContext, Start,
    counters::{SharedRef, lock},
    wall_ns,
};

impl NodeContext {
    /// An input on topic `T::TOPIC` that reads `initial` until a sample
    /// comes ([`Input`]).
    pub fn input<T: Payload>(&self, initial: T) -> Result<Input<T>> {
        ensure!(
            self.kind.reads().contains(&T::TOPIC),
            "node {} does not read {}",
            self.name,
            T::TOPIC.suffix()
        );
        Input::declare(&self.session, &self.run, self.shared.clone(), initial)
    }
}

/// How many samples of later steps a lockstep input holds before it calls
/// the stream broken.
const MAX_EARLY: usize = 65_536;

/// The input of topic `T::TOPIC` ([`NodeContext::input`]).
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
pub struct Input<T> {
    sub: Subscriber<RingChannelHandler<Sample>>,
    run: String,
    shared: SharedRef,
    next_seq: u64,
    /// What the node reads: the newest sample, or the initial value.
    current: T,
    /// The step of `current`; `None` while it is the initial value.
    current_k: Option<u64>,
    /// Lockstep: samples of later steps that arrived before the one awaited
    /// (Zenoh can reorder while a peer's direct link replaces a brokered path).
    early: BTreeMap<u64, T>,
    /// Steps the input runs behind the reader ([`Input::lagging`]).
    lag: u64,
}

impl<T: Payload> Input<T> {
    fn declare(session: &Session, run: &str, shared: SharedRef, initial: T) -> Result<Self> {
        let sub = session
            .declare_subscriber(keys::topic(run, T::TOPIC))
            .with(zenoh::handlers::RingChannel::new(16_384))
            .wait()
            .map_err(|e| anyhow!("declaring subscriber {}: {e}", T::TOPIC.suffix()))?;
        Ok(Self {
            sub,
            run: run.to_string(),
            shared,
            next_seq: 0,
            current: initial,
            current_k: None,
            early: BTreeMap::new(),
            lag: 0,
        })
    }

    /// An input whose publisher runs after its reader in each step: at step
    /// k, lockstep reads step k − `steps` (the initial value before step
    /// `steps`), and realtime does not count it stale before then. The
    /// plant's damper command is one step behind: the damper node computes
    /// it from the plant's measurement.
    pub fn lagging(mut self, steps: u64) -> Self {
        self.lag = steps;
        self
    }

    /// The input at this step: lockstep, the sample of step k (less the
    /// lag), waiting for it up to `input_timeout_s`; realtime, the newest
    /// sample, counting it stale when it is more than `max_age_steps` old.
    /// A sample of another run, another wire version or another topic's
    /// type is rejected and counted in both modes.
    pub fn read(&mut self, ctx: &NodeContext, start: &Start, k: u64) -> Result<&T> {
        match start.mode {
            Mode::Lockstep => match k.checked_sub(self.lag) {
                Some(k) => self.wait_for(ctx, k),
                None => Ok(&self.current),
            },
            Mode::Realtime => Ok(self.newest(k, start.params.max_age_steps)),
        }
    }

    /// The step of the sample [`Input::read`] gave last; `None` while it
    /// gave the initial value.
    pub fn k(&self) -> Option<u64> {
        self.current_k
    }

    /// Decodes and accounts one raw sample; `None` when rejected.
    fn accept(&mut self, s: &Sample) -> Option<(u64, T)> {
        let now = wall_ns();
        let mut sh = lock(&self.shared);
        let decoded = decode(&s.payload().to_bytes())
            .ok()
            .filter(|env| env.header.run == self.run)
            .and_then(|env| Some((env.header, T::from_body(env.body)?)));
        let Some((header, value)) = decoded else {
            sh.counters.rejected += 1;
            return None;
        };
        sh.counters.received += 1;
        if header.seq > self.next_seq {
            sh.counters.missing += header.seq - self.next_seq;
        }
        self.next_seq = header.seq + 1;
        let latency = now.saturating_sub(header.wall_ns);
        let topic = T::TOPIC.suffix();
        match sh.latency.get_mut(topic) {
            Some(l) => l.record(latency),
            None => sh
                .latency
                .entry(topic.to_string())
                .or_default()
                .record(latency),
        }
        Some((header.k, value))
    }

    /// Lockstep: the sample of step `k`. Waits (spinning `spin_us`, then
    /// blocking) up to the launch file's `input_timeout_s`; checks for
    /// aborts. Samples of later steps that come first are kept for their
    /// turn, and repeats of earlier steps are ignored, so only a sample that
    /// never comes stops the run.
    pub fn wait_for(&mut self, ctx: &NodeContext, k: u64) -> Result<&T> {
        while let Some(e) = self.early.first_entry() {
            match e.key().cmp(&k) {
                std::cmp::Ordering::Less => drop(e.remove()),
                std::cmp::Ordering::Equal => {
                    let value = e.remove();
                    return Ok(self.hold(k, value));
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
                    None => format!("publisher {} silent", T::TOPIC.publisher()),
                };
                return Err(fault(format!(
                    "node {}: no {} sample for step {k} within {:.1} s ({why})",
                    ctx.name,
                    T::TOPIC.suffix(),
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
                std::cmp::Ordering::Equal => return Ok(self.hold(k, value)),
                std::cmp::Ordering::Less => continue, // a repeat of an older step
                std::cmp::Ordering::Greater => {
                    if self.early.len() >= MAX_EARLY {
                        return Err(fault(format!(
                            "node {}: input {} is {MAX_EARLY} samples past step {k}, which never came",
                            ctx.name,
                            T::TOPIC.suffix()
                        )));
                    }
                    self.early.insert(sk, value);
                }
            }
        }
    }

    fn hold(&mut self, k: u64, value: T) -> &T {
        self.current = value;
        self.current_k = Some(k);
        &self.current
    }

    /// Realtime: drains the queue and returns the newest sample, counting
    /// samples that arrive more than `max_age` steps after their step
    /// (late) and steps that read a sample older than that, or none yet
    /// (stale).
    fn newest(&mut self, k: u64, max_age: u64) -> &T {
        while let Ok(Some(s)) = self.sub.try_recv() {
            let Some((sk, value)) = self.accept(&s) else {
                continue;
            };
            if sk + max_age < k {
                lock(&self.shared).counters.late += 1;
            }
            if self.current_k.is_none_or(|nk| sk >= nk) {
                self.current = value;
                self.current_k = Some(sk);
            }
        }
        let expected = k >= self.lag;
        if expected && self.current_k.is_none_or(|nk| nk + max_age < k) {
            lock(&self.shared).counters.stale += 1;
        }
        &self.current
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use rths_app::Launch;
    use rths_messages::{
        Body, Envelope, GroundSample, Header, NodeKind, PlantMeasurement, RunParams, encode,
        keys::Topic,
    };

    use super::*;
    use crate::{context::Membership, session};

    /// A realtime input whose samples are lost and then stop holds the last
    /// one (never 0) and counts it; a sample of another topic's type is
    /// rejected and counted in both modes.
    #[test]
    fn a_lost_or_late_sample_is_held_and_counted_never_zero() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch");
        let launch = Launch::load(&root.join("all-simulated-by-site.toml")).unwrap();
        let session = session::open(&[], &[], None).unwrap();
        let member = Membership {
            session: session.clone(),
            failed: Default::default(),
        };
        let ctx = NodeContext::open(NodeKind::Numerical, launch, "held", Some(member)).unwrap();
        let mut ground = ctx.input(GroundSample { ag: 0.0 }).unwrap();
        let publisher = session
            .declare_publisher(keys::topic("held", Topic::Ground))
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
        let read = |ground: &mut Input<GroundSample>, start: &Start, k: u64| {
            *ground.read(&ctx, start, k).unwrap()
        };

        // Before any sample: the initial value (at rest), counted stale.
        assert_eq!(read(&mut ground, &realtime, 0).ag, 0.0);
        assert_eq!(ctx.counters().stale, 1);
        for k in 0..=4 {
            send(k, k, ag(1.0 + k as f64));
        }
        assert_eq!(read(&mut ground, &realtime, 4).ag, 5.0);
        // Sample 5 is lost on the way; 6 and 7 come.
        send(6, 6, ag(7.0));
        send(7, 7, ag(8.0));
        assert_eq!(read(&mut ground, &realtime, 7).ag, 8.0);
        assert_eq!(ctx.counters().missing, 1);
        // Then the samples stop: step 10 reads sample 7, held and stale.
        assert_eq!(read(&mut ground, &realtime, 10).ag, 8.0);
        let c = ctx.counters();
        assert_eq!((c.received, c.stale, c.rejected), (7, 2, 0));
        // A measurement on the ground key is rejected, not read as ground.
        let wrong = Body::Measurement(PlantMeasurement { fd: 1e3, xm: 1.0 });
        send(8, 11, wrong.clone());
        assert_eq!(read(&mut ground, &realtime, 11).ag, 8.0);
        assert_eq!(ctx.counters().rejected, 1);
        // Lockstep waits for its step's sample and rejects the wrong type too.
        send(9, 12, wrong);
        send(10, 12, ag(13.0));
        assert_eq!(read(&mut ground, &lockstep, 12).ag, 13.0);
        assert_eq!(ctx.counters().rejected, 2);
        assert_eq!(ground.k(), Some(12));
    }
}
