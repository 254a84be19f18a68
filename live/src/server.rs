//! The live view's server: a Foxglove WebSocket server on a tokio runtime of
//! its own, and the thread that turns the logger's messages into its
//! channels.

use std::{
    collections::HashMap,
    sync::{
        Arc,
        atomic::{AtomicU64, AtomicUsize, Ordering},
        mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel},
    },
    thread::JoinHandle,
    time::{Duration, Instant},
};

use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer,
    websocket::{Client, ClientChannel, ServerListener, TlsIdentity},
};

use crate::{Error, LiveConfig, STATS_TOPIC, live_topic};

/// Messages waiting between the logger and the server: 2 s of 25 topics at
/// 100 Hz. Past it the logger drops (and counts) rather than waits.
const QUEUE: usize = 5000;
/// Messages the SDK queues per client before it drops that client's oldest.
const CLIENT_BACKLOG: usize = 1024;
/// How often the statistics topic is published.
const STATS_PERIOD: Duration = Duration::from_secs(1);

/// One message for the server.
struct Item {
    topic: String,
    /// Schema name and JSON schema, on a topic's first message.
    schema: Option<(String, String)>,
    json: Vec<u8>,
    log_ns: u64,
}

/// What the live view has done so far.
#[derive(Debug, Default)]
pub struct Counts {
    /// Messages the logger offered (before decimation).
    pub offered: AtomicU64,
    /// Messages handed to the server.
    pub forwarded: AtomicU64,
    /// Messages dropped because the queue to the server was full.
    pub dropped: AtomicU64,
    /// Clients connected now.
    pub clients: AtomicUsize,
    /// Client messages refused (publish, parameters, services: the view is
    /// read-only and advertises none of them).
    pub refused: AtomicU64,
}

/// Counts clients and what they tried to send. The SDK answers a publish,
/// a parameter change or a service call with an error status, since the
/// server advertises none of those capabilities; this only counts them.
struct Listener(Arc<Counts>);

impl ServerListener for Listener {
    fn on_client_connect(&self) {
        self.0.clients.fetch_add(1, Ordering::Relaxed);
    }
    fn on_client_disconnect(&self) {
        self.0.clients.fetch_sub(1, Ordering::Relaxed);
    }
    fn on_client_advertise(&self, _: Client, _: &ClientChannel) {
        self.0.refused.fetch_add(1, Ordering::Relaxed);
    }
    fn on_message_data(&self, _: Client, _: &ClientChannel, _: &[u8]) {
        self.0.refused.fetch_add(1, Ordering::Relaxed);
    }
}

/// The logger's side of the live view: decimates and hands over, never
/// blocking. Dropping it stops the server.
pub struct LiveView {
    tx: Option<SyncSender<Item>>,
    /// Per run-log key: its live topic and the last 1/rate bin a message
    /// of it was forwarded in.
    topics: HashMap<String, (String, i64)>,
    rate_hz: f64,
    counts: Arc<Counts>,
    port: u16,
    thread: Option<JoinHandle<()>>,
}

