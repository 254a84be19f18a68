//! The coupling's options: the launch file's `[coupling]` table (or a WAN
//! node entry's own `[nodes.coupling]`), shared by both sites' nodes.
//! docs/wan.md explains each.

use std::collections::BTreeMap;

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::Setup;
use serde::Deserialize;

/// What the numerical site steps on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scheme {
    /// The specimen model's force now plus its error one round trip ago
    /// (the modified Smith predictor), the model's weights learned online.
    Smith,
    /// The newest measured force as it comes, a round trip old: what a
    /// graph without the coupling does across the link. For comparison.
    Naive,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Options {
    pub scheme: Scheme,
    /// Learn the weights of the model's force parts from the delayed
    /// measurements (recursive least squares).
    pub rls: bool,
    /// The RLS's memory: the time constant of its forgetting [s] (the
    /// factor per measurement is exp(−dt / memory)).
    pub rls_memory_s: f64,
    /// The RLS's initial confidence: the typical square of a force part
    /// [N²]; larger, the weights move more slowly at first.
    pub rls_confidence_n2: f64,
    /// The low-pass cutoff of the model's error before it corrects the
    /// prediction [Hz]; 0: none.
    pub correction_hz: f64,
    /// Realtime: how long the physical site measures the link's one-way
    /// delay before it fixes the playout delay [s].
    pub settle_s: f64,
    /// Realtime: what the playout delay adds to the largest delay seen
    /// while settling [ms]: the jitter the settling did not see, and on a
    /// TCP link one retransmission (about one round trip).
    pub margin_ms: f64,
    /// The stability monitor: the run stops when the energy the coupling
    /// added passes `energy_ratio` × the work the specimen's force
    /// exchanged (Σ|F v| dt) plus `energy_floor_j`.
    pub energy_ratio: f64,
    pub energy_floor_j: f64,
    /// Factors on named parameters of the numerical site's specimen model
    /// (`alpha_a = 1.3`): a deliberately wrong model, to check that the
    /// coupling learns it.
    pub model_error: BTreeMap<String, f64>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            scheme: Scheme::Smith,
            rls: true,
            rls_memory_s: 10.0,
            rls_confidence_n2: 1e4,
            correction_hz: 2.0,
            settle_s: 0.1,
            margin_ms: 150.0,
            energy_ratio: 0.25,
            energy_floor_j: 1.0,
            model_error: BTreeMap::new(),
        }
    }
}

impl Options {
    /// The options of the node `setup` builds: its kind's table, checked;
    /// the defaults when there is none.
    pub fn of(setup: &Setup) -> Result<Self> {
        let field = format!("{}.coupling", setup.node.field);
        let o: Options = match &setup.node.options {
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e| bad_input(format!("{field}: {e}")))?,
            None => Options::default(),
        };
        let check = |ok: bool, key: &str, what: &str, got: f64| {
            if ok {
                Ok(())
            } else {
                Err(bad_input(format!("{field}.{key}: {what}, got {got}")))
            }
        };
        for (key, v) in [
            ("rls_memory_s", o.rls_memory_s),
            ("rls_confidence_n2", o.rls_confidence_n2),
            ("energy_ratio", o.energy_ratio),
        ] {
            check(v.is_finite() && v > 0.0, key, "a positive number", v)?;
        }
        for (key, v) in [
            ("correction_hz", o.correction_hz),
            ("settle_s", o.settle_s),
            ("margin_ms", o.margin_ms),
            ("energy_floor_j", o.energy_floor_j),
        ] {
            check(v.is_finite() && v >= 0.0, key, "a number ≥ 0", v)?;
        }
        Ok(o)
    }
}
