//! The divergence guard around every tracking compensator: a compensator
//! designed on one actuator and run on another (slower, delayed) can drive
//! the actuator away from the desired motion in a growing oscillation. The
//! guard watches what it commands and what the plant then measures, and
//! acts before `[limits]` would: it aborts the run (the plant goes to its
//! safe state, exit 3) or hands the actuator to a feed-forward compensator
//! that cannot diverge, slewing the command to it at a bounded rate.
//! Either way it names itself.
//!
//! It trips on the first of:
//! - **limits**: a commanded |displacement| or |velocity| beyond
//!   `limit_fraction` of `limits.stroke_m` / `limits.velocity_m_s`, seen
//!   before the interlock sees it (the last good command is held);
//! - **departure**: the measured displacement further from the desired
//!   than `departure` × the desired's largest |value| so far plus a floor;
//! - **growing oscillation**: the tracking error's peak over the last four
//!   windows of `window_s`, relative to the desired's, rising in each of
//!   three windows in a row and by more than `growth`³ in all: a
//!   compensator that works keeps that ratio steady while the motion grows
//!   and decays; one that runs away raises it exponentially.
//!
//! It guards the compensators that learn from the measurement or feed it
//! back (adaptive inverse, inverse with PI, RIAC, PI-lead), the ones that
//! can run away. A feed-forward compensator (none, the polynomial, the
//! fixed inverse) is a filter of the desired motion and cannot: a command
//! of it beyond `[limits]` is the desired motion's own, and the interlock
//! names it.

use serde::Deserialize;

use crate::{Error, Result, damper::Kinematics, plant::Limits};

/// What the guard does when it trips.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnTrip {
    /// Stop the run: the plant holds, then returns to zero (exit 3).
    #[default]
    Abort,
    /// Switch to the delay polynomial (order 3, the design model's delay at
    /// 2.9 Hz) and go on, the command slewed to it at half the velocity
    /// limit.
    Fallback,
    /// No guard (the `[limits]` interlocks alone).
    Off,
}

/// `[tracking.guard]`: the bounds, each with a default that leaves a
/// compensator working as designed untouched (see [`GuardSpec::default`]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuardSpec {
    pub on_trip: OnTrip,
    /// Departure bound of the tracking error, relative to the desired's
    /// largest |value| so far.
    pub departure: f64,
    /// Displacement floor of the departure bound [m].
    pub floor_m: f64,
    /// Fraction of `[limits]` stroke and velocity at which the guard trips.
    /// At 1 (the default) the guard still acts first: it sees the command
    /// before the interlock does, holds the last good one and names the
    /// compensator (a benchmark controller may work within 5 % of its
    /// stroke, so a lower default would stop good runs).
    pub limit_fraction: f64,
    /// Growth per window that counts as a growing oscillation (over three
    /// windows, its cube).
    pub growth: f64,
    /// The window [s].
    pub window_s: f64,
}

impl Default for GuardSpec {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl GuardSpec {
    /// A tracking error as large as the motion itself (plus 1 mm) is no
    /// compensation: even the uncompensated actuator does better.
    pub const DEFAULT: GuardSpec = GuardSpec {
        on_trip: OnTrip::Abort,
        departure: 1.0,
        floor_m: 1e-3,
        limit_fraction: 1.0,
        growth: 1.15,
        window_s: 0.1,
    };

