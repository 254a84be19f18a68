//! Reading a run log ([`super`]): every readable message by channel, the
//! measurement table of the run, and a complete copy of a damaged file.

use std::{
    collections::BTreeMap,
    io::{Seek, Write},
};

use rths_messages::{
    DamperCommand, PlantMeasurement, Response,
    keys::{self, topics},
    row,
};
use rths_models::sample::Sample;

use super::{FORMAT_VERSION, Message, PROFILE_PREFIX};
use crate::{Result, format_err, table::Table};

/// One channel's messages, with the MCAP sequence numbers.
#[derive(Debug, Clone, Default)]
pub struct Channel {
    pub messages: Vec<Message>,
    pub sequences: Vec<u32>,
    /// First and last log time [wall ns].
    pub first_ns: u64,
    pub last_ns: u64,
}

impl Channel {
    /// The messages' values of `field`, as numbers, with their step `k`.
    pub fn by_step(&self, field: &str) -> BTreeMap<u64, f64> {
        self.messages
            .iter()
            .filter_map(|m| Some((m.get("k")?.as_u64()?, m.get(field)?.as_f64()?)))
            .collect()
    }

    /// The step `k` of every message, in log order.
    pub fn steps(&self) -> Vec<u64> {
        self.messages
            .iter()
            .filter_map(|m| m.get("k")?.as_u64())
            .collect()
    }
}

/// Every readable message by channel; `complete` is false when the file
/// ended early (a crash) and reading stopped at the damage.
#[derive(Debug, Clone, Default)]
pub struct RunLog {
    pub channels: BTreeMap<String, Channel>,
    pub complete: bool,
    pub problem: Option<String>,
}

fn check_magic(bytes: &[u8], source: &str) -> Result<()> {
    if bytes.starts_with(mcap::MAGIC) {
        Ok(())
    } else {
        Err(format_err(
            source,
            "not an MCAP file (it does not start with the MCAP magic)",
        ))
    }
}

/// The format version the header's profile names: `None` for a file
/// written before the profile carried it (read as version 1) or by
/// another writer.
fn version_of(bytes: &[u8]) -> Option<u32> {
    let mut records = mcap::read::LinearReader::new(bytes).ok()?;
    match records.next()? {
        Ok(mcap::records::Record::Header(h)) => {
            h.profile.strip_prefix(PROFILE_PREFIX)?.parse().ok()
        }
        _ => None,
    }
}

/// Reads every message that can be read; a file cut short reads up to its
/// damage, with `complete` false and the `problem` named.
pub fn read(bytes: &[u8], source: &str) -> Result<RunLog> {
    check_magic(bytes, source)?;
    if let Some(v) = version_of(bytes)
        && v != FORMAT_VERSION
    {
        return Err(format_err(
            source,
            format!("a run log of format version {v}; this build reads version {FORMAT_VERSION}"),
        ));
    }
    let stream = mcap::MessageStream::new(bytes)
        .map_err(|e| format_err(source, format!("not an MCAP file: {e}")))?;
    let mut channels: BTreeMap<String, Channel> = BTreeMap::new();
    let mut problem = None;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                problem = Some(e.to_string());
                break;
            }
        };
        let obj: Message = match serde_json::from_slice(&m.data) {
            Ok(o) => o,
            Err(e) => {
                problem = Some(format!(
                    "{}: message {} is not JSON: {e}",
                    m.channel.topic, m.sequence
                ));
                break;
            }
        };
        let c = channels.entry(m.channel.topic.clone()).or_insert(Channel {
            first_ns: m.log_time,
            last_ns: m.log_time,
            ..Channel::default()
        });
        c.messages.push(obj);
        c.sequences.push(m.sequence);
        c.last_ns = c.last_ns.max(m.log_time);
        c.first_ns = c.first_ns.min(m.log_time);
    }
    Ok(RunLog {
        complete: problem.is_none(),
        problem,
        channels,
    })
}

impl RunLog {
    /// The channel of data topic `t`.
    pub fn topic(&self, t: &str) -> Option<&Channel> {
        self.channels
            .iter()
            .find(|(k, _)| keys::data_topic(k) == Some(t))
            .map(|(_, c)| c)
    }

