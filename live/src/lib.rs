//! The live view of a run: what the operator watches during a test, as
//! the xPC/Speedgoat scopes showed it in the seed's lab.
//!
//! - [`LiveView`]: a read-only Foxglove WebSocket server (the official SDK,
//!   on its own tokio runtime and thread) fed by the logger with every topic
//!   decimated to a set rate and every status as it comes. The logger hands
//!   each message over a bounded queue and never waits: a full queue drops
//!   the message and counts it; a slow client's own queue drops its oldest
//!   messages in the SDK. Nothing here runs on a loop node's threads.
//! - [`probe`]: a WebSocket client of the Foxglove protocol that subscribes
//!   to everything and reports what arrived, at what rate and what was lost
//!   (`rths live probe`, the tests and the bench).
//!
//! The messages are the run log's own JSON, with the same JSON schemas;
//! the topics drop the run id (`/rths/numerical/response`), so one layout
//! serves every run.

mod probe_client;
mod server;

pub use probe_client::{Probe, ProbeOptions, TopicSeen, probe};
pub use server::{Counts, LiveView};

use std::{net::SocketAddr, path::PathBuf};

/// Foxglove's own default address: its app connects there unasked.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Default rate of each topic in the live view [Hz].
pub const DEFAULT_RATE_HZ: f64 = 100.0;
/// The live view's own statistics topic.
pub const STATS_TOPIC: &str = "/rths/live";

/// What can go wrong starting the live view or probing one.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("live view on {addr}: {message}")]
    Server { addr: String, message: String },
    #[error("{0}")]
    Probe(String),
}

/// How the live view serves.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Address to listen on (port 0: any free one).
    pub addr: SocketAddr,
    /// Rate of each topic [Hz]; a topic published slower keeps its rate.
    pub rate_hz: f64,
    /// PEM certificate and PKCS#8 key: `wss://` only.
    pub tls: Option<(PathBuf, PathBuf)>,
    /// The name the server gives its clients (the run).
    pub name: String,
}

/// The live topic of a run-log key `rths/<run>/<topic>`: `/rths/<topic>`.
pub fn live_topic(key: &str) -> String {
    let mut parts = key.splitn(3, '/');
    match (parts.next(), parts.next(), parts.next()) {
        (Some("rths"), Some(_run), Some(rest)) => format!("/rths/{rest}"),
        _ => format!("/{key}"),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn live_topics_drop_the_run() {
        assert_eq!(
            super::live_topic("rths/run-7/numerical/response"),
            "/rths/numerical/response"
        );
        assert_eq!(
            super::live_topic("rths/r/status/plant"),
            "/rths/status/plant"
        );
        assert_eq!(super::live_topic("other"), "/other");
    }
}
