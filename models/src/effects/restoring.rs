//! A story restoring force outside the library of effects: a sparse sum of
//! terms in the story's drift d = x_s − x_{s−1} and drift velocity v
//! (the restoring-force surface of Masri and Caughey, 1979), the form the
//! diagnosis discovers when no library effect explains the residual.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Velocity [m/s] below which `sign_v` is smoothed (tanh(v/v_s)): a
/// discontinuous force would make the explicit step chatter.
pub const SIGN_SMOOTHING_M_S: f64 = 1e-3;

/// The term names, as model files spell them.
pub const TERMS: [&str; 7] = ["d", "v", "d3", "abs_d_d", "sign_v", "v_abs_v", "gap"];

/// One term c·φ(d, v) of a story force [N].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceTerm {
    /// One of [`TERMS`]: `d` (N/m), `v` (N·s/m), `d3` (N/m³), `abs_d_d`
    /// (|d|·d, N/m²), `sign_v` (N), `v_abs_v` (v·|v|, N·s²/m²), `gap` (a
    /// spring engaging beyond ±`gap_m`, N/m).
    pub term: String,
    pub coefficient: f64,
    /// The gap's half-width [m] (only for `gap`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap_m: Option<f64>,
}

impl ForceTerm {
    /// φ(d, v), the term's shape.
    pub fn shape(&self, d: f64, v: f64) -> f64 {
        shape(&self.term, self.gap_m.unwrap_or(0.0), d, v)
    }

    pub fn validate(&self, field: &str) -> Result<()> {
        if !TERMS.contains(&self.term.as_str()) {
            return Err(Error::invalid(
                format!("{field}.term"),
                format!("must be one of {}, got {:?}", TERMS.join(", "), self.term),
            ));
        }
        if !self.coefficient.is_finite() {
            return Err(Error::invalid(
                format!("{field}.coefficient"),
                format!("must be finite, got {}", self.coefficient),
            ));
        }
        match (self.term.as_str(), self.gap_m) {
            ("gap", Some(g)) if g.is_finite() && g >= 0.0 => Ok(()),
            ("gap", g) => Err(Error::invalid(
                format!("{field}.gap_m"),
                format!("a gap term needs its half-width gap_m ≥ 0 [m], got {g:?}"),
            )),
            (_, None) => Ok(()),
            (t, Some(_)) => Err(Error::invalid(
                format!("{field}.gap_m"),
                format!("only a gap term has a gap_m, not {t}"),
            )),
        }
    }
}

/// φ(d, v) of term `name` (`gap_m` for `gap`); 0 for an unknown name.
pub fn shape(name: &str, gap_m: f64, d: f64, v: f64) -> f64 {
    match name {
        "d" => d,
        "v" => v,
        "d3" => d * d * d,
        "abs_d_d" => d.abs() * d,
        "sign_v" => (v / SIGN_SMOOTHING_M_S).tanh(),
        "v_abs_v" => v * v.abs(),
        "gap" => d.signum() * (d.abs() - gap_m).max(0.0),
        _ => 0.0,
    }
}

/// Story `story`'s (0-based) drift d = x_s − x_{s−1} and drift velocity
/// from the floors' displacements `x` and velocities `v` relative to the
/// ground (the first story's drift is floor 1's motion).
pub fn drift(story: usize, x: &[f64], v: &[f64]) -> (f64, f64) {
    match story {
        0 => (x[0], v[0]),
        s => (x[s] - x[s - 1], v[s] - v[s - 1]),
    }
}

/// The story force Σ c·φ(d, v) [N] resisting the drift.
pub fn story_force(terms: &[ForceTerm], d: f64, v: f64) -> f64 {
    terms.iter().map(|t| t.coefficient * t.shape(d, v)).sum()
}
