//! Actuator tracking compensation (the `actuator` node): turns the desired
//! damper displacement into the actuator command.

use serde::Deserialize;

use crate::{
    Error, Result,
    actuator::TransferFunction,
    damper::Kinematics,
    guard::{Guard, GuardSpec, OnTrip, Slew, Trip},
    inverse::InverseTracking,
    pi_lead::{Daq, FirstOrder, Pi, PiLead, convert},
    plant::Limits,
    riac::{Riac, RiacDesign},
};

fn default_forgetting() -> f64 {
    0.9999
}

/// Tracking compensators, as a model file names them (`[tracking]`); each
/// kind takes a `[tracking.guard]` ([`GuardSpec`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrackingSpec {
    /// Command = desired.
    None {
        #[serde(default)]
        guard: GuardSpec,
    },
    /// Polynomial extrapolation (Horiuchi et al. 1999): fit a polynomial of
    /// `order` through the last order+1 desired samples spaced `spacing_steps`
    /// apart and command its value `delay_s` ahead.
    Polynomial {
        order: usize,
        delay_s: f64,
        spacing_steps: usize,
        #[serde(default)]
        guard: GuardSpec,
    },
    /// Model-based feed-forward: the inverse of the actuator model `model`
    /// (an `[actuator]` model name, or `plant` for the model file's own
    /// nominal plant) on the desired displacement ([`crate::inverse`]);
    /// `adapt` re-identifies it online from the measured displacement;
    /// `kp`, `ki` add PI feedback on the tracking error (default none).
    Inverse {
        model: String,
        /// With `model = "transfer-function"`: the design model's
        /// coefficients (highest power of s first, all-pole, order 1–4)
        /// and its transport delay [s], which the inverse leads by.
        num: Option<Vec<f64>>,
        den: Option<Vec<f64>>,
        #[serde(default)]
        delay_s: f64,
        #[serde(default)]
        adapt: bool,
        #[serde(default = "default_forgetting")]
        forgetting: f64,
        #[serde(default)]
        kp: f64,
        #[serde(default)]
        ki: f64,
        /// Differentiate the desired velocity rather than the displacement
        /// (for a displacement that arrives quantized).
        #[serde(default)]
        from_velocity: bool,
        #[serde(default)]
        guard: GuardSpec,
    },
    /// The RIAC class ([`crate::riac`]): the fixed inverse of `model` plus
    /// disturbance-observer feedback through a Kalman estimator on the
    /// measured displacement. Bandwidths default from the model.
    Riac {
        model: String,
        /// With `model = "transfer-function"`: the design model's
        /// coefficients (highest power of s first, all-pole, order 1–4)
        /// and its transport delay [s], which the inverse leads by.
        num: Option<Vec<f64>>,
        den: Option<Vec<f64>>,
        #[serde(default)]
        delay_s: f64,
        feedback_hz: Option<f64>,
        estimator_hz: Option<f64>,
        lvdt_std: Option<f64>,
        #[serde(default)]
        guard: GuardSpec,
    },
    /// PI feedback on the error between the reference, through an optional
    /// first-order phase lead (`lead_num` = [b₁, b₀], `lead_den` = [a₁, a₀]),
    /// and the measured displacement, Tustin at the loop's rate: the RTHS
    /// benchmark's sample controller (Kp 2, Ki 95, lead
    /// (50.83 s + 8570.4)/(s + 8570.4)).
    PiLead {
        kp: f64,
        ki: f64,
        lead_num: Option<[f64; 2]>,
        lead_den: Option<[f64; 2]>,
        #[serde(default)]
        guard: GuardSpec,
    },
}

impl TrackingSpec {
    /// Pass-through with the default guard.
    pub const NONE: TrackingSpec = TrackingSpec::None {
        guard: GuardSpec::DEFAULT,
    };

    /// Its divergence guard.
    pub fn guard(&self) -> &GuardSpec {
        match self {
            TrackingSpec::None { guard }
            | TrackingSpec::Polynomial { guard, .. }
            | TrackingSpec::Inverse { guard, .. }
            | TrackingSpec::Riac { guard, .. }
            | TrackingSpec::PiLead { guard, .. } => guard,
        }
    }

    /// Whether the compensator needs the plant's measured displacement.
    pub fn needs_measurement(&self) -> bool {
        match self {
            TrackingSpec::Inverse { adapt, kp, ki, .. } => *adapt || *kp != 0.0 || *ki != 0.0,
            TrackingSpec::Riac { .. } | TrackingSpec::PiLead { .. } => true,
            _ => false,
        }
    }
}

