//! The logger node: records every topic of the run (from its publishers' log
//! batches), the statuses and the run control in one MCAP file,
//! `<out_dir>/<run>.mcap`. Messages are JSON (header and body fields
//! flattened, so Foxglove plots `x[0]` or `fd` directly) with a `jsonschema`
//! per topic; chunks are zstd-compressed and the file is flushed every
//! second, so a crash loses at most the last second.

use std::{
    collections::{BTreeMap, BTreeSet},
    fs::File,
    io::BufWriter,
    path::PathBuf,
    sync::mpsc,
    time::{Duration, Instant},
};

use anyhow::{Context, Result, anyhow};
use rths_messages::{Body, Control, Envelope, NodeState, batch, decode, keys};
use rths_node_runtime::{NodeArgs, NodeContext, launch::NODE_NAMES, run_node};
use zenoh::Wait;

pub const ABOUT: &str = "rths logger node: records every topic of a run to MCAP";

/// How often completed data reaches the disk.
pub const FLUSH_PERIOD: Duration = Duration::from_secs(1);

/// The JSON object logged for a sample: header fields, then body fields.
pub fn to_json(env: &Envelope) -> serde_json::Map<String, serde_json::Value> {
    let mut m = serde_json::Map::new();
    let h = &env.header;
    m.insert("k".into(), h.k.into());
    m.insert("t".into(), h.t.into());
    m.insert("seq".into(), h.seq.into());
    m.insert("wall_ns".into(), h.wall_ns.into());
    m.insert("publisher".into(), h.publisher.clone().into());
    let body = match &env.body {
        Body::Ground(b) => serde_json::to_value(b),
        Body::Desired(b) => serde_json::to_value(b),
        Body::Command(b) => serde_json::to_value(b),
        Body::Measurement(b) => serde_json::to_value(b),
        Body::DamperCommand(b) => serde_json::to_value(b),
        Body::Response(b) => serde_json::to_value(b),
        Body::Status(b) => serde_json::to_value(b),
        Body::Control(b) => serde_json::to_value(b),
    };
    if let Ok(serde_json::Value::Object(o)) = body {
        m.extend(o);
    }
    m
}

fn schema_of(title: &str, sample: &serde_json::Map<String, serde_json::Value>) -> String {
    let props: serde_json::Map<String, serde_json::Value> = sample
        .iter()
        .map(|(k, v)| {
            let ty = match v {
                serde_json::Value::Number(_) => serde_json::json!({"type": "number"}),
                serde_json::Value::String(_) => serde_json::json!({"type": "string"}),
                serde_json::Value::Array(_) => {
                    serde_json::json!({"type": "array", "items": {"type": "number"}})
                }
                _ => serde_json::json!({}),
            };
            (k.clone(), ty)
        })
        .collect();
    serde_json::json!({"title": title, "type": "object", "properties": props}).to_string()
}

struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<String, u16>,
    seq: BTreeMap<String, u32>,
    buf: Vec<u8>,
}

impl Recorder {
    fn write(&mut self, key: &str, env: &Envelope, recv_ns: u64) -> Result<()> {
        let obj = to_json(env);
        let channel = match self.channels.get(key) {
            Some(c) => *c,
            None => {
                let title = format!(
                    "rths.{}",
                    key.rsplit('/').take(2).collect::<Vec<_>>().join(".")
                );
                let schema = self.writer.add_schema(
                    &title,
                    "jsonschema",
                    schema_of(&title, &obj).as_bytes(),
                )?;
                let c = self
                    .writer
                    .add_channel(schema, key, "json", &BTreeMap::new())?;
                self.channels.insert(key.to_string(), c);
                c
            }
        };
        let seq = self.seq.entry(key.to_string()).or_insert(0);
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &obj)?;
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: *seq,
                log_time: recv_ns,
                publish_time: env.header.wall_ns,
            },
            &self.buf,
        )?;
        *seq = seq.wrapping_add(1);
        Ok(())
    }

    /// Decodes what arrived on `key` (a log batch, or one status or control
    /// sample), writes every sample of the run and returns the status or
    /// control sample; counts each sample received or rejected. A batch's
    /// samples are logged at their publish time, on their topic's channel.
    fn accept(
        &mut self,
        ctx: &NodeContext,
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
            self.write(key, &env, recv_ns)?;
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
                    self.write(&channel, &env, env.header.wall_ns)?;
                }
                None => ctx.count_rejected(),
            }
        }
        Ok(None)
    }
}

