//! The ground-motion player: publishes the model's record, scaled and
//! resampled to the run rate, one sample per step. In lockstep it runs at
//! most `ground_window` steps ahead of the loop (it watches the numerical
//! node's responses); in realtime it is paced by the wall clock.

use anyhow::Result;
use rths_app::{bad_input, load};
use rths_messages::{GroundSample, Mode, NodeKind, Response};
use rths_node_runtime::{Input, LoopNode, NodeArgs, Output, Step, run_loop_node};

pub const ABOUT: &str = "rths ground-motion node: plays the scaled ground acceleration record";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        NodeKind::GroundMotion,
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
                out: ctx.output()?,
                // Lockstep flow control: responses tell how far the loop has come.
                responses: match ctx.mode() {
                    Mode::Lockstep => Some(ctx.input(Response::default())?),
                    Mode::Realtime => None,
                },
                accel,
                acked: 0,
            })
        },
    )
}

struct Player {
    out: Output<GroundSample>,
    responses: Option<Input<Response>>,
    /// The record at the run rate [m/s²]; 0 after its end.
    accel: Vec<f64>,
    /// Lockstep: responses received so far.
    acked: u64,
}

impl LoopNode for Player {
    fn step(&mut self, step: &Step) -> Result<()> {
        if let (Mode::Lockstep, Some(responses)) = (step.start.mode, self.responses.as_mut()) {
            let window = step.start.params.ground_window.max(1);
            while step.k >= self.acked + window {
                responses.wait_for(step.ctx, self.acked)?;
                self.acked += 1;
            }
        }
        let ag = self.accel.get(step.k as usize).copied().unwrap_or(0.0);
        step.publish(&mut self.out, GroundSample { ag })
    }
}
