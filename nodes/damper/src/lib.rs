//! The damper (semi-active) controller node: passive-off, passive-on or
//! clipped-optimal with the LQG estimator (Eq. 4.4–4.15), for every
//! physical substructure that holds an MR damper; publishes each one's
//! command voltage.

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{DynNode, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage};
use rths_messages::{DamperCommand, PlantMeasurement, Response, keys::topics};
use rths_models::{
    assembly,
    control::{DamperController, Measurement},
    sample::MAX_SUBSTRUCTURES,
};

pub static KIND: Kind = Kind {
    name: "damper",
    about: "semi-active damper control (Eq. 4.4) of every MR damper",
    per_substructure: false,
    section: None,
    build,
};

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let dampers: Vec<usize> = assembly::dampers(setup.model)
        .iter()
        .map(|s| s.index)
        .collect();
    let command = ports.stage("command");
    // A model without a damper leaves the node nothing to command: it
    // reads nothing and publishes nothing (a launch file made for the
    // seed's model runs a bare structure unchanged).
    if dampers.is_empty() {
        return Ok(Box::new(Idle));
    }
    let controller = assembly::controller(setup.model, setup.structure)
        .map_err(|e| bad_input(format!("{}: controller: {e}", setup.source)))?;
    Ok(Box::new(Damper {
        controller,
        response: ports.input(command, topics::RESPONSE, Response::default(), 0)?,
        measured: dampers
            .iter()
            .map(|i| {
                ports.input(
                    command,
                    &topics::measurement(*i),
                    PlantMeasurement::default(),
                    0,
                )
            })
            .collect::<Result<_>>()?,
        out: dampers
            .iter()
            .map(|i| ports.output(command, &topics::damper_command(*i)))
            .collect::<Result<_>>()?,
    }))
}

pub struct Damper {
    controller: DamperController,
    response: Input<Response>,
    measured: Vec<Input<PlantMeasurement>>,
    out: Vec<Output<DamperCommand>>,
}

impl Node for Damper {
    #[inline]
    fn step<I: Io + ?Sized>(&mut self, _: Stage, io: &mut I) -> Result<(), Fault> {
        let n = self.measured.len();
        let (mut xd, mut fd) = ([0.0; MAX_SUBSTRUCTURES], [0.0; MAX_SUBSTRUCTURES]);
        for ((x, f), m) in xd.iter_mut().zip(&mut fd).zip(&mut self.measured) {
            let p = io.read(m)?;
            (*x, *f) = (p.xm, p.fd);
        }
        let mut v = [0.0; MAX_SUBSTRUCTURES];
        let accel = &io.read(&mut self.response)?.a;
        self.controller.command(
            &Measurement {
                accel,
                xd: &xd[..n],
                fd: &fd[..n],
            },
            &mut v[..n],
        );
        for (j, (out, v)) in self.out.iter().zip(v).enumerate() {
            let fc = self.controller.desired_force(j);
            io.publish(out, DamperCommand { v, fc })?;
        }
        Ok(())
    }
}

/// The damper node of a model with no damper.
struct Idle;

impl Node for Idle {
    fn step<I: Io + ?Sized>(&mut self, _: Stage, _: &mut I) -> Result<(), Fault> {
        Ok(())
    }

    fn finish(&mut self, _: &rths_graph::End) -> Option<String> {
        Some("no damper to command: the model has none (damper.model = \"none\")".into())
    }
}
