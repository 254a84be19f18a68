//! The numerical substructure node: integrates the structure model on the
//! measured forces of the physical substructures; publishes each one's
//! desired motion, then the floor responses. Two stages: the desired
//! motion is a state, known before the step's forces are; the response
//! needs them.

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{DynNode, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage};
use rths_messages::{
    Desired, Floors, GroundSample, Mode, PlantMeasurement, Response, keys::topics,
};
use rths_models::{assembly, numerical::NumericalSubstructure, sample::MAX_SUBSTRUCTURES};

pub static KIND: Kind = Kind {
    name: "numerical",
    about: "the structure model (numerical substructure)",
    per_substructure: false,
    section: None,
    build,
};

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let structure = assembly::numerical(setup.model, setup.structure)
        .map_err(|e| bad_input(format!("{}: {e}", setup.source)))?;
    let n = structure.substructures();
    let desired = ports.stage("desired");
    let desired_out = (1..=n)
        .map(|i| ports.output(desired, &topics::desired(i)))
        .collect::<Result<_>>()?;
    let respond = ports.stage("respond");
    Ok(Box::new(Numerical {
        desired,
        desired_out,
        // At rest until the first samples come.
        ground: ports.input(respond, topics::GROUND, GroundSample::default(), 0)?,
        measured: (1..=n)
            .map(|i| {
                ports.input(
                    respond,
                    &topics::measurement(i),
                    PlantMeasurement::default(),
                    0,
                )
            })
            .collect::<Result<_>>()?,
        response_out: ports.output(respond, topics::RESPONSE)?,
        structure,
    }))
}

pub struct Numerical {
    structure: NumericalSubstructure,
    desired: Stage,
    desired_out: Vec<Output<Desired>>,
    ground: Input<GroundSample>,
    measured: Vec<Input<PlantMeasurement>>,
    response_out: Output<Response>,
}

impl Node for Numerical {
    #[inline]
    fn step<I: Io + ?Sized>(&mut self, stage: Stage, io: &mut I) -> Result<(), Fault> {
        let k = io.k();
        if stage == self.desired {
            let realtime = io.run().mode == Mode::Realtime;
            for (i, (out, m)) in self.desired_out.iter().zip(&self.measured).enumerate() {
                let d = self.structure.desired(i);
                // How much older than step k − 1 (lockstep's) the force
                // is: 0 in lockstep.
                let force_age = match (realtime, m.k()) {
                    (true, Some(mk)) => {
                        u32::try_from(k.saturating_sub(1).saturating_sub(mk)).unwrap_or(u32::MAX)
                    }
                    _ => 0,
                };
                io.publish(
                    out,
                    Desired {
                        x: d.x,
                        v: d.v,
                        force_age,
                    },
                )?;
            }
            return Ok(());
        }
        let ag = io.read(&mut self.ground)?.ag;
        let mut forces = [0.0; MAX_SUBSTRUCTURES];
        for (f, m) in forces.iter_mut().zip(&mut self.measured) {
            *f = io.read(m)?.fd;
        }
        let forces = &forces[..self.measured.len()];
        let structure = &mut self.structure;
        io.publish_with(&self.response_out, |r: &mut Response| {
            structure.respond_into(forces, ag, [&mut r.x, &mut r.v, &mut r.a]);
            // A sum is finite only when every term is (a NaN or an
            // infinity carries through it).
            if !(r.x.iter().sum::<f64>() + r.a.iter().sum::<f64>()).is_finite() {
                return Err(Fault::new(format!(
                    "numerical: the structure diverged at step {k}"
                )));
            }
            r.ag = ag;
            r.fd = Floors::from_slice(forces);
            Ok(())
        })
    }
}
