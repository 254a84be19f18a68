//! A node kind and a plant backend of the tests' own, registered the way
//! docs/extending.md says a lab registers its own: each is this one file
//! plus one line in `src/bin/rths-probe.rs`.
//!
//! - [`SCALE`] (`ground-scale`): reads the ground acceleration and
//!   publishes it halved on `probe/accel` (a shake-table filter a lab puts
//!   between the record and the structure; a launch file remaps the
//!   numerical node's `ground/accel` to it).
//! - [`SPRING`] (`spring`): a linear spring of `[spring] stiffness_N_m` as
//!   the specimen: the measured force is the stiffness times the commanded
//!   displacement.

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{
    Backend, BackendConfig, DynNode, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage,
};
use rths_messages::{GroundSample, keys::topics};
use rths_models::plant::{PlantBackend, PlantFault, PlantMeasurement, SimPlant, Trial};

/// The topic the scaled ground motion goes to.
pub const SCALED: &str = "probe/accel";

pub static SCALE: Kind = Kind {
    name: "ground-scale",
    about: "the ground acceleration halved (a test kind)",
    per_substructure: false,
    section: None,
    build,
};

fn build(_: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let s = ports.stage("scale");
    Ok(Box::new(Scale {
        input: ports.input(s, topics::GROUND, GroundSample::default(), 0)?,
        out: ports.output(s, SCALED)?,
    }))
}

struct Scale {
    input: Input<GroundSample>,
    out: Output<GroundSample>,
}

impl Node for Scale {
    fn step<I: Io + ?Sized>(&mut self, _: Stage, io: &mut I) -> Result<(), Fault> {
        let ag = io.read(&mut self.input)?.ag;
        io.publish(&self.out, GroundSample { ag: 0.5 * ag })
    }
}

pub static SPRING: Backend = Backend {
    name: "spring",
    section: Some("spring"),
    check: |c| stiffness(c).map(|_| ()),
    open: |c, _: SimPlant| {
        Ok(Box::new(Spring {
            k: stiffness(c)?,
            x: 0.0,
        }))
    },
};

/// `[spring] stiffness_N_m`, positive.
fn stiffness(c: &BackendConfig) -> Result<f64> {
    let k = c
        .section
        .as_ref()
        .and_then(|s| s.get("stiffness_N_m"))
        .and_then(toml::Value::as_float)
        .ok_or_else(|| bad_input(format!("{}.stiffness_N_m: a number [N/m]", c.field)))?;
    if !(k.is_finite() && k > 0.0) {
        return Err(bad_input(format!(
            "{}.stiffness_N_m: a positive stiffness, got {k}",
            c.field
        )));
    }
    Ok(k)
}

struct Spring {
    k: f64,
    x: f64,
}

impl PlantBackend for Spring {
    fn set_trial(&mut self, trial: Trial) -> Result<(), PlantFault> {
        self.x = trial.actuator.x;
        Ok(())
    }

    fn daq_response(&mut self) -> Result<PlantMeasurement, PlantFault> {
        Ok(PlantMeasurement {
            fd: self.k * self.x,
            xm: self.x,
        })
    }

    fn describe(&self) -> String {
        format!("a spring of {} N/m", self.k)
    }
}
