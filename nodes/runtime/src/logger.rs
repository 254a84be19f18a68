//! The logger: records every topic of the run (from its publishers' log
//! batches), the statuses and the run control in one run log
//! ([`rths_recording::runlog`]), `<out_dir>/<run>.mcap`, flushed every
//! second so a crash loses at most the last second. With a logger per site
//! each records its own site's nodes, in `<run>.<logger>.mcap` (the one
//! named `logger`: `<run>.mcap`). It is the runtime's own
//! node (kind `logger`), no part of the graph: it records whatever the
//! graph's nodes publish.

use std::{
    collections::{BTreeMap, BTreeSet},
    fs::File,
    io::BufWriter,
    sync::mpsc,
    time::{Duration, Instant},
};

use anyhow::{Context, Result, anyhow};
use rths_app::{bad_input, launch::LOGGER};
use rths_live::{LiveConfig, LiveView};
use rths_messages::{Body, Control, Envelope, NodeState, batch, decode, keys};
use rths_recording::runlog::{self, FLUSH_PERIOD, RunLogWriter};
use zenoh::Wait;

use crate::NodeContext;

/// Decodes what arrived on `key` (a log batch, or one status or control
/// sample), writes every sample of the run and returns the status or
/// control sample; counts each sample received or rejected. A batch's
/// samples are logged at their publish time, on their topic's channel.
fn accept(
    log: &mut RunLogWriter<BufWriter<File>>,
    live: &mut Option<LiveView>,
    ctx: &NodeContext,
    scope: &Scope,
    key: &str,
    bytes: &[u8],
    recv_ns: u64,
) -> Result<Option<Envelope>> {
    let ours = |bytes: &[u8]| decode(bytes).ok().filter(|e| e.header.run == ctx.run);
    let Some(topic) = keys::logged_topic(key, &ctx.run) else {
        let Some(env) = ours(bytes) else {
            ctx.count_rejected();
            return Ok(None);
        };
        ctx.count_received();
        // Another site's status is that site's logger's to write (its
        // batches never come: the subscriptions are the site's own).
        let foreign = matches!(&env.body, Body::Status(st) if !scope.covers(&st.node));
        if !foreign {
            log.write(key, &env, recv_ns)?;
        }
        // The live view shows every site's status.
        show(live, key, None, recv_ns, &env);
        return Ok(Some(env));
    };
    let Ok(parts) = batch::split(bytes) else {
        ctx.count_rejected();
        return Ok(None);
    };
    let channel = keys::topic(&ctx.run, topic);
    for part in parts {
        match ours(part) {
            Some(env) => {
                ctx.count_received();
                log.write(&channel, &env, env.header.wall_ns)?;
                show(live, &channel, Some(env.header.t), env.header.wall_ns, &env);
            }
            None => ctx.count_rejected(),
        }
    }
    Ok(None)
}

/// Offers `env` on `key` to the live view, if there is one: encoded as the
/// run log encodes it, only when the view keeps it, its schema only with
/// its topic's first message.
fn show(live: &mut Option<LiveView>, key: &str, t: Option<f64>, log_ns: u64, env: &Envelope) {
    if let Some(v) = live {
        v.offer(key, t, log_ns, |with_schema| {
            let obj = runlog::to_json(env);
            let schema = with_schema.then(|| runlog::writer::channel_schema(key, &obj));
            (serde_json::to_vec(&obj).unwrap_or_default(), schema)
        });
    }
}

/// The live view of the run's logger (the one named `logger`) when the
/// launch file has it on. A view that cannot start (its port taken) is a
/// warning in the logger's log, not a failed run: the run and its log do
/// not depend on anyone watching.
fn start_live(ctx: &NodeContext) -> Option<LiveView> {
    let live = &ctx.launch.file.live;
    if ctx.name != LOGGER || !live.enabled {
        return None;
    }
    let addr = live.addr.parse().ok()?;
    let cfg = LiveConfig {
        addr,
        rate_hz: live.rate_hz,
        tls: live
            .cert
            .as_ref()
            .zip(live.key.as_ref())
            .map(|(c, k)| (ctx.launch.relative(c), ctx.launch.relative(k))),
        name: format!("rths {}", ctx.run),
    };
    match LiveView::start(&cfg) {
        Ok(v) => {
            let scheme = if cfg.tls.is_some() { "wss" } else { "ws" };
            eprintln!(
                "live view: {scheme}://{}:{} ({} Hz a topic)",
                cfg.addr.ip(),
                v.port(),
                cfg.rate_hz
            );
            Some(v)
        }
        Err(e) => {
            eprintln!("warning: {e}; the run goes on without a live view");
            None
        }
    }
}

/// Which nodes a logger records: every node of the run when it is the
/// run's only logger; with one logger per site, its own site's, so that
/// each site keeps a complete log of its side however the link between
/// them fares.
struct Scope {
    /// `None`: every node.
    nodes: Option<BTreeSet<String>>,
}

