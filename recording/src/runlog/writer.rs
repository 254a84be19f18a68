//! Writing a run log ([`super`]): the logger node's half of the format.

use std::{
    collections::BTreeMap,
    io::{Seek, Write},
};

use rths_messages::Envelope;

use super::{PROFILE, to_json};
use crate::Result;

/// The JSON schema of a channel, from its first message's fields.
fn schema_of(title: &str, sample: &super::Message) -> String {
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

/// The schema name and JSON schema of the channel of `key`, whose first
/// message is `sample` (the live view serves the same).
pub fn channel_schema(key: &str, sample: &super::Message) -> (String, String) {
    let title = format!(
        "rths.{}",
        key.rsplit('/').take(2).collect::<Vec<_>>().join(".")
    );
    let schema = schema_of(&title, sample);
    (title, schema)
}

/// Writes a run's samples, one channel per key, as they come.
pub struct RunLogWriter<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channels: BTreeMap<String, u16>,
    seq: BTreeMap<String, u32>,
    buf: Vec<u8>,
}

impl<W: Write + Seek> RunLogWriter<W> {
    /// A run log on `out`; `library` names the writer (its version).
    pub fn new(out: W, library: &str) -> Result<Self> {
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile(PROFILE)
            .library(library)
            .create(out)?;
        Ok(Self {
            writer,
            channels: BTreeMap::new(),
            seq: BTreeMap::new(),
            buf: Vec::with_capacity(1024),
        })
    }

    /// Writes `env` on the channel of `key`, logged at `log_ns` [wall ns].
    pub fn write(&mut self, key: &str, env: &Envelope, log_ns: u64) -> Result<()> {
        let obj = to_json(env);
        let channel = match self.channels.get(key) {
            Some(c) => *c,
            None => {
                let (title, schema) = channel_schema(key, &obj);
                let schema = self
                    .writer
                    .add_schema(&title, "jsonschema", schema.as_bytes())?;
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
                log_time: log_ns,
                publish_time: env.header.wall_ns,
            },
            &self.buf,
        )?;
        *seq = seq.wrapping_add(1);
        Ok(())
    }

    /// Ends the current chunk and flushes it to `out` ([`super::FLUSH_PERIOD`]).
    pub fn flush(&mut self) -> Result<()> {
        Ok(self.writer.flush()?)
    }

    /// Writes the summary and indexes: the file is complete.
    pub fn finish(mut self) -> Result<W> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}
