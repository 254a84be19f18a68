//! The damper (semi-active) controller node: passive-off, passive-on or
//! clipped-optimal with the LQG estimator; publishes the command voltage.

use rths_messages::{Body, DamperCommand, Mode, keys::Topic};
use rths_models::control::{DamperController, Measurement};
use rths_node_runtime::{NodeArgs, expect_body, load, run_node};

pub const ABOUT: &str = "rths damper node: semi-active damper control (Eq. 4.4)";

pub fn main(args: &NodeArgs) -> i32 {
    run_node(
        "damper",
        args,
        |launch| load::parts(launch).map(|p| p.controller),
        |ctx, mut controller: DamperController| {
            let mut out = ctx.publisher(Topic::DamperCommand)?;
            let mut response = ctx.input(Topic::Response)?;
            let mut meas = ctx.input(Topic::Measurement)?;
            let start = ctx.wait_start()?;
            out.set_dt(1.0 / start.rate_hz);
            let pacer = ctx.pacer(&start);
            let max_age = ctx.launch.file.max_age_steps;
            let mut m = Measurement::default();
            for k in 0..start.steps {
                match start.mode {
                    Mode::Lockstep => {
                        let r = expect_body!(
                            response.wait_step(k, ctx)?,
                            Body::Response,
                            Topic::Response
                        )?;
                        let p = expect_body!(
                            meas.wait_step(k, ctx)?,
                            Body::Measurement,
                            Topic::Measurement
                        )?;
                        m = Measurement {
                            accel: r.a,
                            xd: p.xm,
                            fd: p.fd,
                        };
                    }
                    Mode::Realtime => {
                        ctx.wait_tick(&pacer, k)?;
                        if let Some((_, Body::Response(r))) = response.newest(k, max_age) {
                            m.accel = r.a;
                        }
                        if let Some((_, Body::Measurement(p))) = meas.newest(k, max_age) {
                            m.xd = p.xm;
                            m.fd = p.fd;
                        }
                    }
                }
                let v = controller.command(&m);
                let fc = match &controller {
                    DamperController::ClippedOptimal(c) => c.last_desired_force,
                    DamperController::Passive(_) => 0.0,
                };
                out.publish(k, Body::DamperCommand(DamperCommand { v, fc }))?;
                ctx.end_step(k, start.mode, &pacer)?;
            }
            Ok(())
        },
    )
}
