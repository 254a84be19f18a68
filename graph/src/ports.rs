//! What a node declares: its stages and, for each, the topics it reads and
//! publishes ([`Ports`]). The declaration is the node's own, made once when
//! its kind builds it; the graph's wiring, its loop order and every
//! transport's subscriptions follow from it.

use std::{collections::BTreeMap, marker::PhantomData};

use rths_messages::{Payload, Slots, keys};

/// One of a node's stages: the part of its step between two exchanges
/// with the rest of the graph (the numerical node publishes the desired
/// motion, then integrates once the measured force is in). A node's stages
/// run in the order it declared them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Stage(pub(crate) usize);

impl Stage {
    /// Its place among the node's stages (0 first).
    pub fn index(self) -> usize {
        self.0
    }

    /// A node's stage `i` (0 first), for a runtime that runs them in order.
    pub fn nth(i: usize) -> Stage {
        Stage(i)
    }
}

/// How an input is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// At step k, the sample of step k − `lag`: 0, a sample its publisher
    /// makes earlier in the same step; 1, one it makes later (the damper
    /// command the plant applies is the previous step's). Realtime reads
    /// the newest instead.
    Data { lag: u64 },
    /// Every sample, in the order they came (a stream across a long link,
    /// where several can arrive between two steps and each one counts):
    /// each read gives the next one not yet read, and the last one again
    /// when none is left, so a node reads until the sample repeats (its
    /// payload says which step it is). Lockstep and in-process read as
    /// [`Role::Data`] with lag 0: one sample a step.
    Stream,
    /// Flow control only: in lockstep, step k waits for the sample of step
    /// k − `ground_window` (the run's), so that a source never runs more
    /// than that far ahead of its consumers; never waited for in realtime,
    /// and no part of the loop's order.
    Flow,
}

/// Which way a port carries samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Input,
    Output,
}

/// One declared port: what the graph's wiring and a transport need.
#[derive(Debug, Clone, PartialEq)]
pub struct PortDecl {
    /// The topic (after any remapping of the launch file).
    pub topic: String,
    /// The payload type's name ([`Payload::NAME`]).
    pub payload: &'static str,
    pub stage: Stage,
    pub direction: Direction,
    /// Inputs only.
    pub role: Role,
    /// Its index among the node's ports (a transport's handle).
    pub port: usize,
}

/// A typed input ([`Ports::input`]): what the node reads, the initial value
/// until the first sample (the system at rest), then the sample the mode
/// gives ([`crate::Io::read`]).
#[derive(Debug, Clone)]
pub struct Input<T> {
    pub(crate) port: usize,
    pub(crate) slot: usize,
    pub(crate) role: Role,
    /// In-process: the first step that reads the slot (the lag; never
    /// for a flow input), and the lag.
    pub(crate) from: u64,
    pub(crate) lag: u64,
    pub(crate) initial: T,
    /// What a remote transport read last.
    pub(crate) value: T,
    /// The step of the sample read last; `None` while it is the initial value.
    pub(crate) k: Option<u64>,
}

impl<T: Payload> Input<T> {
    /// The step of the sample the last read gave; `None` while it gave the
    /// initial value.
    pub fn k(&self) -> Option<u64> {
        self.k
    }
}

/// A typed output ([`Ports::output`]).
#[derive(Debug, Clone)]
pub struct Output<T> {
    pub(crate) port: usize,
    pub(crate) slot: usize,
    _payload: PhantomData<fn(T)>,
}

/// The topics of a graph and, for the in-process executive, each one's slot
/// among its payload type's ([`Slots`]): shared by the declarations of
/// every node of one graph.
#[derive(Debug, Default)]
pub struct Topics {
    by_name: BTreeMap<String, (&'static str, usize)>,
    pub(crate) slots: Slots,
}

impl Topics {
    /// The slot of `topic`, made on its first declaration; an error when an
    /// earlier one gave it another payload type.
    fn slot<T: Payload>(&mut self, topic: &str) -> Result<usize, String> {
        if let Some((payload, slot)) = self.by_name.get(topic) {
            return if *payload == T::NAME {
                Ok(*slot)
            } else {
                Err(format!(
                    "topic {topic:?} carries {payload}; this port declares {}",
                    T::NAME
                ))
            };
        }
        let slots = T::slots_mut(&mut self.slots);
        slots.push(T::default());
        let slot = slots.len() - 1;
        self.by_name.insert(topic.to_string(), (T::NAME, slot));
        Ok(slot)
    }

