//! What a node kind implements ([`Node`]) and what it steps through
//! ([`Io`]): the same step code in every mode, with the transport behind
//! the reads and publishes: the in-process executive's slots ([`Local`]),
//! or a remote transport (Zenoh, in `nodes/runtime`) behind
//! [`RemoteIo`].

use rths_messages::{Body, Mode, Payload, RunParams, Slots};

use crate::ports::{Input, Output, Role, Stage};

/// Why a step stopped the run (exit 3): an interlock, a lost input, a
/// diverged model; the message says which, and where. Two words wide, so
/// a step's `Result` comes back in registers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Fault(Box<str>);

impl Fault {
    pub fn new(message: impl Into<String>) -> Self {
        Self(message.into().into_boxed_str())
    }

    /// The message.
    pub fn message(&self) -> &str {
        &self.0
    }
}

/// What the run's start gives every node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunInfo {
    pub steps: u64,
    pub rate_hz: f64,
    pub mode: Mode,
    pub params: RunParams,
}

impl RunInfo {
    /// An in-process run of `steps` at `rate_hz`: lockstep semantics, the
    /// launch files' defaults.
    pub fn in_process(steps: u64, rate_hz: f64) -> Self {
        Self {
            steps,
            rate_hz,
            mode: Mode::Lockstep,
            params: RunParams {
                max_age_steps: 2,
                ground_window: 64,
                lead_loop_delay: false,
            },
        }
    }

    /// The step [s].
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// How a node's steps ended, for its [`Node::finish`].
#[derive(Debug, Clone)]
pub struct End {
    pub run: RunInfo,
    /// Steps it completed.
    pub steps: u64,
    /// `Err` with the fault's words when a fault stopped it.
    pub outcome: Result<(), String>,
}

/// The transport a step reads and publishes through.
pub trait Io {
    /// The step being run.
    fn k(&self) -> u64;
    fn run(&self) -> &RunInfo;
    /// The input's value at this step: lockstep (and in-process), the sample
    /// of step k − lag, waiting for it; realtime, the newest, held and
    /// counted when it is late or missing. Never made up: the initial value
    /// until the first sample.
    fn read<'a, T: Payload>(&'a mut self, input: &'a mut Input<T>) -> Result<&'a T, Fault>;
    /// Publishes `value` as this step's sample on `output`.
    fn publish<T: Payload>(&mut self, output: &Output<T>, value: T) -> Result<(), Fault>;

    /// Publishes the sample `fill` writes, every field of it (in-process:
    /// into the topic's slot, without a copy); nothing when it fails.
    fn publish_with<T: Payload>(
        &mut self,
        output: &Output<T>,
        fill: impl FnOnce(&mut T) -> Result<(), Fault>,
    ) -> Result<(), Fault> {
        let mut value = T::default();
        fill(&mut value)?;
        self.publish(output, value)
    }

    /// The step's time k·dt [s].
    fn t(&self) -> f64 {
        self.k() as f64 * (1.0 / self.run().rate_hz)
    }
}

/// A node kind's node: its state, its ports and its step.
pub trait Node: Send + 'static {
    /// Stage `stage` of step `io.k()`: read, compute, publish.
    fn step<I: Io + ?Sized>(&mut self, stage: Stage, io: &mut I) -> Result<(), Fault>;

    /// Opens what the node drives outside the process (a lab's target):
    /// called once, before the node reports ready. Building a node has no
    /// such effect, so every process can build the whole graph.
    fn prepare(&mut self) -> anyhow::Result<()> {
        Ok(())
    }

    /// After its last step or the fault that stopped it: its safe state,
    /// and the words for its final status.
    fn finish(&mut self, _end: &End) -> Option<String> {
        None
    }

    /// What it counts beyond the runtime's counters (a backend's datagrams).
    fn counts(&self) -> Vec<(&'static str, u64)> {
        Vec::new()
    }
}

/// A transport behind an object: the Zenoh runtime's. Reads and publishes
/// go by port ([`crate::PortDecl::port`]) with the payload as a [`Body`].
pub trait RemoteIo {
    fn k(&self) -> u64;
    fn run(&self) -> &RunInfo;
    /// The sample input `port` reads at this step, as [`Io::read`] says,
    /// with its step; `None` while none has come.
    fn read_port(&mut self, port: usize, role: Role) -> Result<Option<(u64, &Body)>, Fault>;
    fn publish_port(&mut self, port: usize, body: Body) -> Result<(), Fault>;
}

