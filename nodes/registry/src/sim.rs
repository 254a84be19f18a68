//! The in-process simulation: a model's graph (or a launch file's) run by
//! the in-process executive ([`rths_graph::InProcess`]), the very node
//! steps the distributed graph runs, so a lockstep run over Zenoh gives
//! the same numbers by construction.
//!
//! The loop of one step, in the order the declarations give (seed's RTHS):
//! 1. ground-motion: ẍg[k];
//! 2. numerical: each substructure's desired motion from the structure
//!    state (its story's drift and drift velocity);
//! 3. actuator i: the tracking command from the desired motion;
//! 4. plant i: the actuator moves (Eq. 6.1/6.2), the damper advances from
//!    k−1 to k with v[k−1] held (RK4), its force (Eq. 4.1c), sensors read;
//! 5. numerical: the outputs y[k] with every force (Eq. 3.5, 3.7), then the
//!    ZOH step to k+1 with the forces and ẍg[k] held;
//! 6. damper: v[k] from the floor accelerations and each damper's
//!    displacement and force (Eq. 4.4).

use anyhow::Result;

use crate::Builtin;
use rths_app::{Launch, bad_input};
use rths_graph::{Context, Fault, Graph, InProcess, NodeSpec, Registry, RunInfo};
use rths_messages::{
    DamperCommand, Mode, Payload, PlantMeasurement, Response,
    keys::topics,
    row::{device, fill},
};
use rths_models::{assembly, config::ModelFile, sample::Sample, structure::Structure};

/// The node list a model's run needs: the ground motion, the numerical
/// substructure, the damper controller when a substructure holds a damper,
/// and an actuator and a plant for each substructure (`actuator`, `plant`
/// for the first, `actuator-2`, `plant-2`, … for the others).
pub fn model_specs(model: &ModelFile) -> Vec<NodeSpec> {
    let spec = |name: String, kind: &str, substructure: Option<usize>| NodeSpec {
        field: format!("node {name}"),
        name,
        kind: kind.to_string(),
        substructure,
        ..NodeSpec::default()
    };
    let mut specs = vec![
        spec("ground-motion".into(), "ground-motion", None),
        spec("numerical".into(), "numerical", None),
    ];
    for s in model.substructures() {
        let suffix = if s.index == 1 {
            String::new()
        } else {
            format!("-{}", s.index)
        };
        specs.push(spec(format!("actuator{suffix}"), "actuator", Some(s.index)));
        specs.push(spec(format!("plant{suffix}"), "plant", Some(s.index)));
    }
    if !assembly::dampers(model).is_empty() {
        specs.push(spec("damper".into(), "damper", None));
    }
    specs
}

/// The node list of a model's run with each physical substructure across
/// a long link ([`rths_node_wan`]): [`model_specs`], each actuator and
/// plant behind a `wan-physical` and the structure's force from a
/// `wan-numerical`, with the `coupling` options; with `one_way_ms`, a
/// `wan-delay` of that many milliseconds each way between them (register
/// [`rths_node_wan::DELAY`] with the registry), else none.
pub fn wan_specs(
    model: &ModelFile,
    coupling: Option<toml::Value>,
    one_way_ms: Option<f64>,
) -> Vec<NodeSpec> {
    use rths_node_wan::delayed;
    let mut specs = model_specs(model);
    let remap = |pairs: &[(String, String)]| pairs.iter().cloned().collect();
    for s in model.substructures() {
        let i = s.index;
        let measured = (topics::measurement(i), topics::measured(i));
        for spec in specs.iter_mut().filter(|n| n.substructure == Some(i)) {
            spec.remap = match spec.kind.as_str() {
                "actuator" => remap(&[(topics::desired(i), topics::played(i)), measured.clone()]),
                "plant" => remap(&[
                    (topics::damper_command(i), topics::played_command(i)),
                    measured.clone(),
                ]),
                _ => continue,
            };
        }
        let node = |kind: &str, remap, options: Option<toml::Value>| NodeSpec {
            name: format!("{kind}-{i}"),
            field: format!("node {kind}-{i}"),
            kind: kind.to_string(),
            substructure: Some(i),
            options,
            remap,
            ..NodeSpec::default()
        };
        let delayed_pair = |t: String| (t.clone(), delayed(&t));
        let (up, down) = match one_way_ms {
            Some(_) => (
                remap(&[
                    delayed_pair(topics::uplink(i)),
                    delayed_pair(topics::uplink_command(i)),
                ]),
                remap(&[delayed_pair(topics::downlink(i))]),
            ),
            None => Default::default(),
        };
        specs.push(node("wan-numerical", down, coupling.clone()));
        specs.push(node("wan-physical", up, coupling.clone()));
        if let Some(ms) = one_way_ms {
            let mut t = toml::Table::new();
            t.insert("one_way_ms".into(), ms.into());
            specs.push(node("wan-delay", Default::default(), Some(t.into())));
        }
    }
    specs
}

