//! The diagnosis in sentences a person can check: each effect in words,
//! the summary of the localization, and each candidate's evidence.

use rths_models::effects::Effect;

use super::{
    evaluator::{Evaluator, median},
    report::{Attribution, Localization},
    restoring::DriftEvidence,
};

/// `terms` as a sum, e.g. "1.2e9·d3 + 30·sign_v".
fn law(terms: &[rths_models::effects::restoring::ForceTerm]) -> String {
    terms
        .iter()
        .map(|t| match t.gap_m {
            Some(g) => format!("{:.4e}·gap({:.2} mm)", t.coefficient, 1e3 * g),
            None => format!("{:.4e}·{}", t.coefficient, t.term),
        })
        .collect::<Vec<_>>()
        .join(" + ")
}

/// The error against drift amplitude, in a sentence.
pub(super) fn drift(d: &DriftEvidence) -> String {
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.0}"))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    format!(
        "; story {}'s residual force over the quarters of |drift| (up to {} mm) is {} N RMS before and {} N after",
        d.story,
        d.drift_m
            .iter()
            .map(|x| format!("{:.2}", 1e3 * x))
            .collect::<Vec<_>>()
            .join(" / "),
        list(&d.residual_force_n),
        list(&d.after_n)
    )
}

pub(super) fn describe(e: &Effect) -> String {
    match e {
        Effect::TimeOffset { seconds } => format!("{:.2} ms", seconds * 1e3),
        Effect::SensorBacklash { channel, width } => format!("{channel}, width {width:.3e}"),
        Effect::SensorHighpass {
            channels,
            cutoff_hz,
            order,
        } => format!("{}, {cutoff_hz:.3} Hz, order {order}", channels.join("+")),
        Effect::SensorGain { channel, gain } => format!("{channel} × {gain:.4}"),
        Effect::StoryStiffness { story, factor } => format!("story {story} × {factor:.4}"),
        Effect::FloorMass { floor, factor } => format!("floor {floor} × {factor:.4}"),
        Effect::ModalDamping { mode, ratio } => format!("mode {mode} at {:.3} %", ratio * 100.0),
        Effect::Friction { floor, force_n, .. } => format!("floor {floor}, {force_n:.2} N"),
        Effect::StoryRestoringForce { story, terms } => {
            format!("story {story}: F = {}", law(terms))
        }
        Effect::Appendage {
            floor,
            mass_ratio,
            frequency_hz,
            damping,
        } => format!(
            "floor {floor}, {:.2} % of its mass at {frequency_hz:.2} Hz, ζ {:.2} %",
            100.0 * mass_ratio,
            100.0 * damping
        ),
        Effect::ExtraMode {
            frequency_hz,
            damping,
            floor,
            participation,
        } => format!(
            "{frequency_hz:.2} Hz, ζ {:.2} %, floor {floor}, Γ {participation:.3}",
            damping * 100.0
        ),
        Effect::DamperHysteresis { .. } => "Spencer model fitted".into(),
        Effect::DamperVoltageLag { eta } => format!("η {eta:.1} 1/s"),
        Effect::ActuatorDynamics { delay_s, gain, .. } => {
            format!("{:.2} ms, gain {gain:.4}", delay_s * 1e3)
        }
        Effect::SensorMass { floors, mass_kg } => format!(
            "{mass_kg:.3} kg on each of floors {}",
            floors
                .iter()
                .map(|f| f.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Effect::BaseFlexibility {
            mass_ratio,
            stiffness_ratio,
            damping,
        } => format!(
            "a base of {:.1} % of floor 1's mass on a spring of {stiffness_ratio:.2} × story 1's stiffness, ζ {:.2} %",
            100.0 * mass_ratio,
            100.0 * damping
        ),
    }
}

pub(super) fn summary(
    ev: &Evaluator,
    loc: &Localization,
    attr: &Attribution,
    e0: f64,
) -> Vec<String> {
    let mut out = vec![format!(
        "The model reproduces {} ({} samples at {:.0} Hz) with a criteria-average error of {e0:.2} %.",
        ev.compared.join(", "),
        ev.window.len(),
        ev.data.fs_hz
    )];
    if let Some(worst) = loc
        .channels
        .iter()
        .max_by(|a, b| a.error_pct.total_cmp(&b.error_pct))
    {
        out.push(format!(
            "Largest error in {} ({:.2} % RMS); its worst 1-s window is {:.1}–{:.1} s ({:.2} %).",
            worst.channel,
            worst.error_pct,
            worst.worst_window_s[0],
            worst.worst_window_s[1],
            worst.worst_window_error_pct
        ));
    }
    if let Some(b) = loc
        .bands
        .iter()
        .max_by(|a, b| a.residual_fraction.total_cmp(&b.residual_fraction))
    {
        out.push(format!(
            "{:.0} % of the residual power lies {}.",
            100.0 * b.residual_fraction,
            if b.band.starts_with("mode") {
                format!("near {}", b.band)
            } else {
                b.band.clone()
            }
        ));
    }
    let delays: Vec<f64> = loc.channels.iter().map(|c| c.xcorr_delay_ms).collect();
    let phase: Vec<f64> = loc
        .channels
        .iter()
        .filter_map(|c| c.phase_delay_ms)
        .collect();
    out.push(format!(
        "Measured responses lag the model by {:.2} ms (cross-correlation, median over channels); the residual phase slope gives {:.2} ms.",
        median(delays),
        median(phase)
    ));
    let white = median(loc.channels.iter().map(|c| c.residual_lag1).collect());
    out.push(format!(
        "The unfiltered residual's lag-1 autocorrelation is {white:.2} ({}).",
        if white.abs() < 0.2 {
            "close to white: mostly sensor noise"
        } else {
            "not white: a systematic model error"
        }
    ));
    out.push(format!(
        "Floor error at low floor-1 speed {:.2} %, at high speed {:.2} %.",
        loc.slow_error_pct, loc.fast_error_pct
    ));
    out.push(attr.statement.clone());
    out
}

pub(super) fn evidence(
    e: &Effect,
    loc: &Localization,
    attr: &Attribution,
    e0: f64,
    e1: f64,
    modes: &[f64],
) -> String {
    let ch = |name: &str| loc.channels.iter().find(|c| c.channel == name);
    let cut = format!("adding it cuts the error from {e0:.2} % to {e1:.2} %");
    // The residual PSD's peak on a floor (acceleration, else displacement)
    // and the model's modes, for the effects that add a resonance.
    let peak = |floor: usize| {
        ch(&format!("a{floor}"))
            .or(ch(&format!("x{floor}")))
            .map_or(f64::NAN, |c| c.residual_peak_hz)
    };
    let mode_list = || {
        modes
            .iter()
            .map(|f| format!("{f:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match e {
        Effect::TimeOffset { seconds } => {
            let x: Vec<f64> = loc.channels.iter().map(|c| c.xcorr_delay_ms).collect();
            let p: Vec<f64> = loc
                .channels
                .iter()
                .filter_map(|c| c.phase_delay_ms)
                .collect();
            format!(
                "every channel lags by the same time: cross-correlation {:.2} ms, residual phase falls linearly with frequency, slope {:.2} ms; fitted {:.2} ms; {cut}",
                median(x),
                median(p),
                seconds * 1e3
            )
        }
        Effect::SensorGain { channel, gain } => {
            let c = ch(channel);
            format!(
                "{channel} is {:.4}× the model by least squares while its error is {:.2} % (others median {:.2} %); {cut}",
                c.map_or(*gain, |c| c.gain),
                c.map_or(f64::NAN, |c| c.error_pct),
                median(
                    loc.channels
                        .iter()
                        .filter(|c| c.channel != *channel)
                        .map(|c| c.error_pct)
                        .collect()
                )
            )
        }
        Effect::SensorBacklash { channel, width } => {
            let c = ch(channel);
            format!(
                "{channel}'s error is {:.2} % over its smallest quarter of amplitudes and {:.2} % over the largest: a sensor that sticks; play {:.3} mm; {cut}",
                c.map_or(f64::NAN, |c| c.small_amplitude_error_pct),
                c.map_or(f64::NAN, |c| c.large_amplitude_error_pct),
                width * 1e3
            )
        }
        Effect::SensorHighpass {
            channels,
            cutoff_hz,
            order,
        } => {
            let low = loc.bands.first().map_or(0.0, |b| b.residual_fraction);
            format!(
                "{:.0} % of the residual power lies below 1 Hz, where the structure has no mode: {} read as through an order-{order} high-pass at {cutoff_hz:.3} Hz; {cut}",
                100.0 * low,
                channels.join(", ")
            )
        }
        Effect::StoryStiffness { .. } | Effect::FloorMass { .. } | Effect::ModalDamping { .. } => {
            let near: Vec<String> = loc
                .bands
                .iter()
                .filter(|b| b.band.starts_with("mode"))
                .map(|b| format!("{:.0} %", 100.0 * b.residual_fraction))
                .collect();
            format!(
                "the residual concentrates at the modes (residual power near modes {}: {}); {}; {cut}",
                modes
                    .iter()
                    .map(|f| format!("{f:.2}"))
                    .collect::<Vec<_>>()
                    .join("/"),
                near.join(" / "),
                describe(e)
            )
        }
        Effect::Friction { .. } => format!(
            "the floor error is {:.2} % at low floor-1 speed and {:.2} % at high speed: a force that does not scale with velocity; {}; {cut}",
            loc.slow_error_pct,
            loc.fast_error_pct,
            describe(e)
        ),
        Effect::StoryRestoringForce { .. } => format!(
            "no library effect explains the residual; the restoring-force surface (M·a + C·ẋ + K·x from the measured floors) finds a story law outside it, {}; {cut}",
            describe(e)
        ),
        Effect::Appendage {
            floor,
            frequency_hz,
            ..
        } => format!(
            "the residual PSD of floor {floor} peaks at {:.2} Hz beside the model's modes ({} Hz): a mass on a spring coupled to the floor, which shifts and splits the modes near {frequency_hz:.2} Hz; {}; {cut}",
            peak(*floor),
            mode_list(),
            describe(e)
        ),
        Effect::ExtraMode {
            frequency_hz,
            floor,
            ..
        } => format!(
            "the residual PSD of floor {floor} peaks at {:.2} Hz, away from the model's modes ({} Hz); an added mode at {frequency_hz:.2} Hz; {cut}",
            peak(*floor),
            mode_list()
        ),
        Effect::DamperVoltageLag { eta } => format!(
            "{} the current driver's lag rate η {eta:.1} 1/s; {cut}",
            attr.damper_force_error.map_or(String::new(), |d| format!(
                "the damper replay is off by {d:.2} % in force;"
            ))
        ),
        Effect::ActuatorDynamics { delay_s, gain, .. } => format!(
            "{} the damper moves {:.2} ms late with gain {gain:.4}; {cut}",
            attr.damper_force_error.map_or(String::new(), |d| format!(
                "the damper replay is off by {d:.2} % in force;"
            )),
            delay_s * 1e3
        ),
        Effect::SensorMass { .. } => format!(
            "every instrumented floor weighs the same few kg more: {}; {cut}",
            describe(e)
        ),
        Effect::BaseFlexibility { .. } => format!(
            "the frame does not stand on a rigid base: {}; {cut}",
            describe(e)
        ),
        Effect::DamperHysteresis { .. } => format!(
            "{} a Spencer (Bouc–Wen) damper fitted per command level; {cut}",
            attr.damper_force_error.map_or(String::new(), |d| format!(
                "the viscous damper model is off by {d:.2} % in force;"
            ))
        ),
    }
}
