//! What a run log tells about the run's timing: each realtime publisher's
//! lateness against its ticks, and the loop's latencies from the
//! publishers' wall clocks.

use std::collections::BTreeMap;

use rths_messages::{
    HopLatency, Ticks,
    keys::{self, topics},
};

use super::RunLog;
use crate::latency::Latency;

/// How late one realtime publisher published against its ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct TickLateness {
    /// Publish time − tick time (t0 + k / rate) [ns].
    pub lateness: HopLatency,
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

/// The realtime schedule of the run, from its logged start; `None` for a
/// lockstep run or a log without its start.
pub fn realtime_ticks(log: &RunLog) -> Option<Ticks> {
    let start = log
        .channels
        .iter()
        .filter(|(k, _)| k.ends_with("/control"))
        .flat_map(|(_, c)| &c.messages)
        .find_map(|m| m.get("Start"))?;
    if start.get("mode").and_then(|m| m.as_str()) != Some("Realtime") {
        return None;
    }
    Some(Ticks::new(
        start.get("t0_wall_ns")?.as_u64()?,
        start.get("rate_hz")?.as_f64()?,
    ))
}

/// [`TickLateness`] of every data topic of a realtime run, from the logged
/// publish wall times and the run's start; empty for a lockstep run or a
/// log without its start.
pub fn tick_lateness(log: &RunLog) -> Vec<TickLateness> {
    let Some(ticks) = realtime_ticks(log) else {
        return Vec::new();
    };
    log.channels
        .iter()
        .filter_map(|(key, c)| Some((keys::data_topic(key)?, c)))
        .map(|(topic, c)| {
            let mut hist = Latency::default();
            let (mut late, mut bursts, mut was_late) = (0, 0, false);
            for m in &c.messages {
                let (Some(k), Some(wall)) = (
                    m.get("k").and_then(|v| v.as_u64()),
                    m.get("wall_ns").and_then(|v| v.as_u64()),
                ) else {
                    continue;
                };
                hist.record(wall.saturating_sub(ticks.due(k)));
                let is_late = ticks.past_deadline(k, wall);
                late += u64::from(is_late);
                bursts += u64::from(is_late && !was_late);
                was_late = is_late;
            }
            TickLateness {
                lateness: hist.summary(topic),
                late,
                bursts,
            }
        })
        .collect()
}

/// The loop's latencies from the logged publish wall times, of the first
/// physical substructure: desired(k) → measurement(k) is the physical
/// side's answer (two hops), desired(k) → desired(k+1) the whole step round
/// trip (the lockstep period).
pub fn loop_latencies(log: &RunLog) -> Vec<(String, HopLatency)> {
    let wall_by_k = |t: &str| -> BTreeMap<u64, u64> {
        log.topic(t)
            .map(|c| {
                c.messages
                    .iter()
                    .filter_map(|m| Some((m.get("k")?.as_u64()?, m.get("wall_ns")?.as_u64()?)))
                    .collect()
            })
            .unwrap_or_default()
    };
    let desired = wall_by_k(&topics::desired(1));
    let measured = wall_by_k(&topics::measurement(1));
    let mut answer = Latency::default();
    let mut step = Latency::default();
    for (k, t) in &desired {
        if let Some(m) = measured.get(k) {
            answer.record(m.saturating_sub(*t));
        }
        if let Some(n) = desired.get(&(k + 1)) {
            step.record(n.saturating_sub(*t));
        }
    }
    ["desired→measurement", "step round trip"]
        .into_iter()
        .zip([answer, step])
        .map(|(name, l)| (name.to_string(), l.summary(name)))
        .collect()
}
