//! Launch files (`launch/*.toml`): which nodes run, on which site, with which
//! Zenoh endpoints, in which mode. Both `rths launch` and every node read the
//! same file, so it is the one source of truth of a deployment.
//!
//! ```toml
//! name = "all-simulated"
//! model = "../configs/models/rths-sa.toml"   # relative to this file
//! mode = "lockstep"                          # or "realtime"
//! duration_s = 10.0                          # absent: the whole record
//! out_dir = "../out"                         # MCAP log and run summary
//!
//! [sites.local]
//! launcher = "tcp/127.0.0.1:47400"           # the site launcher's endpoint
//! coordinator = true                          # this site starts the run
//!
//! [[nodes]]
//! name = "numerical"
//! site = "local"
//! listen = "tcp/127.0.0.1:47402"
//! ```
//!
//! Multi-site files add `via = "HOST"` to a site reached through a relay or
//! NAT, and a `[security]` table (`ca`, `certs`, `acl`) for mutual TLS and
//! access control.
//!
//! A process is the nodes that list the same `listen` endpoint: they run as
//! threads of one process sharing its Zenoh session, so the samples between
//! them never leave it (`launch/all-simulated-by-site.toml`: one process per
//! site). By default each node has its own endpoint and its own process.

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
};

use rths_messages::Mode;
use serde::Deserialize;

/// The six node kinds of the graph.
pub const NODE_NAMES: [&str; 6] = [
    "ground-motion",
    "numerical",
    "actuator",
    "damper",
    "plant",
    "logger",
];

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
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
    /// (SPEC §8: waking from idle costs ~100 µs; spinning avoids it).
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
    /// thread, each tick in dataflow order ([`crate::executive`]), so inside
    /// a process a node always reads this step's sample. `false`: each
    /// sleeps to the tick on its own thread, and the newest sample wins
    /// there too.
    #[serde(default = "default_true")]
    pub ordered_ticks: bool,
    pub sites: BTreeMap<String, Site>,
    pub nodes: Vec<NodeEntry>,
    /// Mutual TLS and access control for multi-site runs (absent: plain links).
    pub security: Option<Security>,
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
    /// [`Launch::process_name`]: `numerical`, or `actuator+plant` for nodes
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

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeEntry {
    pub name: String,
    pub site: String,
    /// Zenoh endpoint this node's process listens on; every other process
    /// connects to it. Nodes with the same endpoint are one process.
    pub listen: String,
    /// Plant backend: `sim` (default).
    pub backend: Option<String>,
    /// Realtime: the CPU the process's threads run on (its loop nodes,
    /// Zenoh's threads; not the logger). A process's nodes then hand each
    /// tick to one another on one core instead of waking a thread on the
    /// other, which on a VM waits for the host to run that vCPU. Nodes of one
    /// process give the same CPU or none.
    #[serde(default)]
    pub cpu: Option<usize>,
}

/// The name of a process (its nodes, as [`Launch::processes`] gives them):
/// its nodes in file order joined by `+` (`actuator+plant`), or the node's
/// own name. Its log file and, with `[security]`, its certificate are named
/// so.
pub fn process_label(nodes: &[&NodeEntry]) -> String {
    let names: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
    names.join("+")
}

/// A launch file with its location (for relative paths).
#[derive(Debug, Clone)]
pub struct Launch {
    pub path: PathBuf,
    pub file: LaunchFile,
}

/// A launch-file problem, naming the file and field.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct LaunchError {
    pub file: String,
    pub message: String,
}