/// A running compensator, behind the DAQ's converters when the model has
/// them: the desired and measured displacements pass its A/D, the command
/// its D/A (the desired velocity, a state the numerical substructure sends
/// with the displacement, does not).
#[derive(Debug, Clone)]
pub struct Tracking {
    law: Law,
    daq: Option<Daq>,
    guard: Guard,
    /// `on_trip = "fallback"`: the delay polynomial, stepped alongside so
    /// that it has its history when it takes over.
    fallback: Option<Box<Polynomial>>,
    /// After a fallback: the move from the last command to the fallback's.
    slew: Option<Slew>,
    /// The speed of that move [m/s]: half the velocity limit.
    slew_speed: f64,
    /// The last command sent.
    last: Kinematics,
    dt: f64,
}

#[derive(Debug, Clone)]
enum Law {
    None,
    Polynomial(Polynomial),
    Inverse(Box<InverseTracking>),
    Riac(Box<Riac>),
    PiLead(Box<PiLead>),
}

/// What a compensator is designed with besides its spec: the loop's step,
/// the model file's own nominal plant (x/u), its DAQ and the interlock
/// limits its guard trips below.
#[derive(Debug, Clone, Copy)]
pub struct Design<'a> {
    pub dt: f64,
    pub plant: Option<&'a TransferFunction>,
    pub daq: Option<Daq>,
    pub limits: Option<&'a Limits>,
}

impl Design<'_> {
    /// Only the loop's step: no plant model, no converters.
    pub fn at(dt: f64) -> Self {
        Design {
            dt,
            plant: None,
            daq: None,
            limits: None,
        }
    }
}

/// The model a model-based compensator inverts: an `[actuator]` model by
/// name, `plant`, the model file's own nominal plant, or
/// `transfer-function` with `num`/`den` (an identified model: `rths
/// identify actuator --out` writes one, a model file names its path). The
/// inverse takes b₀/(sⁿ + …), n ≤ 4: a 5th-order plant (the benchmark's)
/// is truncated after s⁴, whose dropped coefficient (m_e/gain·a₁β₀ there)
/// changes its inverse by under 1 % below 20 Hz, while a 5th derivative
/// of a measured-force-driven displacement would be mostly noise.
fn design_model(
    model: &str,
    num: Option<&Vec<f64>>,
    den: Option<&Vec<f64>>,
    plant: Option<&TransferFunction>,
) -> Result<TransferFunction> {
    if model == "transfer-function" {
        let (Some(num), Some(den)) = (num, den) else {
            return Err(Error::invalid(
                "tracking.num",
                "model = \"transfer-function\" needs num and den (coefficients, highest power of s first)",
            ));
        };
        return TransferFunction::new(num.clone(), den.clone())
            .map_err(|e| Error::invalid("tracking.den", e.to_string()));
    }
    if num.is_some() || den.is_some() {
        return Err(Error::invalid(
            "tracking.num",
            format!("num and den belong to model = \"transfer-function\", not {model:?}"),
        ));
    }
    if model == "plant" {
        let tf = plant.ok_or_else(|| {
            Error::invalid(
                "tracking.model",
                "\"plant\" needs a plant model in the model file ([actuator] model = \"csi\" or a named actuator)",
            )
        })?;
        return if tf.den.len() == 6 && tf.num.len() == 1 {
            let d4 = tf.den[1];
            TransferFunction::new(
                vec![tf.num[0] / d4],
                tf.den[1..].iter().map(|c| c / d4).collect(),
            )
        } else {
            Ok(tf.clone())
        };
    }
    crate::actuator::by_name(model)?.ok_or_else(|| {
        Error::invalid(
            "tracking.model",
            "a model-based compensator needs an actuator model, not \"none\"",
        )
    })
}

/// A design model's transport delay [s]: the compensator leads by it.
fn design_delay(delay_s: f64) -> Result<f64> {
    if delay_s.is_finite() && (0.0..=0.05).contains(&delay_s) {
        Ok(delay_s)
    } else {
        Err(Error::invalid(
            "tracking.delay_s",
            format!("a design model's transport delay in [0, 0.05] s, got {delay_s}"),
        ))
    }
}

