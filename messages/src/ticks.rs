//! The realtime schedule a start sets: step k is due at t0 + k/rate on the
//! wall clock ([`crate::Control::Start`]). The nodes pace themselves by it
//! and a run log's analysis measures each sample's lateness against it.

/// Step k is due at `t0_wall_ns + k · 10⁹ / rate_hz` [ns since the Unix epoch].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ticks {
    t0_ns: u64,
    period_ns: f64,
}

impl Ticks {
    pub fn new(t0_wall_ns: u64, rate_hz: f64) -> Self {
        Self {
            t0_ns: t0_wall_ns,
            period_ns: 1e9 / rate_hz,
        }
    }

    /// When step k is due [wall ns].
    pub fn due(&self, k: u64) -> u64 {
        self.t0_ns + (k as f64 * self.period_ns) as u64
    }

    /// Whether `wall_ns` is after step k's deadline (step k+1 due).
    pub fn past_deadline(&self, k: u64, wall_ns: u64) -> bool {
        wall_ns > self.due(k + 1)
    }

    /// The tick rate [Hz].
    pub fn rate_hz(&self) -> f64 {
        1e9 / self.period_ns
    }

    /// The first tick [wall ns].
    pub fn t0_ns(&self) -> u64 {
        self.t0_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_5_khz_schedule_is_200_us_a_step_without_drift() {
        let t = Ticks::new(1_000, 5_000.0);
        assert_eq!(t.due(0), 1_000);
        assert_eq!(t.due(1), 201_000);
        // One hour of steps: no accumulated rounding.
        assert_eq!(t.due(18_000_000), 1_000 + 3_600_000_000_000);
        assert!(!t.past_deadline(0, 201_000) && t.past_deadline(0, 201_001));
        assert!((t.rate_hz() - 5_000.0).abs() < 1e-9);
    }
}