impl Launch {
    pub fn load(path: &Path) -> Result<Self, LaunchError> {
        let file_name = path.display().to_string();
        let err = |message: String| LaunchError {
            file: file_name.clone(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let file: LaunchFile =
            toml::from_str(&text).map_err(|e| err(e.to_string().trim_end().to_string()))?;
        let l = Launch {
            path: path.to_path_buf(),
            file,
        };
        l.validate().map_err(err)?;
        Ok(l)
    }

    fn validate(&self) -> Result<(), String> {
        let f = &self.file;
        let coordinators = f.sites.values().filter(|s| s.coordinator).count();
        if coordinators != 1 {
            return Err(format!(
                "sites: exactly one site must have coordinator = true, found {coordinators}"
            ));
        }
        for name in NODE_NAMES {
            let n = f.nodes.iter().filter(|n| n.name == name).count();
            if n != 1 {
                return Err(format!(
                    "nodes: the graph needs exactly one {name:?} node, found {n}"
                ));
            }
        }
        for (name, site) in &f.sites {
            check_endpoint(&format!("sites.{name}.launcher"), &site.launcher)?;
        }
        for (i, n) in f.nodes.iter().enumerate() {
            if !NODE_NAMES.contains(&n.name.as_str()) {
                return Err(format!(
                    "nodes[{i}].name: unknown node {:?}; expected one of {NODE_NAMES:?}",
                    n.name
                ));
            }
            if !f.sites.contains_key(&n.site) {
                return Err(format!("nodes[{i}].site: no site {:?} in [sites]", n.site));
            }
            check_endpoint(&format!("nodes[{i}].listen"), &n.listen)?;
            if let Some(b) = &n.backend
                && b != "sim"
            {
                return Err(format!(
                    "nodes[{i}].backend: unknown backend {b:?}; expected \"sim\""
                ));
            }
        }
        for (i, n) in f.nodes.iter().enumerate() {
            if let Some(c) = n.cpu {
                if c >= libc::CPU_SETSIZE as usize {
                    return Err(format!(
                        "nodes[{i}].cpu: a CPU number below {}, got {c}",
                        libc::CPU_SETSIZE
                    ));
                }
                if let Some((other, oc)) = f.nodes[..i]
                    .iter()
                    .filter(|m| m.listen == n.listen)
                    .find_map(|m| m.cpu.filter(|oc| *oc != c).map(|oc| (m, oc)))
                {
                    return Err(format!(
                        "nodes[{i}].cpu: {c} differs from {}'s {oc} in the same process; its nodes give one CPU",
                        other.name
                    ));
                }
            }
            if let Some(first) = f.nodes[..i].iter().find(|m| m.listen == n.listen)
                && first.site != n.site
            {
                return Err(format!(
                    "nodes[{i}].listen: {:?} is {}'s endpoint on site {:?}; nodes that share an endpoint are one process, on one site",
                    n.listen, first.name, first.site
                ));
            }
            if let Some((s, _)) = f.sites.iter().find(|(_, s)| s.launcher == n.listen) {
                return Err(format!(
                    "nodes[{i}].listen: {:?} is site {s:?}'s launcher endpoint",
                    n.listen
                ));
            }
        }
        if f.sites.len() > 1
            && let Some((what, e)) = self
                .all_endpoints()
                .into_iter()
                .find(|(_, e)| e.starts_with("unixsock-stream/"))
        {
            return Err(format!(
                "sites: {e:?} (site {what}) is a Unix socket, which reaches only its own host; a launch file of several sites needs tcp/, udp/ or tls/ endpoints"
            ));
        }
        if f.security.is_some() {
            for (what, e) in self.all_endpoints() {
                if !e.starts_with("tls/") {
                    return Err(format!(
                        "security: every endpoint must be tls/ when [security] is set; {e:?} (site {what}) is not"
                    ));
                }
            }
        }
        for (name, site) in &f.sites {
            if let Some(v) = &site.via
                && (v.is_empty() || v.contains('/'))
            {
                return Err(format!(
                    "sites.{name}.via: {v:?} is not a host such as 127.0.0.1 (the ports stay the endpoints' own)"
                ));
            }
        }
        if let Some(d) = f.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            return Err(format!("duration_s: must be a positive time in s, got {d}"));
        }
        if f.realtime_priority > 99 {
            return Err(format!(
                "realtime_priority: a SCHED_FIFO priority is 1–99 (0: off), got {}",
                f.realtime_priority
            ));
        }
        if let Some(p) = f.network_priority
            && !(1..=f.realtime_priority).contains(&p)
        {
            return Err(format!(
                "network_priority: a SCHED_FIFO priority from 1 to realtime_priority ({}), got {p}",
                f.realtime_priority
            ));
        }
        for (field, v) in [
            ("startup_timeout_s", f.startup_timeout_s),
            ("input_timeout_s", f.input_timeout_s),
            ("max_lag_s", f.max_lag_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{field}: must be a positive time in s, got {v}"));
            }
        }
        Ok(())
    }

    pub fn relative(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.path.parent().unwrap_or(Path::new(".")).join(p)
        }
    }

    pub fn model_path(&self) -> PathBuf {
        self.relative(&self.file.model)
    }

    pub fn out_dir(&self) -> PathBuf {
        self.relative(&self.file.out_dir)
    }