    /// The slot of `topic` if it carries `T`.
    pub fn find<T: Payload>(&self, topic: &str) -> Option<usize> {
        self.by_name
            .get(topic)
            .filter(|(p, _)| *p == T::NAME)
            .map(|(_, s)| *s)
    }
}

/// A node's declarer: the builder of a node kind makes its stages and
/// ports here, each port typed by its payload and named by its topic.
pub struct Ports<'g> {
    node: String,
    decls: Vec<PortDecl>,
    stages: Vec<&'static str>,
    remap: &'g BTreeMap<String, String>,
    topics: &'g mut Topics,
}

impl<'g> Ports<'g> {
    pub(crate) fn new(
        node: &str,
        remap: &'g BTreeMap<String, String>,
        topics: &'g mut Topics,
    ) -> Self {
        Self {
            node: node.to_string(),
            decls: Vec::new(),
            stages: Vec::new(),
            remap,
            topics,
        }
    }

    /// A new stage, after those declared before it.
    pub fn stage(&mut self, name: &'static str) -> Stage {
        self.stages.push(name);
        Stage(self.stages.len() - 1)
    }

    /// The topic a port on `topic` uses: the launch file's remapping of it
    /// (`[nodes.remap]`), else itself; checked.
    fn topic(&self, topic: &str) -> anyhow::Result<String> {
        let t = self.remap.get(topic).map_or(topic, String::as_str);
        anyhow::ensure!(
            keys::valid_topic(t),
            "node {}: topic {t:?} is not 1–8 key chunks of letters, digits, '-', '_', '.' joined by '/'",
            self.node
        );
        Ok(t.to_string())
    }

    fn declare<T: Payload>(
        &mut self,
        stage: Stage,
        topic: &str,
        direction: Direction,
        role: Role,
    ) -> anyhow::Result<(usize, usize)> {
        anyhow::ensure!(
            stage.0 < self.stages.len(),
            "node {}: a port of an undeclared stage",
            self.node
        );
        let topic = self.topic(topic)?;
        if let Some(d) = self.decls.iter().find(|d| d.topic == topic) {
            anyhow::bail!(
                "node {}: topic {topic:?} declared twice ({:?} and {direction:?})",
                self.node,
                d.direction
            );
        }
        let slot = self
            .topics
            .slot::<T>(&topic)
            .map_err(|e| anyhow::anyhow!("node {}: {e}", self.node))?;
        let port = self.decls.len();
        self.decls.push(PortDecl {
            topic,
            payload: T::NAME,
            stage,
            direction,
            role,
            port,
        });
        Ok((port, slot))
    }

    /// An input of `stage` on `topic`, reading `initial` until its first
    /// sample; `lag` 0 or 1 ([`Role::Data`]).
    pub fn input<T: Payload>(
        &mut self,
        stage: Stage,
        topic: &str,
        initial: T,
        lag: u64,
    ) -> anyhow::Result<Input<T>> {
        anyhow::ensure!(
            lag <= 1,
            "node {}: an input lags 0 or 1 steps, not {lag}",
            self.node
        );
        self.input_with(stage, topic, initial, Role::Data { lag })
    }

    /// A stream input of `stage` on `topic` ([`Role::Stream`]), reading
    /// `initial` until its first sample.
    pub fn stream<T: Payload>(
        &mut self,
        stage: Stage,
        topic: &str,
        initial: T,
    ) -> anyhow::Result<Input<T>> {
        self.input_with(stage, topic, initial, Role::Stream)
    }

    /// A flow-control input of `stage` on `topic` ([`Role::Flow`]).
    pub fn flow<T: Payload>(&mut self, stage: Stage, topic: &str) -> anyhow::Result<Input<T>> {
        self.input_with(stage, topic, T::default(), Role::Flow)
    }

    fn input_with<T: Payload>(
        &mut self,
        stage: Stage,
        topic: &str,
        initial: T,
        role: Role,
    ) -> anyhow::Result<Input<T>> {
        let (port, slot) = self.declare::<T>(stage, topic, Direction::Input, role)?;
        let (from, lag) = match role {
            Role::Data { lag } => (lag, lag),
            Role::Stream => (0, 0),
            Role::Flow => (u64::MAX, 0),
        };
        Ok(Input {
            port,
            slot,
            role,
            from,
            lag,
            initial,
            value: initial,
            k: None,
        })
    }

    /// An output of `stage` on `topic`.
    pub fn output<T: Payload>(&mut self, stage: Stage, topic: &str) -> anyhow::Result<Output<T>> {
        let (port, slot) =
            self.declare::<T>(stage, topic, Direction::Output, Role::Data { lag: 0 })?;
        Ok(Output {
            port,
            slot,
            _payload: PhantomData,
        })
    }

    /// The declaration: stages and ports.
    pub(crate) fn finish(self) -> (Vec<&'static str>, Vec<PortDecl>) {
        (self.stages, self.decls)
    }
}
