//! Node kinds and plant backends as data: each is a value its own crate
//! defines ([`Kind`], [`Backend`]), and a [`Registry`] lists them. A graph
//! is built from node specifications ([`NodeSpec`], a launch file's
//! `[[nodes]]`) against a registry.

use std::collections::BTreeMap;

use anyhow::Result;
use rths_app::{Launch, bad_input};
use rths_messages::Mode;
use rths_models::{
    config::{ModelFile, Substructure},
    plant::{PlantBackend, SimPlant},
    structure::Structure,
};

use crate::{node::DynNode, ports::Ports};

/// The kind of the run's recorder, which the runtime provides: it records
/// whatever the graph publishes and is no part of the graph.
pub use rths_app::launch::LOGGER;

/// One node of a graph as a launch file lists it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NodeSpec {
    /// Unique in the graph: its status key, its process's name.
    pub name: String,
    /// A [`Kind::name`] of the registry (or [`LOGGER`]).
    pub kind: String,
    /// The physical substructure (1-based) a per-substructure kind serves.
    pub substructure: Option<usize>,
    /// A plant's backend ([`Backend::name`]); `sim` when absent.
    pub backend: Option<String>,
    /// The backend's table of this node's entry (its [`Backend::section`]),
    /// or the launch file's shared one.
    pub backend_section: Option<toml::Value>,
    /// The kind's own table ([`Kind::section`]) of this node's entry, or
    /// the launch file's shared one.
    pub options: Option<toml::Value>,
    /// Topics the node uses under other names: its default topic → the
    /// topic it reads or publishes instead.
    pub remap: BTreeMap<String, String>,
    /// Where it is described, for messages (`nodes[3]`).
    pub field: String,
}

/// A node kind: its name and how it builds a node, declaring the node's
/// stages and ports as it does.
pub struct Kind {
    pub name: &'static str,
    /// One line for `rths node --help` and the docs.
    pub about: &'static str,
    /// One node per physical substructure (`substructure = i` in the
    /// launch file; the first when absent), rather than one per graph.
    pub per_substructure: bool,
    /// The table of options it takes (`coupling` for the WAN coupling's
    /// kinds): the node entry's `[nodes.<section>]`, else the launch file's
    /// top-level one ([`NodeSpec::options`]); `None`: it takes none.
    pub section: Option<&'static str>,
    /// Builds the node of `setup.node`, declaring its ports on `ports`.
    /// Bad configuration is an error naming the file and field; nothing
    /// outside the process is touched ([`crate::Node::prepare`] does that).
    pub build: fn(&Setup, &mut Ports) -> Result<Box<dyn DynNode>>,
}

impl std::fmt::Debug for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Kind").field("name", &self.name).finish()
    }
}

/// What every node of a graph is built with besides its spec.
pub struct Context<'a> {
    pub model: &'a ModelFile,
    pub structure: &'a Structure,
    /// The model file, for messages.
    pub source: &'a str,
    /// The launch file's mode (how a backend answers: stepped or
    /// free-running), known before the start.
    pub mode: Mode,
    /// Realtime: the input age beyond which a sample is stale [steps].
    pub max_age_steps: u64,
    /// The run's ground acceleration at the run's rate [m/s²], loaded on
    /// demand (only the ground-motion player needs it).
    pub record: &'a dyn Fn() -> Result<Vec<f64>>,
}

/// What a node kind builds its node from: its spec, the registry's
/// backends, and what every node of the graph is built with (the model,
/// the mode, the record: [`Context`], which it derefs to).
pub struct Setup<'a> {
    pub node: &'a NodeSpec,
    pub backends: &'a [&'static Backend],
    pub(crate) context: &'a Context<'a>,
}

impl<'a> std::ops::Deref for Setup<'a> {
    type Target = Context<'a>;
    fn deref(&self) -> &Context<'a> {
        self.context
    }
}

impl<'a> Setup<'a> {
    /// The substructure the node serves: its spec's, which the model must
    /// have.
    pub fn substructure(&self) -> Result<Substructure<'a>> {
        let i = self.node.substructure.unwrap_or(1);
        let all = self.context.model.substructures();
        let n = all.len();
        all.into_iter().nth(i.wrapping_sub(1)).ok_or_else(|| {
            bad_input(format!(
                "{}.substructure: {i}, but the model {} has {n} physical substructure{} (1{})",
                self.node.field,
                self.source,
                if n == 1 { "" } else { "s" },
                if n > 1 {
                    format!("–{n}")
                } else {
                    String::new()
                }
            ))
        })
    }

    /// The backend the node's spec names (`sim` when absent).
    pub fn backend(&self) -> Result<&'static Backend> {
        let name = self.node.backend.as_deref().unwrap_or("sim");
        self.backends
            .iter()
            .find(|b| b.name == name)
            .copied()
            .ok_or_else(|| {
                let names: Vec<&str> = self.backends.iter().map(|b| b.name).collect();
                bad_input(format!(
                    "{}.backend: unknown backend {name:?}; expected one of {names:?}",
                    self.node.field
                ))
            })
    }
}

