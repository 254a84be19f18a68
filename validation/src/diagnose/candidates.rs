//! The candidate effects' fits: each one searches its parameters (scan,
//! golden section, Nelder–Mead) for the least normalized residual. Each
//! effect's [`Search`] is registered beside its fit, in [`SEARCHES`].

use rths_analysis::spectral::welch;
use rths_models::{
    config::ControllerSection,
    effects::{self, Effect, Kind},
};

use super::{
    evaluator::{Channels, Evaluator, dot, median},
    report::Localization,
};
use crate::{
    damper_fit::{self, command_of},
    fit,
};

pub(super) fn fit_time_offset(ev: &Evaluator, loc: &Localization) -> (Effect, usize) {
    let tau0 = 1e-3 * median(loc.channels.iter().map(|c| c.xcorr_delay_ms).collect());
    let f = |tau: f64| ev.eval(&[Effect::TimeOffset { seconds: tau }]);
    let (tau, _) = fit::scan_then_golden(f, tau0 - 3.0 * ev.dt, tau0 + 3.0 * ev.dt, 13, 25);
    (Effect::TimeOffset { seconds: tau }, 1)
}

/// `y0`: the nominal model's prepared channels.
pub(super) fn fit_gain(ev: &Evaluator, y0: &Channels) -> Option<(Effect, usize)> {
    ev.compared
        .iter()
        .map(|&c| {
            let (m, _) = &ev.meas[c];
            let y = &y0[c];
            let g = dot(m, y) / dot(y, y).max(1e-300);
            let e = Effect::SensorGain {
                channel: c.to_string(),
                gain: g.max(1e-6),
            };
            (ev.eval(std::slice::from_ref(&e)), e)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 1))
}

pub(super) fn fit_backlash(ev: &Evaluator) -> Option<(Effect, usize)> {
    ev.compared
        .iter()
        .filter(|c| c.starts_with('x'))
        .map(|&c| {
            let hi = 0.5 * ev.meas[c].1.sqrt();
            let f = |w: f64| {
                ev.eval(&[Effect::SensorBacklash {
                    channel: c.into(),
                    width: w.max(0.0),
                }])
            };
            let (w, j) = fit::scan_then_golden(f, 0.0, hi, 11, 20);
            (
                j,
                Effect::SensorBacklash {
                    channel: c.into(),
                    width: w.max(0.0),
                },
            )
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 1))
}

pub(super) fn fit_highpass(ev: &Evaluator) -> Option<(Effect, usize)> {
    let of = |prefix: char| -> Vec<String> {
        ev.compared
            .iter()
            .filter(|c| c.starts_with(prefix))
            .map(|c| c.to_string())
            .collect()
    };
    let mut groups: Vec<Vec<String>> = vec![of('a'), of('x')];
    groups.extend(ev.compared.iter().map(|c| vec![c.to_string()]));
    groups.retain(|g| !g.is_empty());
    groups.dedup();
    let nyq = ev.data.fs_hz / 2.0;
    let search = |channels: &Vec<String>, order: usize| {
        let make = |lf: f64| Effect::SensorHighpass {
            channels: channels.clone(),
            cutoff_hz: lf.exp().min(0.45 * nyq),
            order,
        };
        let (lf, j) =
            fit::scan_then_golden(|lf| ev.eval(&[make(lf)]), 0.01f64.ln(), 5f64.ln(), 12, 18);
        (j, make(lf))
    };
    let (_, best) = groups
        .iter()
        .map(|g| search(g, 2))
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    let Effect::SensorHighpass { channels, .. } = &best else {
        return None;
    };
    (1..=4)
        .map(|o| search(channels, o))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 2))
}