impl Tracking {
    /// Command = desired, no converters (and so no guard).
    pub fn none() -> Self {
        Self::new(&TrackingSpec::NONE, &Design::at(1.0)).expect("the pass-through is valid")
    }

    pub fn new(spec: &TrackingSpec, design: &Design) -> Result<Self> {
        let dt = design.dt;
        if let Some(d) = &design.daq {
            d.validate()?;
        }
        let law = match spec {
            TrackingSpec::None { .. } => Law::None,
            TrackingSpec::Polynomial {
                order,
                delay_s,
                spacing_steps,
                ..
            } => Law::Polynomial(Polynomial::new(*order, *delay_s, *spacing_steps, dt)?),
            TrackingSpec::Inverse {
                model,
                num,
                den,
                delay_s,
                adapt,
                forgetting,
                kp,
                ki,
                from_velocity,
                ..
            } => {
                let mut inverse = InverseTracking::new(
                    &design_model(model, num.as_ref(), den.as_ref(), design.plant)?,
                    *adapt,
                    *forgetting,
                    dt,
                )?
                .with_lead(design_delay(*delay_s)?)?;
                if *kp != 0.0 || *ki != 0.0 {
                    inverse = inverse.with_feedback(Pi::new(*kp, *ki, dt)?);
                }
                if *from_velocity {
                    inverse = inverse.from_velocity();
                }
                Law::Inverse(Box::new(inverse))
            }
            TrackingSpec::PiLead {
                kp,
                ki,
                lead_num,
                lead_den,
                ..
            } => {
                let lead = match (lead_num, lead_den) {
                    (Some(n), Some(d)) => Some(FirstOrder::tustin(*n, *d, dt)?),
                    (None, None) => None,
                    _ => {
                        return Err(Error::invalid(
                            "tracking.lead_num",
                            "a lead needs both lead_num and lead_den",
                        ));
                    }
                };
                Law::PiLead(Box::new(PiLead::new(
                    Pi::new(*kp, *ki, dt)?,
                    lead,
                    design.daq,
                )))
            }
            TrackingSpec::Riac {
                model,
                num,
                den,
                delay_s,
                feedback_hz,
                estimator_hz,
                lvdt_std,
                ..
            } => Law::Riac(Box::new(Riac::new(
                &design_model(model, num.as_ref(), den.as_ref(), design.plant)?,
                RiacDesign {
                    feedback_hz: *feedback_hz,
                    estimator_hz: *estimator_hz,
                    lvdt_std: *lvdt_std,
                    delay_s: design_delay(*delay_s)?,
                },
                dt,
            )?)),
        };
        // A feed-forward compensator is a filter of the desired motion: it
        // cannot run away, and a command of it beyond `[limits]` is the
        // desired motion's own (the interlock's to name). The guard watches
        // the ones that learn from the measurement or feed it back.
        let learns = law.learns();
        let mut guarded = *spec.guard();
        if !learns {
            guarded.on_trip = OnTrip::Off;
        }
        let guard = Guard::new(guarded, design.limits, dt)?;
        let fallback = if guard.spec().on_trip == OnTrip::Fallback {
            Some(Box::new(fallback(spec, design)?))
        } else {
            None
        };
        Ok(Self {
            law,
            daq: design.daq,
            guard,
            fallback,
            slew: None,
            slew_speed: Slew::speed_within(design.limits),
            last: Kinematics::default(),
            dt,
        })
    }

    /// The guard's trip, once it tripped: with `on_trip = "abort"` the
    /// caller stops the run (the command holds meanwhile).
    pub fn trip(&self) -> Option<&Trip> {
        self.guard.trip()
    }

    /// What the adaptive inverse has learned: the identified actuator's delay
    /// (−phase/ω) and gain at 2.9 Hz, the seed's reference frequency. Over a
    /// real loop this includes the transport and processing delay the
    /// compensator sees.
    pub fn learned(&self) -> Option<String> {
        match &self.law {
            Law::Inverse(t) if t.adapts() => {
                let g = t.identified().eval(2.9);
                let delay = -g.arg() / (2.0 * std::f64::consts::PI * 2.9);
                Some(format!(
                    "adaptive inverse: identified actuator delay {:.2} ms, gain {:.4} at 2.9 Hz",
                    1e3 * delay,
                    g.norm()
                ))
            }
            _ => None,
        }
    }

    /// Whether [`Tracking::observe`] matters (the adaptive inverse, the
    /// feedback of the inverse, RIAC and PI).
    pub fn learns(&self) -> bool {
        self.law.learns()
    }

