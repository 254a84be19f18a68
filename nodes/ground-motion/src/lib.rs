//! The ground-motion player: publishes the model's record, scaled and
//! resampled to the run rate, one sample per step. In lockstep it runs at
//! most `ground_window` steps ahead of the loop (it watches the numerical
//! node's responses); in realtime it is paced by the wall clock.

use rths_messages::{Body, GroundSample, Mode, keys::Topic};
use rths_node_runtime::{NodeArgs, exit::bad_input, load, run_node};

pub const ABOUT: &str = "rths ground-motion node: plays the scaled ground acceleration record";

pub fn main(args: &NodeArgs) -> i32 {
    run_node(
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
            let mut out = ctx.publisher(Topic::Ground)?;
            // Lockstep flow control: responses tell how far the loop has come.
            let mut responses = match Mode::from(ctx.launch.file.mode) {
                Mode::Lockstep => Some(ctx.input(Topic::Response)?),
                Mode::Realtime => None,
            };
            let start = ctx.wait_start()?;
            out.set_dt(1.0 / start.rate_hz);
            let ag = |k: u64| accel.get(k as usize).copied().unwrap_or(0.0);
            match (start.mode, responses.as_mut()) {
                (Mode::Lockstep, Some(responses)) => {
                    let window = ctx.launch.file.ground_window.max(1);
                    let mut acked = 0u64; // responses received so far
                    for k in 0..start.steps {
                        while k >= acked + window {
                            responses.wait_step(acked, ctx)?;
                            acked += 1;
                        }
                        out.publish(k, Body::Ground(GroundSample { ag: ag(k) }))?;
                        ctx.step_done(false);
                    }
                }
                _ => {
                    let pacer = ctx.pacer(&start);
                    for k in 0..start.steps {
                        ctx.wait_tick(&pacer, k)?;
                        out.publish(k, Body::Ground(GroundSample { ag: ag(k) }))?;
                        ctx.end_step(k, Mode::Realtime, &pacer)?;
                    }
                }
            }
            Ok::<(), anyhow::Error>(())
        },
    )
}
