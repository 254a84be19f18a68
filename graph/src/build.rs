//! A graph from a node list: each node built by its kind, declaring its
//! ports; then the wiring checked (every input has a publisher of its
//! payload type, every topic one publisher) and the loop's order derived
//! from the declarations alone.

use std::collections::{BTreeMap, BTreeSet};

use anyhow::Result;
use rths_app::bad_input;
use rths_messages::keys;

use crate::{
    kind::{Context, LOGGER, NodeSpec, Registry, Setup},
    node::DynNode,
    ports::{Direction, PortDecl, Ports, Role, Stage, Topics},
};

/// One node of a graph: its spec, its kind's node and its declaration.
pub struct Instance {
    pub spec: NodeSpec,
    pub node: Box<dyn DynNode>,
    /// Its stages' names, in order.
    pub stages: Vec<&'static str>,
    pub ports: Vec<PortDecl>,
}

impl Instance {
    /// The topics it publishes.
    pub fn outputs(&self) -> impl Iterator<Item = &str> {
        self.ports
            .iter()
            .filter(|p| p.direction == Direction::Output)
            .map(|p| p.topic.as_str())
    }
}

/// The graph: its nodes (the logger aside) and the loop's order, every
/// node's stages in an order in which each lag-0 input comes after its
/// publisher's stage and each lag-1 input before it.
pub struct Graph {
    pub nodes: Vec<Instance>,
    /// (node, stage) pairs, the whole loop of one step.
    pub order: Vec<(usize, Stage)>,
    pub topics: Topics,
}

impl Graph {
    /// Builds every node of `specs` but the logger and checks the wiring.
    pub fn build(registry: &Registry, specs: &[NodeSpec], cx: &Context) -> Result<Self> {
        let mut topics = Topics::default();
        let mut nodes: Vec<Instance> = Vec::new();
        for spec in specs.iter().filter(|s| s.kind != LOGGER) {
            if !keys::valid_node_name(&spec.name) {
                return Err(bad_input(format!(
                    "{}.name: {:?} is not 1–64 letters, digits, '-', '_' or '.'",
                    spec.field, spec.name
                )));
            }
            if nodes.iter().any(|n| n.spec.name == spec.name) {
                return Err(bad_input(format!(
                    "{}.name: a second node named {:?}; node names are unique",
                    spec.field, spec.name
                )));
            }
            let kind = registry.kind(&spec.kind).ok_or_else(|| {
                bad_input(format!(
                    "{}.kind: unknown node kind {:?}; expected one of {:?}",
                    spec.field,
                    spec.kind,
                    registry.kind_names()
                ))
            })?;
            if spec.substructure.is_some() && !kind.per_substructure {
                return Err(bad_input(format!(
                    "{}.substructure: a {} node serves the whole graph, not one substructure",
                    spec.field, kind.name
                )));
            }
            let setup = Setup {
                node: spec,
                backends: registry.backends(),
                context: cx,
            };
            let mut ports = Ports::new(&spec.name, &spec.remap, &mut topics);
            let node = (kind.build)(&setup, &mut ports)
                .map_err(|e| e.context(format!("node {} ({})", spec.name, kind.name)))?;
            let (stages, ports) = ports.finish();
            nodes.push(Instance {
                spec: spec.clone(),
                node,
                stages,
                ports,
            });
        }
        check_wiring(&nodes)?;
        let order = loop_order(&nodes)?;
        Ok(Self {
            nodes,
            order,
            topics,
        })
    }

    /// The node named `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.spec.name == name)
    }

    /// Every topic with its publisher's node name.
    pub fn publishers(&self) -> BTreeMap<&str, &str> {
        self.nodes
            .iter()
            .flat_map(|n| n.outputs().map(move |t| (t, n.spec.name.as_str())))
            .collect()
    }
}

/// Every topic has one publisher, and every input a publisher.
fn check_wiring(nodes: &[Instance]) -> Result<()> {
    let mut publisher: BTreeMap<&str, &str> = BTreeMap::new();
    for n in nodes {
        for t in n.outputs() {
            if let Some(other) = publisher.insert(t, &n.spec.name) {
                return Err(bad_input(format!(
                    "{}: node {} publishes {t}, which node {other} publishes too; a topic has one publisher",
                    n.spec.field, n.spec.name
                )));
            }
        }
    }
    for n in nodes {
        for p in n.ports.iter().filter(|p| p.direction == Direction::Input) {
            if !publisher.contains_key(p.topic.as_str()) {
                return Err(bad_input(format!(
                    "{}: node {} ({}) reads {}, which no node of the graph publishes: add the node that does{}, or remap the input ([nodes.remap])",
                    n.spec.field,
                    n.spec.name,
                    n.spec.kind,
                    p.topic,
                    hint(&p.topic)
                )));
            }
        }
    }
    Ok(())
}

