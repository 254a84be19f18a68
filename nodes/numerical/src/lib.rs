//! The numerical substructure node: integrates the structure model on the
//! measured damper force; publishes the desired damper kinematics and the
//! floor responses.

use rths_messages::{Body, Desired, Mode, Response, keys::Topic};
use rths_node_runtime::{NodeArgs, RunFault, expect_body, load, run_node};

pub const ABOUT: &str = "rths numerical node: the structure model (numerical substructure)";

pub fn main(args: &NodeArgs) -> i32 {
    run_node(
        "numerical",
        args,
        |launch| load::parts(launch).map(|p| p.numerical),
        |ctx, mut structure| {
            let mut desired_out = ctx.publisher(Topic::Desired)?;
            let mut response_out = ctx.publisher(Topic::Response)?;
            let mut ground = ctx.input(Topic::Ground)?;
            let mut meas = ctx.input(Topic::Measurement)?;
            let start = ctx.wait_start()?;
            desired_out.set_dt(1.0 / start.rate_hz);
            response_out.set_dt(1.0 / start.rate_hz);
            let pacer = ctx.pacer(&start);
            let max_age = ctx.launch.file.max_age_steps;
            // Realtime: the step of the measurement the last response used.
            let mut force_k: Option<u64> = None;
            for k in 0..start.steps {
                if start.mode == Mode::Realtime {
                    ctx.wait_tick(&pacer, k)?;
                }
                let d = structure.desired();
                let force_age = match force_k {
                    Some(mk) => u32::try_from((k - 1).saturating_sub(mk)).unwrap_or(u32::MAX),
                    None => 0,
                };
                desired_out.publish(
                    k,
                    Body::Desired(Desired {
                        x: d.x,
                        v: d.v,
                        force_age,
                    }),
                )?;
                let (ag, fd) = match start.mode {
                    Mode::Lockstep => {
                        let g =
                            expect_body!(ground.wait_step(k, ctx)?, Body::Ground, Topic::Ground)?;
                        let m = expect_body!(
                            meas.wait_step(k, ctx)?,
                            Body::Measurement,
                            Topic::Measurement
                        )?;
                        (g.ag, m.fd)
                    }
                    Mode::Realtime => {
                        let ag = match ground.newest(k, max_age) {
                            Some((_, Body::Ground(g))) => g.ag,
                            _ => 0.0,
                        };
                        let fd = match meas.newest(k, max_age) {
                            Some((mk, Body::Measurement(m))) => {
                                force_k = Some(mk);
                                m.fd
                            }
                            _ => 0.0,
                        };
                        (ag, fd)
                    }
                };
                let r = structure.respond(fd, ag);
                if r.x.iter().chain(&r.a).any(|v| !v.is_finite()) {
                    return Err(
                        RunFault(format!("numerical: the structure diverged at step {k}")).into(),
                    );
                }
                response_out.publish(
                    k,
                    Body::Response(Response {
                        x: r.x,
                        v: r.v,
                        a: r.a,
                        ag,
                        fd,
                    }),
                )?;
                ctx.end_step(k, start.mode, &pacer)?;
            }
            Ok::<(), anyhow::Error>(())
        },
    )
}