    /// The TLS identity of process `name` (a [`Launch::process_name`] or
    /// `launcher-<site>`), when `[security]` is set.
    pub fn identity(&self, name: &str) -> Option<crate::session::Identity> {
        let s = self.file.security.as_ref()?;
        let dir = self.relative(&s.certs);
        Some(crate::session::Identity {
            name: name.to_string(),
            ca: self.relative(&s.ca),
            cert: dir.join(format!("{name}.pem")),
            key: dir.join(format!("{name}.key")),
            acl: s.acl,
            processes: self
                .all_processes()
                .into_iter()
                .map(|p| {
                    let nodes = p.iter().map(|n| n.name.clone()).collect();
                    (process_label(&p), nodes)
                })
                .collect(),
            launchers: self
                .file
                .sites
                .keys()
                .map(|s| format!("launcher-{s}"))
                .collect(),
        })
    }

    pub fn node(&self, name: &str) -> Option<&NodeEntry> {
        self.file.nodes.iter().find(|n| n.name == name)
    }

    /// The SCHED_FIFO priority the loops' threads run at: the launch
    /// file's `realtime_priority`, in realtime mode, when set.
    pub fn fifo_priority(&self) -> Option<u8> {
        let p = self.file.realtime_priority;
        (p > 0 && self.file.mode == ModeName::Realtime).then_some(p)
    }

    /// The SCHED_FIFO priority of the node processes' other threads
    /// (Zenoh's, the heartbeats): `network_priority`, by default one below
    /// the loop's, when the loop runs SCHED_FIFO.
    pub fn network_fifo_priority(&self) -> Option<u8> {
        self.fifo_priority().map(|p| {
            self.file
                .network_priority
                .unwrap_or(p.saturating_sub(1).max(1))
        })
    }

    /// How many SCHED_FIFO loop threads `site` runs in realtime: one per
    /// process that holds loop nodes (its executive), or one per loop node
    /// without `ordered_ticks`; 0 when the loops are not SCHED_FIFO.
    pub fn fifo_loop_threads(&self, site: &str) -> usize {
        if self.fifo_priority().is_none() {
            return 0;
        }
        self.processes(site)
            .iter()
            .map(|p| {
                let loops = p
                    .iter()
                    .filter(|n| crate::executive::LOOP_ORDER.contains(&n.name.as_str()))
                    .count();
                if self.file.ordered_ticks {
                    loops.min(1)
                } else {
                    loops
                }
            })
            .sum()
    }

    /// The processes of `site`, each as its nodes (in file order), in the
    /// order of their first node.
    pub fn processes(&self, site: &str) -> Vec<Vec<&NodeEntry>> {
        let mut procs = self.all_processes();
        procs.retain(|p| p[0].site == site);
        procs
    }

    /// Every process of the deployment, as [`Launch::processes`].
    pub fn all_processes(&self) -> Vec<Vec<&NodeEntry>> {
        let mut procs: Vec<Vec<&NodeEntry>> = Vec::new();
        for n in &self.file.nodes {
            match procs.iter_mut().find(|p| p[0].listen == n.listen) {
                Some(p) => p.push(n),
                None => procs.push(vec![n]),
            }
        }
        procs
    }

    /// The nodes of the process `node` runs in: those that share its listen
    /// endpoint, in file order.
    pub fn process_of(&self, node: &NodeEntry) -> Vec<&NodeEntry> {
        self.file
            .nodes
            .iter()
            .filter(|n| n.listen == node.listen)
            .collect()
    }

    /// The name of the process `node` runs in ([`process_label`]).
    pub fn process_name(&self, node: &NodeEntry) -> String {
        process_label(&self.process_of(node))
    }

    pub fn coordinator_site(&self) -> &str {
        self.file
            .sites
            .iter()
            .find(|(_, s)| s.coordinator)
            .map_or("", |(n, _)| n.as_str())
    }

    /// Every endpoint of the deployment with its site, once each: node
    /// processes' listeners and site launchers.
    pub fn all_endpoints(&self) -> Vec<(&str, &str)> {
        let nodes = self
            .file
            .nodes
            .iter()
            .enumerate()
            .filter(|(i, n)| !self.file.nodes[..*i].iter().any(|m| m.listen == n.listen))
            .map(|(_, n)| (n.site.as_str(), n.listen.as_str()));
        let launchers = self
            .file
            .sites
            .iter()
            .map(|(n, s)| (n.as_str(), s.launcher.as_str()));
        nodes.chain(launchers).collect()
    }