/// Which built-in node a missing topic asks for.
fn hint(topic: &str) -> String {
    use keys::topics;
    let of = |base: &str, kind: &str| {
        topics::substructure_of(topic, base)
            .map(|i| format!(" (a {kind} node with substructure = {i})"))
    };
    of("actuator/command", "actuator")
        .or_else(|| of("plant/measurement", "plant"))
        .or_else(|| of("numerical/desired", "numerical").map(|_| " (the numerical node)".into()))
        .or_else(|| of("damper/command", "damper").map(|_| " (the damper node)".into()))
        .or_else(|| match topic {
            topics::GROUND => Some(" (the ground-motion node)".into()),
            topics::RESPONSE => Some(" (the numerical node)".into()),
            _ => None,
        })
        .unwrap_or_default()
}

/// The loop's order: a topological order of the stages under their
/// declarations, the earliest node of the list first among the ready ones
/// (any such order computes the same numbers).
fn loop_order(nodes: &[Instance]) -> Result<Vec<(usize, Stage)>> {
    let publisher: BTreeMap<&str, (usize, Stage)> = nodes
        .iter()
        .enumerate()
        .flat_map(|(i, n)| {
            n.ports
                .iter()
                .filter(|p| p.direction == Direction::Output)
                .map(move |p| (p.topic.as_str(), (i, p.stage)))
        })
        .collect();
    let vertices: Vec<(usize, Stage)> = nodes
        .iter()
        .enumerate()
        .flat_map(|(i, n)| (0..n.stages.len()).map(move |s| (i, Stage(s))))
        .collect();
    let mut edges: BTreeSet<((usize, Stage), (usize, Stage))> = BTreeSet::new();
    for (i, n) in nodes.iter().enumerate() {
        for s in 1..n.stages.len() {
            edges.insert(((i, Stage(s - 1)), (i, Stage(s))));
        }
        for p in n.ports.iter().filter(|p| p.direction == Direction::Input) {
            let Some(&from) = publisher.get(p.topic.as_str()) else {
                continue;
            };
            let to = (i, p.stage);
            match p.role {
                Role::Data { lag: 0 } | Role::Stream => {
                    if from == to {
                        return Err(bad_input(format!(
                            "{}: node {} reads its own {} in the stage that publishes it (lag 0)",
                            n.spec.field, n.spec.name, p.topic
                        )));
                    }
                    edges.insert((from, to));
                }
                Role::Data { .. } if from != to => {
                    edges.insert((to, from));
                }
                _ => {}
            }
        }
    }
    let mut indegree: BTreeMap<(usize, Stage), usize> = vertices.iter().map(|v| (*v, 0)).collect();
    for (_, to) in &edges {
        *indegree.entry(*to).or_default() += 1;
    }
    let mut order = Vec::with_capacity(vertices.len());
    let mut ready: BTreeSet<(usize, Stage)> = indegree
        .iter()
        .filter(|(_, d)| **d == 0)
        .map(|(v, _)| *v)
        .collect();
    while let Some(v) = ready.pop_first() {
        order.push(v);
        for (_, to) in edges.iter().filter(|(from, _)| *from == v) {
            let d = indegree.entry(*to).or_default();
            *d -= 1;
            if *d == 0 {
                ready.insert(*to);
            }
        }
    }
    if order.len() < vertices.len() {
        let stuck: Vec<String> = vertices
            .iter()
            .filter(|v| !order.contains(v))
            .map(|(i, s)| format!("{}.{}", nodes[*i].spec.name, nodes[*i].stages[s.0]))
            .collect();
        return Err(bad_input(format!(
            "nodes: the graph's inputs form a loop within one step through {}: one of them must lag a step",
            stuck.join(", ")
        )));
    }
    Ok(order)
}

#[cfg(test)]
mod tests {
    use rths_messages::{GroundSample, Mode};

    use super::*;
    use crate::{
        DynNode, Fault, Io, Kind, Node, Stage,
        ports::{Input, Output},
    };

    /// A node of one stage: reads `reads` (topic, lag), publishes `writes`.
    struct Probe {
        inputs: Vec<Input<GroundSample>>,
        outputs: Vec<Output<GroundSample>>,
    }

    impl Node for Probe {
        fn step<I: Io + ?Sized>(&mut self, _: Stage, io: &mut I) -> Result<(), Fault> {
            let mut sum = 0.0;
            for i in &mut self.inputs {
                sum += io.read(i)?.ag;
            }
            for o in &self.outputs {
                io.publish(o, GroundSample { ag: sum + 1.0 })?;
            }
            Ok(())
        }
    }