/// A structural effect of `kind` (story stiffness, floor mass, modal
/// damping or friction): the best of each floor's (story's, mode's) fit.
pub(super) fn fit_structural(ev: &Evaluator, kind: Kind) -> Option<(Effect, usize)> {
    let make = |i: usize, p: f64| -> Effect {
        match kind {
            Kind::StoryStiffness => Effect::StoryStiffness {
                story: i,
                factor: p,
            },
            Kind::FloorMass => Effect::FloorMass {
                floor: i,
                factor: p,
            },
            Kind::ModalDamping => Effect::ModalDamping {
                mode: i,
                ratio: p.exp(),
            },
            _ => Effect::Friction {
                floor: i,
                force_n: p.max(0.0),
                smoothing_m_s: 1e-3,
            },
        }
    };
    let (_, best) = (1..=ev.structure.dofs())
        .map(|i| {
            let (lo, hi, grid) = match kind {
                Kind::StoryStiffness => (0.6, 1.4, 41),
                Kind::FloorMass => (0.7, 1.4, 36),
                Kind::ModalDamping => (3e-4f64.ln(), 0.1f64.ln(), 12),
                _ => {
                    let m = ev.structure.m[(i - 1, i - 1)];
                    let a = ev
                        .meas
                        .get(format!("a{i}").as_str())
                        .map_or(3.0, |(_, v)| v.sqrt());
                    (0.0, 0.2 * m * a, 11)
                }
            };
            let (p, j) = fit::scan_then_golden(|p| ev.eval(&[make(i, p)]), lo, hi, grid, 14);
            (j, make(i, p))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    // Friction: refine the force with the smoothing velocity (the law's
    // shape near zero velocity differs between real joints).
    if let Effect::Friction { floor, force_n, .. } = best {
        let dt = ev.dt;
        let m = ev.structure.m[(floor - 1, floor - 1)];
        // Stable explicit update needs v_s > dt·F/m.
        let make2 = |p: &[f64]| {
            let f = p[0].max(0.0);
            Effect::Friction {
                floor,
                force_n: f,
                smoothing_m_s: p[1].exp().max(1.5 * dt * f / m),
            }
        };
        let (x, _) = fit::nelder_mead(
            |p| ev.eval(&[make2(p)]),
            &[force_n, 1e-3f64.ln()],
            &[0.1 * force_n.max(1.0), 0.7],
            30,
        );
        return Some((make2(&x), 2));
    }
    Some((best, 1))
}

/// An appendage on `floor` from the searches' parameters
/// [ln mass ratio, ln frequency, ln damping], the ratio at most 1 and the
/// damping at most 0.5 (both domains search it this way).
pub(crate) fn appendage_of(floor: usize, p: &[f64]) -> Effect {
    Effect::Appendage {
        floor,
        mass_ratio: p[0].exp().min(1.0),
        frequency_hz: p[1].exp(),
        damping: p[2].exp().min(0.5),
    }
}

/// A flexible base from [ln mass ratio, ln stiffness ratio, ln damping],
/// the damping at most 0.5.
pub(crate) fn base_of(p: &[f64]) -> Effect {
    Effect::BaseFlexibility {
        mass_ratio: p[0].exp(),
        stiffness_ratio: p[1].exp(),
        damping: p[2].exp().min(0.5),
    }
}

/// A coupled oscillator on `floor`. Its frequency is scanned over the
/// band, from half the first mode to the top of the compared band, at a
/// light, a middling and a heavy mass (2, 5 and 15 %, ζ 2 %): a light
/// appendage tuned above the highest mode barely moves the error at a
/// heavy mass's best frequency, so one mass alone can miss it. Mass
/// ratio, frequency and damping are then fitted together by Nelder–Mead
/// on their logarithms from the best of the scans, with a restart. `modes_hz`: the
/// nominal model's modes. One search per floor, so the floors share the
/// cores.
pub(super) fn fit_appendage(
    ev: &Evaluator,
    modes_hz: &[f64],
    floor: usize,
) -> Option<(Effect, usize)> {
    let top = 0.9 * ev.band_fraction * ev.data.fs_hz / 2.0;
    let lo = 0.5 * modes_hz.first().copied().unwrap_or(1.0);
    if top.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let make = |p: &[f64]| appendage_of(floor, p);
    let (x, _) = fit::multistart(
        |p| ev.eval(&[make(p)]),
        &fit::Multistart {
            starts: &[0.02f64.ln(), 0.05f64.ln(), 0.15f64.ln()],
            scan: (lo.ln(), top.ln(), 32),
            p2: 0.02f64.ln(),
            steps: [0.7, 0.05, 0.7],
            iters: 90,
            restart: [0.15, 0.01, 0.2],
            restart_iters: 40,
        },
    );
    Some((make(&x), 3))
}

/// The accelerometers' mass on every instrumented floor (a floor with a
/// channel in the comparison; two at least, else it is `floor_mass`): one
/// mass for all, scanned up to a third of the lightest such floor's.
pub(super) fn fit_sensor_mass(ev: &Evaluator) -> Option<(Effect, usize)> {
    let mut floors: Vec<usize> = ev
        .meas
        .keys()
        .filter_map(|c| c.get(1..)?.parse().ok())
        .filter(|f| (1..=ev.structure.dofs()).contains(f))
        .collect();
    floors.sort_unstable();
    floors.dedup();
    let lightest = ev.structure.lightest_floor(&floors);
    // On one instrumented floor the sensors' mass is that floor's mass.
    if floors.len() < 2 || !lightest.is_finite() {
        return None;
    }
    let make = |m: f64| Effect::SensorMass {
        floors: floors.clone(),
        mass_kg: m.max(0.0),
    };
    let (m, _) = fit::scan_then_golden(|m| ev.eval(&[make(m)]), 0.0, lightest / 3.0, 31, 16);
    Some((make(m), 1))
}

/// A flexible base: its stiffness (relative to story 1's) scanned at a
/// base as heavy as floor 1, then mass, stiffness and damping together by
/// Nelder–Mead on their logarithms.
pub(super) fn fit_base_flexibility(ev: &Evaluator) -> Option<(Effect, usize)> {
    let make = base_of;
    let (x, _) = fit::multistart(
        |p| ev.eval(&[make(p)]),
        &fit::Multistart {
            starts: &[0.0],
            scan: (0.5f64.ln(), 1000f64.ln(), 30),
            p2: 0.05f64.ln(),
            steps: [0.7, 0.3, 0.7],
            iters: 80,
            restart: [0.0; 3],
            restart_iters: 0,
        },
    );
    Some((make(&x), 3))
}

/// `y0`: the nominal model's prepared channels.
pub(super) fn fit_extra_mode(ev: &Evaluator, y0: &Channels) -> Option<(Effect, usize)> {
    let fs = ev.data.fs_hz;
    let top = ev.band_fraction * fs / 2.0;
    (1..=ev.structure.dofs())
        .filter_map(|floor| {
            let names: Vec<&'static str> = crate::measured::FLOOR_CHANNELS
                .iter()
                .copied()
                .filter(|c| c[1..] == floor.to_string() && ev.meas.contains_key(c))
                .collect();
            let key = *names.last()?;
            let (m, _) = &ev.meas[key];
            let r: Vec<f64> = m.iter().zip(&y0[key]).map(|(a, b)| a - b).collect();
            let spec = welch(&r, &r, fs, 4096.min(r.len() / 4).max(64));
            let (k, _) = spec
                .pxx
                .iter()
                .enumerate()
                .filter(|(k, _)| spec.f[*k] > 0.5 && spec.f[*k] < 0.9 * top)
                .fold((1, -1.0), |b, (k, v)| if *v > b.1 { (k, *v) } else { b });
            let f0 = spec.f[k];
            // Γ by least squares over the floor's channels for given (f, ζ).
            let fit_gamma = |f: f64, z: f64| -> (f64, f64) {
                let (q, qdd) = effects::extra_mode_response(&ev.ag, f, z, 1.0, ev.dt);
                let (mut num, mut den) = (0.0, 0.0);
                let mut parts = Vec::new();
                for &c in &names {
                    let t = ev.prepare(if c.starts_with('x') { &q } else { &qdd });
                    let (m, var) = &ev.meas[c];
                    let r: Vec<f64> = m.iter().zip(&y0[c]).map(|(a, b)| a - b).collect();
                    let w = 1.0 / (m.len() as f64 * var);
                    num += w * dot(&t, &r);
                    den += w * dot(&t, &t);
                    parts.push((t, r, w));
                }
                let g = if den > 0.0 { num / den } else { 0.0 };
                let sse: f64 = parts
                    .iter()
                    .map(|(t, r, w)| {
                        w * r
                            .iter()
                            .zip(t)
                            .map(|(a, b)| (a - g * b).powi(2))
                            .sum::<f64>()
                    })
                    .sum();
                (g, sse)
            };
            let (x, _) = fit::nelder_mead(
                |p| fit_gamma(p[0].exp(), p[1].exp().min(0.5)).1,
                &[f0.ln(), 0.02f64.ln()],
                &[0.03, 0.5],
                80,
            );
            let (f, z) = (x[0].exp(), x[1].exp().min(0.5));
            let (g, _) = fit_gamma(f, z);
            let e = Effect::ExtraMode {
                frequency_hz: f,
                damping: z,
                floor,
                participation: g,
            };
            Some((ev.eval(std::slice::from_ref(&e)), e))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, e)| (e, 3))
}

pub(super) fn fit_voltage_lag(ev: &Evaluator) -> Option<(Effect, usize)> {
    let make = |l: f64| Effect::DamperVoltageLag { eta: l.exp() };
    let (l, _) = fit::scan_then_golden(|l| ev.eval(&[make(l)]), 3f64.ln(), 1000f64.ln(), 12, 16);
    Some((make(l), 1))
}

pub(super) fn fit_actuator(ev: &Evaluator) -> Option<(Effect, usize)> {
    let make = |d: f64, g: f64| Effect::ActuatorDynamics {
        delay_s: d.max(0.0),
        gain: g.max(1e-3),
        transfer_function: None,
    };
    let (d0, _) = fit::scan_then_golden(|d| ev.eval(&[make(d, 1.0)]), 0.0, 0.05, 11, 6);
    let (x, _) = fit::nelder_mead(
        |p| ev.eval(&[make(p[0], p[1])]),
        &[d0, 1.0],
        &[2.0 * ev.dt, 0.03],
        30,
    );
    Some((make(x[0], x[1]), 2))
}

pub(super) fn fit_hysteresis_structural(ev: &Evaluator) -> Option<(Effect, usize)> {
    let data = ev.data;
    let (xd, fd) = (data.get("xd")?, data.get("fd")?);
    let cmd = command_of(ev.model, data)?;
    let kin = ev.damper_kinematics(xd);
    let eta = ev.model.damper.viscous.map_or(60.0, |v| v.eta);
    let p = damper_fit::fit_spencer(&kin, fd, &cmd, ev.dt, eta, ev.filter.as_ref()).parameters;
    Some((
        Effect::DamperHysteresis { parameters: p },
        damper_fit::FITTED,
    ))
}

/// One fit of a search: a task the diagnosis runs on any core.
pub(super) type Task<'s> = Box<dyn Fn() -> Option<(Effect, usize)> + Send + Sync + 's>;

/// What a search sees: the model against the data, the localization, the
/// nominal model's channels and modes.
pub(super) struct Scope<'a> {
    pub ev: &'a Evaluator<'a>,
    pub loc: &'a Localization,
    pub y0: &'a Channels,
    pub modes: &'a [f64],
}

impl Scope<'_> {
    /// Whether the model has a damper (the damper and actuator effects act
    /// on it).
    fn has_damper(&self) -> bool {
        self.ev.model.damper.model != "none"
    }
}

