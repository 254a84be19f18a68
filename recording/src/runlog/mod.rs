//! The run log: one MCAP file per graph run, `<out_dir>/<run>.mcap`.
//!
//! - One channel per key: every data topic (`rths/<run>/<topic>`), every
//!   node's status (`rths/<run>/status/<node>`: heartbeats and the final
//!   report) and the run control (`rths/<run>/control`: start, abort).
//! - Each message is a JSON object: the sample header's fields (`k`, `t`,
//!   `seq`, `wall_ns`, `publisher`), then the body's, flattened, so Foxglove
//!   plots `x[0]` or `fd` directly ([`to_json`]). Each channel has a
//!   `jsonschema` schema.
//! - A data sample is logged at its publish time; statuses and control at
//!   their receive time.
//! - Chunks are zstd-compressed; the writer flushes every
//!   [`FLUSH_PERIOD`], so a crash loses at most that much, and a file cut
//!   short still reads up to its damage ([`read`] says so;
//!   [`reader::recover`] writes a complete copy).
//! - The header's profile names the format and its version
//!   ([`PROFILE`]); a reader refuses a version it does not know.
//!
//! ```
//! use rths_messages::{Body, Envelope, GroundSample, Header};
//! use rths_recording::runlog::{self, RunLogWriter};
//! let mut w = RunLogWriter::new(std::io::Cursor::new(Vec::new()), "doc").unwrap();
//! let env = Envelope {
//!     header: Header { run: "r".into(), publisher: "ground-motion".into(), seq: 0, k: 0, t: 0.0, wall_ns: 5 },
//!     body: Body::Ground(GroundSample { ag: 0.25 }),
//! };
//! w.write("rths/r/ground/accel", &env, 5).unwrap();
//! let bytes = w.finish().unwrap().into_inner();
//! let log = runlog::read(&bytes, "doc.mcap").unwrap();
//! assert!(log.complete);
//! assert_eq!(log.channels["rths/r/ground/accel"].messages[0]["ag"], 0.25);
//! ```

pub mod analysis;
pub mod reader;
pub mod writer;

use std::{
    path::{Path, PathBuf},
    time::Duration,
};

use rths_messages::{Body, Envelope};

pub use reader::{Channel, RunLog, read};

/// One logged message: the sample's header and body fields.
pub type Message = serde_json::Map<String, serde_json::Value>;
pub use writer::RunLogWriter;

/// The run-log format's version: bump on any change of the channels, the
/// message fields or their meaning (2: the topics of each physical
/// substructure, `plant/measurement/1`; a response's `fd` per substructure).
pub const FORMAT_VERSION: u32 = 2;
const _: () = assert!(FORMAT_VERSION >= 1, "0 is no version");

/// The MCAP profile of a run log, with its version.
pub const PROFILE: &str = "rths-run-log-v2";
/// The profile's prefix: a file with another version is refused, not misread.
pub const PROFILE_PREFIX: &str = "rths-run-log-v";

/// How often the writer's completed data reaches the disk at most.
pub const FLUSH_PERIOD: Duration = Duration::from_secs(1);

/// The run log `stem` ([`stem`]) in `out_dir`.
pub fn path(out_dir: &Path, stem: &str) -> PathBuf {
    out_dir.join(format!("{stem}.mcap"))
}

/// The name of the files (log, summary) of logger node `logger` of run
/// `run`: `<run>` for the node named `logger` (a run's one logger, or the
/// coordinating site's), `<run>.<logger>` for another (one per site).
pub fn stem(run: &str, logger: &str) -> String {
    if logger == "logger" {
        run.to_string()
    } else {
        format!("{run}.{logger}")
    }
}

/// The JSON object logged for a sample: header fields, then body fields.
pub fn to_json(env: &Envelope) -> Message {
    let mut m = Message::new();
    let h = &env.header;
    m.insert("k".into(), h.k.into());
    m.insert("t".into(), h.t.into());
    m.insert("seq".into(), h.seq.into());
    m.insert("wall_ns".into(), h.wall_ns.into());
    m.insert("publisher".into(), h.publisher.clone().into());
    let body = match &env.body {
        Body::Ground(b) => serde_json::to_value(b),
        Body::Desired(b) => serde_json::to_value(b),
        Body::Command(b) => serde_json::to_value(b),
        Body::Measurement(b) => serde_json::to_value(b),
        Body::DamperCommand(b) => serde_json::to_value(b),
        Body::Response(b) => serde_json::to_value(b),
        Body::Status(b) => serde_json::to_value(b),
        Body::Control(b) => serde_json::to_value(b),
        Body::WanMotion(b) => serde_json::to_value(b),
        Body::WanCommand(b) => serde_json::to_value(b),
        Body::WanMeasurement(b) => serde_json::to_value(b),
        Body::CouplingState(b) => serde_json::to_value(b),
    };
    if let Ok(serde_json::Value::Object(o)) = body {
        m.extend(o);
    }
    m
}
