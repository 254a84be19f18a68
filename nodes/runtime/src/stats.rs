//! Latency accounting: a bounded reservoir of samples per hop, summarized as
//! p50/p99/max (the run summary's latency table).

use rths_messages::HopLatency;

/// Keeps every sample up to `CAP`, then a uniform reservoir (Algorithm R with
/// a deterministic LCG), so memory stays bounded on long runs.
#[derive(Debug, Clone, Default)]
pub struct Latency {
    samples: Vec<u64>,
    count: u64,
    max: u64,
    lcg: u64,
}

const CAP: usize = 200_000;

impl Latency {
    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max = self.max.max(ns);
        if self.samples.len() < CAP {
            self.samples.push(ns);
        } else {
            self.lcg = self
                .lcg
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let j = (self.lcg >> 11) % self.count;
            if (j as usize) < CAP {
                self.samples[j as usize] = ns;
            }
        }
    }

    pub fn summary(&self, topic: &str) -> HopLatency {
        let mut s = self.samples.clone();
        s.sort_unstable();
        let q = |p: f64| {
            if s.is_empty() {
                0
            } else {
                s[((s.len() - 1) as f64 * p).round() as usize]
            }
        };
        HopLatency {
            topic: topic.to_string(),
            count: self.count,
            p50_ns: q(0.5),
            p99_ns: q(0.99),
            max_ns: self.max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_uniform_ramp() {
        let mut l = Latency::default();
        for i in 0..=1000 {
            l.record(i);
        }
        let s = l.summary("x");
        assert_eq!(
            (s.p50_ns, s.p99_ns, s.max_ns, s.count),
            (500, 990, 1000, 1001)
        );
    }
}