    /// The plant's measured displacement after this step's command (the
    /// adaptive inverse learns from it, RIAC and the PI feed it back; the
    /// others ignore it).
    #[inline]
    pub fn observe(&mut self, measured_x: f64) {
        self.guard.measured(measured_x);
        let x = convert(self.daq.as_ref(), measured_x);
        match &mut self.law {
            Law::Inverse(t) => t.observe(x),
            Law::Riac(r) => r.observe(x),
            Law::PiLead(p) => p.observe(x),
            _ => {}
        }
    }

    /// The command for this step's desired kinematics, checked by the
    /// guard: after an abort trip it holds the last command; after a
    /// fallback it slews to the fallback's.
    #[inline]
    pub fn command(&mut self, desired: Kinematics) -> Kinematics {
        let fallback = self.fallback.as_mut().map(|p| p.command(desired));
        if self.slew.is_none()
            && let Some(t) = self.guard.trip()
        {
            if t.action != OnTrip::Fallback {
                return self.last;
            }
            self.slew = Some(Slew::new(self.last.x, self.slew_speed, self.dt));
            self.law = Law::None;
        }
        if let Some(slew) = self.slew.as_mut() {
            self.last = slew.toward(fallback.unwrap_or(desired));
            return self.last;
        }
        let c = self.converted(desired);
        if self.guard.command(desired, c).is_some() {
            // Not sent: the last command holds, and the next step acts.
            return self.last;
        }
        self.last = c;
        c
    }

    /// The law's command behind the converters.
    #[inline]
    fn converted(&mut self, desired: Kinematics) -> Kinematics {
        let Some(daq) = self.daq else {
            return self.law.command(desired);
        };
        // The desired displacement passes the A/D (the benchmark's y_n
        // channel); its velocity is the numerical substructure's own state,
        // sent with it, not a converted channel.
        let c = self.law.command(Kinematics {
            x: daq.convert(desired.x),
            v: desired.v,
        });
        Kinematics {
            x: daq.convert(c.x),
            v: c.v,
        }
    }
}

impl Law {
    /// Whether it reads the measurement (the adaptive inverse, the
    /// inverse's PI feedback, RIAC and PI-lead).
    fn learns(&self) -> bool {
        match self {
            Law::Inverse(t) => t.adapts() || t.feeds_back(),
            Law::Riac(_) | Law::PiLead(_) => true,
            _ => false,
        }
    }

    #[inline]
    fn command(&mut self, desired: Kinematics) -> Kinematics {
        let (x, v) = match self {
            Law::None => return desired,
            Law::Polynomial(p) => return p.command(desired),
            Law::Inverse(t) => t.command(desired.x, desired.v),
            Law::Riac(r) => r.command(desired.x),
            // A feedback command's own rate is mostly the feedback of
            // sensor noise, which the actuator's lag filters out: the
            // velocity the interlock checks is the reference's.
            Law::PiLead(p) => (p.command(desired.x), desired.v),
        };
        Kinematics { x, v }
    }
}

/// The guard's fallback: the delay polynomial (order 3, 2 ms spacing) over
/// the design model's delay at 2.9 Hz (its transport delay included), a feed-forward of the desired
/// motion that cannot diverge; without a design model, the compensator's
/// own polynomial or none (delay 0).
fn fallback(spec: &TrackingSpec, design: &Design) -> Result<Polynomial> {
    let (model, lag) = match spec {
        TrackingSpec::Inverse {
            model,
            num,
            den,
            delay_s,
            ..
        }
        | TrackingSpec::Riac {
            model,
            num,
            den,
            delay_s,
            ..
        } => (
            Some(design_model(
                model,
                num.as_ref(),
                den.as_ref(),
                design.plant,
            )?),
            *delay_s,
        ),
        TrackingSpec::Polynomial {
            order,
            delay_s,
            spacing_steps,
            ..
        } => return Polynomial::new(*order, *delay_s, *spacing_steps, design.dt),
        _ => (design.plant.cloned(), 0.0),
    };
    let f = 2.9;
    let delay = lag + model.map_or(0.0, |m| -m.eval(f).arg() / (2.0 * std::f64::consts::PI * f));
    let spacing = ((0.002 / design.dt).round() as usize).max(1);
    Polynomial::new(3, delay.clamp(0.0, 0.1), spacing, design.dt)
}

