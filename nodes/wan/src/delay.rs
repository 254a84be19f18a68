//! `wan-delay`: the link itself in an in-process run, a fixed delay of
//! `one_way_ms` each way (its `[delay]` table), for the benchmarks and the
//! tests of the coupling at a given round trip, run as fast as the
//! machine goes and the same every time. Each stream of the link comes in
//! on its topic and goes on, that many steps later, on [`delayed`] of it;
//! the receiving node reads that instead (a remap). In a distributed run
//! the link is the network, jitter and loss included (`rths relay`).

use std::collections::VecDeque;

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{DynNode, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage};
use rths_messages::{WanCommand, WanMeasurement, WanMotion, keys::topics};
use serde::Deserialize;

use crate::{Numbered, take_new};

pub static DELAY: Kind = Kind {
    name: "wan-delay",
    about: "a fixed link delay each way, in-process (benchmarks, tests)",
    per_substructure: true,
    section: Some("delay"),
    build,
};

/// The topic a delayed stream of `topic` goes on.
pub fn delayed(topic: &str) -> String {
    format!("{topic}/delayed")
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DelayOptions {
    /// The one-way delay [ms].
    one_way_ms: f64,
}

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let sub = setup.substructure()?;
    let field = format!("{}.delay", setup.node.field);
    let o: DelayOptions = setup
        .node
        .options
        .clone()
        .ok_or_else(|| bad_input(format!("{field}: the node needs its one_way_ms")))?
        .try_into()
        .map_err(|e| bad_input(format!("{field}: {e}")))?;
    if !(o.one_way_ms.is_finite() && o.one_way_ms >= 0.0) {
        return Err(bad_input(format!(
            "{field}.one_way_ms: a delay ≥ 0, got {}",
            o.one_way_ms
        )));
    }
    let steps = (o.one_way_ms * 1e-3 * setup.model.run.rate_hz).round() as u64;
    let i = sub.index;
    let up = ports.stage("up");
    let down = ports.stage("down");
    let command = if sub.has_damper() {
        let stage = ports.stage("command");
        Some((
            stage,
            Line::declare(ports, stage, &topics::uplink_command(i), steps)?,
        ))
    } else {
        None
    };
    Ok(Box::new(Delay {
        up: (up, Line::declare(ports, up, &topics::uplink(i), steps)?),
        down: (
            down,
            Line::declare(ports, down, &topics::downlink(i), steps)?,
        ),
        command,
    }))
}

/// One stream of the link: what came in, due `steps` later.
struct Line<T: Numbered> {
    input: Input<T>,
    out: Output<T>,
    steps: u64,
    queue: VecDeque<(u64, T)>,
    last: u64,
    missing: u64,
}

impl<T: Numbered> Line<T> {
    fn declare(ports: &mut Ports, stage: Stage, topic: &str, steps: u64) -> Result<Self> {
        Ok(Self {
            input: ports.stream(stage, topic, T::default())?,
            out: ports.output(stage, &delayed(topic))?,
            steps,
            queue: VecDeque::new(),
            last: 0,
            missing: 0,
        })
    }

    fn step<I: Io + ?Sized>(&mut self, io: &mut I) -> Result<(), Fault> {
        let k = io.k();
        let (queue, due) = (&mut self.queue, k + self.steps);
        take_new(
            io,
            &mut self.input,
            &mut self.last,
            &mut self.missing,
            |s| queue.push_back((due, s)),
        )?;
        // One sample a step comes in, so at most one is due.
        if self.queue.front().is_some_and(|(d, _)| *d <= k)
            && let Some((_, s)) = self.queue.pop_front()
        {
            io.publish(&self.out, s)?;
        }
        Ok(())
    }
}

pub struct Delay {
    up: (Stage, Line<WanMotion>),
    down: (Stage, Line<WanMeasurement>),
    command: Option<(Stage, Line<WanCommand>)>,
}

impl Node for Delay {
    fn step<I: Io + ?Sized>(&mut self, stage: Stage, io: &mut I) -> Result<(), Fault> {
        if stage == self.up.0 {
            return self.up.1.step(io);
        }
        if stage == self.down.0 {
            return self.down.1.step(io);
        }
        match &mut self.command {
            Some((s, line)) if *s == stage => line.step(io),
            _ => Ok(()),
        }
    }
}