impl Scope {
    fn of(launch: &rths_app::Launch, logger: &str) -> Self {
        let nodes = &launch.file.nodes;
        let loggers = nodes.iter().filter(|n| n.kind() == LOGGER).count();
        let site = launch.node(logger).map(|n| n.site.clone());
        Self {
            nodes: (loggers > 1).then(|| {
                nodes
                    .iter()
                    .filter(|n| Some(&n.site) == site.as_ref())
                    .map(|n| n.name.clone())
                    .collect()
            }),
        }
    }

    fn covers(&self, node: &str) -> bool {
        self.nodes.as_ref().is_none_or(|n| n.contains(node))
    }
}

/// Subscribes to the run, waits for its start and records until every
/// loop node has reported its end (or the run was aborted).
pub(crate) fn record(ctx: &mut NodeContext, publishers: &BTreeMap<String, String>) -> Result<()> {
    let dir = ctx.launch.out_dir();
    std::fs::create_dir_all(&dir)
        .map_err(|e| bad_input(format!("out_dir {}: {e}", dir.display())))?;
    let path = runlog::path(&dir, &runlog::stem(&ctx.run, &ctx.name));
    let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    let mut rec = RunLogWriter::new(
        BufWriter::new(file),
        concat!("rths-logger ", env!("CARGO_PKG_VERSION")),
    )?;
    // Zenoh's receive path only pushes into an unbounded queue; this
    // thread decodes and writes, so nothing is dropped under load.
    // The data topics come in their publishers' log batches, not as
    // a second delivery of every sample.
    let (tx, rx) = mpsc::channel::<(String, Vec<u8>, u64)>();
    let mut subscribers = Vec::new();
    // A site's logger subscribes to its own site's topics only, so no log
    // batch crosses the link between the sites.
    let scope = Scope::of(&ctx.launch, &ctx.name);
    let logs = match &scope.nodes {
        None => vec![keys::all_log(&ctx.run)],
        Some(_) => publishers
            .iter()
            .filter(|(_, node)| scope.covers(node))
            .map(|(topic, _)| keys::log(&ctx.run, topic))
            .collect(),
    };
    let others = [keys::all_status(&ctx.run), keys::control(&ctx.run)];
    for key in logs.into_iter().chain(others) {
        let tx = tx.clone();
        subscribers.push(
            ctx.session()
                .declare_subscriber(&key)
                .callback(move |s| {
                    let _ = tx.send((
                        s.key_expr().to_string(),
                        s.payload().to_bytes().into_owned(),
                        crate::wall_ns(),
                    ));
                })
                .wait()
                .map_err(|e| anyhow!("subscribing to {key}: {e}"))?,
        );
    }
    drop(tx);
    let mut live = start_live(ctx);
    ctx.wait_start()?;
    let launch = ctx.launch.clone();
    let others: BTreeSet<&str> = launch
        .file
        .nodes
        .iter()
        .filter(|n| n.is_loop() && scope.covers(&n.name))
        .map(|n| n.name.as_str())
        .collect();
    let mut finished: BTreeSet<String> = BTreeSet::new();
    let mut last_flush = Instant::now();
    let mut stop_at: Option<Instant> = None;
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok((key, bytes, recv_ns)) => {
                if let Some(env) = accept(&mut rec, &mut live, ctx, &scope, &key, &bytes, recv_ns)?
                {
                    if let Body::Status(st) = &env.body
                        && matches!(st.state, NodeState::Done | NodeState::Failed)
                    {
                        finished.insert(st.node.clone());
                    }
                    if let Body::Control(Control::Abort { .. }) = &env.body {
                        stop_at.get_or_insert(Instant::now() + Duration::from_millis(500));
                    }
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if last_flush.elapsed() >= FLUSH_PERIOD {
            rec.flush()?;
            last_flush = Instant::now();
        }
        if stop_at.is_none() && others.iter().all(|n| finished.contains(*n)) {
            // Every publisher sent its final status after its last
            // log batch, on the same link.
            stop_at = Some(Instant::now() + Duration::from_millis(200));
        }
        if stop_at.is_some_and(|t| Instant::now() >= t) {
            while let Ok((key, bytes, recv_ns)) = rx.try_recv() {
                accept(&mut rec, &mut live, ctx, &scope, &key, &bytes, recv_ns)?;
            }
            break;
        }
        ctx.check_abort().or_else(|_| {
            stop_at.get_or_insert(Instant::now() + Duration::from_millis(500));
            Ok::<(), anyhow::Error>(())
        })?;
    }
    drop(subscribers);
    rec.finish()?;
    // The log is complete before the view stops (which waits for no client).
    if let Some(v) = live.take() {
        let c = v.counts();
        let (forwarded, dropped) = (
            c.forwarded.load(std::sync::atomic::Ordering::Relaxed),
            c.dropped.load(std::sync::atomic::Ordering::Relaxed),
        );
        eprintln!("live view: {forwarded} messages forwarded, {dropped} dropped (queue full)");
    }
    ctx.set_detail(format!("wrote {}", path.display()));
    Ok(())
}
