//! The damper (semi-active) controller node: passive-off, passive-on or
//! clipped-optimal with the LQG estimator; publishes the command voltage.

use anyhow::Result;
use rths_app::load;
use rths_messages::{DamperCommand, NodeKind, PlantMeasurement, Response};
use rths_models::control::{DamperController, Measurement};
use rths_node_runtime::{Input, LoopNode, NodeArgs, Output, Step, run_loop_node};

pub const ABOUT: &str = "rths damper node: semi-active damper control (Eq. 4.4)";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        NodeKind::Damper,
        args,
        |launch| load::parts(launch).map(|p| p.controller),
        |ctx, controller| {
            Ok(Damper {
                controller,
                out: ctx.output()?,
                response: ctx.input(Response::default())?,
                meas: ctx.input(PlantMeasurement::default())?,
            })
        },
    )
}

struct Damper {
    controller: DamperController,
    out: Output<DamperCommand>,
    response: Input<Response>,
    meas: Input<PlantMeasurement>,
}

impl LoopNode for Damper {
    fn step(&mut self, step: &Step) -> Result<()> {
        let accel = step.read(&mut self.response)?.a;
        let p = *step.read(&mut self.meas)?;
        let v = self.controller.command(&Measurement {
            accel,
            xd: p.xm,
            fd: p.fd,
        });
        let fc = match &self.controller {
            DamperController::ClippedOptimal(c) => c.last_desired_force,
            DamperController::Passive(_) => 0.0,
        };
        step.publish(&mut self.out, DamperCommand { v, fc })
    }
}