/// Lagrange extrapolation from equally spaced past samples.
#[derive(Debug, Clone)]
pub struct Polynomial {
    /// Weights on x[k − i·spacing], i = 0..=order, for the value delay ahead.
    weights: Vec<f64>,
    /// Same for the velocity (derivative of the interpolant) delay ahead.
    weights_v: Vec<f64>,
    spacing: usize,
    history: Vec<f64>,
    head: usize,
    seen: usize,
}

impl Polynomial {
    pub fn new(order: usize, delay_s: f64, spacing: usize, dt: f64) -> Result<Self> {
        if !(1..=4).contains(&order) {
            return Err(Error::invalid(
                "tracking.order",
                format!("must be 1..=4, got {order}"),
            ));
        }
        if !(0.0..0.2).contains(&delay_s) {
            return Err(Error::invalid(
                "tracking.delay_s",
                format!("must be in [0, 0.2) s, got {delay_s}"),
            ));
        }
        if spacing == 0 {
            return Err(Error::invalid(
                "tracking.spacing_steps",
                "must be at least 1",
            ));
        }
        // Nodes at τ_i = −i·h (h = spacing·dt), evaluate at τ = delay.
        let h = spacing as f64 * dt;
        let nodes: Vec<f64> = (0..=order).map(|i| -(i as f64) * h).collect();
        let tau = delay_s;
        let mut weights = vec![0.0; order + 1];
        let mut weights_v = vec![0.0; order + 1];
        for i in 0..=order {
            let denom: f64 = (0..=order)
                .filter(|&j| j != i)
                .map(|j| nodes[i] - nodes[j])
                .product();
            let l: f64 = (0..=order)
                .filter(|&j| j != i)
                .map(|j| tau - nodes[j])
                .product();
            // d/dτ Π (τ − τ_j) = Σ_m Π_{j≠m} (τ − τ_j)
            let dl: f64 = (0..=order)
                .filter(|&m| m != i)
                .map(|m| {
                    (0..=order)
                        .filter(|&j| j != i && j != m)
                        .map(|j| tau - nodes[j])
                        .product::<f64>()
                })
                .sum();
            weights[i] = l / denom;
            weights_v[i] = dl / denom;
        }
        Ok(Self {
            weights,
            weights_v,
            spacing,
            history: vec![0.0; order * spacing + 1],
            head: 0,
            seen: 0,
        })
    }

    fn command(&mut self, desired: Kinematics) -> Kinematics {
        let n = self.history.len();
        self.head = (self.head + 1) % n;
        self.history[self.head] = desired.x;
        self.seen += 1;
        if self.seen < n {
            // Not enough history yet (the run starts at rest): pass through.
            return desired;
        }
        let mut x = 0.0;
        let mut v = 0.0;
        for (i, (w, wv)) in self.weights.iter().zip(&self.weights_v).enumerate() {
            let s = self.history[(self.head + n - i * self.spacing) % n];
            x += w * s;
            v += wv * s;
        }
        Kinematics { x, v }
    }
}

/// Realtime loop-delay lead: the desired kinematics extrapolated `h` steps
/// ahead, so that the force measured `h` steps after a command matches the
/// desired motion at the time the numerical substructure uses it. `h` is the
/// loop's network and processing delay measured in steps (the desired
/// sample's age at the actuator plus the measured force's age at the
/// numerical node; 0 in lockstep, where the lead is the identity).
///
/// Quadratic through x[k], x[k−s], x[k−2s] with s = h, evaluated at k + h:
/// weights 3, −3, 1 (Horiuchi-style extrapolation with the spacing matched to
/// the horizon, which keeps the noise gain at √19 ≈ 4.4 for any h).
///
/// The lead follows [`Lead::set_target`] one step at a time, cross-fading
/// over [`Lead::RAMP`] samples per step: a jump in the lead would be a jump
/// in the command, which the tracking compensator would amplify.
#[derive(Debug, Clone)]
pub struct Lead {
    ring: Vec<Kinematics>,
    head: usize,
    seen: usize,
    /// Cross-fade from lead `from` to `to` [steps], `blend` of the way.
    from: usize,
    to: usize,
    blend: f64,
    target: usize,
}

impl Default for Lead {
    fn default() -> Self {
        Self {
            ring: vec![Kinematics::default(); 2 * Self::MAX_STEPS + 1],
            head: 0,
            seen: 0,
            from: 0,
            to: 0,
            blend: 0.0,
            target: 0,
        }
    }
}

