//! `wan-numerical`: the numerical site's end of the link for one physical
//! substructure. Three stages: `send` (the desired motion across),
//! `couple` (the measurements that came back, then the force the structure
//! steps on, published as the substructure's measurement) and, with a
//! damper, `command` (the damper controller's command across).

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{DynNode, End, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage};
use rths_messages::{
    CouplingState, DamperCommand, Desired, PlantMeasurement, WanCommand, WanMeasurement, WanMotion,
    keys::topics,
};
use rths_models::{
    assembly,
    coupling::{EnergyMonitor, PARTS, Rls, SmithPredictor, SpecimenModel},
    damper::Kinematics,
};

use crate::{Options, Scheme, take_new};

pub static NUMERICAL: Kind = Kind {
    name: "wan-numerical",
    about: "the numerical site's end of a long link: the motion sent, the specimen's force predicted",
    per_substructure: true,
    section: Some("coupling"),
    build,
};

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let sub = setup.substructure()?;
    let o = Options::of(setup)?;
    let i = sub.index;
    let rate = setup.model.run.rate_hz;
    let field = format!("{}.coupling.model_error", setup.node.field);
    let (model, rls, correction_hz) = match o.scheme {
        Scheme::Smith => (
            assembly::specimen_model(setup.model, &sub, &o.model_error, &field)
                .map_err(|e| bad_input(format!("{}: {e}", setup.source)))?,
            o.rls
                .then(|| Rls::new((-1.0 / (o.rls_memory_s * rate)).exp(), o.rls_confidence_n2))
                .transpose()
                .map_err(|e| bad_input(format!("{}: {e}", setup.node.field)))?,
            (o.correction_hz > 0.0).then_some(o.correction_hz),
        ),
        Scheme::Naive => (SpecimenModel::None, None, None),
    };
    let send = ports.stage("send");
    let couple = ports.stage("couple");
    let u0 = assembly::initial_voltage(setup.model);
    let command = if sub.has_damper() {
        let stage = ports.stage("command");
        Some(Command {
            stage,
            input: ports.input(
                stage,
                &topics::damper_command(i),
                DamperCommand { v: u0, fc: 0.0 },
                0,
            )?,
            out: ports.output(stage, &topics::uplink_command(i))?,
            sent: 0,
        })
    } else {
        None
    };
    Ok(Box::new(WanNumerical {
        i,
        send,
        couple,
        desired: ports.input(send, &topics::desired(i), Desired::default(), 0)?,
        motion_out: ports.output(send, &topics::uplink(i))?,
        answers: ports.stream(couple, &topics::downlink(i), WanMeasurement::default())?,
        force_out: ports.output(couple, &topics::measurement(i))?,
        state_out: ports.output(couple, &topics::coupling(i))?,
        command,
        predictor: SmithPredictor::new(model, rls, correction_hz, rate),
        monitor: EnergyMonitor::new(o.energy_ratio, o.energy_floor_j),
        scheme: o.scheme,
        dt: 1.0 / rate,
        motion: Kinematics { x: 0.0, v: 0.0 },
        command_v: u0,
        sent: 0,
        last_answer: 0,
        missing: 0,
        answered_at: None,
        earlier: Vec::with_capacity(64),
    }))
}

struct Command {
    stage: Stage,
    input: Input<DamperCommand>,
    out: Output<WanCommand>,
    sent: u64,
}

pub struct WanNumerical {
    i: usize,
    send: Stage,
    couple: Stage,
    desired: Input<Desired>,
    motion_out: Output<WanMotion>,
    answers: Input<WanMeasurement>,
    force_out: Output<PlantMeasurement>,
    state_out: Output<CouplingState>,
    command: Option<Command>,
    predictor: SmithPredictor,
    monitor: EnergyMonitor,
    scheme: Scheme,
    dt: f64,
    /// This step's desired motion.
    motion: Kinematics,
    /// The damper command in force at this step (the previous step's).
    command_v: f64,
    sent: u64,
    /// The number of the newest answer taken, and the numbers skipped.
    last_answer: u64,
    missing: u64,
    /// The newest numerical step answered before this one.
    answered_at: Option<u64>,
    /// This step's answers of earlier steps (kept to reuse its memory).
    earlier: Vec<WanMeasurement>,
}