/// A graph run in-process, one measurement-table row a step.
pub struct Simulation {
    exec: InProcess<Builtin>,
    /// The slots of the responses and of each substructure's measurement
    /// and damper command.
    response: usize,
    devices: Vec<(usize, Option<usize>)>,
    sample: Sample,
    dt: f64,
    floors: usize,
    reads_at_end_of_step: bool,
}

impl Simulation {
    /// A model's graph ([`model_specs`]) at rest, its ground motion playing
    /// `accel` (one sample per step at the model's rate, [m/s²]; 0 after
    /// its end).
    pub fn from_model(model: &ModelFile, structure: &Structure, accel: Vec<f64>) -> Result<Self> {
        Self::from_specs(
            &crate::registry(),
            &model_specs(model),
            model,
            structure,
            accel,
        )
    }

    /// The graph of `specs`, in-process: a launch file's nodes
    /// ([`Registry::specs`]), the logger aside, each plant on its `sim`
    /// backend when `simulated` (the in-process twin of a run against a
    /// lab's target).
    pub fn from_launch(
        registry: &Registry,
        launch: &Launch,
        model: &ModelFile,
        structure: &Structure,
        accel: Vec<f64>,
    ) -> Result<Self> {
        let mut specs = registry.specs(launch)?;
        for s in &mut specs {
            s.backend = None;
            s.backend_section = None;
        }
        Self::from_specs(registry, &specs, model, structure, accel)
    }

    /// The graph of `specs` at rest.
    pub fn from_specs(
        registry: &Registry,
        specs: &[NodeSpec],
        model: &ModelFile,
        structure: &Structure,
        accel: Vec<f64>,
    ) -> Result<Self> {
        let rate = model.run.rate_hz;
        let steps = accel.len() as u64;
        let record = move || Ok(accel.clone());
        let graph = Graph::build(
            registry,
            specs,
            &Context {
                model,
                structure,
                source: &model.name,
                mode: Mode::Lockstep,
                max_age_steps: 2,
                record: &record,
            },
        )?;
        let mut graph = graph;
        for n in &mut graph.nodes {
            n.node
                .prepare()
                .map_err(|e| e.context(format!("node {}", n.spec.name)))?;
        }
        let exec = InProcess::with_nodes(graph, RunInfo::in_process(steps, rate), Builtin::of);
        let response = exec.slot::<Response>(topics::RESPONSE).ok_or_else(|| {
            bad_input(format!(
                "{}: the graph has no {}",
                model.name,
                topics::RESPONSE
            ))
        })?;
        let n = model.substructures().len();
        let devices = (1..=n)
            .map(|i| {
                let m = exec
                    .slot::<PlantMeasurement>(&topics::measurement(i))
                    .ok_or_else(|| {
                        bad_input(format!(
                            "{}: the graph has no {}",
                            model.name,
                            topics::measurement(i)
                        ))
                    })?;
                Ok((m, exec.slot::<DamperCommand>(&topics::damper_command(i))))
            })
            .collect::<Result<Vec<_>>>()?;
        let floors = structure.dofs();
        Ok(Self {
            exec,
            response,
            devices,
            sample: Sample::default(),
            dt: 1.0 / rate,
            floors,
            reads_at_end_of_step: model.csi_plant().ok().flatten().is_some(),
        })
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The floors its samples carry.
    pub fn floors(&self) -> usize {
        self.floors
    }

    /// The physical substructures its samples carry.
    pub fn substructures(&self) -> usize {
        self.devices.len()
    }

    /// Whether a sample's measured displacement `xd` is the plant's reading
    /// at the end of the step (the CSI plant's) rather than at its start:
    /// then sample k's `xd` is the displacement at t = (k + 1)·dt.
    pub fn reads_at_end_of_step(&self) -> bool {
        self.reads_at_end_of_step
    }

    /// Runs the next step; returns its row, or the fault (an interlock, a
    /// diverged model) that stopped it.
    #[inline]
    pub fn step(&mut self) -> Result<&Sample, Fault> {
        let k = self.exec.k();
        self.exec.step()?;
        let slots = self.exec.slots();
        let (measured, commands) = (PlantMeasurement::slots(slots), DamperCommand::slots(slots));
        let devices = &self.devices;
        fill(
            &mut self.sample,
            k as f64 * self.dt,
            &Response::slots(slots)[self.response],
            devices.len(),
            |i| {
                let (m, c) = devices[i];
                device(&measured[m], c.map(|c| &commands[c]))
            },
        );
        Ok(&self.sample)
    }

    /// Runs every step of the ground motion, calling `each` with every
    /// row, until the end or a fault.
    pub fn run(&mut self, mut each: impl FnMut(&Sample)) -> Result<(), Fault> {
        while self.exec.k() < self.exec.run().steps {
            each(self.step()?);
        }
        Ok(())
    }

    /// Every node's end (the plants' safe state), with its closing words.
    pub fn finish(&mut self, outcome: &Result<(), Fault>) -> Vec<(String, Option<String>)> {
        self.exec.finish(outcome)
    }
}
