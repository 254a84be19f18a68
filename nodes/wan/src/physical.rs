//! `wan-physical`: the physical site's end of the link for one physical
//! substructure. Three stages: `play` (the motion that came, played out at
//! the constant delay to the actuator), `answer` (the plant's measurement
//! back, with the step it answers) and, with a damper, `command` (the
//! damper command, at the same delay, to the plant).

use anyhow::Result;
use rths_graph::{DynNode, End, Fault, Input, Io, Kind, Node, Output, Ports, Setup, Stage};
use rths_messages::{
    DamperCommand, Desired, Mode, PlantMeasurement, WanCommand, WanMeasurement, WanMotion,
    keys::topics,
};
use rths_models::{
    assembly,
    coupling::{Motion, Playout},
};

use crate::{Options, take_new};

pub static PHYSICAL: Kind = Kind {
    name: "wan-physical",
    about: "the physical site's end of a long link: the motion played out at a constant delay",
    per_substructure: true,
    section: Some("coupling"),
    build,
};

fn build(setup: &Setup, ports: &mut Ports) -> Result<Box<dyn DynNode>> {
    let sub = setup.substructure()?;
    let o = Options::of(setup)?;
    let i = sub.index;
    let rate = setup.model.run.rate_hz;
    // Lockstep has no jitter: the first sample's delay is the link's.
    let playout = match setup.mode {
        Mode::Lockstep => Playout::new(1, 1, 0, 1.0 / rate),
        Mode::Realtime => Playout::new(
            1,
            ((o.settle_s * rate).ceil() as usize).max(1),
            (o.margin_ms * 1e-3 * rate).ceil() as u64,
            1.0 / rate,
        ),
    };
    let play = ports.stage("play");
    let answer = ports.stage("answer");
    let u0 = assembly::initial_voltage(setup.model);
    let command = if sub.has_damper() {
        let stage = ports.stage("command");
        Some(Command {
            stage,
            input: ports.stream(stage, &topics::uplink_command(i), WanCommand::default())?,
            out: ports.output(stage, &topics::played_command(i))?,
            playout: Playout::new(1, usize::MAX, 0, 1.0 / rate),
            last: 0,
            missing: 0,
        })
    } else {
        None
    };
    Ok(Box::new(WanPhysical {
        i,
        play,
        answer,
        motion_in: ports.stream(play, &topics::uplink(i), WanMotion::default())?,
        desired_out: ports.output(play, &topics::played(i))?,
        measured: ports.input(answer, &topics::measured(i), PlantMeasurement::default(), 0)?,
        answer_out: ports.output(answer, &topics::downlink(i))?,
        command,
        playout,
        u0,
        rate,
        last: 0,
        missing: 0,
        playing: None,
        answered: 0,
    }))
}

struct Command {
    stage: Stage,
    input: Input<WanCommand>,
    out: Output<DamperCommand>,
    /// Played at the motion's delay once that is fixed.
    playout: Playout,
    last: u64,
    missing: u64,
}

pub struct WanPhysical {
    i: usize,
    play: Stage,
    answer: Stage,
    motion_in: Input<WanMotion>,
    desired_out: Output<Desired>,
    measured: Input<PlantMeasurement>,
    answer_out: Output<WanMeasurement>,
    command: Option<Command>,
    playout: Playout,
    u0: f64,
    rate: f64,
    /// The number of the newest motion sample taken, and the numbers
    /// skipped.
    last: u64,
    missing: u64,
    /// The numerical step this step plays, if any yet.
    playing: Option<u64>,
    answered: u64,
}

impl Node for WanPhysical {
    fn step<I: Io + ?Sized>(&mut self, stage: Stage, io: &mut I) -> Result<(), Fault> {
        let p = io.k();
        if stage == self.play {
            let playout = &mut self.playout;
            take_new(
                io,
                &mut self.motion_in,
                &mut self.last,
                &mut self.missing,
                |s| {
                    let m = Motion {
                        x: s.x,
                        v: s.v,
                        command_v: 0.0,
                    };
                    playout.push(s.step, m, p);
                },
            )?;
            let held = self.playout.counts.held;
            let played = self.playout.play(p);
            // A held motion is not the step's: its measurement answers no
            // step.
            self.playing = played
                .filter(|_| self.playout.counts.held == held)
                .and(self.playout.delay.and_then(|d| p.checked_sub(d)));
            // Before the first sample's turn the specimen stays at rest.
            let m = played.unwrap_or_default();
            return io.publish(
                &self.desired_out,
                Desired {
                    x: m.x,
                    v: m.v,
                    force_age: 0,
                },
            );
        }
        if stage == self.answer {
            let m = *io.read(&mut self.measured)?;
            let Some(answers) = self.playing else {
                return Ok(());
            };
            self.answered += 1;
            return io.publish(
                &self.answer_out,
                WanMeasurement {
                    n: self.answered,
                    step: p,
                    answers,
                    fd: m.fd,
                    xm: m.xm,
                },
            );
        }
        if let Some(c) = &mut self.command
            && stage == c.stage
        {
            let playout = &mut c.playout;
            take_new(io, &mut c.input, &mut c.last, &mut c.missing, |s| {
                let m = Motion {
                    x: 0.0,
                    v: 0.0,
                    command_v: s.v,
                };
                playout.push(s.step, m, p);
            })?;
            if c.playout.delay.is_none()
                && let Some(d) = self.playout.delay
            {
                c.playout.set_delay(d);
            }
            let v = c.playout.play(p).map_or(self.u0, |m| m.command_v);
            return io.publish(&c.out, DamperCommand { v, fc: 0.0 });
        }
        Ok(())
    }

    fn finish(&mut self, _end: &End) -> Option<String> {
        let c = &self.playout.counts;
        let (lo, hi, sum, n) = self.playout.tracked;
        let ms = |steps: f64| steps / self.rate * 1e3;
        let tracked = if n > 0 {
            format!(
                "; one-way delay since {:.1}/{:.1}/{:.1} ms (min/mean/max)",
                ms(lo as f64),
                ms(sum as f64 / n as f64),
                ms(hi as f64)
            )
        } else {
            String::new()
        };
        Some(format!(
            "playout {}: delay {}{tracked}; received {}, late {}, missing at their turn {}, held {}, lost on the link {}",
            self.i,
            self.playout
                .delay
                .map_or("never fixed".to_string(), |d| format!(
                    "{d} steps ({:.1} ms)",
                    ms(d as f64)
                )),
            c.received,
            c.late,
            c.missing,
            c.held,
            self.missing + self.command.as_ref().map_or(0, |c| c.missing)
        ))
    }

    fn counts(&self) -> Vec<(&'static str, u64)> {
        let c = &self.playout.counts;
        vec![
            ("playout_delay_steps", self.playout.delay.unwrap_or(0)),
            ("late", c.late),
            ("missing_at_turn", c.missing),
            ("held", c.held),
            ("lost", self.missing),
        ]
    }
}