    /// The error for a log that ends early.
    pub fn truncated(&self, source: &str) -> crate::Error {
        format_err(
            source,
            format!(
                "the log ends early ({}); `rths log recover` writes a complete copy of the readable part",
                self.problem.as_deref().unwrap_or("no summary section")
            ),
        )
    }

    /// The measurement table of the run ([`Sample::columns`] of its
    /// floors and substructures, as many as its responses and measurement
    /// channels carry): one row per step k that has a response and a
    /// measurement of every substructure (and a damper command of each that
    /// has a damper), made as the in-process run makes its rows
    /// ([`row::fill`]). A log that ends early is refused rather than read
    /// as if it were the whole run.
    pub fn table(&self, source: &str) -> Result<Table> {
        if !self.complete {
            return Err(self.truncated(source));
        }
        let resp = self.topic(topics::RESPONSE).ok_or_else(|| {
            format_err(
                source,
                format!("no {} channel in the log", topics::RESPONSE),
            )
        })?;
        let by_k = |c: &Channel| -> BTreeMap<u64, usize> {
            c.messages
                .iter()
                .enumerate()
                .filter_map(|(i, m)| m.get("k").and_then(|v| v.as_u64()).map(|k| (k, i)))
                .collect()
        };
        let mut devices = Vec::new();
        for i in 1.. {
            let Some(m) = self.topic(&topics::measurement(i)) else {
                break;
            };
            let c = self.topic(&topics::damper_command(i));
            devices.push(((m, by_k(m)), c.map(|c| (c, by_k(c)))));
        }
        if devices.is_empty() {
            return Err(format_err(
                source,
                format!("no {} channel in the log", topics::measurement(1)),
            ));
        }
        // A sample's payload from its logged fields (the header's are ignored).
        fn payload<T: serde::de::DeserializeOwned>(m: &Message) -> Option<T> {
            serde_json::from_value(serde_json::Value::Object(m.clone())).ok()
        }
        let floors = resp
            .messages
            .iter()
            .find_map(|r| r.get("x").and_then(|x| x.as_array()).map(|x| x.len()))
            .unwrap_or(0);
        let names = Sample::columns(floors, devices.len());
        let mut columns = vec![Vec::new(); names.len()];
        let mut sample = Sample::default();
        let mut values = Vec::with_capacity(names.len());
        let bad = |k: u64, what: &str| {
            format_err(
                source,
                format!("step {k}: its {what} lacks a field of the measurement table"),
            )
        };
        'steps: for r in &resp.messages {
            let Some(k) = r.get("k").and_then(|v| v.as_u64()) else {
                continue;
            };
            let response: Response = payload(r).ok_or_else(|| bad(k, topics::RESPONSE))?;
            let mut parts = Vec::with_capacity(devices.len());
            for (i, ((m, mk), c)) in devices.iter().enumerate() {
                let Some(&mi) = mk.get(&k) else {
                    continue 'steps;
                };
                let meas: PlantMeasurement =
                    payload(&m.messages[mi]).ok_or_else(|| bad(k, &topics::measurement(i + 1)))?;
                let cmd = match c {
                    Some((c, ck)) => {
                        let Some(&ci) = ck.get(&k) else {
                            continue 'steps;
                        };
                        let cmd: DamperCommand = payload(&c.messages[ci])
                            .ok_or_else(|| bad(k, &topics::damper_command(i + 1)))?;
                        Some(cmd)
                    }
                    None => None,
                };
                parts.push((meas, cmd));
            }
            let t = r
                .get("t")
                .and_then(|v| v.as_f64())
                .ok_or_else(|| bad(k, "t"))?;
            row::fill(&mut sample, t, &response, parts.len(), |i| {
                parts
                    .get(i)
                    .map_or([0.0; 3], |(m, c)| row::device(m, c.as_ref()))
            });
            sample.values_into(&mut values);
            for (c, x) in columns.iter_mut().zip(&values) {
                c.push(*x);
            }
        }
        Ok(Table { names, columns })
    }
}

