//! The plant node: the physical substructure. Backend `sim`: the actuator
//! transfer function moving the Spencer damper, with seeded sensor noise
//! (the same `SimPlant` the in-process simulation uses). On any stop the
//! plant goes to its safe state: damper command 0 V, the actuator held, then
//! returned to zero at the limits' bounded speed.

use anyhow::Result;
use rths_messages::{Body, Mode, PlantMeasurement, keys::Topic};
use rths_models::{damper::Kinematics, plant::SimPlant};
use rths_node_runtime::{
    Input, LoopNode, NodeArgs, NodeContext, RunFault, Start, TopicPublisher, expect_body, load,
    run_loop_node,
};

pub const ABOUT: &str = "rths plant node: the physical substructure (backend: sim)";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        "plant",
        args,
        |launch| {
            let parts = load::parts(launch)?;
            Ok((parts.plant, parts.controller.initial_voltage()))
        },
        |ctx, (plant, v0)| {
            Ok(Plant {
                plant,
                out: ctx.publisher(Topic::Measurement)?,
                command: ctx.input(Topic::Command)?,
                voltage: ctx.input(Topic::DamperCommand)?,
                c: Kinematics::default(),
                v_prev: v0,
                held: Kinematics::default(),
            })
        },
    )
}

struct Plant {
    plant: SimPlant,
    out: TopicPublisher,
    command: Input,
    voltage: Input,
    /// The actuator command of this step.
    c: Kinematics,
    /// The damper voltage in force (the previous step's command) [V].
    v_prev: f64,
    /// The last command applied.
    held: Kinematics,
}

impl LoopNode for Plant {
    fn step(&mut self, ctx: &NodeContext, start: &Start, k: u64) -> Result<()> {
        match start.mode {
            Mode::Lockstep => {
                let cmd = expect_body!(
                    self.command.wait_step(k, ctx)?,
                    Body::Command,
                    Topic::Command
                )?;
                self.c = Kinematics { x: cmd.x, v: cmd.v };
                if k > 0 {
                    let v = expect_body!(
                        self.voltage.wait_step(k - 1, ctx)?,
                        Body::DamperCommand,
                        Topic::DamperCommand
                    )?;
                    self.v_prev = v.v;
                }
            }
            Mode::Realtime => {
                let max_age = ctx.launch.file.max_age_steps;
                if let Some((_, Body::Command(cmd))) = self.command.newest(k, max_age) {
                    self.c = Kinematics { x: cmd.x, v: cmd.v };
                }
                if let Some((_, Body::DamperCommand(v))) = self.voltage.newest(k, max_age) {
                    self.v_prev = v.v;
                }
            }
        }
        let m = self.plant.measure(self.c, self.v_prev).map_err(|e| {
            RunFault(format!(
                "plant at step {k} (t = {:.4} s): {e}",
                k as f64 / start.rate_hz
            ))
        })?;
        self.held = self.c;
        self.out.publish(
            k,
            Body::Measurement(PlantMeasurement { fd: m.fd, xm: m.xm }),
        )
    }

    /// Safe state, however the steps ended: the damper switched off, the
    /// actuator held at its last position, then ramped back to zero at a
    /// bounded speed; a hardware backend does the same here.
    fn finish(&mut self, ctx: &NodeContext, _start: &Start, _outcome: &Result<()>) {
        let speed = self.plant.return_speed();
        let held = self.held.x;
        let detail = match self.plant.return_to_zero(held, speed) {
            Ok(r) => format!(
                "safe state: damper 0 V; actuator held at {:.6} m after {} steps, returned to 0 at ≤ {:.4} m/s in {:.3} s (final {:.2e} m)",
                r.from_m,
                ctx.counters().steps,
                r.peak_speed_m_s,
                r.seconds,
                r.final_m
            ),
            Err(e) => format!(
                "safe state: damper 0 V; actuator held at {held:.6} m (return to zero stopped: {e})"
            ),
        };
        ctx.set_detail(detail);
    }
}
