//! Every key expression of the graph, defined once: `rths/<run>/<topic>`.

pub use crate::graph::Topic;

/// Key of a data topic.
pub fn topic(run: &str, t: Topic) -> String {
    format!("rths/{run}/{}", t.suffix())
}

/// Key of a topic's log batches ([`crate::batch`]), which the logger
/// records instead of subscribing to the topic itself.
pub fn log(run: &str, t: Topic) -> String {
    format!("rths/{run}/log/{}", t.suffix())
}

/// Every topic's log batches.
pub fn all_log(run: &str) -> String {
    format!("rths/{run}/log/**")
}

/// The data topic of `key` (`rths/<any run>/<topic>`), if it is one.
pub fn data_topic(key: &str) -> Option<Topic> {
    Topic::from_suffix(key.strip_prefix("rths/")?.split_once('/')?.1)
}

/// The topic whose log batches travel on `key`, if `key` is one of `run`.
pub fn logged_topic(key: &str, run: &str) -> Option<Topic> {
    Topic::from_suffix(strip_run(key, run)?.strip_prefix("log/")?)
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

/// A run id is a key-expression chunk: no `/`, `*`, `$`, `?`, `#`, spaces.
pub fn valid_run_id(run: &str) -> bool {
    !run.is_empty()
        && run.len() <= 64
        && run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        for t in Topic::ALL {
            let k = topic("r-1", t);
            assert_eq!(Topic::from_suffix(strip_run(&k, "r-1").unwrap()), Some(t));
            assert!(strip_run(&k, "r-2").is_none());
            assert_eq!(data_topic(&k), Some(t));
            assert_eq!(data_topic(&log("r-1", t)), None);
            assert_eq!(logged_topic(&log("r-1", t), "r-1"), Some(t));
            assert_eq!(logged_topic(&k, "r-1"), None);
            assert_eq!(logged_topic(&log("r-1", t), "r-2"), None);
        }
        assert_eq!(data_topic(&status("r-1", "plant")), None);
        assert_eq!(data_topic(&control("r-1")), None);
        assert!(valid_run_id("20261213-120000-ab"));
        assert!(!valid_run_id("a/b") && !valid_run_id("*") && !valid_run_id(""));
    }
}
