//! The numerical substructure node: integrates the structure model on the
//! measured damper force; publishes the desired damper kinematics and the
//! floor responses.

use anyhow::Result;
use rths_app::{fault, load};
use rths_messages::{Desired, GroundSample, NodeKind, PlantMeasurement, Response};
use rths_models::numerical::NumericalSubstructure;
use rths_node_runtime::{Input, LoopNode, NodeArgs, Output, Step, run_loop_node};

pub const ABOUT: &str = "rths numerical node: the structure model (numerical substructure)";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        NodeKind::Numerical,
        args,
        |launch| load::parts(launch).map(|p| p.numerical),
        |ctx, structure| {
            Ok(Numerical {
                structure,
                desired_out: ctx.output()?,
                response_out: ctx.output()?,
                // At rest until the first samples come.
                ground: ctx.input(GroundSample::default())?,
                meas: ctx.input(PlantMeasurement::default())?,
            })
        },
    )
}

struct Numerical {
    structure: NumericalSubstructure,
    desired_out: Output<Desired>,
    response_out: Output<Response>,
    ground: Input<GroundSample>,
    meas: Input<PlantMeasurement>,
}

impl LoopNode for Numerical {
    fn step(&mut self, step: &Step) -> Result<()> {
        let k = step.k;
        let d = self.structure.desired();
        // How much older than step k − 1 (lockstep's) the force is.
        let force_age = self.meas.k().map_or(0, |mk| {
            u32::try_from(k.saturating_sub(1).saturating_sub(mk)).unwrap_or(u32::MAX)
        });
        step.publish(
            &mut self.desired_out,
            Desired {
                x: d.x,
                v: d.v,
                force_age,
            },
        )?;
        let ag = step.read(&mut self.ground)?.ag;
        let fd = step.read(&mut self.meas)?.fd;
        let r = self.structure.respond(fd, ag);
        if r.x.iter().chain(&r.a).any(|v| !v.is_finite()) {
            return Err(fault(format!(
                "numerical: the structure diverged at step {k}"
            )));
        }
        step.publish(
            &mut self.response_out,
            Response {
                x: r.x,
                v: r.v,
                a: r.a,
                ag,
                fd,
            },
        )
    }
}
