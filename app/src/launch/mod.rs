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
//! Every key, its default and its meaning: `docs/launch-files.md`.
//! Multi-site files add `via = "HOST"` to a site reached through a relay or
//! NAT, and a `[security]` table (`ca`, `certs`, `acl`) for mutual TLS and
//! access control.
//!
//! A process is the nodes that list the same `listen` endpoint: they run as
//! threads of one process sharing its Zenoh session, so the samples between
//! them never leave it (`launch/all-simulated-by-site.toml`: one process per
//! site). By default each node has its own endpoint and its own process.

mod file;
mod topology;
mod validate;

use std::path::{Path, PathBuf};

use rths_messages::RunParams;

pub use file::{LOGGER, LaunchFile, Link, Live, ModeName, NodeEntry, Security, Site};
pub use topology::process_label;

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
    /// Reads and checks a launch file.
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
                let loops = p.iter().filter(|n| n.is_loop()).count();
                if self.file.ordered_ticks {
                    loops.min(1)
                } else {
                    loops
                }
            })
            .sum()
    }

    pub fn coordinator_site(&self) -> &str {
        self.file
            .sites
            .iter()
            .find(|(_, s)| s.coordinator)
            .map_or("", |(n, _)| n.as_str())
    }

    /// What the nodes' own code needs of this file, sent with the start.
    pub fn run_params(&self) -> RunParams {
        RunParams {
            max_age_steps: self.file.max_age_steps,
            ground_window: self.file.ground_window,
            lead_loop_delay: self.file.lead_loop_delay,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A valid two-site file, one process per node; `via` goes into the
    /// physical site's table.
    pub(crate) fn two_site(via: &str) -> Launch {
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
}