impl WanNumerical {
    /// The measurement of step `a.answers` (< k): the predictor learns
    /// from it, and the monitor counts the energy the force stepped on
    /// then put in. A fault when that passes its bound.
    fn answered(&mut self, a: &WanMeasurement, k: u64) -> Result<(), Fault> {
        let Some(used) = self.predictor.measured(a.answers, a.fd, k) else {
            return Ok(());
        };
        let steps = self
            .answered_at
            .map_or(1, |j| a.answers.saturating_sub(j).max(1));
        self.answered_at = Some(a.answers);
        self.monitor
            .add(a.fd, used.force, used.v, steps as f64 * self.dt);
        if self.monitor.tripped() {
            let m = &self.monitor;
            return Err(Fault::new(format!(
                "wan-numerical {}: stability monitor: the coupling added {:.1} J by step {k}, past its bound {:.1} J \
                 ({} × the {:.1} J the specimen's force exchanged + {} J): the force it steps on is not the specimen's; stopping",
                self.i,
                m.added_j,
                m.bound_j(),
                m.ratio,
                m.exchanged_j,
                m.floor_j
            )));
        }
        Ok(())
    }

    fn state(&self) -> CouplingState {
        CouplingState {
            theta: self
                .predictor
                .rls
                .as_ref()
                .map_or([1.0; PARTS], |r| r.theta),
            correction: self.predictor.correction,
            added_j: self.monitor.added_j,
            exchanged_j: self.monitor.exchanged_j,
            round_trip_steps: self.predictor.round_trip_steps,
        }
    }
}

impl Node for WanNumerical {
    fn step<I: Io + ?Sized>(&mut self, stage: Stage, io: &mut I) -> Result<(), Fault> {
        let k = io.k();
        if stage == self.send {
            let d = *io.read(&mut self.desired)?;
            self.motion = Kinematics { x: d.x, v: d.v };
            self.sent += 1;
            return io.publish(
                &self.motion_out,
                WanMotion {
                    n: self.sent,
                    step: k,
                    x: d.x,
                    v: d.v,
                },
            );
        }
        if stage == self.couple {
            let mut now = None;
            let earlier = &mut self.earlier;
            earlier.clear();
            take_new(
                io,
                &mut self.answers,
                &mut self.last_answer,
                &mut self.missing,
                |a| match a.answers.cmp(&k) {
                    std::cmp::Ordering::Less => earlier.push(a),
                    std::cmp::Ordering::Equal => now = Some(a),
                    std::cmp::Ordering::Greater => {}
                },
            )?;
            for j in 0..self.earlier.len() {
                let a = self.earlier[j];
                self.answered(&a, k)?;
            }
            let predicted = self.predictor.predict(k, self.motion, self.command_v);
            // The answer of this very step (no delay: lockstep): the
            // measurement itself.
            let (fd, xm) = match now {
                Some(a) => {
                    self.predictor.measured(k, a.fd, k);
                    self.answered_at = Some(k);
                    (a.fd, a.xm)
                }
                None => (predicted, self.motion.x),
            };
            if !fd.is_finite() {
                return Err(Fault::new(format!(
                    "wan-numerical {}: the predicted force is {fd} at step {k}",
                    self.i
                )));
            }
            io.publish(&self.force_out, PlantMeasurement { fd, xm })?;
            return io.publish(&self.state_out, self.state());
        }
        if let Some(c) = &mut self.command
            && stage == c.stage
        {
            let v = io.read(&mut c.input)?.v;
            self.command_v = v;
            c.sent += 1;
            return io.publish(
                &c.out,
                WanCommand {
                    n: c.sent,
                    step: k,
                    v,
                },
            );
        }
        Ok(())
    }

    fn finish(&mut self, _end: &End) -> Option<String> {
        let s = self.state();
        Some(format!(
            "coupling {}: {:?}; round trip {} steps; weights {:.3?}; energy added {:.2} J of {:.2} J exchanged; answers missing {}",
            self.i,
            self.scheme,
            s.round_trip_steps,
            s.theta,
            s.added_j,
            s.exchanged_j,
            self.missing
        ))
    }

    fn counts(&self) -> Vec<(&'static str, u64)> {
        vec![
            ("answers_missing", self.missing),
            ("round_trip_steps", self.predictor.round_trip_steps),
        ]
    }
}
