//! The plant node: the physical substructure behind its backend
//! ([`rths_models::plant::PlantBackend`]) with the `[limits]` interlocks
//! around it. Backend `sim`: the actuator transfer function moving the
//! Spencer damper, with seeded sensor noise (the same `SimPlant` the
//! in-process simulation uses). On any stop the plant goes to its safe
//! state: damper command 0 V, the actuator held, then returned to zero at
//! the limits' bounded speed, then the backend's own safe state.

use anyhow::Result;
use rths_app::{
    Launch, bad_input, fault,
    launch::{ModeName, PLANT_BACKENDS},
    load,
};
use rths_lab_target::client::{Answering, UdpTarget};
use rths_messages::{ActuatorCommand, DamperCommand, NodeKind, PlantMeasurement};
use rths_models::{
    damper::Kinematics,
    plant::{Interlocked, PlantBackend, Trial},
};
use rths_node_runtime::{
    Input, LoopNode, NodeArgs, NodeContext, Output, Start, Step, run_loop_node,
};

pub const ABOUT: &str =
    "rths plant node: the physical substructure (backend: sim, or a lab's target over udp)";

/// The plant of the launch file's model behind the backend its plant node
/// names, with the model's interlocks: the simulation, or the lab's target
/// over UDP (`[target]`), stepped in lockstep and free-running in realtime.
fn plant(launch: &Launch) -> Result<(Interlocked<Box<dyn PlantBackend>>, f64)> {
    let parts = load::parts(launch)?;
    let v0 = parts.controller.initial_voltage();
    let backend = launch
        .node(NodeKind::Plant.name())
        .and_then(|n| n.backend.as_deref())
        .unwrap_or("sim");
    let file = launch.path.display();
    match (backend, &launch.file.target) {
        ("sim", _) => Ok((parts.plant.boxed(), v0)),
        ("udp", Some(target)) => {
            let answering = match launch.file.mode {
                ModeName::Lockstep => Answering::Stepped,
                ModeName::Realtime => Answering::FreeRunning,
            };
            let dt = parts.numerical.dt();
            let udp = UdpTarget::new(target, answering, dt, launch.file.max_age_steps)
                .map_err(|e| bad_input(format!("{file}: {e}")))?;
            Ok((parts.plant.with_backend(udp).boxed(), v0))
        }
        (other, _) => Err(bad_input(format!(
            "{file}: plant backend {other:?}: expected one of {PLANT_BACKENDS:?}, and [target] for udp"
        ))),
    }
}

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(NodeKind::Plant, args, plant, |ctx, (plant, v0)| {
        Ok(Plant {
            plant,
            out: ctx.output()?,
            command: ctx.input(ActuatorCommand::default())?,
            // The damper's command of step k − 1 is in force at step k: the
            // damper computes it from this step's measurement.
            voltage: ctx.input(DamperCommand { v: v0, fc: 0.0 })?.lagging(1),
            held: Kinematics::default(),
        })
    })
}

struct Plant {
    plant: Interlocked<Box<dyn PlantBackend>>,
    out: Output<PlantMeasurement>,
    command: Input<ActuatorCommand>,
    voltage: Input<DamperCommand>,
    /// The last command applied.
    held: Kinematics,
}

impl LoopNode for Plant {
    fn step(&mut self, step: &Step) -> Result<()> {
        let cmd = *step.read(&mut self.command)?;
        let v = step.read(&mut self.voltage)?.v;
        let c = Kinematics { x: cmd.x, v: cmd.v };
        let m = self
            .plant
            .step(Trial {
                actuator: c,
                damper_command: v,
            })
            .map_err(|e| {
                fault(format!(
                    "plant at step {} (t = {:.4} s): {e}",
                    step.k,
                    step.t()
                ))
            })?;
        self.held = c;
        if step.k.is_multiple_of(256) {
            step.ctx.set_backend_counts(&self.plant.backend().counts());
        }
        step.publish(&mut self.out, PlantMeasurement { fd: m.fd, xm: m.xm })
    }

    /// Safe state, however the steps ended: the damper switched off, the
    /// actuator held at its last position, then ramped back to zero at a
    /// bounded speed, then the backend's own safe state.
    fn finish(&mut self, ctx: &NodeContext, _start: &Start, _outcome: &Result<()>) {
        let held = self.held.x;
        let detail = match self.plant.return_to_zero(held) {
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
        ctx.set_detail(format!(
            "{detail}; backend: {}",
            self.plant.backend().describe()
        ));
        ctx.set_backend_counts(&self.plant.backend().counts());
    }
}