    /// The endpoints a process of `site` listening on `own` connects to. Each
    /// pair of processes is joined by one connection that one side opens: a
    /// site with `via` opens its cross-site ones (to the other sites'
    /// endpoints at its `via` host); otherwise the process whose endpoint
    /// sorts first opens it. Two peers dialling each other at once would make
    /// Zenoh drop one of the two links, and samples in flight with it; with
    /// one link, a relay on the path also sees all of their traffic.
    pub fn connect_endpoints(&self, site: &str, own: &str) -> Vec<String> {
        let via = |s: &str| self.file.sites.get(s).and_then(|s| s.via.as_deref());
        self.all_endpoints()
            .into_iter()
            .filter(|(_, e)| *e != own)
            .filter_map(|(s, e)| match (s == site, via(site), via(s)) {
                (false, Some(host), _) => Some(with_host(e, host)),
                (false, None, Some(_)) => None,
                _ => (e > own).then(|| e.to_string()),
            })
            .collect()
    }
}

/// The link protocols this build of Zenoh carries.
const PROTOCOLS: [&str; 4] = ["tcp", "udp", "tls", "unixsock-stream"];

/// An endpoint `proto/address` of a protocol this build carries; a Unix
/// socket's address is an absolute path (every process of the site resolves
/// it alike) that fits `sockaddr_un` (107 bytes and the NUL).
fn check_endpoint(field: &str, e: &str) -> Result<(), String> {
    let bad = |why: String| {
        Err(format!(
            "{field}: {e:?} {why}; expected a Zenoh endpoint like tcp/127.0.0.1:47401 or unixsock-stream//tmp/rths-site.sock"
        ))
    };
    match e.split_once('/') {
        Some((proto, _)) if !PROTOCOLS.contains(&proto) => {
            bad(format!("has protocol {proto:?}, not one of {PROTOCOLS:?}"))
        }
        Some(("unixsock-stream", path)) if !path.starts_with('/') => {
            bad("is not an absolute socket path".to_string())
        }
        Some(("unixsock-stream", path)) if path.len() > 107 => bad(format!(
            "has a socket path of {} bytes, more than a Unix socket's 107",
            path.len()
        )),
        Some((_, address)) if !address.is_empty() => Ok(()),
        _ => bad("is not protocol/address".to_string()),
    }
}

