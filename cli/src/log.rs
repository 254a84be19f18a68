//! `rths log info|export|recover`: reading run logs written by the logger.

use std::{collections::BTreeMap, path::PathBuf};

use anyhow::Result;
use rths_messages::keys::{self, Topic};
use rths_models::sim::Sample;
use rths_node_runtime::exit::{bad_input, print_stdout};
use rths_recording::table::{CsvWriter, Table};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Topics, message counts, sequence gaps and duration; for a realtime run,
    /// each topic's publish lateness against its tick.
    Info { mcap: PathBuf },
    /// Export the measurement-table columns (t, ag, x1..x3, v1..v3, a1..a3, fd, xd, v_cmd).
    Export {
        mcap: PathBuf,
        /// Write CSV (the only format so far; the flag makes it explicit).
        #[arg(long)]
        csv: bool,
        /// Output file (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Read what a crashed logger left (no summary, cut chunk) and write a
    /// complete MCAP with every message that can be read.
    Recover {
        mcap: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
}

/// One channel's messages as JSON objects, with the MCAP sequence numbers.
pub struct Channel {
    pub messages: Vec<serde_json::Map<String, serde_json::Value>>,
    pub sequences: Vec<u32>,
    pub first_ns: u64,
    pub last_ns: u64,
}

/// Every readable message by topic; `complete` is false when the file ended
/// early (a crash) and reading stopped at the damage.
pub struct Log {
    pub channels: BTreeMap<String, Channel>,
    pub complete: bool,
    pub problem: Option<String>,
}

pub fn read(bytes: &[u8], source: &str) -> Result<Log> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(bad_input(format!(
            "{source}: not an MCAP file (it does not start with the MCAP magic)"
        )));
    }
    let stream = mcap::MessageStream::new(bytes)
        .map_err(|e| bad_input(format!("{source}: not an MCAP file: {e}")))?;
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
        let obj: serde_json::Map<String, serde_json::Value> = match serde_json::from_slice(&m.data)
        {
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
            messages: Vec::new(),
            sequences: Vec::new(),
            first_ns: m.log_time,
            last_ns: m.log_time,
        });
        c.messages.push(obj);
        c.sequences.push(m.sequence);
        c.last_ns = c.last_ns.max(m.log_time);
        c.first_ns = c.first_ns.min(m.log_time);
    }
    Ok(Log {
        complete: problem.is_none(),
        problem,
        channels,
    })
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

/// How late one realtime publisher published against its ticks.
pub struct TickLateness {
    /// Publish time − tick time (t0 + k / rate) [ns].
    pub lateness: rths_messages::HopLatency,
    /// Samples published more than one period after their tick: the step
    /// ran past its deadline.
    pub late: u64,
    /// Runs of consecutive late samples. A few long bursts are stalls (of
    /// the host, or a lock); many short ones an overloaded node.
    pub bursts: u64,
}

impl std::fmt::Display for TickLateness {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let l = &self.lateness;
        write!(
            f,
            "tick lateness {}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; {} samples more than a period late, in {} bursts",
            l.topic,
            l.p50_ns as f64 / 1e3,
            l.p99_ns as f64 / 1e3,
            l.max_ns as f64 / 1e3,
            self.late,
            self.bursts
        )
    }
}

/// [`TickLateness`] of every data topic of a realtime run, from the logged
/// publish wall times and the run's start message; empty for a lockstep run
/// or a log without its start.
pub fn tick_lateness(log: &Log) -> Vec<TickLateness> {
    let start = log
        .channels
        .iter()
        .filter(|(k, _)| k.ends_with("/control"))
        .flat_map(|(_, c)| &c.messages)
        .find_map(|m| m.get("Start"));
    let Some((t0, rate)) = start
        .filter(|s| s.get("mode").and_then(|m| m.as_str()) == Some("Realtime"))
        .and_then(|s| Some((s.get("t0_wall_ns")?.as_u64()?, s.get("rate_hz")?.as_f64()?)))
    else {
        return Vec::new();
    };
    let pacer = rths_node_runtime::Pacer::ticks(t0, rate);
    log.channels
        .iter()
        .filter_map(|(key, c)| Some((keys::data_topic(key)?, c)))
        .map(|(topic, c)| {
            let mut hist = rths_node_runtime::stats::Latency::default();
            let (mut late, mut bursts, mut was_late) = (0, 0, false);
            for m in &c.messages {
                let (Some(k), Some(wall)) = (
                    m.get("k").and_then(|v| v.as_u64()),
                    m.get("wall_ns").and_then(|v| v.as_u64()),
                ) else {
                    continue;
                };
                hist.record(wall.saturating_sub(pacer.due(k)));
                let is_late = pacer.past_deadline(k, wall);
                late += u64::from(is_late);
                bursts += u64::from(is_late && !was_late);
                was_late = is_late;
            }
            TickLateness {
                lateness: hist.summary(topic.suffix()),
                late,
                bursts,
            }
        })
        .collect()
}

fn num(
    m: &serde_json::Map<String, serde_json::Value>,
    key: &str,
    idx: Option<usize>,
) -> Option<f64> {
    let v = m.get(key)?;
    match idx {
        Some(i) => v.as_array()?.get(i)?.as_f64(),
        None => v.as_f64(),
    }
}

