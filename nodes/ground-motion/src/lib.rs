//! The ground-motion player: publishes the model's record, scaled and
//! resampled to the run rate, one sample per step. In lockstep it runs at
//! most `ground_window` steps ahead of the loop (it watches the numerical
//! node's responses); in realtime it is paced by the wall clock.

use anyhow::Result;
use rths_messages::{Body, GroundSample, Mode, keys::Topic};
use rths_node_runtime::{
    Input, LoopNode, NodeArgs, NodeContext, Start, TopicPublisher, exit::bad_input, load,
    run_loop_node,
};

pub const ABOUT: &str = "rths ground-motion node: plays the scaled ground acceleration record";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        "ground-motion",
        args,
        |launch| {
            let model = load::model(&launch.model_path())?;
            let record = load::model_record(&model)?;
            if (1.0 / record.dt - model.file.run.rate_hz).abs() > 1e-6 * model.file.run.rate_hz {
                return Err(bad_input(
                    "record rate differs from run.rate_hz after resampling",
                ));
            }
            Ok(record.accel)
        },
        |ctx, accel| {
            Ok(Player {
                out: ctx.publisher(Topic::Ground)?,
                // Lockstep flow control: responses tell how far the loop has come.
                responses: match Mode::from(ctx.launch.file.mode) {
                    Mode::Lockstep => Some(ctx.input(Topic::Response)?),
                    Mode::Realtime => None,
                },
                accel,
                acked: 0,
            })
        },
    )
}

struct Player {
    out: TopicPublisher,
    responses: Option<Input>,
    /// The record at the run rate [m/s²]; 0 after its end.
    accel: Vec<f64>,
    /// Lockstep: responses received so far.
    acked: u64,
}

impl LoopNode for Player {
    fn step(&mut self, ctx: &NodeContext, start: &Start, k: u64) -> Result<()> {
        if let (Mode::Lockstep, Some(responses)) = (start.mode, self.responses.as_mut()) {
            let window = ctx.launch.file.ground_window.max(1);
            while k >= self.acked + window {
                responses.wait_step(self.acked, ctx)?;
                self.acked += 1;
            }
        }
        let ag = self.accel.get(k as usize).copied().unwrap_or(0.0);
        self.out.publish(k, Body::Ground(GroundSample { ag }))
    }
}