impl Lead {
    /// The longest lead [steps]; a longer loop delay is compensated up to it.
    pub const MAX_STEPS: usize = 64;
    /// Samples to move the lead by one step.
    pub const RAMP: usize = 64;

    /// The next desired sample (one per step).
    pub fn push(&mut self, d: Kinematics) {
        self.head = (self.head + 1) % self.ring.len();
        self.ring[self.head] = d;
        self.seen += 1;
        if self.from != self.to {
            self.blend += 1.0 / Self::RAMP as f64;
            if self.blend >= 1.0 {
                (self.from, self.blend) = (self.to, 0.0);
            }
        }
        if self.from == self.to && self.to != self.target {
            self.to = if self.target > self.to {
                self.to + 1
            } else {
                self.to - 1
            };
        }
    }

    /// The lead to move to [steps].
    pub fn set_target(&mut self, h: usize) {
        self.target = h.min(Self::MAX_STEPS);
    }

    /// The lead in effect now [steps, fractional while it moves].
    pub fn steps(&self) -> f64 {
        self.from as f64 + self.blend * (self.to as f64 - self.from as f64)
    }

    /// The newest sample led by the current lead.
    pub fn output(&self) -> Kinematics {
        let (a, b) = (self.ahead(self.from), self.ahead(self.to));
        let w = self.blend;
        Kinematics {
            x: (1.0 - w) * a.x + w * b.x,
            v: (1.0 - w) * a.v + w * b.v,
        }
    }

    /// The newest sample extrapolated `h` steps ahead (the newest itself
    /// while there is not yet 2h steps of history).
    pub fn ahead(&self, h: usize) -> Kinematics {
        let h = h.min(Self::MAX_STEPS);
        let n = self.ring.len();
        let at = |i: usize| self.ring[(self.head + n - i) % n];
        if h == 0 || self.seen <= 2 * h {
            return at(0);
        }
        let (a, b, c) = (at(0), at(h), at(2 * h));
        Kinematics {
            x: 3.0 * a.x - 3.0 * b.x + c.x,
            v: 3.0 * a.v - 3.0 * b.v + c.v,
        }
    }
}

/// The loop delay a realtime actuator sees, from the last 255 desired
/// samples: each one's age on arrival (numerical → actuator, steps) and the
/// age of the force it was computed from (plant → numerical). Medians, so a
/// burst of late samples does not swing the lead.
#[derive(Debug, Clone, Default)]
pub struct LoopDelay {
    desired_age: std::collections::VecDeque<u64>,
    force_age: std::collections::VecDeque<u64>,
}

impl LoopDelay {
    const WINDOW: usize = 255;

    pub fn record(&mut self, desired_age: u64, force_age: u64) {
        for (w, v) in [
            (&mut self.desired_age, desired_age),
            (&mut self.force_age, force_age),
        ] {
            if w.len() == Self::WINDOW {
                w.pop_front();
            }
            w.push_back(v);
        }
    }

    fn median(w: &std::collections::VecDeque<u64>) -> u64 {
        let mut v: Vec<u64> = w.iter().copied().collect();
        v.sort_unstable();
        v.get(v.len() / 2).copied().unwrap_or(0)
    }

    /// (desired age, force age) medians [steps].
    pub fn medians(&self) -> (u64, u64) {
        (
            Self::median(&self.desired_age),
            Self::median(&self.force_age),
        )
    }

