//! Latency accounting: an HDR histogram per hop, summarized as p50/p99/max
//! (the run summary's latency table).
//!
//! Recording and summarizing both cost a fixed, small time whatever the run
//! length. This matters in realtime: the heartbeat summarizes the histograms
//! under the lock that the loop's inputs take for every sample. A reservoir of
//! samples sorted at each heartbeat held that lock for milliseconds once a run
//! had tens of thousands of samples, and every node missed its deadlines in a
//! burst every 200 ms.

use hdrhistogram::Histogram;
use rths_messages::HopLatency;

/// Highest latency resolved [ns] (one hour); longer ones count as one hour.
/// The exact maximum is kept apart.
const HIGHEST_NS: u64 = 3_600_000_000_000;

/// Two significant digits: a quantile is within 1 % of the sample's value,
/// and the histogram is a few thousand counters (summarized in microseconds).
const SIGNIFICANT_DIGITS: u8 = 2;

#[derive(Debug, Clone)]
pub struct Latency {
    histogram: Histogram<u64>,
    max: u64,
}

impl Default for Latency {
    fn default() -> Self {
        Self {
            histogram: Histogram::new_with_max(HIGHEST_NS, SIGNIFICANT_DIGITS)
                .expect("constant histogram bounds are valid"),
            max: 0,
        }
    }
}

impl Latency {
    pub fn record(&mut self, ns: u64) {
        self.max = self.max.max(ns);
        self.histogram.saturating_record(ns);
    }

    pub fn summary(&self, topic: &str) -> HopLatency {
        let q = |p: f64| {
            if self.histogram.is_empty() {
                0
            } else {
                // A bucket's highest value can pass the largest sample.
                self.histogram.value_at_quantile(p).min(self.max)
            }
        };
        HopLatency {
            topic: topic.to_string(),
            count: self.histogram.len(),
            p50_ns: q(0.5),
            p99_ns: q(0.99),
            max_ns: self.max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Within the histogram's 1 % of the exact order statistics.
    #[test]
    fn percentiles_of_a_uniform_ramp() {
        let mut l = Latency::default();
        for i in 0..=1_000_000u64 {
            l.record(i * 10);
        }
        let s = l.summary("x");
        assert_eq!((s.max_ns, s.count), (10_000_000, 1_000_001));
        let near = |got: u64, exact: f64| (got as f64 - exact).abs() <= 0.01 * exact;
        assert!(near(s.p50_ns, 5_000_000.0), "p50 {}", s.p50_ns);
        assert!(near(s.p99_ns, 9_900_000.0), "p99 {}", s.p99_ns);
    }

    #[test]
    fn small_values_are_exact_and_huge_ones_saturate() {
        let mut l = Latency::default();
        for i in 0..=100 {
            l.record(i);
        }
        let s = l.summary("x");
        assert_eq!((s.p50_ns, s.p99_ns, s.max_ns), (50, 99, 100));
        l.record(u64::MAX);
        let s = l.summary("x");
        assert_eq!((s.max_ns, s.count), (u64::MAX, 102));
        assert_eq!(Latency::default().summary("x").p50_ns, 0);
    }
}
