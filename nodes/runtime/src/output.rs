//! A node's output on one topic over Zenoh: it stamps every sample's
//! header, sends it to the topic's readers at once and to the logger in
//! batches.

use std::sync::{Arc, OnceLock};

use anyhow::{Result, anyhow};
use rths_messages::{Body, Envelope, Header, Mode, batch::Batch, encode_into, keys};
use zenoh::{Session, Wait, pubsub::Publisher, qos::Priority};

use crate::{
    Start,
    counters::{SharedRef, lock},
    wall_ns,
};

/// How long a sample waits in its log batch at most [ns]: the samples a
/// killed node had not yet sent to the logger.
pub const LOG_BATCH_PERIOD_NS: u64 = 20_000_000;

/// The output of one declared port: every sample goes to its consumers at
/// once (realtime priority) and to the logger in batches
/// ([`rths_messages::batch`]) of up to 8 KiB or [`LOG_BATCH_PERIOD_NS`],
/// both with the mode's congestion control ([`crate::session::congestion`]).
/// A sample is express (never batched) in lockstep; in realtime Zenoh may
/// batch it, which it does only while a link is backed up: a queue holds
/// 16 batches, which is 16 express samples but thousands of batched ones,
/// so a link that stalls for a moment (a retransmission across a long
/// link) delays the samples instead of dropping them.
pub(crate) struct RemoteOutput {
    publisher: Publisher<'static>,
    log: Publisher<'static>,
    batch: Batch,
    /// Publish time of the batch's first sample.
    batch_since_ns: u64,
    header: Header,
    buf: Vec<u8>,
    shared: SharedRef,
    start: Arc<OnceLock<Start>>,
}

impl RemoteOutput {
    pub(crate) fn declare(
        session: &Session,
        run: &str,
        name: &str,
        topic: &str,
        shared: SharedRef,
        start: Arc<OnceLock<Start>>,
        mode: Mode,
    ) -> Result<Self> {
        let declare = |key: String, data: bool| {
            session
                .declare_publisher(key)
                .congestion_control(crate::session::congestion(mode))
                .priority(if data {
                    Priority::RealTime
                } else {
                    Priority::DataLow
                })
                .express(data && mode == Mode::Lockstep)
                .wait()
                .map_err(|e| anyhow!("declaring publisher {topic}: {e}"))
        };
        Ok(Self {
            publisher: declare(keys::topic(run, topic), true)?,
            log: declare(keys::log(run, topic), false)?,
            batch: Batch::default(),
            batch_since_ns: 0,
            header: Header {
                run: run.to_string(),
                publisher: name.to_string(),
                seq: 0,
                k: 0,
                t: 0.0,
                wall_ns: 0,
            },
            buf: Vec::with_capacity(256),
            shared,
            start,
        })
    }

    /// Publishes `body` as the sample of step `k` (at t = k · dt).
    pub(crate) fn publish(&mut self, k: u64, body: Body) -> Result<()> {
        self.header.k = k;
        // k · dt, as the in-process simulation's clock (not k / rate, which
        // rounds differently).
        self.header.t = self
            .start
            .get()
            .map_or(0.0, |s| k as f64 * (1.0 / s.rate_hz));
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
        lock(&self.shared).counters.published += 1;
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
impl Drop for RemoteOutput {
    fn drop(&mut self) {
        let _ = self.flush_log();
    }
}
