//! The run summary, `<out_dir>/<run>.summary.json`: what `rths launch`
//! learnt of a graph run, beside its run log. Scripts and tests read it;
//! every field is here with its unit.

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
};

use rths_messages::{HopLatency, Mode, Status};
use serde::{Deserialize, Serialize};

/// A run's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSummary {
    pub run: String,
    #[serde(with = "lowercase_mode")]
    pub mode: Mode,
    /// Steps the run was started with.
    pub steps: u64,
    pub rate_hz: f64,
    /// `completed`, or `aborted: <reason>`.
    pub outcome: String,
    /// Wall time from the start to the end of the run [s].
    pub elapsed_s: f64,
    /// The steps the structure took per second of `elapsed_s`.
    pub steps_per_s: f64,
    /// Whether the run log was complete (it ends with its summary section).
    pub log_complete: bool,
    /// Per channel of the log: its samples and, for data topics, the gaps
    /// in their publisher's sequence numbers.
    pub topics: BTreeMap<String, TopicCount>,
    /// Each node's final status: state, detail, counters, input latency.
    pub nodes: BTreeMap<String, Status>,
    /// Max |RTHS − in-process| / peak per channel, and `max_relative`.
    pub vs_in_process: BTreeMap<String, f64>,
    /// The loop's latencies from the log ([`crate::runlog::analysis::loop_latencies`]).
    pub loops: BTreeMap<String, HopLatency>,
    /// Realtime: each CPU's steal time during the run [ms]; `None` where
    /// the host does not report it.
    pub host_steal_ms: Option<BTreeMap<String, f64>>,
    /// The steal clock's resolution [ms].
    pub host_steal_resolution_ms: f64,
    /// How the loop was paced, in words.
    pub pacing: String,
    /// Realtime: each data topic's publish lateness against its ticks.
    pub tick_lateness: BTreeMap<String, TickLatenessSummary>,
    /// The RTHS run against the virtual shake table of the same case (the
    /// full in-process model), the seed's Table 6.1 criteria per floor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vs_shake_table: Option<ShakeTableComparison>,
    /// The HTML report of that comparison.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<PathBuf>,
}

/// A channel's sample count and sequence gaps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicCount {
    pub samples: usize,
    /// Data topics only: samples missing from the publisher's sequence.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gaps: Option<u64>,
}

/// One topic's publish lateness against its ticks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TickLatenessSummary {
    pub samples: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    /// Samples published more than one period after their tick.
    pub late: u64,
    /// Runs of consecutive late samples.
    pub bursts: u64,
}

/// The RTHS run against the virtual shake table: which model stood for the
/// shake table, over which window, and the criteria of each floor [%].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShakeTableComparison {
    /// The shake-table model file.
    pub reference: PathBuf,
    /// The comparison window [s].
    pub window_s: [f64; 2],
    /// J1–J6 of each floor, in %.
    pub floors: Vec<FloorCriteriaPct>,
    /// The criteria-average error over the floors [%].
    pub average_pct: f64,
}

/// The seed's criteria of one floor (Table 3.1), in %.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorCriteriaPct {
    pub floor: usize,
    pub j1: f64,
    pub j2: f64,
    pub j3: f64,
    pub j4: f64,
    pub j5: f64,
    pub j6: f64,
}

impl RunSummary {
    /// The summary file `stem` ([`crate::runlog::stem`]: a run's, or one
    /// site's logger's) in `out_dir`.
    pub fn path(out_dir: &Path, stem: &str) -> PathBuf {
        out_dir.join(format!("{stem}.summary.json"))
    }

    /// Reads a summary; the error names the file.
    pub fn from_json(text: &str, source: &str) -> crate::Result<Self> {
        serde_json::from_str(text).map_err(|e| crate::format_err(source, e.to_string()))
    }

    pub fn to_json(&self) -> String {
        // A summary is plain data: serializing it cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Whether the run completed.
    pub fn completed(&self) -> bool {
        self.outcome == "completed"
    }
}

/// `lockstep` / `realtime`, as launch files spell the mode.
mod lowercase_mode {
    use rths_messages::Mode;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(m: &Mode, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(match m {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        })
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Mode, D::Error> {
        match String::deserialize(d)?.as_str() {
            "lockstep" => Ok(Mode::Lockstep),
            "realtime" => Ok(Mode::Realtime),
            other => Err(serde::de::Error::custom(format!(
                "mode {other:?}: expected \"lockstep\" or \"realtime\""
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_round_trips_and_names_an_unknown_field() {
        let s = RunSummary {
            run: "r".into(),
            mode: Mode::Realtime,
            steps: 3,
            rate_hz: 5000.0,
            outcome: "completed".into(),
            elapsed_s: 1.5,
            steps_per_s: 2.0,
            log_complete: true,
            topics: BTreeMap::from([(
                "rths/r/ground/accel".into(),
                TopicCount {
                    samples: 3,
                    gaps: Some(0),
                },
            )]),
            nodes: BTreeMap::new(),
            vs_in_process: BTreeMap::from([("max_relative".into(), 0.0)]),
            loops: BTreeMap::new(),
            host_steal_ms: None,
            host_steal_resolution_ms: 10.0,
            pacing: "realtime".into(),
            tick_lateness: BTreeMap::new(),
            vs_shake_table: None,
            report: None,
        };
        let json = s.to_json();
        assert!(json.contains("\"mode\": \"realtime\""), "{json}");
        assert!(!json.contains("vs_shake_table"), "{json}");
        assert_eq!(RunSummary::from_json(&json, "s.json").unwrap(), s);
        let bad = json.replace("\"pacing\"", "\"pace\"");
        let e = RunSummary::from_json(&bad, "s.json")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("s.json: unknown field `pace`"), "{e}");
    }
}