    pub fn validate(&self) -> Result<()> {
        for (f, v, ok) in [
            ("departure", self.departure, self.departure > 0.0),
            ("floor_m", self.floor_m, self.floor_m >= 0.0),
            (
                "limit_fraction",
                self.limit_fraction,
                self.limit_fraction > 0.0 && self.limit_fraction <= 1.0,
            ),
            ("growth", self.growth, self.growth > 1.0),
            ("window_s", self.window_s, self.window_s > 0.0),
        ] {
            if !(v.is_finite() && ok) {
                return Err(Error::invalid(
                    format!("tracking.guard.{f}"),
                    format!("out of range: {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// Why the guard tripped, when, and what it did.
#[derive(Debug, Clone, PartialEq)]
pub struct Trip {
    /// The measurement at the trip (from 1; 0: the first command).
    pub step: u64,
    pub reason: String,
    pub action: OnTrip,
}

impl std::fmt::Display for Trip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let then = match self.action {
            OnTrip::Fallback => "fell back to the delay polynomial",
            _ => "stopped the run before [limits]",
        };
        write!(
            f,
            "tracking guard: {}; {then} (tracking.guard)",
            self.reason
        )
    }
}

/// Windows the growing-oscillation peaks span: 0.4 s at the default
/// window, over a cycle of the frame's motion, so that a steady motion's
/// peak does not depend on where the window falls in its cycle.
const SPAN: usize = 4;

/// The running guard.
#[derive(Debug, Clone)]
pub struct Guard {
    spec: GuardSpec,
    /// The limits scaled by `limit_fraction`, at which it trips.
    limits: Option<Limits>,
    window: u64,
    /// Measurements checked.
    step: u64,
    /// The last command's desired displacement and the largest so far [m].
    desired: f64,
    peak_x: f64,
    /// This window's peaks of the tracking error and of the desired.
    win_e: f64,
    win_d: f64,
    /// The last SPAN windows' peaks, oldest first.
    peaks: [(f64, f64); SPAN],
    /// The last three windows' ratios of the two, oldest first.
    ratios: [f64; 3],
    trip: Option<Trip>,
}

impl Guard {
    pub fn new(spec: GuardSpec, limits: Option<&Limits>, dt: f64) -> Result<Self> {
        spec.validate()?;
        Ok(Self {
            spec,
            limits: limits.map(|l| Limits {
                stroke_m: spec.limit_fraction * l.stroke_m,
                velocity_m_s: spec.limit_fraction * l.velocity_m_s,
                ..*l
            }),
            window: ((spec.window_s / dt).round() as u64).max(1),
            step: 0,
            desired: 0.0,
            peak_x: 0.0,
            win_e: 0.0,
            win_d: 0.0,
            ratios: [f64::INFINITY; 3],
            peaks: [(0.0, 0.0); SPAN],
            trip: None,
        })
    }

    pub fn spec(&self) -> &GuardSpec {
        &self.spec
    }

    /// The trip, once it happened.
    pub fn trip(&self) -> Option<&Trip> {
        self.trip.as_ref()
    }

    /// Checks this step's `command` for the `desired` motion against the
    /// limits; the first failed check trips the guard (once) and is
    /// returned.
    #[inline]
    pub fn command(&mut self, desired: Kinematics, command: Kinematics) -> Option<&Trip> {
        if self.spec.on_trip == OnTrip::Off || self.trip.is_some() {
            return None;
        }
        self.desired = desired.x;
        self.peak_x = self.peak_x.max(desired.x.abs());
        let reason = if !(command.x.is_finite() && command.v.is_finite()) {
            Some("the command is not finite".to_string())
        } else {
            let beyond = self.limits.as_ref()?.check_command(command).err()?;
            Some(format!(
                "{} {:.6}, beyond {} × {}",
                beyond.quantity, beyond.value, self.spec.limit_fraction, beyond.field
            ))
        };
        self.tripped(reason?)
    }

    /// Checks the measured displacement `x` that followed the last command
    /// against that command's desired motion: the tracking error's
    /// departure and its growth.
    #[inline]
    pub fn measured(&mut self, x: f64) -> Option<&Trip> {
        if self.spec.on_trip == OnTrip::Off || self.trip.is_some() {
            return None;
        }
        self.step += 1;
        let e = (x - self.desired).abs();
        let s = &self.spec;
        let reason = if !x.is_finite() {
            Some("the measured displacement is not finite".to_string())
        } else if e > s.departure * self.peak_x + s.floor_m {
            Some(format!(
                "the measured displacement departs from the desired by {:.2} mm, over {} × its peak {:.2} mm + {:.2} mm",
                1e3 * e,
                s.departure,
                1e3 * self.peak_x,
                1e3 * s.floor_m
            ))
        } else {
            self.oscillation(e, self.desired)
        };
        self.tripped(reason?)
    }

    fn tripped(&mut self, reason: String) -> Option<&Trip> {
        self.trip = Some(Trip {
            step: self.step,
            reason,
            action: self.spec.on_trip,
        });
        self.trip.as_ref()
    }

    /// The growing-oscillation check on the tracking error, at the end of
    /// each window.
    fn oscillation(&mut self, departure: f64, desired: f64) -> Option<String> {
        self.win_e = self.win_e.max(departure);
        self.win_d = self.win_d.max(desired.abs());
        if !self.step.is_multiple_of(self.window) {
            return None;
        }
        self.peaks.rotate_left(1);
        self.peaks[SPAN - 1] = (self.win_e, self.win_d);
        (self.win_e, self.win_d) = (0.0, 0.0);
        let (e, d) = self
            .peaks
            .iter()
            .fold((0.0f64, 0.0f64), |(e, d), p| (e.max(p.0), d.max(p.1)));
        let ratio = e / d.max(f64::MIN_POSITIVE);
        let [a, b, c] = self.ratios;
        self.ratios = [b, c, ratio];
        // Rising in each window and by growth³ over three, to above a
        // quarter of the floor and of the desired: a compensator that
        // leaves a steady error (the delay polynomial on a rig slower than
        // its design, 40 %) is no runaway.
        let rising = a < b && b < c && c < ratio;
        let large = e > 0.25 * self.spec.floor_m && ratio > 0.25;
        (rising && large && ratio > self.spec.growth.powi(3) * a).then(|| {
            format!(
                "a growing oscillation: the tracking error's peak rose in each of 3 windows of {} s, by {:.1}× in all, to {:.2} mm ({:.2} × the desired's)",
                self.spec.window_s,
                ratio / a,
                1e3 * e,
                ratio
            )
        })
    }
}

/// The bounded-rate move of the command from where it was to a new
/// compensator's command (a fallback's, a resync's): at most `speed` m/s.
#[derive(Debug, Clone, Copy)]
pub struct Slew {
    at: f64,
    speed: f64,
    dt: f64,
    done: bool,
}

impl Slew {
    /// The speed of a bounded move within `limits`: half the velocity
    /// limit, well inside the interlock and faster than any desired
    /// motion (0.1 m/s without limits).
    pub fn speed_within(limits: Option<&Limits>) -> f64 {
        limits.map_or(0.1, |l| 0.5 * l.velocity_m_s)
    }

    pub fn new(from: f64, speed: f64, dt: f64) -> Self {
        Self {
            at: from,
            speed,
            dt,
            done: false,
        }
    }

    /// The command this step, moving toward `to`; `to` itself once reached.
    #[inline]
    pub fn toward(&mut self, to: Kinematics) -> Kinematics {
        if self.done {
            return to;
        }
        let step = self.speed * self.dt;
        let d = to.x - self.at;
        if d.abs() <= step {
            self.done = true;
            return to;
        }
        self.at += step.copysign(d);
        Kinematics {
            x: self.at,
            v: self.speed.copysign(d),
        }
    }

    pub fn done(&self) -> bool {
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sine of amplitude `a` reached over the first second (a motion
    /// starts at rest).
    fn sine(k: u64, dt: f64, a: f64, f: f64) -> Kinematics {
        let w = 2.0 * std::f64::consts::PI * f;
        let t = k as f64 * dt;
        let a = a * t.min(1.0);
        Kinematics {
            x: a * (w * t).sin(),
            v: a * w * (w * t).cos(),
        }
    }

    #[test]
    fn a_steady_tracking_error_never_trips_a_growing_one_does() {
        let dt = 2e-4;
        // A response that lags a 3 Hz, 5 mm sine by 40 ms at 0.6× its
        // amplitude (the uncompensated lag of a slow rig): never trips.
        let mut g = Guard::new(GuardSpec::default(), None, dt).unwrap();
        for k in 0..50_000 {
            let d = sine(k, dt, 0.005, 3.0);
            assert!(g.command(d, d).is_none());
            let x = sine(k.saturating_sub(200), dt, 0.003, 3.0).x;
            assert!(g.measured(x).is_none(), "{:?}", g.trip());
        }
        // On a 2 mm sine, a response that lags it by 15 ms at 0.9× plus,
        // from 2 s, a 7 Hz oscillation growing 1.3× a window from 10 µm (a
        // slow rig's runaway, as RIAC's on one several times slower than
        // its design): the guard names the growth once it dominates the
        // steady error, at a quarter of the velocity limit's amplitude.
        let mut g = Guard::new(GuardSpec::default(), None, dt).unwrap();
        let mut tripped = None;
        for k in 0..50_000u64 {
            let d = sine(k, dt, 0.002, 3.0);
            g.command(d, d);
            let t = k as f64 * dt;
            let mut x = sine(k.saturating_sub(75), dt, 0.0018, 3.0).x;
            let o = 1e-5 * 1.3f64.powf((t - 2.0).max(0.0) / 0.1);
            if t > 2.0 {
                x += sine(k, dt, o, 7.0).x;
            }
            if let Some(t) = g.measured(x) {
                tripped = Some((t.clone(), o));
                break;
            }
        }
        let (t, amplitude) = tripped.expect("trips");
        assert!(t.reason.contains("growing oscillation"), "{t}");
        assert!(amplitude < 3e-3, "{t}: at {amplitude} m");
        assert_eq!(t.action, OnTrip::Abort);
    }

    #[test]
    fn the_guard_trips_at_the_limits_and_on_a_departure_and_names_the_bound() {
        let dt = 1e-3;
        let limits = Limits {
            stroke_m: 0.075,
            velocity_m_s: 0.5,
            force: 5000.0,
            return_speed_m_s: 0.005,
        };
        let mut g = Guard::new(GuardSpec::default(), Some(&limits), dt).unwrap();
        let d = Kinematics { x: 0.0, v: 0.3 };
        assert!(g.command(d, Kinematics { x: 0.0, v: 0.5 }).is_none());
        let t = g.command(d, Kinematics { x: 0.0, v: 0.51 }).unwrap();
        assert!(t.to_string().contains("limits.velocity_m_s"), "{t}");
        // Once tripped, it stays tripped and reports once.
        assert!(g.command(d, Kinematics { x: 0.0, v: 9.0 }).is_none());
        assert!(g.measured(1.0).is_none());
        // The measured departure, on a fresh guard.
        let mut g = Guard::new(GuardSpec::default(), Some(&limits), dt).unwrap();
        let d = Kinematics { x: 0.004, v: 0.0 };
        g.command(d, d);
        assert!(g.measured(0.0).is_none());
        let t = g.measured(-0.0011).unwrap();
        assert!(t.reason.contains("departs"), "{t}");
        let bad = GuardSpec {
            growth: 0.9,
            ..GuardSpec::default()
        };
        let e = Guard::new(bad, None, dt).unwrap_err().to_string();
        assert!(e.contains("tracking.guard.growth"), "{e}");
    }

    #[test]
    fn a_slew_moves_at_its_speed_and_then_follows() {
        let mut s = Slew::new(0.0, 0.1, 1e-3);
        let to = Kinematics { x: 0.001, v: 0.0 };
        for i in 1..10 {
            let c = s.toward(to);
            assert!((c.x - i as f64 * 1e-4).abs() < 1e-15 && c.v == 0.1);
        }
        assert_eq!(s.toward(to).x, 0.001);
        assert!(s.done());
    }
}
