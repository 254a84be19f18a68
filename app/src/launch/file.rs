//! The launch file's schema: every key with its default.

use std::collections::BTreeMap;

use rths_messages::Mode;
use serde::Deserialize;

/// A launch file. Besides the keys below it may hold tables that configure
/// a plant backend for every plant node that uses it (`[target]` of the
/// `udp` backend): [`LaunchFile::tables`].
#[derive(Debug, Clone, Deserialize)]
pub struct LaunchFile {
    pub name: String,
    /// Model file, relative to the launch file.
    pub model: String,
    pub mode: ModeName,
    pub duration_s: Option<f64>,
    /// Output folder for the MCAP log and run summary, relative to the launch file.
    pub out_dir: String,
    #[serde(default = "default_startup")]
    pub startup_timeout_s: f64,
    /// Lockstep: a node waiting longer than this for an input aborts the run.
    #[serde(default = "default_watchdog")]
    pub input_timeout_s: f64,
    /// Realtime: a loop node whose step ends this long after its deadline
    /// stops the run [s]. The host cannot hold the rate then: the loop no
    /// longer runs at the record's time scale, and catching up step after
    /// step at its priority it would keep its process's other threads
    /// (Zenoh's, the heartbeats) from the CPU.
    #[serde(default = "default_max_lag")]
    pub max_lag_s: f64,
    /// Realtime: an input older than this many steps is stale.
    #[serde(default = "default_max_age")]
    pub max_age_steps: u64,
    /// Lockstep: how far the ground-motion player may run ahead of the loop.
    #[serde(default = "default_window")]
    pub ground_window: u64,
    /// Busy-wait this long before blocking on an input or a tick [µs]
    /// (waking from idle costs ~100 µs on a VM; spinning avoids it).
    #[serde(default = "default_spin")]
    pub spin_us: u64,
    /// Realtime: the actuator leads the desired motion by the loop's measured
    /// network and processing delay ([`rths_models::tracking::Lead`]). Off by
    /// default: it suits a steady delay; on a link with bursts (TCP
    /// retransmissions) the extrapolated bursts can trip the velocity limit.
    #[serde(default)]
    pub lead_loop_delay: bool,
    /// Realtime: the SCHED_FIFO priority (1–99) of the loop's thread (a
    /// process's executive, or a node's own; not the logger's), so a tick is
    /// never kept waiting behind an ordinary thread; the loop then sleeps to
    /// each tick without spinning (`spin_us` is not used). 0: the normal scheduler.
    #[serde(default)]
    pub realtime_priority: u8,
    /// Realtime, with `realtime_priority`: the SCHED_FIFO priority of the
    /// node processes' other threads (Zenoh's, the status heartbeats).
    /// Absent: one below `realtime_priority`, so a sample arriving while a
    /// process runs its tick is received after that tick's steps, not in
    /// the middle of them.
    pub network_priority: Option<u8>,
    /// Realtime: the loop nodes of one process run their steps on one
    /// thread, each tick in dataflow order (the process's cyclic executive), so inside
    /// a process a node always reads this step's sample. `false`: each
    /// sleeps to the tick on its own thread, and the newest sample wins
    /// there too.
    #[serde(default = "default_true")]
    pub ordered_ticks: bool,
    /// A model file standing for the shake table of the same case (the
    /// full model run in-process, relative to the launch file): the
    /// coordinator compares the RTHS run with it on the run's own ground
    /// motion, by the seed's criteria, and writes an HTML report beside the
    /// log. Absent: no such comparison.
    pub shake_table: Option<String>,
    /// The window of that comparison [s] (the seed's El Centro strong
    /// motion: 2–5 s); absent: the whole run.
    pub shake_table_window_s: Option<[f64; 2]>,
    pub sites: BTreeMap<String, Site>,
    pub nodes: Vec<NodeEntry>,
    /// Mutual TLS and access control for multi-site runs (absent: plain links).
    pub security: Option<Security>,
    /// The emulated link between the sites when every site runs on this
    /// host (`rths launch` without `--site`): `rths relay` in front of the
    /// site with `via`. Absent: the sites connect directly.
    pub link: Option<Link>,
    /// The live view the logger serves (absent: on, at its defaults).
    #[serde(default)]
    pub live: Live,
    /// Every other key: the tables of plant backends (their sections,
    /// which the registry's backends name and check).
    #[serde(flatten)]
    pub tables: BTreeMap<String, toml::Value>,
}

/// `[link]`: the impairments of `rths relay` ([`LaunchFile::link`]), each
/// way. The mean round trip is 2 · `delay_ms` + `jitter_ms`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// One-way delay added to every chunk [ms].
    #[serde(default)]
    pub delay_ms: f64,
    /// Uniform extra one-way delay in [0, jitter_ms] [ms].
    #[serde(default)]
    pub jitter_ms: f64,
    /// Fraction of chunks lost each way (TCP: retransmitted after `rto_ms`).
    #[serde(default)]
    pub loss: f64,
    /// The extra delay of a lost chunk [ms].
    #[serde(default = "default_rto_ms")]
    pub rto_ms: f64,
    /// Seed of the impairments' random draws.
    #[serde(default = "default_seed")]
    pub seed: u64,
}

