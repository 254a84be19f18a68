//! The actuator (tracking) controller node: turns the desired damper
//! displacement into the actuator command (pass-through, polynomial
//! extrapolation or the model-based inverse, `[tracking]` in the model
//! file). The adaptive inverse also subscribes to the plant's measurement
//! and learns from it after each command, as the in-process run does.

use anyhow::Result;
use rths_messages::{ActuatorCommand, Body, Mode, keys::Topic};
use rths_models::{
    damper::Kinematics,
    tracking::{Lead, LoopDelay, Tracking},
};
use rths_node_runtime::{
    Input, LoopNode, NodeArgs, NodeContext, Start, TopicPublisher, expect_body, load, run_loop_node,
};

pub const ABOUT: &str = "rths actuator node: tracking compensation of the actuator command";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        "actuator",
        args,
        |launch| load::parts(launch).map(|p| p.tracking),
        |ctx, tracking| {
            Ok(Actuator {
                out: ctx.publisher(Topic::Command)?,
                desired: ctx.input(Topic::Desired)?,
                measured: if tracking.learns() {
                    Some(ctx.input(Topic::Measurement)?)
                } else {
                    None
                },
                tracking,
                observed: None,
                fed: None,
                c: Kinematics::default(),
                lead: Lead::default(),
                delay: LoopDelay::default(),
            })
        },
    )
}

struct Actuator {
    tracking: Tracking,
    out: TopicPublisher,
    desired: Input,
    /// The adaptive inverse's measurement input.
    measured: Option<Input>,
    /// Realtime: the step of the last measurement the inverse learnt from.
    observed: Option<u64>,
    /// Realtime: the compensator's history must be the desired signal
    /// itself, one entry per desired step: a repeated or skipped sample
    /// would look like a staircase to the extrapolation and be amplified.
    /// The last desired step fed, and its kinematics.
    fed: Option<(u64, Kinematics)>,
    /// The command of this step.
    c: Kinematics,
    /// Realtime: the lead of the desired motion by the loop delay it sees.
    lead: Lead,
    delay: LoopDelay,
}

impl Actuator {
    /// Realtime: feeds the compensator the desired steps that came since
    /// the last one fed (interpolating the ones that were skipped) and
    /// takes the command from the newest; with nothing new, holds the last
    /// command.
    fn follow(&mut self, ctx: &NodeContext, k: u64) {
        let max_age = ctx.launch.file.max_age_steps;
        let Some((dk, Body::Desired(d))) = self.desired.newest(k, max_age) else {
            return;
        };
        let now = Kinematics { x: d.x, v: d.v };
        let force_age = u64::from(d.force_age);
        let (lead, tracking) = (&mut self.lead, &mut self.tracking);
        let mut step = |x: Kinematics| {
            lead.push(x);
            tracking.command(lead.output())
        };
        match self.fed {
            Some((lk, prev)) if dk > lk => {
                for j in lk + 1..dk {
                    let f = (j - lk) as f64 / (dk - lk) as f64;
                    step(Kinematics {
                        x: prev.x + f * (now.x - prev.x),
                        v: prev.v + f * (now.v - prev.v),
                    });
                }
            }
            Some(_) => return, // nothing new
            None => {}
        }
        self.c = step(now);
        self.fed = Some((dk, now));
        self.delay.record(k.saturating_sub(dk), force_age);
    }
}

impl LoopNode for Actuator {
    fn step(&mut self, ctx: &NodeContext, start: &Start, k: u64) -> Result<()> {
        match start.mode {
            Mode::Lockstep => {
                let d = expect_body!(
                    self.desired.wait_step(k, ctx)?,
                    Body::Desired,
                    Topic::Desired
                )?;
                self.c = self.tracking.command(Kinematics { x: d.x, v: d.v });
            }
            Mode::Realtime => {
                self.follow(ctx, k);
                if ctx.launch.file.lead_loop_delay && k.is_multiple_of(64) {
                    self.lead.set_target(self.delay.lead_steps());
                }
            }
        }
        let c = self.c;
        self.out
            .publish(k, Body::Command(ActuatorCommand { x: c.x, v: c.v }))?;
        if let Some(m) = self.measured.as_mut() {
            match start.mode {
                // The measurement that follows this command, before the
                // next one: the in-process order.
                Mode::Lockstep => {
                    let p =
                        expect_body!(m.wait_step(k, ctx)?, Body::Measurement, Topic::Measurement)?;
                    self.tracking.observe(p.xm);
                }
                // Each new measurement once, as it arrives.
                Mode::Realtime => {
                    let max_age = ctx.launch.file.max_age_steps;
                    if let Some((mk, Body::Measurement(p))) = m.newest(k, max_age)
                        && self.observed.is_none_or(|o| mk > o)
                    {
                        self.tracking.observe(p.xm);
                        self.observed = Some(mk);
                    }
                }
            }
        }
        Ok(())
    }

    /// The inverse's learnt model and, in realtime, the loop delay and lead.
    fn finish(&mut self, ctx: &NodeContext, start: &Start, _outcome: &Result<()>) {
        let mut detail: Vec<String> = self.tracking.learned().into_iter().collect();
        if start.mode == Mode::Realtime {
            let (a, b) = self.delay.medians();
            let ms = |n: u64| 1e3 * n as f64 / start.rate_hz;
            detail.push(format!(
                "loop delay: desired {a} steps old on arrival + force {b} steps old at the numerical node = {:.1} ms; {}",
                ms(a + b),
                if ctx.launch.file.lead_loop_delay {
                    format!(
                        "led by {:.1} steps ({:.1} ms)",
                        self.lead.steps(),
                        1e3 * self.lead.steps() / start.rate_hz
                    )
                } else {
                    "not compensated (lead_loop_delay = false)".to_string()
                }
            ));
        }
        if !detail.is_empty() {
            ctx.set_detail(detail.join("; "));
        }
    }
}
