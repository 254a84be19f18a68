//! The actuator (tracking) controller node of one physical substructure:
//! turns its desired motion into the actuator command (pass-through,
//! polynomial extrapolation, the model-based inverse, RIAC or PI-lead:
//! `[tracking]` of the substructure). A compensator that learns from the
//! measured displacement (adaptive inverse, feedback) has a second stage
//! that reads the plant's measurement after each command, as the loop
//! makes it.

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{DynNode, End, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage};
use rths_messages::{ActuatorCommand, Desired, Mode, PlantMeasurement, keys::topics};
use rths_models::{
    assembly,
    damper::Kinematics,
    guard::{OnTrip, Slew},
    tracking::{Lead, LoopDelay, Tracking},
};

pub static KIND: Kind = Kind {
    name: "actuator",
    about: "tracking compensation of one substructure's actuator command",
    per_substructure: true,
    section: None,
    build,
};

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let sub = setup.substructure()?;
    let tracking = assembly::tracking(setup.model, &sub)
        .map_err(|e| bad_input(format!("{}: {}: {e}", setup.source, sub.field("tracking"))))?;
    let i = sub.index;
    let command = ports.stage("command");
    let desired = ports.input(command, &topics::desired(i), Desired::default(), 0)?;
    let out = ports.output(command, &topics::command(i))?;
    let measured = if tracking.learns() {
        let observe = ports.stage("observe");
        Some(ports.input(
            observe,
            &topics::measurement(i),
            PlantMeasurement::default(),
            0,
        )?)
    } else {
        None
    };
    let rate = setup.model.run.rate_hz;
    let resync_speed = Slew::speed_within(sub.limits.as_ref());
    Ok(Box::new(Actuator {
        command,
        out,
        desired,
        measured,
        tracking,
        resync: None,
        resyncs: 0,
        resync_speed,
        resync_after: ((RESYNC_AFTER_S * rate).ceil() as u64).max(2),
        dt: 1.0 / rate,
        observed: None,
        fed: None,
        c: Kinematics::default(),
        lead: Lead::default(),
        delay: LoopDelay::default(),
    }))
}

/// A gap in the desired samples longer than this [s] (a stalled host, a
/// stalled link) is resynced: the command slews from where it was to the
/// compensator's at a bounded speed instead of jumping there.
const RESYNC_AFTER_S: f64 = 0.005;

pub struct Actuator {
    tracking: Tracking,
    /// After a stall: the bounded-rate move back to the compensator's
    /// command, its speed [m/s] and the gap that starts one [steps].
    resync: Option<Slew>,
    resyncs: u64,
    resync_speed: f64,
    resync_after: u64,
    dt: f64,
    command: Stage,
    out: Output<ActuatorCommand>,
    desired: Input<Desired>,
    /// The learning compensator's measurement input.
    measured: Option<Input<PlantMeasurement>>,
    /// The step of the last measurement the compensator learnt from.
    observed: Option<u64>,
    /// The compensator's history must be the desired signal itself, one
    /// entry per desired step: a repeated or skipped sample would look like
    /// a staircase to the extrapolation and be amplified. The last desired
    /// step fed, and its kinematics.
    fed: Option<(u64, Kinematics)>,
    /// The command of this step.
    c: Kinematics,
    /// Realtime: the lead of the desired motion by the loop delay it sees
    /// (none in lockstep, where it passes the desired motion unchanged).
    lead: Lead,
    delay: LoopDelay,
}

impl Actuator {
    /// Feeds the compensator the desired steps that came since the last
    /// one fed (realtime may skip some: they are interpolated) and takes the
    /// command from the newest; with nothing new, holds the last command.
    /// Lockstep reads each step's own: it feeds it.
    fn follow<I: Io + ?Sized>(&mut self, io: &mut I) -> Result<Kinematics, Fault> {
        // Field by field: the numerical node stored them so, and a load as
        // wide as the whole sample would wait for those stores to drain.
        let d = io.read(&mut self.desired)?;
        let (now, force_age) = (Kinematics { x: d.x, v: d.v }, d.force_age);
        if io.run().mode == Mode::Lockstep {
            // Every step's desired motion, in order: nothing to fill in,
            // and neither a lead nor a loop delay.
            let c = self.tracking.command(now);
            self.c = c;
            return Ok(c);
        }
        self.follow_realtime(now, force_age, io.k());
        Ok(self.c)
    }

