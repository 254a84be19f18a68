//! The plant node: the physical substructure. Backend `sim`: the actuator
//! transfer function moving the Spencer damper, with seeded sensor noise
//! (the same `SimPlant` the in-process simulation uses). On any stop the
//! plant goes to its safe state: damper command 0 V, the actuator held, then
//! returned to zero at the limits' bounded speed.

use rths_messages::{Body, Mode, PlantMeasurement, keys::Topic};
use rths_models::damper::Kinematics;
use rths_node_runtime::{NodeArgs, RunFault, expect_body, load, run_node};

pub const ABOUT: &str = "rths plant node: the physical substructure (backend: sim)";

pub fn main(args: &NodeArgs) -> i32 {
    run_node(
        "plant",
        args,
        |launch| {
            let parts = load::parts(launch)?;
            Ok((parts.plant, parts.controller.initial_voltage()))
        },
        |ctx, (mut plant, v0)| {
            let mut out = ctx.publisher(Topic::Measurement)?;
            let mut command = ctx.input(Topic::Command)?;
            let mut voltage = ctx.input(Topic::DamperCommand)?;
            let start = ctx.wait_start()?;
            out.set_dt(1.0 / start.rate_hz);
            let pacer = ctx.pacer(&start);
            let max_age = ctx.launch.file.max_age_steps;
            let (mut c, mut v_prev) = (Kinematics::default(), v0);
            let mut held = Kinematics::default(); // the last command applied
            let result = (|| {
                for k in 0..start.steps {
                    match start.mode {
                        Mode::Lockstep => {
                            let cmd = expect_body!(
                                command.wait_step(k, ctx)?,
                                Body::Command,
                                Topic::Command
                            )?;
                            c = Kinematics { x: cmd.x, v: cmd.v };
                            if k > 0 {
                                let v = expect_body!(
                                    voltage.wait_step(k - 1, ctx)?,
                                    Body::DamperCommand,
                                    Topic::DamperCommand
                                )?;
                                v_prev = v.v;
                            }
                        }
                        Mode::Realtime => {
                            ctx.wait_tick(&pacer, k)?;
                            if let Some((_, Body::Command(cmd))) = command.newest(k, max_age) {
                                c = Kinematics { x: cmd.x, v: cmd.v };
                            }
                            if let Some((_, Body::DamperCommand(v))) = voltage.newest(k, max_age) {
                                v_prev = v.v;
                            }
                        }
                    }
                    let m = plant.measure(c, v_prev).map_err(|e| {
                        RunFault(format!(
                            "plant at step {k} (t = {:.4} s): {e}",
                            k as f64 / start.rate_hz
                        ))
                    })?;
                    held = c;
                    out.publish(
                        k,
                        Body::Measurement(PlantMeasurement { fd: m.fd, xm: m.xm }),
                    )?;
                    ctx.end_step(k, start.mode, &pacer)?;
                }
                Ok::<(), anyhow::Error>(())
            })();
            // Safe state: the damper switched off, the actuator held at its
            // last position, then ramped back to zero at a bounded speed; a
            // hardware backend does the same here.
            let speed = plant.return_speed();
            let detail = match plant.return_to_zero(held.x, speed) {
                Ok(r) => format!(
                    "safe state: damper 0 V; actuator held at {:.6} m after {} steps, returned to 0 at ≤ {:.4} m/s in {:.3} s (final {:.2e} m)",
                    r.from_m,
                    ctx.counters().steps,
                    r.peak_speed_m_s,
                    r.seconds,
                    r.final_m
                ),
                Err(e) => format!(
                    "safe state: damper 0 V; actuator held at {:.6} m (return to zero stopped: {e})",
                    held.x
                ),
            };
            ctx.set_detail(detail);
            result
        },
    )
}