/// The measurement table of a run: one row per step k that has a response,
/// a plant measurement and a damper command. A log that ends early is
/// refused rather than read as if it were the whole run.
pub fn table(log: &Log, source: &str) -> Result<Table> {
    if !log.complete {
        return Err(truncated(log, source));
    }
    let channel = |t: Topic| {
        log.channels
            .iter()
            .find(|(k, _)| k.ends_with(t.suffix()))
            .map(|(_, c)| c)
            .ok_or_else(|| bad_input(format!("{source}: no {} channel in the log", t.suffix())))
    };
    let by_k = |c: &Channel| -> BTreeMap<u64, usize> {
        c.messages
            .iter()
            .enumerate()
            .filter_map(|(i, m)| m.get("k").and_then(|v| v.as_u64()).map(|k| (k, i)))
            .collect()
    };
    let (resp, meas, volt) = (
        channel(Topic::Response)?,
        channel(Topic::Measurement)?,
        channel(Topic::DamperCommand)?,
    );
    let (mk, vk) = (by_k(meas), by_k(volt));
    let mut columns = vec![Vec::new(); Sample::COLUMNS.len()];
    for r in &resp.messages {
        let Some(k) = r.get("k").and_then(|v| v.as_u64()) else {
            continue;
        };
        let (Some(&mi), Some(&vi)) = (mk.get(&k), vk.get(&k)) else {
            continue;
        };
        let (m, v) = (&meas.messages[mi], &volt.messages[vi]);
        let row = [
            num(r, "t", None),
            num(r, "ag", None),
            num(r, "x", Some(0)),
            num(r, "x", Some(1)),
            num(r, "x", Some(2)),
            num(r, "v", Some(0)),
            num(r, "v", Some(1)),
            num(r, "v", Some(2)),
            num(r, "a", Some(0)),
            num(r, "a", Some(1)),
            num(r, "a", Some(2)),
            num(r, "fd", None),
            num(m, "xm", None),
            num(v, "v", None),
        ];
        let row: Option<Vec<f64>> = row.into_iter().collect();
        let row = row.ok_or_else(|| {
            bad_input(format!(
                "{source}: step {k} lacks a field of the measurement table"
            ))
        })?;
        for (c, x) in columns.iter_mut().zip(row) {
            c.push(x);
        }
    }
    Ok(Table {
        names: Sample::COLUMNS.iter().map(|s| s.to_string()).collect(),
        columns,
    })
}

fn truncated(log: &Log, source: &str) -> anyhow::Error {
    bad_input(format!(
        "{source}: the log ends early ({}); `rths log recover` writes a complete copy of the readable part",
        log.problem.as_deref().unwrap_or("no summary section")
    ))
}

fn load(path: &PathBuf) -> Result<(Vec<u8>, String)> {
    let source = path.display().to_string();
    let bytes =
        std::fs::read(path).map_err(|e| bad_input(format!("{source}: cannot read: {e}")))?;
    Ok((bytes, source))
}

pub fn run(cmd: &Command) -> Result<()> {
    use std::fmt::Write as _;
    match cmd {
        Command::Info { mcap } => {
            let (bytes, source) = load(mcap)?;
            let log = read(&bytes, &source)?;
            let mut t = String::new();
            let _ = writeln!(
                t,
                "{source}: {} channels{}",
                log.channels.len(),
                if log.complete {
                    ""
                } else {
                    " (file ends early: run `rths log recover`)"
                }
            );
            if let Some(p) = &log.problem {
                let _ = writeln!(t, "  stopped reading at: {p}");
            }
            let _ = writeln!(
                t,
                "{:<40} {:>9} {:>6} {:>10}",
                "topic", "messages", "gaps", "duration s"
            );
            for (k, c) in &log.channels {
                let _ = writeln!(
                    t,
                    "{k:<40} {:>9} {:>6} {:>10.3}",
                    c.messages.len(),
                    seq_gaps(k, c).map_or("-".to_string(), |g| g.to_string()),
                    (c.last_ns - c.first_ns) as f64 * 1e-9
                );
            }
            for p in tick_lateness(&log) {
                let _ = writeln!(t, "{p}");
            }
            print_stdout(&t);
            if log.complete {
                Ok(())
            } else {
                Err(truncated(&log, &source))
            }
        }
        Command::Export { mcap, csv: _, out } => {
            let (bytes, source) = load(mcap)?;
            let log = read(&bytes, &source)?;
            let table = table(&log, &source)?;
            let names: Vec<&str> = table.names.iter().map(String::as_str).collect();
            let mut w = CsvWriter::new(Vec::new(), &names)?;
            for i in 0..table.rows() {
                let row: Vec<f64> = table.columns.iter().map(|c| c[i]).collect();
                w.write_row(&row)?;
            }
            let text = w.finish()?;
            match out {
                Some(p) => std::fs::write(p, text)
                    .map_err(|e| bad_input(format!("--out {}: {e}", p.display())))?,
                None => print_stdout(&String::from_utf8_lossy(&text)),
            }
            Ok(())
        }
        Command::Recover { mcap, out } => {
            let (bytes, source) = load(mcap)?;
            let n = recover(&bytes, &source, out)?;
            print_stdout(&format!(
                "recovered {n} messages from {source} into {}\n",
                out.display()
            ));
            Ok(())
        }
    }
}

/// Copies every readable message into a new, complete MCAP file.
pub fn recover(bytes: &[u8], source: &str, out: &PathBuf) -> Result<u64> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(bad_input(format!(
            "{source}: not an MCAP file (it does not start with the MCAP magic)"
        )));
    }
    let stream = mcap::MessageStream::new(bytes)
        .map_err(|e| bad_input(format!("{source}: not an MCAP file: {e}")))?;
    let file = std::fs::File::create(out)
        .map_err(|e| bad_input(format!("--out {}: {e}", out.display())))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(file))?;
    let mut n = 0;
    for m in stream {
        let Ok(m) = m else { break };
        w.write(&m)?;
        n += 1;
    }
    w.finish()?;
    Ok(n)
}
