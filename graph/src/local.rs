//! The in-process executive: a graph's stages run one after the other in
//! the loop's order on the caller's thread, the samples handed over in
//! memory ([`crate::node::Local`]). No middleware, no threads: the
//! simulation the analysis and the fits run, with the very node code the
//! graph's processes run.

use rths_messages::{Payload, Slots};

use crate::{
    build::Graph,
    node::{DynNode, End, Fault, Local, RunInfo},
    ports::{Stage, Topics},
};

/// A node as the in-process executive steps it: a [`DynNode`], or a type
/// of the caller's that dispatches the kinds it knows without a dynamic
/// call (so that the compiler inlines their steps into the loop) and the
/// others as [`DynNode`]s.
pub trait LocalNode {
    fn step(&mut self, stage: Stage, io: &mut Local<'_>) -> Result<(), Fault>;
    fn finish(&mut self, end: &End) -> Option<String>;
}

impl LocalNode for Box<dyn DynNode> {
    #[inline]
    fn step(&mut self, stage: Stage, io: &mut Local<'_>) -> Result<(), Fault> {
        self.step_local(stage, io)
    }

    fn finish(&mut self, end: &End) -> Option<String> {
        DynNode::finish(&mut **self, end)
    }
}

/// A graph stepped in-process.
pub struct InProcess<N: LocalNode = Box<dyn DynNode>> {
    names: Vec<String>,
    nodes: Vec<N>,
    order: Vec<(usize, Stage)>,
    topics: Topics,
    run: RunInfo,
    k: u64,
}

impl InProcess {
    /// The graph's nodes, at rest, to run as `run` says.
    pub fn new(graph: Graph, run: RunInfo) -> Self {
        Self::with_nodes(graph, run, |n| n)
    }
}

impl<N: LocalNode> InProcess<N> {
    /// As [`InProcess::new`], each node made an `N` by `wrap`.
    pub fn with_nodes(
        graph: Graph,
        run: RunInfo,
        mut wrap: impl FnMut(Box<dyn DynNode>) -> N,
    ) -> Self {
        let (names, nodes) = graph
            .nodes
            .into_iter()
            .map(|n| (n.spec.name, wrap(n.node)))
            .unzip();
        Self {
            names,
            nodes,
            order: graph.order,
            topics: graph.topics,
            run,
            k: 0,
        }
    }

    /// Runs step k (then k + 1 is next); a fault stops it where it occurs.
    #[inline]
    pub fn step(&mut self) -> Result<(), Fault> {
        let mut io = Local {
            slots: &mut self.topics.slots,
            k: self.k,
            run: &self.run,
        };
        for &(n, stage) in &self.order {
            self.nodes[n].step(stage, &mut io)?;
        }
        self.k += 1;
        Ok(())
    }

    /// The next step to run.
    pub fn k(&self) -> u64 {
        self.k
    }

    pub fn run(&self) -> &RunInfo {
        &self.run
    }

    /// Each topic's newest sample.
    pub fn slots(&self) -> &Slots {
        &self.topics.slots
    }

    /// The slot of `topic`, if the graph has it with payload `T`.
    pub fn slot<T: Payload>(&self, topic: &str) -> Option<usize> {
        self.topics.find::<T>(topic)
    }

    /// Every node's end (its safe state), with its closing words, by name.
    pub fn finish(&mut self, outcome: &Result<(), Fault>) -> Vec<(String, Option<String>)> {
        let end = End {
            run: self.run,
            steps: self.k,
            outcome: outcome.clone().map_err(|f| f.message().to_string()),
        };
        self.names
            .iter()
            .zip(&mut self.nodes)
            .map(|(name, node)| (name.clone(), node.finish(&end)))
            .collect()
    }
}
