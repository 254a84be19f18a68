//! The plant node of one physical substructure: the specimen behind its
//! backend ([`rths_models::plant::PlantBackend`]) with the `[limits]`
//! interlocks around it. Backend `sim` ([`SIM`]): the actuator transfer
//! function moving the Spencer damper, with seeded sensor noise, or the
//! `csi` plant with a linear specimen; other backends (a lab's target over
//! UDP) register beside it. On any stop the plant goes to its safe state:
//! damper command 0 V, the actuator held, then returned to zero at the
//! limits' bounded speed, then the backend's own safe state.

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{
    Backend, BackendConfig, DynNode, End, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage,
};
use rths_messages::{ActuatorCommand, DamperCommand, PlantMeasurement, keys::topics};
use rths_models::{
    assembly,
    damper::Kinematics,
    plant::{Interlocked, PlantBackend, PlantFault, SimPlant, Trial},
};

pub static KIND: Kind = Kind {
    name: "plant",
    about: "one physical substructure behind its backend (sim, or a lab's target)",
    per_substructure: true,
    section: None,
    build,
};

/// The simulated plant: the model's own physics as the backend.
pub static SIM: Backend = Backend {
    name: "sim",
    section: None,
    check: |_| Ok(()),
    open: |_, sim| Ok(Box::new(sim)),
};

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let sub = setup.substructure()?;
    let sim = assembly::plant(setup.model, &sub)
        .map_err(|e| bad_input(format!("{}: {e}", setup.source)))?;
    let backend = setup.backend()?;
    let config = BackendConfig {
        section: setup.node.backend_section.clone(),
        field: format!(
            "{}.{}",
            setup.node.field,
            backend.section.unwrap_or("backend")
        ),
        mode: setup.mode,
        dt: 1.0 / setup.model.run.rate_hz,
        max_age_steps: setup.max_age_steps,
    };
    if backend.section.is_some() && config.section.is_none() {
        return Err(bad_input(format!(
            "{}: backend {:?} needs its [{}] table (the node's own, or the launch file's)",
            setup.node.field,
            backend.name,
            backend.section.unwrap_or_default()
        )));
    }
    (backend.check)(&config)?;
    let i = sub.index;
    let step = ports.stage("step");
    Ok(Box::new(Plant {
        command: ports.input(step, &topics::command(i), ActuatorCommand::default(), 0)?,
        // The damper's command of step k − 1 is in force at step k: the
        // damper computes it from this step's measurement.
        voltage: if sub.has_damper() {
            let v0 = assembly::initial_voltage(setup.model);
            Some(ports.input(
                step,
                &topics::damper_command(i),
                DamperCommand { v: v0, fc: 0.0 },
                1,
            )?)
        } else {
            None
        },
        out: ports.output(step, &topics::measurement(i))?,
        plant: None,
        unopened: Some(Box::new(Unopened {
            sim,
            backend,
            config,
        })),
        held: Kinematics::default(),
    }))
}

/// The plant as built: the simulated plant with its interlocks, and the
/// backend to open in its place.
struct Unopened {
    sim: Interlocked<SimPlant>,
    backend: &'static Backend,
    config: BackendConfig,
}

/// The specimen behind the interlocks: the simulated one by a direct call
/// (the in-process simulation's hot loop), any other backend as an object.
enum Specimen {
    Sim(Box<SimPlant>),
    Other(Box<dyn PlantBackend>),
}

impl PlantBackend for Specimen {
    #[inline]
    fn set_trial(&mut self, trial: Trial) -> Result<(), PlantFault> {
        match self {
            Specimen::Sim(s) => s.set_trial(trial),
            Specimen::Other(b) => b.set_trial(trial),
        }
    }

    #[inline]
    fn daq_response(&mut self) -> Result<rths_models::plant::PlantMeasurement, PlantFault> {
        match self {
            Specimen::Sim(s) => s.daq_response(),
            Specimen::Other(b) => b.daq_response(),
        }
    }

    fn begin_safe_state(&mut self) {
        match self {
            Specimen::Sim(s) => s.begin_safe_state(),
            Specimen::Other(b) => b.begin_safe_state(),
        }
    }

    fn safe_state(&mut self) -> Result<(), PlantFault> {
        match self {
            Specimen::Sim(s) => s.safe_state(),
            Specimen::Other(b) => b.safe_state(),
        }
    }

    fn describe(&self) -> String {
        match self {
            Specimen::Sim(s) => s.describe(),
            Specimen::Other(b) => b.describe(),
        }
    }

    fn counts(&self) -> Vec<(&'static str, u64)> {
        match self {
            Specimen::Sim(s) => s.counts(),
            Specimen::Other(b) => b.counts(),
        }
    }
}

pub struct Plant {
    /// The plant behind its backend, once [`Node::prepare`] opened it.
    plant: Option<Interlocked<Specimen>>,
    unopened: Option<Box<Unopened>>,
    command: Input<ActuatorCommand>,
    voltage: Option<Input<DamperCommand>>,
    out: Output<PlantMeasurement>,
    /// The last command applied.
    held: Kinematics,
}

impl Node for Plant {
    /// Opens the backend: the simulated plant, or the lab's target.
    fn prepare(&mut self) -> Result<()> {
        if let Some(u) = self.unopened.take() {
            let specimen = if std::ptr::eq(u.backend, &SIM) {
                Specimen::Sim(Box::new(u.sim.backend().clone()))
            } else {
                Specimen::Other((u.backend.open)(&u.config, u.sim.backend().clone())?)
            };
            self.plant = Some(u.sim.with_backend(specimen));
        }
        Ok(())
    }

    #[inline]
    fn step<I: Io + ?Sized>(&mut self, _: Stage, io: &mut I) -> Result<(), Fault> {
        let cmd = io.read(&mut self.command)?;
        let c = Kinematics { x: cmd.x, v: cmd.v };
        let v = match self.voltage.as_mut() {
            Some(input) => io.read(input)?.v,
            None => 0.0,
        };
        let k = io.k();
        let rate = io.run().rate_hz;
        let plant = self
            .plant
            .as_mut()
            .ok_or_else(|| Fault::new("plant: its backend was not opened"))?;
        let m = plant
            .step(Trial {
                actuator: c,
                damper_command: v,
            })
            .map_err(|e| {
                let t = k as f64 / rate;
                Fault::new(format!("plant at step {k} (t = {t:.4} s): {e}"))
            })?;
        self.held = c;
        io.publish(&self.out, PlantMeasurement { fd: m.fd, xm: m.xm })
    }

    /// Safe state, however the steps ended: the damper switched off, the
    /// actuator held at its last position, then ramped back to zero at a
    /// bounded speed, then the backend's own safe state.
    fn finish(&mut self, end: &End) -> Option<String> {
        let held = self.held.x;
        let Some(plant) = self.plant.as_mut() else {
            return Some("safe state: the backend was never opened".to_string());
        };
        let detail = match plant.return_to_zero(held) {
            Ok(r) => format!(
                "safe state: damper 0 V; actuator held at {:.6} m after {} steps, returned to 0 at ≤ {:.4} m/s in {:.3} s (final {:.2e} m)",
                r.from_m, end.steps, r.peak_speed_m_s, r.seconds, r.final_m
            ),
            Err(e) => format!(
                "safe state: damper 0 V; actuator held at {held:.6} m (return to zero stopped: {e})"
            ),
        };
        Some(format!("{detail}; backend: {}", plant.backend().describe()))
    }

    fn counts(&self) -> Vec<(&'static str, u64)> {
        self.plant
            .as_ref()
            .map_or_else(Vec::new, |p| p.backend().counts())
    }
}
