//! The actuator (tracking) controller node: turns the desired damper
//! displacement into the actuator command (pass-through, polynomial
//! extrapolation or the model-based inverse, `[tracking]` in the model
//! file). The adaptive inverse also subscribes to the plant's measurement
//! and learns from it after each command, as the in-process run does.

use anyhow::Result;
use rths_app::load;
use rths_messages::{ActuatorCommand, Desired, Mode, NodeKind, PlantMeasurement};
use rths_models::{
    damper::Kinematics,
    tracking::{Lead, LoopDelay, Tracking},
};
use rths_node_runtime::{
    Input, LoopNode, NodeArgs, NodeContext, Output, Start, Step, run_loop_node,
};

pub const ABOUT: &str = "rths actuator node: tracking compensation of the actuator command";

pub fn main(args: &NodeArgs) -> i32 {
    run_loop_node(
        NodeKind::Actuator,
        args,
        |launch| load::parts(launch).map(|p| p.tracking),
        |ctx, tracking| {
            Ok(Actuator {
                out: ctx.output()?,
                desired: ctx.input(Desired::default())?,
                measured: if tracking.learns() {
                    Some(ctx.input(PlantMeasurement::default())?)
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
    out: Output<ActuatorCommand>,
    desired: Input<Desired>,
    /// The adaptive inverse's measurement input.
    measured: Option<Input<PlantMeasurement>>,
    /// The step of the last measurement the inverse learnt from.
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
    fn follow(&mut self, step: &Step) -> Result<()> {
        let d = *step.read(&mut self.desired)?;
        let Some(dk) = self.desired.k() else {
            return Ok(());
        };
        let now = Kinematics { x: d.x, v: d.v };
        let (lead, tracking) = (&mut self.lead, &mut self.tracking);
        let mut feed = |x: Kinematics| {
            lead.push(x);
            tracking.command(lead.output())
        };
        match self.fed {
            Some((lk, prev)) if dk > lk => {
                for j in lk + 1..dk {
                    let f = (j - lk) as f64 / (dk - lk) as f64;
                    feed(Kinematics {
                        x: prev.x + f * (now.x - prev.x),
                        v: prev.v + f * (now.v - prev.v),
                    });
                }
            }
            Some(_) => return Ok(()), // nothing new
            None => {}
        }
        self.c = feed(now);
        self.fed = Some((dk, now));
        self.delay
            .record(step.k.saturating_sub(dk), u64::from(d.force_age));
        Ok(())
    }
}

impl LoopNode for Actuator {
    fn step(&mut self, step: &Step) -> Result<()> {
        self.follow(step)?;
        if step.start.mode == Mode::Realtime
            && step.start.params.lead_loop_delay
            && step.k.is_multiple_of(64)
        {
            self.lead.set_target(self.delay.lead_steps());
        }
        let c = self.c;
        step.publish(&mut self.out, ActuatorCommand { x: c.x, v: c.v })?;
        // The measurement that follows this command (lockstep waits for
        // it, before the next command: the in-process order); each new one
        // once.
        if let Some(m) = self.measured.as_mut() {
            let xm = step.read(m)?.xm;
            if let Some(mk) = m.k()
                && self.observed.is_none_or(|o| mk > o)
            {
                self.tracking.observe(xm);
                self.observed = Some(mk);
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
                if start.params.lead_loop_delay {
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
