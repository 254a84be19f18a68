//! The actuator (tracking) controller node: turns the desired damper
//! displacement into the actuator command (pass-through, polynomial
//! extrapolation or the model-based inverse, `[tracking]` in the model
//! file). The adaptive inverse also subscribes to the plant's measurement
//! and learns from it after each command, as the in-process run does.

use rths_messages::{ActuatorCommand, Body, Mode, keys::Topic};
use rths_models::{
    damper::Kinematics,
    tracking::{Lead, LoopDelay},
};
use rths_node_runtime::{NodeArgs, expect_body, load, run_node};

pub const ABOUT: &str = "rths actuator node: tracking compensation of the actuator command";

pub fn main(args: &NodeArgs) -> i32 {
    run_node(
        "actuator",
        args,
        |launch| load::parts(launch).map(|p| p.tracking),
        |ctx, mut tracking| {
            let mut out = ctx.publisher(Topic::Command)?;
            let mut desired = ctx.input(Topic::Desired)?;
            let mut measured = if tracking.learns() {
                Some(ctx.input(Topic::Measurement)?)
            } else {
                None
            };
            let mut observed: Option<u64> = None;
            let start = ctx.wait_start()?;
            out.set_dt(1.0 / start.rate_hz);
            let pacer = ctx.pacer(&start);
            let max_age = ctx.launch.file.max_age_steps;
            // Realtime: the compensator's history must be the desired signal
            // itself, one entry per desired step: a repeated or skipped sample
            // would look like a staircase to the extrapolation and be amplified.
            let mut fed: Option<(u64, Kinematics)> = None;
            let mut c = Kinematics::default();
            // Realtime: lead the desired motion by the loop delay it sees.
            let (mut lead, mut delay) = (Lead::default(), LoopDelay::default());
            let leads = ctx.launch.file.lead_loop_delay;
            for k in 0..start.steps {
                match start.mode {
                    Mode::Lockstep => {
                        let d = expect_body!(
                            desired.wait_step(k, ctx)?,
                            Body::Desired,
                            Topic::Desired
                        )?;
                        c = tracking.command(Kinematics { x: d.x, v: d.v });
                    }
                    Mode::Realtime => {
                        ctx.wait_tick(&pacer, k)?;
                        if let Some((dk, Body::Desired(d))) = desired.newest(k, max_age) {
                            let now = Kinematics { x: d.x, v: d.v };
                            let force_age = u64::from(d.force_age);
                            let mut step = |x: Kinematics| {
                                lead.push(x);
                                tracking.command(lead.output())
                            };
                            match fed {
                                Some((lk, prev)) if dk > lk => {
                                    for j in lk + 1..dk {
                                        let f = (j - lk) as f64 / (dk - lk) as f64;
                                        step(Kinematics {
                                            x: prev.x + f * (now.x - prev.x),
                                            v: prev.v + f * (now.v - prev.v),
                                        });
                                    }
                                    c = step(now);
                                    fed = Some((dk, now));
                                    delay.record(k.saturating_sub(dk), force_age);
                                }
                                None => {
                                    c = step(now);
                                    fed = Some((dk, now));
                                    delay.record(k.saturating_sub(dk), force_age);
                                }
                                Some(_) => {} // nothing new: hold the last command
                            }
                        }
                        if leads && k.is_multiple_of(64) {
                            lead.set_target(delay.lead_steps());
                        }
                    }
                }
                out.publish(k, Body::Command(ActuatorCommand { x: c.x, v: c.v }))?;
                if let Some(m) = measured.as_mut() {
                    match start.mode {
                        // The measurement that follows this command, before
                        // the next one: the in-process order.
                        Mode::Lockstep => {
                            let p = expect_body!(
                                m.wait_step(k, ctx)?,
                                Body::Measurement,
                                Topic::Measurement
                            )?;
                            tracking.observe(p.xm);
                        }
                        // Each new measurement once, as it arrives.
                        Mode::Realtime => {
                            if let Some((mk, Body::Measurement(p))) = m.newest(k, max_age)
                                && observed.is_none_or(|o| mk > o)
                            {
                                tracking.observe(p.xm);
                                observed = Some(mk);
                            }
                        }
                    }
                }
                ctx.end_step(k, start.mode, &pacer)?;
            }
            let mut detail: Vec<String> = tracking.learned().into_iter().collect();
            if start.mode == Mode::Realtime {
                let (a, b) = delay.medians();
                let ms = |n: u64| 1e3 * n as f64 / start.rate_hz;
                detail.push(format!(
                    "loop delay: desired {a} steps old on arrival + force {b} steps old at the numerical node = {:.1} ms; {}",
                    ms(a + b),
                    if leads {
                        format!(
                            "led by {:.1} steps ({:.1} ms)",
                            lead.steps(),
                            1e3 * lead.steps() / start.rate_hz
                        )
                    } else {
                        "not compensated (lead_loop_delay = false)".to_string()
                    }
                ));
            }
            if !detail.is_empty() {
                ctx.set_detail(detail.join("; "));
            }
            Ok(())
        },
    )
}