    /// The lead that compensates them [steps].
    pub fn lead_steps(&self) -> usize {
        let (a, b) = self.medians();
        usize::try_from(a + b).unwrap_or(usize::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_delay_takes_medians_over_its_window() {
        let mut d = LoopDelay::default();
        for i in 0..1000u64 {
            // Mostly 3 + 2 steps, with a late burst every tenth sample.
            let late = if i % 10 == 0 { 40 } else { 0 };
            d.record(3 + late, 2);
        }
        assert_eq!(d.medians(), (3, 2));
        assert_eq!(d.lead_steps(), 5);
        assert_eq!(LoopDelay::default().lead_steps(), 0);
    }

    #[test]
    fn lead_is_exact_for_quadratics_and_the_identity_at_zero() {
        let f = |k: f64| 0.3 - 0.02 * k + 1e-4 * k * k;
        let mut l = Lead::default();
        for k in 0..200 {
            l.push(Kinematics {
                x: f(k as f64),
                v: 0.0,
            });
        }
        assert_eq!(l.ahead(0).x, f(199.0));
        for h in [1, 7, 40] {
            assert!((l.ahead(h).x - f(199.0 + h as f64)).abs() < 1e-10, "h {h}");
        }
        // Beyond MAX_STEPS it leads by MAX_STEPS; with too little history, none.
        assert!((l.ahead(500).x - f(199.0 + 64.0)).abs() < 1e-10);
        let mut short = Lead::default();
        short.push(Kinematics { x: 1.0, v: 0.0 });
        assert_eq!(short.ahead(3).x, 1.0);
    }

    #[test]
    fn lead_moves_to_its_target_one_step_per_ramp() {
        let mut l = Lead::default();
        l.set_target(3);
        let mut last = 0.0;
        // One push to start moving, then RAMP pushes a step.
        for _ in 0..3 * Lead::RAMP + 1 {
            l.push(Kinematics::default());
            let s = l.steps();
            assert!(s >= last && s - last <= 1.0 / Lead::RAMP as f64 + 1e-12);
            last = s;
        }
        assert!((l.steps() - 3.0).abs() < 1e-9, "{}", l.steps());
        l.set_target(2);
        for _ in 0..Lead::RAMP + 1 {
            l.push(Kinematics::default());
        }
        assert_eq!(l.steps(), 2.0);
    }

    #[test]
    fn lead_cancels_a_pure_delay_on_a_slow_sine() {
        // 2.9 Hz at 1 kHz: an 8-step delay is 8.4° of phase; the lead takes
        // the tracking error of the delayed signal from 15 % to under 0.5 %.
        let (dt, h, w) = (1e-3, 8usize, 2.0 * std::f64::consts::PI * 2.9);
        let mut l = Lead::default();
        let (mut e_delayed, mut e_lead, mut norm) = (0.0, 0.0, 0.0);
        for k in 0..3000 {
            let t = k as f64 * dt;
            l.push(Kinematics {
                x: (w * t).sin(),
                v: 0.0,
            });
            if k > 500 {
                let truth = (w * (t + h as f64 * dt)).sin();
                e_delayed += ((w * t).sin() - truth).powi(2);
                e_lead += (l.ahead(h).x - truth).powi(2);
                norm += truth * truth;
            }
        }
        let (ed, el) = ((e_delayed / norm).sqrt(), (e_lead / norm).sqrt());
        assert!(ed > 0.1 && el < 0.005, "delayed {ed}, with lead {el}");
    }

    #[test]
    fn polynomial_extrapolation_is_exact_for_polynomials() {
        // A cubic is predicted exactly by order-3 extrapolation.
        let dt = 1e-3;
        let mut p = Polynomial::new(3, 0.016, 4, dt).unwrap();
        let f = |t: f64| 1.0 + 2.0 * t - 3.0 * t * t + 0.5 * t * t * t;
        let df = |t: f64| 2.0 - 6.0 * t + 1.5 * t * t;
        let mut last = Kinematics::default();
        for k in 0..100 {
            let t = k as f64 * dt;
            last = p.command(Kinematics { x: f(t), v: df(t) });
        }
        let t_ahead = 99.0 * dt + 0.016;
        assert!(
            (last.x - f(t_ahead)).abs() < 1e-12,
            "{} vs {}",
            last.x,
            f(t_ahead)
        );
        assert!((last.v - df(t_ahead)).abs() < 1e-9);
    }

    #[test]
    fn compensates_a_pure_delay_on_a_sine() {
        // 2.9 Hz sine, 16 ms delay: the uncompensated error is ~29 % of the
        // amplitude; order-3 extrapolation brings it under 1 %.
        let dt = 2e-4;
        let w = 2.0 * std::f64::consts::PI * 2.9;
        let delay_steps = 80;
        let mut p = Polynomial::new(3, delay_steps as f64 * dt, 20, dt).unwrap();
        let mut cmds = Vec::new();
        for k in 0..5000 {
            let t = k as f64 * dt;
            cmds.push(
                p.command(Kinematics {
                    x: (w * t).sin(),
                    v: w * (w * t).cos(),
                })
                .x,
            );
        }
        let err = (1000..5000 - delay_steps)
            .map(|k| (cmds[k] - (w * ((k + delay_steps) as f64) * dt).sin()).abs())
            .fold(0.0, f64::max);
        assert!(err < 0.01, "max error {err}");
    }
}
