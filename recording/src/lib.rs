//! The records of a run, written and read in one place:
//! - [`table`]: run tables (named f64 columns at a uniform rate) as CSV and
//!   as MCAP, bit-exact both ways;
//! - [`mat`]: the same tables as MATLAB MAT-files (Level 5);
//! - [`runlog`]: the graph's run log, one MCAP file per run (the logger
//!   writes it; `rths log`, `rths launch` and the tests read it);
//! - [`summary`]: the run summary `rths launch` writes beside the log;
//! - [`latency`]: the latency histograms behind the summary's p50/p99/max.
//!
//! No Zenoh and no clocks: the logger node and the `rths` command do the I/O
//! with the bytes these modules produce and read.

pub mod latency;
pub mod mat;
pub mod runlog;
pub mod summary;
pub mod table;

/// What can go wrong reading or writing a table or a run log.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The bytes are not what the format says; names the file.
    #[error("{source_name}: {message}")]
    Format {
        source_name: String,
        message: String,
    },
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

pub(crate) fn format_err(source: &str, message: impl Into<String>) -> Error {
    Error::Format {
        source_name: source.to_string(),
        message: message.into(),
    }
}