    /// The probe kind: its spec's name says what it reads and writes,
    /// `r:a:0,w:b` reads `a` at lag 0 and writes `b`.
    fn build(setup: &Setup, ports: &mut Ports) -> anyhow::Result<Box<dyn DynNode>> {
        let s = ports.stage("only");
        let (mut inputs, mut outputs) = (Vec::new(), Vec::new());
        for part in setup.node.kind.split(',').skip(1) {
            let f: Vec<&str> = part.split(':').collect();
            match f.as_slice() {
                ["r", t, lag] => {
                    inputs.push(ports.input(s, t, GroundSample::default(), lag.parse()?)?)
                }
                ["w", t] => outputs.push(ports.output(s, t)?),
                _ => anyhow::bail!("bad probe {part}"),
            }
        }
        Ok(Box::new(Probe { inputs, outputs }))
    }

    static PROBE: Kind = Kind {
        name: "probe",
        about: "a test kind",
        per_substructure: false,
        section: None,
        build,
    };

    /// Builds the graph of nodes `(name, ports)`, ports as `r:topic:lag`
    /// and `w:topic` joined by commas.
    fn graph(nodes: &[(&str, &str)]) -> Result<Graph> {
        let model = rths_models::config::ModelFile::from_toml(
            include_str!("../../configs/models/uncontrolled.toml"),
            "uncontrolled.toml",
        )
        .unwrap();
        let structure = rths_models::structure::Structure::mck_eq_3_41();
        let record = || Ok(vec![0.0; 10]);
        let specs: Vec<NodeSpec> = nodes
            .iter()
            .enumerate()
            .map(|(i, (name, ports))| NodeSpec {
                name: name.to_string(),
                kind: format!("probe,{ports}"),
                field: format!("nodes[{i}]"),
                ..NodeSpec::default()
            })
            .collect();
        // The kinds' names are their specs': one registry entry per spec.
        let kinds: Vec<&'static Kind> = specs
            .iter()
            .map(|s| {
                &*Box::leak(Box::new(Kind {
                    name: Box::leak(s.kind.clone().into_boxed_str()),
                    ..PROBE
                }))
            })
            .collect();
        Graph::build(
            &Registry::new(&kinds, &[]),
            &specs,
            &Context {
                model: &model,
                structure: &structure,
                source: "test",
                mode: Mode::Lockstep,
                max_age_steps: 2,
                record: &record,
            },
        )
    }

    fn order(g: &Graph) -> Vec<&str> {
        g.order
            .iter()
            .map(|(i, _)| g.nodes[*i].spec.name.as_str())
            .collect()
    }

    /// The order follows the data: a lag-0 reader after its publisher, a
    /// lag-1 reader before it, whatever the list's order.
    #[test]
    fn the_loop_order_follows_the_declarations() {
        let g = graph(&[
            ("sink", "r:b:0"),
            ("relay", "r:a:0,r:c:1,w:b"),
            ("source", "w:a"),
            ("late", "r:b:0,w:c"),
        ])
        .unwrap();
        let o = order(&g);
        let at = |n: &str| o.iter().position(|x| *x == n).unwrap();
        assert!(at("source") < at("relay"), "{o:?}");
        assert!(
            at("relay") < at("sink") && at("relay") < at("late"),
            "{o:?}"
        );
        assert_eq!(o.len(), 4);
        assert_eq!(g.publishers()["b"], "relay");
    }

    /// Wiring mistakes are bad input naming the node and the topic.
    #[test]
    fn wiring_mistakes_name_the_node_and_the_topic() {
        let err = |nodes: &[(&str, &str)]| {
            let e = graph(nodes).err().expect("an error");
            assert_eq!(rths_app::error::exit_code(&e), 2, "{e:#}");
            format!("{e:#}")
        };
        let e = err(&[("sink", "r:nowhere:0")]);
        assert!(
            e.contains("node sink") && e.contains("reads nowhere, which no node"),
            "{e}"
        );
        let e = err(&[("one", "w:a"), ("two", "w:a")]);
        assert!(
            e.contains("two publishes a, which node one publishes too"),
            "{e}"
        );
        let e = err(&[("x", "r:b:0,w:a"), ("y", "r:a:0,w:b")]);
        assert!(
            e.contains("form a loop within one step") && e.contains("x.only"),
            "{e}"
        );
        let e = err(&[("same", "w:a"), ("same", "w:b")]);
        assert!(e.contains("a second node named \"same\""), "{e}");
        let e = err(&[("bad name/x", "w:a")]);
        assert!(e.contains("nodes[0].name"), "{e}");
        // A lag breaks the loop.
        assert!(graph(&[("x", "r:b:1,w:a"), ("y", "r:a:0,w:b")]).is_ok());
    }
}
