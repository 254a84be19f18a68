//! A measured record (a measurement table) as the diagnosis sees it: uniform
//! sampling, named channels, every value finite.

use std::collections::BTreeMap;

use crate::Error;

/// Channels of a measurement table by name (`ag`, `x1`…, `fd`, `xd`,
/// `v_cmd`, `i_cmd`), sampled at `fs_hz` from t = 0.
#[derive(Debug, Clone)]
pub struct Measured {
    pub fs_hz: f64,
    pub channels: BTreeMap<String, Vec<f64>>,
    /// Where it came from, for messages.
    pub source: String,
}

/// Floor channels that enter the criteria (Table 3.1): the displacements
/// of floors 1…8, then their accelerations.
pub const FLOOR_CHANNELS: [&str; 16] = [
    "x1", "x2", "x3", "x4", "x5", "x6", "x7", "x8", "a1", "a2", "a3", "a4", "a5", "a6", "a7", "a8",
];

impl Measured {
    /// Checks lengths and finiteness, naming the channel and row.
    pub fn new(
        fs_hz: f64,
        channels: BTreeMap<String, Vec<f64>>,
        source: &str,
    ) -> Result<Self, Error> {
        if !(fs_hz.is_finite() && fs_hz > 0.0) {
            return Err(Error::Data(format!(
                "{source}: sample rate must be positive, got {fs_hz} Hz"
            )));
        }
        let n = channels.values().map(Vec::len).max().unwrap_or(0);
        for (name, c) in &channels {
            if c.len() != n {
                return Err(Error::Data(format!(
                    "{source}: channel {name} has {} samples, others {n}",
                    c.len()
                )));
            }
            if let Some(i) = c.iter().position(|v| !v.is_finite()) {
                return Err(Error::Data(format!(
                    "{source}: channel {name} row {} is not a finite number",
                    i + 2
                )));
            }
        }
        if n < 64 {
            return Err(Error::Data(format!(
                "{source}: {n} samples; the diagnosis needs at least 64"
            )));
        }
        Ok(Self {
            fs_hz,
            channels,
            source: source.to_string(),
        })
    }

    pub fn len(&self) -> usize {
        self.channels.values().next().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn get(&self, name: &str) -> Option<&[f64]> {
        self.channels.get(name).map(Vec::as_slice)
    }

    /// The floor channels present, displacements first (x1, x2, …, a1, …).
    pub fn floor_channels(&self) -> Vec<&'static str> {
        FLOOR_CHANNELS
            .iter()
            .copied()
            .filter(|c| self.channels.contains_key(*c))
            .collect()
    }
}
