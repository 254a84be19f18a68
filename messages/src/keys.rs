//! Every key expression of the graph, defined once: `rths/<run>/<topic>`.
//!
//! A topic is a path of key chunks (`ground/accel`, `plant/measurement/2`)
//! that the node kind publishing it declares; [`topics`] names those of the
//! built-in kinds, so that the tables and reports that read them find them
//! by the same names.

/// The built-in node kinds' topics. A topic of one physical substructure
/// ends in its number (1-based): `plant/measurement/2`.
pub mod topics {
    /// Ground acceleration, from `ground-motion`.
    pub const GROUND: &str = "ground/accel";
    /// Floor responses, from `numerical`.
    pub const RESPONSE: &str = "numerical/response";

    /// The desired motion of substructure `i`, from `numerical`.
    pub fn desired(i: usize) -> String {
        format!("numerical/desired/{i}")
    }

    /// The actuator command of substructure `i`, from its `actuator`.
    pub fn command(i: usize) -> String {
        format!("actuator/command/{i}")
    }

    /// The measured force and displacement of substructure `i`, from its
    /// `plant`.
    pub fn measurement(i: usize) -> String {
        format!("plant/measurement/{i}")
    }

    /// The damper command of substructure `i`, from `damper`.
    pub fn damper_command(i: usize) -> String {
        format!("damper/command/{i}")
    }

    /// Across a long link, substructure `i`'s desired motion, from
    /// `wan-numerical` to `wan-physical`.
    pub fn uplink(i: usize) -> String {
        format!("wan/uplink/{i}")
    }

    /// Across a long link, substructure `i`'s damper command, from
    /// `wan-numerical` to `wan-physical`.
    pub fn uplink_command(i: usize) -> String {
        format!("wan/uplink-command/{i}")
    }

    /// Across a long link, substructure `i`'s measurements, from
    /// `wan-physical` to `wan-numerical`.
    pub fn downlink(i: usize) -> String {
        format!("wan/downlink/{i}")
    }

    /// At the physical site, the desired motion `wan-physical` plays out
    /// to the actuator (remapped from [`desired`]).
    pub fn played(i: usize) -> String {
        format!("wan/desired/{i}")
    }

    /// At the physical site, the damper command `wan-physical` plays out
    /// to the plant (remapped from [`damper_command`]).
    pub fn played_command(i: usize) -> String {
        format!("wan/command/{i}")
    }

    /// At the physical site, the plant's measurement (remapped from
    /// [`measurement`], which `wan-numerical` publishes at the numerical
    /// site: the force the structure steps on).
    pub fn measured(i: usize) -> String {
        format!("wan/measured/{i}")
    }

    /// The numerical site's coupling of substructure `i`: its model's
    /// weights, its correction, the energy it added.
    pub fn coupling(i: usize) -> String {
        format!("wan/coupling/{i}")
    }

    /// The substructure a per-substructure topic `base/i` belongs to.
    pub fn substructure_of(topic: &str, base: &str) -> Option<usize> {
        topic
            .strip_prefix(base)?
            .strip_prefix('/')?
            .parse()
            .ok()
            .filter(|i| *i >= 1)
    }
}

/// Key of a data topic.
pub fn topic(run: &str, topic: &str) -> String {
    format!("rths/{run}/{topic}")
}

/// Key of a topic's log batches ([`crate::batch`]), which the logger
/// records instead of subscribing to the topic itself.
pub fn log(run: &str, topic: &str) -> String {
    format!("rths/{run}/log/{topic}")
}

/// Every topic's log batches.
pub fn all_log(run: &str) -> String {
    format!("rths/{run}/log/**")
}

/// The topic whose log batches travel on `key`, if `key` is one of `run`.
pub fn logged_topic<'a>(key: &'a str, run: &str) -> Option<&'a str> {
    strip_run(key, run)?
        .strip_prefix("log/")
        .filter(|t| valid_topic(t))
}

/// The data topic of `key` (`rths/<any run>/<topic>`), if it is one: not a
/// status, the control or a log batch.
pub fn data_topic(key: &str) -> Option<&str> {
    let rest = key.strip_prefix("rths/")?.split_once('/')?.1;
    let first = rest.split('/').next()?;
    (!matches!(first, "log" | "status" | "control") && valid_topic(rest)).then_some(rest)
}

/// Key of a node's status (heartbeats and the final report).
pub fn status(run: &str, node: &str) -> String {
    format!("rths/{run}/status/{node}")
}

/// Every node's status.
pub fn all_status(run: &str) -> String {
    format!("rths/{run}/status/*")
}

/// Run control (start, abort) from the coordinating launcher.
pub fn control(run: &str) -> String {
    format!("rths/{run}/control")
}

/// Everything of a run.
pub fn everything(run: &str) -> String {
    format!("rths/{run}/**")
}

/// The part of `key` after `rths/<run>/`, if it belongs to `run`.
pub fn strip_run<'a>(key: &'a str, run: &str) -> Option<&'a str> {
    key.strip_prefix("rths/")?
        .strip_prefix(run)?
        .strip_prefix('/')
}

/// A chunk of a key expression: 1–64 letters, digits, `-`, `_` or `.`
/// (no `/`, `*`, `$`, `?`, `#`, spaces).
fn valid_chunk(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

/// A run id is a key-expression chunk.
pub fn valid_run_id(run: &str) -> bool {
    valid_chunk(run)
}

/// A topic is one to eight chunks joined by `/`, the first not one the
/// run's own keys use (`log`, `status`, `control`).
pub fn valid_topic(topic: &str) -> bool {
    let chunks: Vec<&str> = topic.split('/').collect();
    (1..=8).contains(&chunks.len())
        && chunks.iter().all(|c| valid_chunk(c))
        && !matches!(chunks[0], "log" | "status" | "control")
}

/// A node name is a key-expression chunk (it names a status key).
pub fn valid_node_name(name: &str) -> bool {
    valid_chunk(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        for t in [
            topics::GROUND.to_string(),
            topics::RESPONSE.to_string(),
            topics::measurement(2),
            topics::damper_command(1),
        ] {
            let k = topic("r-1", &t);
            assert_eq!(strip_run(&k, "r-1"), Some(t.as_str()));
            assert!(strip_run(&k, "r-2").is_none());
            assert_eq!(data_topic(&k), Some(t.as_str()));
            assert_eq!(data_topic(&log("r-1", &t)), None);
            assert_eq!(logged_topic(&log("r-1", &t), "r-1"), Some(t.as_str()));
            assert_eq!(logged_topic(&k, "r-1"), None);
            assert_eq!(logged_topic(&log("r-1", &t), "r-2"), None);
        }
        assert_eq!(data_topic(&status("r-1", "plant")), None);
        assert_eq!(data_topic(&control("r-1")), None);
        assert!(valid_run_id("20261213-120000-ab"));
        assert!(!valid_run_id("a/b") && !valid_run_id("*") && !valid_run_id(""));
        assert!(valid_topic("plant/measurement/2"));
        assert!(!valid_topic("status/x") && !valid_topic("a//b") && !valid_topic("a/*"));
        assert_eq!(
            topics::substructure_of("plant/measurement/2", "plant/measurement"),
            Some(2)
        );
        assert_eq!(
            topics::substructure_of("plant/measurement/0", "plant/measurement"),
            None
        );
    }
}