/// A plant backend: what stands behind a plant node, simulated or a lab's
/// hardware, configured by its own table of the node's launch entry.
pub struct Backend {
    pub name: &'static str,
    /// The table that configures it (`target` for `udp`): the node entry's
    /// `[nodes.<section>]`, else the launch file's top-level one; `None`:
    /// it takes none.
    pub section: Option<&'static str>,
    /// Checks its configuration (bad input names the field), without
    /// opening anything.
    pub check: fn(&BackendConfig) -> Result<()>,
    /// Opens it (sockets, hardware) at the node's prepare; `sim` is the
    /// model's simulated plant of the substructure, which a simulated
    /// backend runs.
    pub open: fn(&BackendConfig, SimPlant) -> Result<Box<dyn PlantBackend>>,
}

impl std::fmt::Debug for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Backend").field("name", &self.name).finish()
    }
}

/// What a backend is configured and opened with.
#[derive(Debug, Clone)]
pub struct BackendConfig {
    /// Its table, if any.
    pub section: Option<toml::Value>,
    /// Where the table is, for messages (`nodes[4].target`).
    pub field: String,
    /// Lockstep: the backend is stepped; realtime: it free-runs.
    pub mode: Mode,
    /// The run's step [s].
    pub dt: f64,
    /// Realtime: the age beyond which a measurement is stale [steps].
    pub max_age_steps: u64,
}

/// The node kinds and plant backends a graph may use.
#[derive(Debug, Clone, Default)]
pub struct Registry {
    kinds: Vec<&'static Kind>,
    backends: Vec<&'static Backend>,
}

impl Registry {
    pub fn new(kinds: &[&'static Kind], backends: &[&'static Backend]) -> Self {
        Self {
            kinds: kinds.to_vec(),
            backends: backends.to_vec(),
        }
    }

    /// This registry with kind `k` too (a kind of one's own: `tests/`).
    pub fn with_kind(mut self, k: &'static Kind) -> Self {
        self.kinds.retain(|o| o.name != k.name);
        self.kinds.push(k);
        self
    }

    /// This registry with backend `b` too.
    pub fn with_backend(mut self, b: &'static Backend) -> Self {
        self.backends.retain(|o| o.name != b.name);
        self.backends.push(b);
        self
    }

    pub fn kind(&self, name: &str) -> Option<&'static Kind> {
        self.kinds.iter().find(|k| k.name == name).copied()
    }

    pub fn kinds(&self) -> &[&'static Kind] {
        &self.kinds
    }

    pub fn backends(&self) -> &[&'static Backend] {
        &self.backends
    }

    /// The node specifications of a launch file's `[[nodes]]`, each plant's
    /// backend table resolved (its own `[nodes.<section>]`, else the
    /// file's); a table no backend of the node takes is an error naming it.
    pub fn specs(&self, launch: &Launch) -> Result<Vec<NodeSpec>> {
        let file = launch.path.display();
        let sections: Vec<&str> = self
            .backends
            .iter()
            .filter_map(|b| b.section)
            .chain(self.kinds.iter().filter_map(|k| k.section))
            .collect();
        if let Some(k) = launch
            .file
            .tables
            .keys()
            .find(|k| !sections.contains(&k.as_str()))
        {
            return Err(bad_input(format!(
                "{file}: [{k}]: unknown table; the backends' and node kinds' tables are {sections:?}"
            )));
        }
        let shared = |n: &rths_app::launch::NodeEntry, s: &str| {
            n.tables
                .get(s)
                .or_else(|| launch.file.tables.get(s))
                .cloned()
        };
        let mut specs = Vec::new();
        for (i, n) in launch.file.nodes.iter().enumerate() {
            let field = format!("{file}: nodes[{i}]");
            let section = match n.backend.as_deref() {
                Some(b) => self
                    .backends
                    .iter()
                    .find(|x| x.name == b)
                    .and_then(|x| x.section),
                None => None,
            };
            let own = self.kind(n.kind()).and_then(|k| k.section);
            if let Some(k) = n
                .tables
                .keys()
                .find(|k| Some(k.as_str()) != section && Some(k.as_str()) != own)
            {
                let takes: Vec<String> = section
                    .iter()
                    .chain(&own)
                    .map(|s| format!("[nodes.{s}]"))
                    .collect();
                return Err(bad_input(format!(
                    "{field}.{k}: unknown key; {}",
                    if takes.is_empty() {
                        "this node takes no table".to_string()
                    } else {
                        format!("this node takes {}", takes.join(" and "))
                    }
                )));
            }
            specs.push(NodeSpec {
                name: n.name.clone(),
                kind: n.kind().to_string(),
                substructure: n.substructure,
                backend: n.backend.clone(),
                backend_section: section.and_then(|s| shared(n, s)),
                options: own.and_then(|s| shared(n, s)),
                remap: n.remap.clone(),
                field,
            });
        }
        Ok(specs)
    }

    /// Every kind a launch file may name: the registry's and the logger.
    pub fn kind_names(&self) -> Vec<&'static str> {
        self.kinds.iter().map(|k| k.name).chain([LOGGER]).collect()
    }
}