impl LiveView {
    /// Binds the server and starts it on its own thread and runtime.
    pub fn start(cfg: &LiveConfig) -> Result<Self, Error> {
        let err = |message: String| Error::Server {
            addr: cfg.addr.to_string(),
            message,
        };
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
            return Err(err(format!(
                "rate_hz = {}: expected a positive rate",
                cfg.rate_hz
            )));
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("rths-live")
            .enable_all()
            .build()
            .map_err(|e| err(format!("starting its runtime: {e}")))?;
        let ctx = Context::new();
        let counts = Arc::new(Counts::default());
        let mut server = WebSocketServer::new()
            .name(cfg.name.clone())
            .bind(cfg.addr.ip().to_string(), cfg.addr.port())
            .context(&ctx)
            .message_backlog_size(CLIENT_BACKLOG)
            .listener(Arc::new(Listener(counts.clone())))
            .tokio_runtime(runtime.handle());
        if let Some((cert, key)) = &cfg.tls {
            let read = |p: &std::path::PathBuf| {
                std::fs::read(p).map_err(|e| err(format!("{}: {e}", p.display())))
            };
            server = server.tls(TlsIdentity {
                cert: read(cert)?,
                key: read(key)?,
            });
        }
        let handle = runtime
            .block_on(server.start())
            .map_err(|e| err(e.to_string()))?;
        let port = handle.port();
        let (tx, rx) = sync_channel(QUEUE);
        let c = counts.clone();
        let thread = std::thread::Builder::new()
            .name("rths-live-feed".into())
            .spawn(move || {
                feed(&ctx, &rx, &c);
                // A stalled client does not hold up the end of the run.
                runtime.block_on(async {
                    let _ =
                        tokio::time::timeout(Duration::from_secs(1), handle.stop().wait()).await;
                });
                runtime.shutdown_timeout(Duration::from_secs(1));
            })
            .map_err(|e| err(format!("starting its thread: {e}")))?;
        Ok(Self {
            tx: Some(tx),
            topics: HashMap::new(),
            rate_hz: cfg.rate_hz,
            counts,
            port,
            thread: Some(thread),
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// What it has done so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// Offers the message of run-log key `key` at sample time `t` [s]
    /// (`None`: an event, always forwarded — statuses, run control). A
    /// sample is forwarded if it is its topic's first in its 1/rate bin;
    /// `encode` is called only then, so the decimated ones cost nothing. It
    /// returns the JSON message and, when asked (`true`: the topic's first
    /// message), the schema name and JSON schema.
    pub fn offer(
        &mut self,
        key: &str,
        t: Option<f64>,
        log_ns: u64,
        encode: impl FnOnce(bool) -> (Vec<u8>, Option<(String, String)>),
    ) {
        self.counts.offered.fetch_add(1, Ordering::Relaxed);
        let bin = t.map_or(i64::MIN, |t| (t * self.rate_hz + 1e-6).floor() as i64);
        let first = match self.topics.get_mut(key) {
            Some(last) if t.is_some() && bin <= last.1 => return,
            Some(last) => {
                last.1 = bin;
                false
            }
            None => {
                self.topics.insert(key.to_string(), (live_topic(key), bin));
                true
            }
        };
        let Some(tx) = &self.tx else { return };
        let (json, schema) = encode(first);
        let item = Item {
            topic: self.topics[key].0.clone(),
            schema,
            json,
            log_ns,
        };
        match tx.try_send(item) {
            Ok(()) => {
                self.counts.forwarded.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Full(item)) => {
                self.counts.dropped.fetch_add(1, Ordering::Relaxed);
                if item.schema.is_some() {
                    // The schema goes with the topic's next message.
                    self.topics.remove(key);
                }
            }
            Err(TrySendError::Disconnected(_)) => self.tx = None,
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Turns items into the server's channels until the logger's side is gone;
/// publishes [`STATS_TOPIC`] every [`STATS_PERIOD`] and once at the end.
fn feed(ctx: &Arc<Context>, rx: &Receiver<Item>, counts: &Counts) {
    let mut channels: HashMap<String, Arc<RawChannel>> = HashMap::new();
    let stats_schema = r#"{"title":"rths.live","type":"object","properties":{"offered":{"type":"number"},"forwarded":{"type":"number"},"dropped":{"type":"number"},"clients":{"type":"number"},"refused":{"type":"number"}}}"#;
    let stats = ChannelBuilder::new(STATS_TOPIC)
        .message_encoding("json")
        .schema(Schema::new(
            "rths.live",
            "jsonschema",
            stats_schema.as_bytes().to_vec(),
        ))
        .context(ctx)
        .build_raw()
        .ok();
    let publish_stats = || {
        if let Some(ch) = &stats {
            let msg = serde_json::json!({
                "offered": counts.offered.load(Ordering::Relaxed),
                "forwarded": counts.forwarded.load(Ordering::Relaxed),
                "dropped": counts.dropped.load(Ordering::Relaxed),
                "clients": counts.clients.load(Ordering::Relaxed),
                "refused": counts.refused.load(Ordering::Relaxed),
            });
            ch.log(msg.to_string().as_bytes());
        }
    };
    let mut last_stats = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(item) => {
                let ch = match channels.get(&item.topic) {
                    Some(c) => Some(c.clone()),
                    None => item.schema.and_then(|(name, schema)| {
                        let c = ChannelBuilder::new(item.topic.clone())
                            .message_encoding("json")
                            .schema(Schema::new(name, "jsonschema", schema.into_bytes()))
                            .context(ctx)
                            .build_raw()
                            .ok()?;
                        channels.insert(item.topic.clone(), c.clone());
                        Some(c)
                    }),
                };
                if let Some(ch) = ch {
                    ch.log_with_meta(
                        &item.json,
                        PartialMetadata {
                            log_time: Some(item.log_ns),
                        },
                    );
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if last_stats.elapsed() >= STATS_PERIOD {
            publish_stats();
            last_stats = Instant::now();
        }
    }
    publish_stats();
}