/// `[live]`: the read-only Foxglove WebSocket server of the run's logger
/// (the one named `logger`), which publishes every topic decimated to
/// `rate_hz` and every status as it comes.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Live {
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// `host:port` to listen on (Foxglove's default; port 0: any free one).
    #[serde(default = "default_live_addr")]
    pub addr: String,
    /// Rate of each topic [Hz].
    #[serde(default = "default_live_rate")]
    pub rate_hz: f64,
    /// PEM certificate and PKCS#8 key, relative to the launch file: the
    /// view serves `wss://` only.
    pub cert: Option<String>,
    pub key: Option<String>,
}

impl Live {
    /// A listening address: `IP:port`.
    pub fn parse_addr(addr: &str) -> Result<std::net::SocketAddr, String> {
        addr.parse()
            .map_err(|_| "expected host:port with an IP address (127.0.0.1:8765)".into())
    }
}

impl Default for Live {
    fn default() -> Self {
        Self {
            enabled: true,
            addr: default_live_addr(),
            rate_hz: default_live_rate(),
            cert: None,
            key: None,
        }
    }
}

fn default_live_addr() -> String {
    "127.0.0.1:8765".into()
}

fn default_live_rate() -> f64 {
    100.0
}

fn default_rto_ms() -> f64 {
    200.0
}

fn default_seed() -> u64 {
    1
}

/// `[security]`: every link is `tls/` with mutual authentication against one
/// root CA, and (with `acl`) each process may publish only its own nodes'
/// topics, so only the actuator commands the plant and only the plant
/// measures.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Security {
    /// Root CA certificate (PEM), relative to the launch file.
    pub ca: String,
    /// Folder with `<name>.pem` and `<name>.key` for every process (its
    /// [`super::Launch::process_name`]: `numerical`, or `actuator+plant` for nodes
    /// sharing an endpoint) and for `launcher-<site>`; the certificate's
    /// common name must be that name (the ACL's subject) and its subject
    /// alternative names the host.
    pub certs: String,
    #[serde(default = "default_true")]
    pub acl: bool,
}

fn default_true() -> bool {
    true
}

fn default_startup() -> f64 {
    30.0
}
fn default_watchdog() -> f64 {
    5.0
}
fn default_max_lag() -> f64 {
    0.5
}
fn default_max_age() -> u64 {
    2
}
fn default_window() -> u64 {
    64
}
fn default_spin() -> u64 {
    50
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModeName {
    Lockstep,
    Realtime,
}

impl From<ModeName> for Mode {
    fn from(m: ModeName) -> Mode {
        match m {
            ModeName::Lockstep => Mode::Lockstep,
            ModeName::Realtime => Mode::Realtime,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Site {
    /// Zenoh endpoint the site's launcher listens on.
    pub launcher: String,
    #[serde(default)]
    pub coordinator: bool,
    /// The host at which this site reaches every other site's endpoints (same
    /// protocol and ports): a relay, NAT or tunnel on the path, such as
    /// `rths relay`. A site with `via` opens every cross-site connection; the
    /// other sites only accept them, so all cross-site traffic takes that path.
    pub via: Option<String>,
}

/// A node of the graph, `[[nodes]]`. Besides the keys below it may hold
/// its plant backend's table (`[nodes.target]`), which wins over the
/// launch file's shared one: [`NodeEntry::tables`].
#[derive(Debug, Clone, Deserialize)]
pub struct NodeEntry {
    /// Unique in the file: its status, its process's and its log's name.
    pub name: String,
    /// Its node kind; its name when absent (`numerical`, `plant`, …).
    pub kind: Option<String>,
    pub site: String,
    /// Zenoh endpoint this node's process listens on; every other process
    /// connects to it. Nodes with the same endpoint are one process.
    pub listen: String,
    /// The physical substructure (1-based, the model's `[[substructures]]`
    /// after the first) an actuator or plant node serves; 1 when absent.
    pub substructure: Option<usize>,
    /// Plant backend (`sim`, `udp`, or one registered by the build); `sim`
    /// when absent.
    pub backend: Option<String>,
    /// Realtime: the CPU the process's threads run on (its loop nodes,
    /// Zenoh's threads; not the logger). A process's nodes then hand each
    /// tick to one another on one core instead of waking a thread on the
    /// other, which on a VM waits for the host to run that vCPU. Nodes of one
    /// process give the same CPU or none.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Topics the node uses under other names: `"its topic" = "the topic
    /// it uses instead"` (a node of one's own between two others).
    #[serde(default)]
    pub remap: BTreeMap<String, String>,
    /// Every other key: its backend's table.
    #[serde(flatten)]
    pub tables: BTreeMap<String, toml::Value>,
}

impl NodeEntry {
    /// The node's kind: `kind`, else its name.
    pub fn kind(&self) -> &str {
        self.kind.as_deref().unwrap_or(&self.name)
    }

    /// Whether it runs the run's steps (paced in realtime, on its
    /// process's executive), unlike the logger.
    pub fn is_loop(&self) -> bool {
        self.kind() != LOGGER
    }
}

/// The kind of the run's recorder (`nodes/runtime`'s logger).
pub const LOGGER: &str = "logger";
