//! The damper (semi-active) controller node: passive-off, passive-on or
//! clipped-optimal with the LQG estimator; publishes the command voltage.

use anyhow::Result;
use rths_messages::{Body, DamperCommand, Mode, keys::Topic};
use rths_models::control::{DamperController, Measurement};
use rths_node_runtime::{
    Input, LoopNode, NodeArgs, NodeContext, Start, TopicPublisher, expect_body, load, run_loop_node,
};

pub const ABOUT: &str = "rths damper node: semi-active damper control (Eq. 4.4)";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        "damper",
        args,
        |launch| load::parts(launch).map(|p| p.controller),
        |ctx, controller| {
            Ok(Damper {
                controller,
                out: ctx.publisher(Topic::DamperCommand)?,
                response: ctx.input(Topic::Response)?,
                meas: ctx.input(Topic::Measurement)?,
                m: Measurement::default(),
            })
        },
    )
}

struct Damper {
    controller: DamperController,
    out: TopicPublisher,
    response: Input,
    meas: Input,
    /// The controller's measurement; realtime: the newest of each part.
    m: Measurement,
}

impl LoopNode for Damper {
    fn step(&mut self, ctx: &NodeContext, start: &Start, k: u64) -> Result<()> {
        match start.mode {
            Mode::Lockstep => {
                let r = expect_body!(
                    self.response.wait_step(k, ctx)?,
                    Body::Response,
                    Topic::Response
                )?;
                let p = expect_body!(
                    self.meas.wait_step(k, ctx)?,
                    Body::Measurement,
                    Topic::Measurement
                )?;
                self.m = Measurement {
                    accel: r.a,
                    xd: p.xm,
                    fd: p.fd,
                };
            }
            Mode::Realtime => {
                let max_age = ctx.launch.file.max_age_steps;
                if let Some((_, Body::Response(r))) = self.response.newest(k, max_age) {
                    self.m.accel = r.a;
                }
                if let Some((_, Body::Measurement(p))) = self.meas.newest(k, max_age) {
                    self.m.xd = p.xm;
                    self.m.fd = p.fd;
                }
            }
        }
        let v = self.controller.command(&self.m);
        let fc = match &self.controller {
            DamperController::ClippedOptimal(c) => c.last_desired_force,
            DamperController::Passive(_) => 0.0,
        };
        self.out
            .publish(k, Body::DamperCommand(DamperCommand { v, fc }))
    }
}