/// Gaps in the publisher's own sequence numbers (the `seq` header field) of
/// a data topic's channel; `None` for the status and control channels, whose
/// samples come from more than one sender (heartbeats, the final report) and
/// carry no gapless sequence.
pub fn seq_gaps(key: &str, c: &Channel) -> Option<u64> {
    keys::data_topic(key)?;
    let mut gaps = 0;
    let mut prev: Option<u64> = None;
    for m in &c.messages {
        if let Some(s) = m.get("seq").and_then(|v| v.as_u64()) {
            if let Some(p) = prev
                && s > p.saturating_add(1)
            {
                gaps += s - p - 1;
            }
            prev = Some(s);
        }
    }
    Some(gaps)
}

/// Copies every readable message of `bytes` into a new, complete MCAP file
/// on `out`; returns how many and the output.
pub fn recover<W: Write + Seek>(bytes: &[u8], source: &str, out: W) -> Result<(u64, W)> {
    check_magic(bytes, source)?;
    let stream = mcap::MessageStream::new(bytes)
        .map_err(|e| format_err(source, format!("not an MCAP file: {e}")))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile(super::PROFILE)
        .create(out)?;
    let mut n = 0;
    for m in stream {
        let Ok(m) = m else { break };
        w.write(&m)?;
        n += 1;
    }
    w.finish()?;
    Ok((n, w.into_inner()))
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use rths_messages::{Body, Envelope, Header, PlantMeasurement};

    use super::*;
    use crate::runlog::RunLogWriter;

    fn log_of(profile_version: Option<u32>) -> Vec<u8> {
        let mut w = match profile_version {
            None => RunLogWriter::new(Cursor::new(Vec::new()), "test").unwrap(),
            Some(v) => {
                // A writer of another format version.
                let mut w = mcap::WriteOptions::new()
                    .profile(format!("{PROFILE_PREFIX}{v}"))
                    .create(Cursor::new(Vec::new()))
                    .unwrap();
                w.finish().unwrap();
                return w.into_inner().into_inner();
            }
        };
        for k in [0u64, 1, 3] {
            let env = Envelope {
                header: Header {
                    run: "r".into(),
                    publisher: "plant".into(),
                    seq: k,
                    k,
                    t: k as f64 * 1e-3,
                    wall_ns: 10 + k,
                },
                body: Body::Measurement(PlantMeasurement {
                    fd: k as f64,
                    xm: 0.0,
                }),
            };
            w.write(&keys::topic("r", &topics::measurement(1)), &env, 10 + k)
                .unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    #[test]
    fn a_log_reads_back_with_its_gaps_and_a_cut_one_says_so() {
        let bytes = log_of(None);
        let log = read(&bytes, "t.mcap").unwrap();
        assert!(log.complete);
        let key = keys::topic("r", &topics::measurement(1));
        let c = &log.channels[&key];
        assert_eq!(c.steps(), [0, 1, 3]);
        assert_eq!(c.by_step("fd")[&3], 3.0);
        assert_eq!(seq_gaps(&key, c), Some(1));
        assert_eq!((c.first_ns, c.last_ns), (10, 13));
        // Cut inside its last chunk: what is before the damage still reads.
        let cut = read(&bytes[..bytes.len() - 40], "t.mcap").unwrap();
        assert!(!cut.complete);
        let e = cut.table("t.mcap").unwrap_err().to_string();
        assert!(e.starts_with("t.mcap: the log ends early"), "{e}");
        let (n, out) = recover(&bytes, "t.mcap", Cursor::new(Vec::new())).unwrap();
        assert_eq!(n, 3);
        assert!(read(&out.into_inner(), "r.mcap").unwrap().complete);
    }

    #[test]
    fn a_log_of_another_format_version_or_no_mcap_is_refused() {
        for v in [1, FORMAT_VERSION + 1] {
            let e = read(&log_of(Some(v)), "other.mcap")
                .unwrap_err()
                .to_string();
            assert_eq!(
                e,
                format!(
                    "other.mcap: a run log of format version {v}; this build reads version {FORMAT_VERSION}"
                )
            );
        }
        let e = read(b"PK\x03\x04 a zip file", "x.zip")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an MCAP file"), "{e}");
    }
}
