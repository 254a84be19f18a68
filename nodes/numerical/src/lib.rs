//! The numerical substructure node: integrates the structure model on the
//! measured damper force; publishes the desired damper kinematics and the
//! floor responses.

use anyhow::Result;
use rths_messages::{Body, Desired, Mode, Response, keys::Topic};
use rths_models::numerical::NumericalSubstructure;
use rths_node_runtime::{
    Input, LoopNode, NodeArgs, NodeContext, RunFault, Start, TopicPublisher, expect_body, load,
    run_loop_node,
};

pub const ABOUT: &str = "rths numerical node: the structure model (numerical substructure)";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        "numerical",
        args,
        |launch| load::parts(launch).map(|p| p.numerical),
        |ctx, structure| {
            Ok(Numerical {
                structure,
                desired_out: ctx.publisher(Topic::Desired)?,
                response_out: ctx.publisher(Topic::Response)?,
                ground: ctx.input(Topic::Ground)?,
                meas: ctx.input(Topic::Measurement)?,
                force_k: None,
            })
        },
    )
}

struct Numerical {
    structure: NumericalSubstructure,
    desired_out: TopicPublisher,
    response_out: TopicPublisher,
    ground: Input,
    meas: Input,
    /// Realtime: the step of the measurement the last response used.
    force_k: Option<u64>,
}

impl LoopNode for Numerical {
    fn step(&mut self, ctx: &NodeContext, start: &Start, k: u64) -> Result<()> {
        let d = self.structure.desired();
        let force_age = match self.force_k {
            Some(mk) => u32::try_from((k - 1).saturating_sub(mk)).unwrap_or(u32::MAX),
            None => 0,
        };
        self.desired_out.publish(
            k,
            Body::Desired(Desired {
                x: d.x,
                v: d.v,
                force_age,
            }),
        )?;
        let (ag, fd) = match start.mode {
            Mode::Lockstep => {
                let g = expect_body!(self.ground.wait_step(k, ctx)?, Body::Ground, Topic::Ground)?;
                let m = expect_body!(
                    self.meas.wait_step(k, ctx)?,
                    Body::Measurement,
                    Topic::Measurement
                )?;
                (g.ag, m.fd)
            }
            Mode::Realtime => {
                let max_age = ctx.launch.file.max_age_steps;
                let ag = match self.ground.newest(k, max_age) {
                    Some((_, Body::Ground(g))) => g.ag,
                    _ => 0.0,
                };
                let fd = match self.meas.newest(k, max_age) {
                    Some((mk, Body::Measurement(m))) => {
                        self.force_k = Some(mk);
                        m.fd
                    }
                    _ => 0.0,
                };
                (ag, fd)
            }
        };
        let r = self.structure.respond(fd, ag);
        if r.x.iter().chain(&r.a).any(|v| !v.is_finite()) {
            return Err(RunFault(format!("numerical: the structure diverged at step {k}")).into());
        }
        self.response_out.publish(
            k,
            Body::Response(Response {
                x: r.x,
                v: r.v,
                a: r.a,
                ag,
                fd,
            }),
        )
    }
}
