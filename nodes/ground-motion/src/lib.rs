//! The ground-motion player: publishes the run's record, scaled and
//! resampled to the run rate, one sample per step (0 after its end). In
//! lockstep it runs at most `ground_window` steps ahead of the loop (a flow
//! input on the numerical node's responses); in realtime the wall clock
//! paces it, and it is the loop's first stage.

use anyhow::Result;
use rths_graph::{DynNode, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage};
use rths_messages::{GroundSample, Mode, Response, keys::topics};

pub static KIND: Kind = Kind {
    name: "ground-motion",
    about: "plays the scaled ground acceleration record",
    per_substructure: false,
    section: None,
    build,
};

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let accel = (setup.record)()?;
    let play = ports.stage("play");
    Ok(Box::new(Player {
        out: ports.output(play, topics::GROUND)?,
        // Lockstep flow control: the responses tell how far the loop has come.
        flow: match setup.mode {
            Mode::Lockstep => Some(ports.flow(play, topics::RESPONSE)?),
            Mode::Realtime => None,
        },
        accel,
    }))
}

pub struct Player {
    out: Output<GroundSample>,
    flow: Option<Input<Response>>,
    /// The record at the run rate [m/s²].
    accel: Vec<f64>,
}

impl Node for Player {
    #[inline]
    fn step<I: Io + ?Sized>(&mut self, _: Stage, io: &mut I) -> Result<(), Fault> {
        if let Some(flow) = self.flow.as_mut() {
            io.read(flow)?;
        }
        let ag = self.accel.get(io.k() as usize).copied().unwrap_or(0.0);
        io.publish(&self.out, GroundSample { ag })
    }
}