/// A candidate effect's search: its kind (the verdict's name is the
/// effect's own) and its fits, none where the effect cannot apply.
pub(super) struct Search {
    pub kind: Kind,
    pub tasks: for<'s> fn(&'s Scope<'s>) -> Vec<Task<'s>>,
}

/// Every effect's search, in the order they are tried.
pub(super) const SEARCHES: &[Search] = &[
    Search {
        kind: Kind::TimeOffset,
        tasks: |s| vec![Box::new(move || Some(fit_time_offset(s.ev, s.loc)))],
    },
    Search {
        kind: Kind::SensorGain,
        tasks: |s| vec![Box::new(move || fit_gain(s.ev, s.y0))],
    },
    Search {
        kind: Kind::SensorBacklash,
        tasks: |s| vec![Box::new(move || fit_backlash(s.ev))],
    },
    Search {
        kind: Kind::SensorHighpass,
        tasks: |s| vec![Box::new(move || fit_highpass(s.ev))],
    },
    Search {
        kind: Kind::ExtraMode,
        tasks: |s| vec![Box::new(move || fit_extra_mode(s.ev, s.y0))],
    },
    Search {
        kind: Kind::Appendage,
        // One search per floor, so the floors share the cores.
        tasks: |s| {
            (1..=s.ev.structure.dofs())
                .map(|floor| -> Task { Box::new(move || fit_appendage(s.ev, s.modes, floor)) })
                .collect()
        },
    },
    Search {
        kind: Kind::SensorMass,
        tasks: |s| vec![Box::new(move || fit_sensor_mass(s.ev))],
    },
    Search {
        kind: Kind::BaseFlexibility,
        tasks: |s| vec![Box::new(move || fit_base_flexibility(s.ev))],
    },
    Search {
        kind: Kind::StoryRestoringForce,
        tasks: |s| {
            vec![Box::new(move || {
                super::restoring::fit_restoring_force(s.ev)
            })]
        },
    },
    Search {
        kind: Kind::StoryStiffness,
        tasks: |s| vec![Box::new(move || fit_structural(s.ev, Kind::StoryStiffness))],
    },
    Search {
        kind: Kind::FloorMass,
        tasks: |s| vec![Box::new(move || fit_structural(s.ev, Kind::FloorMass))],
    },
    Search {
        kind: Kind::ModalDamping,
        tasks: |s| vec![Box::new(move || fit_structural(s.ev, Kind::ModalDamping))],
    },
    Search {
        kind: Kind::Friction,
        tasks: |s| vec![Box::new(move || fit_structural(s.ev, Kind::Friction))],
    },
    Search {
        kind: Kind::DamperVoltageLag,
        // A constant command leaves the lag nothing to show.
        tasks: |s| {
            let varying = !matches!(s.ev.model.controller, ControllerSection::Passive { .. });
            if s.has_damper() && varying {
                vec![Box::new(move || fit_voltage_lag(s.ev))]
            } else {
                Vec::new()
            }
        },
    },
    Search {
        kind: Kind::ActuatorDynamics,
        tasks: |s| {
            if s.has_damper() {
                vec![Box::new(move || fit_actuator(s.ev))]
            } else {
                Vec::new()
            }
        },
    },
    Search {
        kind: Kind::DamperHysteresis,
        // Hysteresis replaces a viscous damper; a Spencer one has it.
        tasks: |s| {
            if s.ev.model.damper.model == "viscous" {
                vec![Box::new(move || fit_hysteresis_structural(s.ev))]
            } else {
                Vec::new()
            }
        },
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    /// Every effect a model file can name has one search, so the diagnosis
    /// can propose each.
    #[test]
    fn every_effect_has_a_search() {
        for k in Kind::ALL {
            let n = SEARCHES.iter().filter(|s| s.kind == k).count();
            assert_eq!(n, 1, "{}: {n} searches", k.name());
        }
    }
}