/// Path of a run's MCAP log.
pub fn mcap_path(out_dir: &std::path::Path, run: &str) -> PathBuf {
    out_dir.join(format!("{run}.mcap"))
}

pub fn main(args: &NodeArgs) -> i32 {
    rths_node_runtime::priority::yield_to_the_loop();
    run_node(
        "logger",
        args,
        |launch| {
            let dir = launch.out_dir();
            std::fs::create_dir_all(&dir).map_err(|e| {
                rths_node_runtime::exit::bad_input(format!("out_dir {}: {e}", dir.display()))
            })?;
            Ok(dir)
        },
        |ctx, dir| {
            let path = mcap_path(&dir, &ctx.run);
            let file =
                File::create(&path).with_context(|| format!("creating {}", path.display()))?;
            let writer = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Zstd))
                .library(concat!("rths-logger ", env!("CARGO_PKG_VERSION")))
                .create(BufWriter::new(file))?;
            let mut rec = Recorder {
                writer,
                channels: BTreeMap::new(),
                seq: BTreeMap::new(),
                buf: Vec::with_capacity(1024),
            };
            // Zenoh's receive path only pushes into an unbounded queue; this
            // thread decodes and writes, so nothing is dropped under load.
            // The data topics come in their publishers' log batches, not as
            // a second delivery of every sample.
            let (tx, rx) = mpsc::channel::<(String, Vec<u8>, u64)>();
            let mut subscribers = Vec::new();
            for key in [
                keys::all_log(&ctx.run),
                keys::all_status(&ctx.run),
                keys::control(&ctx.run),
            ] {
                let tx = tx.clone();
                subscribers.push(
                    ctx.session()
                        .declare_subscriber(&key)
                        .callback(move |s| {
                            let _ = tx.send((
                                s.key_expr().to_string(),
                                s.payload().to_bytes().into_owned(),
                                rths_node_runtime::wall_ns(),
                            ));
                        })
                        .wait()
                        .map_err(|e| anyhow!("subscribing to {key}: {e}"))?,
                );
            }
            drop(tx);
            ctx.wait_start()?;
            let others: BTreeSet<&str> = NODE_NAMES
                .iter()
                .copied()
                .filter(|n| *n != "logger")
                .collect();
            let mut finished: BTreeSet<String> = BTreeSet::new();
            let mut last_flush = Instant::now();
            let mut stop_at: Option<Instant> = None;
            loop {
                match rx.recv_timeout(Duration::from_millis(50)) {
                    Ok((key, bytes, recv_ns)) => {
                        if let Some(env) = rec.accept(ctx, &key, &bytes, recv_ns)? {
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
                    rec.writer.flush()?;
                    last_flush = Instant::now();
                }
                if stop_at.is_none() && others.iter().all(|n| finished.contains(*n)) {
                    // Every publisher sent its final status after its last
                    // log batch, on the same link.
                    stop_at = Some(Instant::now() + Duration::from_millis(200));
                }
                if stop_at.is_some_and(|t| Instant::now() >= t) {
                    while let Ok((key, bytes, recv_ns)) = rx.try_recv() {
                        rec.accept(ctx, &key, &bytes, recv_ns)?;
                    }
                    break;
                }
                ctx.check_abort().or_else(|_| {
                    stop_at.get_or_insert(Instant::now() + Duration::from_millis(500));
                    Ok::<(), anyhow::Error>(())
                })?;
            }
            drop(subscribers);
            rec.writer.finish()?;
            ctx.set_detail(format!("wrote {}", path.display()));
            Ok(())
        },
    )
}