    /// Realtime's part of [`Self::follow`]: the newest desired sample `d`
    /// at step `k`, the ones it skipped interpolated, led by the loop delay.
    #[inline(never)]
    fn follow_realtime(&mut self, now: Kinematics, force_age: u32, k: u64) {
        let Some(dk) = self.desired.k() else {
            return;
        };
        let (lead, tracking) = (&mut self.lead, &mut self.tracking);
        let mut feed = |x: Kinematics| {
            lead.push(x);
            tracking.command(lead.output())
        };
        match self.fed {
            Some((lk, prev)) if dk > lk => {
                if dk > lk + self.resync_after && self.resync.is_none() {
                    self.resync = Some(Slew::new(self.c.x, self.resync_speed, self.dt));
                }
                for j in lk + 1..dk {
                    let f = (j - lk) as f64 / (dk - lk) as f64;
                    feed(Kinematics {
                        x: prev.x + f * (now.x - prev.x),
                        v: prev.v + f * (now.v - prev.v),
                    });
                }
            }
            Some(_) => return, // nothing new
            None => {}
        }
        let c = feed(now);
        self.c = match self.resync.as_mut() {
            Some(slew) => {
                let c = slew.toward(c);
                if slew.done() {
                    self.resync = None;
                    self.resyncs += 1;
                }
                c
            }
            None => c,
        };
        self.fed = Some((dk, now));
        self.delay
            .record(k.saturating_sub(dk), u64::from(force_age));
    }
}

impl Node for Actuator {
    fn step<I: Io + ?Sized>(&mut self, stage: Stage, io: &mut I) -> Result<(), Fault> {
        if stage == self.command {
            let c = self.follow(io)?;
            if let Some(t) = self.tracking.trip()
                && t.action == OnTrip::Abort
            {
                return Err(Fault::new(t.to_string()));
            }
            let run = io.run();
            if run.mode == Mode::Realtime && run.params.lead_loop_delay && io.k().is_multiple_of(64)
            {
                self.lead.set_target(self.delay.lead_steps());
            }
            return io.publish(&self.out, ActuatorCommand { x: c.x, v: c.v });
        }
        // The measurement that follows this command, each new one once.
        if let Some(m) = self.measured.as_mut() {
            let xm = io.read(m)?.xm;
            if let Some(mk) = m.k()
                && self.observed.is_none_or(|o| mk > o)
            {
                self.tracking.observe(xm);
                self.observed = Some(mk);
            }
        }
        Ok(())
    }

    /// The compensator's learnt model and, in realtime, the loop delay and
    /// lead.
    fn finish(&mut self, end: &End) -> Option<String> {
        let mut detail: Vec<String> = self.tracking.learned().into_iter().collect();
        if let Some(t) = self.tracking.trip()
            && t.action == OnTrip::Fallback
        {
            detail.push(format!("{t} at {:.3} s", t.step as f64 / end.run.rate_hz));
        }
        let run = end.run;
        if self.resyncs > 0 {
            detail.push(format!(
                "{} stall{} of the desired motion resynced at ≤ {} m/s",
                self.resyncs,
                if self.resyncs == 1 { "" } else { "s" },
                self.resync_speed
            ));
        }
        if run.mode == Mode::Realtime {
            let (a, b) = self.delay.medians();
            let ms = |n: u64| 1e3 * n as f64 / run.rate_hz;
            detail.push(format!(
                "loop delay: desired {a} steps old on arrival + force {b} steps old at the numerical node = {:.1} ms; {}",
                ms(a + b),
                if run.params.lead_loop_delay {
                    format!(
                        "led by {:.1} steps ({:.1} ms)",
                        self.lead.steps(),
                        1e3 * self.lead.steps() / run.rate_hz
                    )
                } else {
                    "not compensated (lead_loop_delay = false)".to_string()
                }
            ));
        }
        (!detail.is_empty()).then(|| detail.join("; "))
    }
}