/// `proto/host:port[#opts]` with another host.
fn with_host(endpoint: &str, host: &str) -> String {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return endpoint.to_string();
    };
    match rest.rfind(':') {
        Some(i) => format!("{proto}/{host}{}", &rest[i..]),
        None => endpoint.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_site(via: &str) -> Launch {
        let text = format!(
            r#"
name = "t"
model = "m.toml"
mode = "lockstep"
out_dir = "out"
[sites.num]
launcher = "udp/10.0.0.1:100"
coordinator = true
[sites.phy]
launcher = "udp/10.0.0.2:200"
{via}
[[nodes]]
name = "ground-motion"
site = "num"
listen = "udp/10.0.0.1:101"
[[nodes]]
name = "numerical"
site = "num"
listen = "udp/10.0.0.1:102"
[[nodes]]
name = "damper"
site = "num"
listen = "udp/10.0.0.1:103"
[[nodes]]
name = "logger"
site = "num"
listen = "udp/10.0.0.1:104"
[[nodes]]
name = "actuator"
site = "phy"
listen = "udp/10.0.0.2:201"
[[nodes]]
name = "plant"
site = "phy"
listen = "udp/10.0.0.2:202"
"#
        );
        let file: LaunchFile = toml::from_str(&text).unwrap();
        let l = Launch {
            path: PathBuf::from("t.toml"),
            file,
        };
        l.validate().unwrap();
        l
    }

    #[test]
    fn a_site_runs_one_fifo_loop_per_process_with_loop_nodes_or_per_node_unordered() {
        let mut l = two_site("");
        assert_eq!(l.fifo_loop_threads("num"), 0, "lockstep");
        l.file.mode = ModeName::Realtime;
        assert_eq!(l.fifo_loop_threads("num"), 0, "not SCHED_FIFO");
        l.file.realtime_priority = 50;
        // One process per node: ground-motion, numerical, damper (not the
        // logger); actuator, plant.
        assert_eq!(l.fifo_loop_threads("num"), 3);
        assert_eq!(l.fifo_loop_threads("phy"), 2);
        // The numerical site's nodes in one process: its executive.
        for n in l.file.nodes.iter_mut().filter(|n| n.site == "num") {
            n.listen = "udp/10.0.0.1:101".into();
        }
        assert_eq!(l.fifo_loop_threads("num"), 1);
        l.file.ordered_ticks = false;
        assert_eq!(
            l.fifo_loop_threads("num"),
            3,
            "each node paces its own thread"
        );
    }

    #[test]
    fn without_via_each_pair_is_connected_once() {
        let l = two_site("");
        let ends: Vec<String> = l
            .all_endpoints()
            .iter()
            .map(|(_, e)| e.to_string())
            .collect();
        let mut pairs = std::collections::BTreeSet::new();
        for (site, own) in l.all_endpoints() {
            for e in l.connect_endpoints(site, own) {
                assert!(ends.contains(&e), "{e}");
                assert!(pairs.insert((own.to_string(), e.clone())));
                assert!(
                    !pairs.contains(&(e, own.to_string())),
                    "a pair dials both ways"
                );
            }
        }
        assert_eq!(
            pairs.len(),
            8 * 7 / 2,
            "every pair of the 8 processes, once"
        );
    }

    #[test]
    fn via_routes_one_sites_cross_site_connections_and_the_other_site_waits() {
        let l = two_site("via = \"127.0.0.1\"");
        let mut c = l.connect_endpoints("phy", "udp/10.0.0.2:200");
        c.sort();
        assert_eq!(
            c,
            [
                "udp/10.0.0.2:201",
                "udp/10.0.0.2:202",
                "udp/127.0.0.1:100",
                "udp/127.0.0.1:101",
                "udp/127.0.0.1:102",
                "udp/127.0.0.1:103",
                "udp/127.0.0.1:104",
            ]
        );
        // The numerical site reaches only its own processes.
        let c = l.connect_endpoints("num", "udp/10.0.0.1:100");
        assert_eq!(c.len(), 4);
        assert!(l.connect_endpoints("num", "udp/10.0.0.1:104").is_empty());
        assert!(c.iter().all(|e| e.starts_with("udp/10.0.0.1:")));
    }

    #[test]
    fn nodes_sharing_an_endpoint_are_one_process_connected_once() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/all-simulated-by-site.toml");
        let l = Launch::load(&path).unwrap();
        let procs: Vec<Vec<&str>> = l
            .processes("local")
            .iter()
            .map(|p| p.iter().map(|n| n.name.as_str()).collect())
            .collect();
        assert_eq!(
            procs,
            [
                vec!["ground-motion", "numerical", "damper", "logger"],
                vec!["actuator", "plant"]
            ]
        );
        // The launcher and two node processes: three endpoints, three links.
        let ends = l.all_endpoints();
        assert_eq!(ends.len(), 3, "{ends:?}");
        let links: usize = ends
            .iter()
            .map(|(site, own)| l.connect_endpoints(site, own).len())
            .sum();
        assert_eq!(links, 3);
    }

    #[test]
    fn endpoints_name_a_protocol_of_this_build_and_unix_sockets_an_absolute_path() {
        for e in [
            "tcp/127.0.0.1:47401",
            "udp/10.0.0.1:100",
            "tls/host.lab:7447",
            "unixsock-stream//tmp/rths.sock",
        ] {
            assert_eq!(check_endpoint("f", e), Ok(()), "{e}");
        }
        let long = format!("unixsock-stream//{}", "s".repeat(107));
        for (e, why) in [
            ("47401", "is not protocol/address"),
            ("tcp/", "is not protocol/address"),
            ("quic/127.0.0.1:1", "has protocol \"quic\""),
            ("unixsock-stream/rths.sock", "not an absolute socket path"),
            (long.as_str(), "socket path of 108 bytes"),
        ] {
            let err = check_endpoint("nodes[2].listen", e).unwrap_err();
            assert!(
                err.starts_with("nodes[2].listen: ") && err.contains(why),
                "{err}"
            );
        }
    }

    #[test]
    fn a_unix_socket_in_a_file_of_several_sites_is_refused() {
        let l = two_site("");
        let mut file = l.file.clone();
        file.nodes[4].listen = "unixsock-stream//tmp/phy.sock".to_string();
        let e = Launch { file, ..l }.validate().unwrap_err();
        assert!(
            e.starts_with("sites: \"unixsock-stream//tmp/phy.sock\" (site phy)"),
            "{e}"
        );
    }

    #[test]
    fn a_via_that_is_not_a_host_is_refused() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/two-site.toml"),
        )
        .unwrap()
        .replace(
            "launcher = \"tcp/10.77.0.2:47500\"",
            "launcher = \"tcp/10.77.0.2:47500\"\nvia = \"tcp/127.0.0.1\"",
        );
        let l = Launch {
            path: PathBuf::from("two-site.toml"),
            file: toml::from_str(&text).unwrap(),
        };
        let e = l.validate().unwrap_err();
        assert!(e.contains("sites.physical.via"), "{e}");
    }
}