impl Io for dyn RemoteIo + '_ {
    fn k(&self) -> u64 {
        RemoteIo::k(self)
    }

    fn run(&self) -> &RunInfo {
        RemoteIo::run(self)
    }

    fn read<'a, T: Payload>(&'a mut self, input: &'a mut Input<T>) -> Result<&'a T, Fault> {
        if let Some((k, body)) = self.read_port(input.port, input.role)? {
            let value = T::from_body(body).ok_or_else(|| {
                Fault::new(format!(
                    "port {} read a {} sample, not {}",
                    input.port,
                    body.kind(),
                    T::NAME
                ))
            })?;
            input.value = *value;
            input.k = Some(k);
        }
        Ok(&input.value)
    }

    fn publish<T: Payload>(&mut self, output: &Output<T>, value: T) -> Result<(), Fault> {
        self.publish_port(output.port, value.into_body())
    }
}

/// The in-process transport: each topic's newest sample in its slot. The
/// executive runs the stages in the graph's order, so a lag-0 read finds
/// this step's sample and a lag-1 read the previous step's.
pub struct Local<'a> {
    pub(crate) slots: &'a mut Slots,
    pub(crate) k: u64,
    pub(crate) run: &'a RunInfo,
}

impl Io for Local<'_> {
    #[inline]
    fn k(&self) -> u64 {
        self.k
    }

    fn run(&self) -> &RunInfo {
        self.run
    }

    #[inline]
    fn read<'a, T: Payload>(&'a mut self, input: &'a mut Input<T>) -> Result<&'a T, Fault> {
        if self.k < input.from {
            return Ok(&input.initial);
        }
        input.k = Some(self.k - input.lag);
        Ok(&T::slots(self.slots)[input.slot])
    }

    #[inline]
    fn publish<T: Payload>(&mut self, output: &Output<T>, value: T) -> Result<(), Fault> {
        T::slots_mut(self.slots)[output.slot] = value;
        Ok(())
    }

    /// Writes into the slot itself; a failed fill leaves it half written,
    /// and the run stops at its fault.
    #[inline]
    fn publish_with<T: Payload>(
        &mut self,
        output: &Output<T>,
        fill: impl FnOnce(&mut T) -> Result<(), Fault>,
    ) -> Result<(), Fault> {
        fill(&mut T::slots_mut(self.slots)[output.slot])
    }
}

/// A [`Node`] as an object: each transport steps it through its own
/// monomorphized [`Node::step`].
pub trait DynNode: Send {
    fn step_local(&mut self, stage: Stage, io: &mut Local<'_>) -> Result<(), Fault>;
    /// The node itself, for an executive that steps the kinds it knows
    /// without the dynamic call ([`crate::InProcess::with_nodes`]).
    fn into_any(self: Box<Self>) -> Box<dyn std::any::Any>;
    fn as_any(&self) -> &dyn std::any::Any;
    fn step_remote(&mut self, stage: Stage, io: &mut dyn RemoteIo) -> Result<(), Fault>;
    fn prepare(&mut self) -> anyhow::Result<()>;
    fn finish(&mut self, end: &End) -> Option<String>;
    fn counts(&self) -> Vec<(&'static str, u64)>;
}

impl<N: Node> DynNode for N {
    #[inline]
    fn step_local(&mut self, stage: Stage, io: &mut Local<'_>) -> Result<(), Fault> {
        self.step(stage, io)
    }

    fn step_remote(&mut self, stage: Stage, io: &mut dyn RemoteIo) -> Result<(), Fault> {
        self.step(stage, io)
    }

    fn into_any(self: Box<Self>) -> Box<dyn std::any::Any> {
        self
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }

    fn prepare(&mut self) -> anyhow::Result<()> {
        Node::prepare(self)
    }

    fn finish(&mut self, end: &End) -> Option<String> {
        Node::finish(self, end)
    }

    fn counts(&self) -> Vec<(&'static str, u64)> {
        Node::counts(self)
    }
}
