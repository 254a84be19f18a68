//! `rths identify actuator|damper <data>` (seed Sec. 6.1.1, 4.2.2): fit a
//! model to open-loop test data.

use std::path::PathBuf;

use anyhow::Result;
use rths_app::error::{bad_input, print_stdout};
use rths_validation::{damper_fit, identify};

use crate::diagnose::measured;

#[derive(clap::Subcommand)]
pub enum Command {
    /// A discrete output-error model of the actuator (command → measured
    /// displacement) from band-limited white-noise data, reported over
    /// frequency (`rths synth --actuator-test` makes such data).
    Actuator {
        /// Table with the command and the measured displacement.
        data: PathBuf,
        /// Model order (the seed's models are 4th order).
        #[arg(long, default_value_t = 4)]
        order: usize,
        /// Command column [m].
        #[arg(long, default_value = "x_cmd")]
        input: String,
        /// Measured displacement column [m].
        #[arg(long, default_value = "xd")]
        output: String,
        /// Highest frequency of the report [Hz].
        #[arg(long, default_value_t = 20.0)]
        band: f64,
        /// The rate the loop held its command at [Hz], when the data were
        /// recorded below it (a 5 kHz loop logged at 1 kHz: 5000). Default:
        /// the data's rate (an rths log records every tick).
        #[arg(long)]
        hold_rate: Option<f64>,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the actuator as a model file's `[actuator]`: the
        /// continuous all-pole model b₀/(sᵐ + …) (m = 1–4) with its
        /// transport delay, fitted over 1 Hz–`--band`, with the discrete
        /// model, its rate, hold and provenance. `[actuator] model` and
        /// `[tracking] model` take its path.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The whole Spencer damper model (Eq. 4.1–4.2) from damper-only data
    /// (t, xd, fd, v_cmd or i_cmd), linear in the command, with the force
    /// NRMSE per constant-command level.
    Damper {
        data: PathBuf,
        /// Current-driver lag rate η [1/s]: the start of its fit when the
        /// command varies, its value under a constant command (which cannot
        /// inform it).
        #[arg(long, default_value_t = 60.0)]
        eta: f64,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the damper as a model file's `[damper]` (Spencer, these
        /// parameters) with its provenance; `[damper] model` takes its path.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// A structure from impact-hammer or base-excitation tests: FRFs, ERA,
    /// and the CK or MCK updating of an analytical structure (seed Ch. 3).
    Structure(crate::structure_id::IdentifyArgs),
}

fn column<'a>(m: &'a rths_validation::measured::Measured, name: &str) -> Result<&'a [f64]> {
    m.get(name).ok_or_else(|| {
        bad_input(format!(
            "{}: no column {name:?} (has {})",
            m.source,
            m.channels.keys().cloned().collect::<Vec<_>>().join(", ")
        ))
    })
}

pub fn run(cmd: &Command) -> Result<()> {
    use std::fmt::Write as _;
    match cmd {
        Command::Structure(args) => crate::structure_id::identify(args)?,
        Command::Actuator {
            data,
            order,
            input,
            output,
            band,
            hold_rate,
            json,
            out,
        } => {
            let m = measured(data)?;
            let (u, y) = (column(&m, input)?, column(&m, output)?);
            let hold = hold_rate.unwrap_or(m.fs_hz);
            let model = identify::fit(u, y, m.fs_hz, hold, *order).map_err(bad_input)?;
            let freqs: Vec<f64> = (1..=20).map(|k| band * k as f64 / 20.0).collect();
            let points = identify::report(&model, u, y, &freqs);
            let sim = model.simulate(u);
            let err: f64 = y
                .iter()
                .zip(&sim)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
                / y.iter().map(|a| a * a).sum::<f64>().sqrt();
            let mut t = format!(
                "rths identify actuator: {} ({} samples at {} Hz), order {order}\ncommand held at {hold} Hz ({}); the hold is divided out of the responses below\nsimulated output vs measured: {:.3} % RMS error\n",
                data.display(),
                u.len(),
                m.fs_hz,
                if hold_rate.is_some() {
                    "--hold-rate"
                } else {
                    "the data rate; --hold-rate for data recorded below the loop's rate"
                },
                100.0 * err
            );
            let _ = writeln!(
                t,
                " f [Hz]   model gain  phase [°]   data gain  phase [°]  coherence"
            );
            for p in &points {
                let _ = writeln!(
                    t,
                    "{:7.2}   {:10.4}  {:9.2}   {:9.4}  {:9.2}  {:9.3}",
                    p.f_hz, p.gain, p.phase_deg, p.data_gain, p.data_phase_deg, p.coherence
                );
            }
            let g = model.continuous_response(2.9);
            let _ = writeln!(
                t,
                "at 2.9 Hz: gain {:.4}, delay {:.2} ms (−phase/ω)",
                g.norm(),
                -g.arg() / (2.0 * std::f64::consts::PI * 2.9) * 1e3
            );
            let continuous = match out {
                Some(_) => Some(identify::continuous(&model, [1.0, *band]).map_err(bad_input)?),
                None => None,
            };
            if let Some(c) = &continuous {
                let _ = writeln!(
                    t,
                    "continuous: b0/(s^{} + …) = {:?}/{:?}, delay {:.3} ms; against the discrete model over 1–{band} Hz: gain within {:.2} %, phase within {:.2}°",
                    c.tf.den.len() - 1,
                    c.tf.num,
                    c.tf.den,
                    1e3 * c.delay_s,
                    100.0 * c.gain_error,
                    c.phase_error_deg
                );
            }
            if let (Some(p), Some(c)) = (out, &continuous) {
                std::fs::write(p, actuator_file(data, &model, c, err))
                    .map_err(|e| bad_input(format!("--out {}: {e}", p.display())))?;
                let _ = writeln!(t, "wrote {}", p.display());
            }
            print_stdout(&t);
            if let Some(p) = json {
                let v = serde_json::json!({"model": model, "fit": points, "simulation_error": err, "continuous": continuous});
                std::fs::write(p, serde_json::to_string_pretty(&v)?)
                    .map_err(|e| bad_input(format!("--json {}: {e}", p.display())))?;
            }
        }
        Command::Damper {
            data,
            eta,
            json,
            out,
        } => {
            let m = measured(data)?;
            let (xd, fd) = (column(&m, "xd")?, column(&m, "fd")?);
            let cmd = m
                .get("v_cmd")
                .or(m.get("i_cmd"))
                .map(<[f64]>::to_vec)
                .ok_or_else(|| {
                    bad_input(format!("{}: no command column v_cmd or i_cmd", m.source))
                })?;
            let kin = rths_validation::damper_fit::kinematics(xd, m.fs_hz, Some(50.0));
            let filter = rths_analysis::filter::Butterworth::low_pass(5, 50.0, m.fs_hz).ok();
            let fit = damper_fit::fit_spencer(&kin, fd, &cmd, 1.0 / m.fs_hz, *eta, filter.as_ref());
            let unit = if m.get("v_cmd").is_some() { "V" } else { "A" };
            let p = &fit.parameters;
            let mut t = format!(
                "rths identify damper: {} ({} samples at {:.3} Hz)\nforce NRMSE of the fit: {:.2} %\n",
                data.display(),
                xd.len(),
                m.fs_hz,
                100.0 * fit.nrmse
            );
            for l in &fit.levels {
                let _ = writeln!(
                    t,
                    "  level {:.3} {unit}: {:.2} % over {} samples",
                    l.command,
                    100.0 * l.nrmse,
                    l.samples
                );
            }
            let _ = writeln!(t, "parameters (Eq. 4.1–4.2; α, c0, c1 = a + b·command):");
            for (name, v, u) in [
                ("alpha_a", p.alpha_a, "N/m".to_string()),
                ("alpha_b", p.alpha_b, format!("N/m/{unit}")),
                ("c0a", p.c0a, "N·s/m".into()),
                ("c0b", p.c0b, format!("N·s/m/{unit}")),
                ("c1a", p.c1a, "N·s/m".into()),
                ("c1b", p.c1b, format!("N·s/m/{unit}")),
                ("k0", p.k0, "N/m".into()),
                ("k1", p.k1, "N/m".into()),
                ("x0", p.x0, "m".into()),
                ("A", p.a, "-".into()),
                ("beta", p.beta, format!("m^-{:.2}", p.n)),
                ("gamma", p.gamma, format!("m^-{:.2}", p.n)),
                ("n", p.n, "-".into()),
                ("eta", p.eta, "1/s".into()),
            ] {
                let _ = writeln!(t, "  {name:8} {v:14.6e}  {u}");
            }
            let text = toml::to_string(p)?;
            if let Some(path) = out {
                let levels: Vec<String> = fit
                    .levels
                    .iter()
                    .map(|l| format!("{:.4} {unit}: {:.4}", l.command, l.nrmse))
                    .collect();
                let file = format!(
                    "# The damper of this rig, identified by `rths identify damper {}`\n\
                     # (Spencer model, Eq. 4.1–4.2, linear in the command). Name this file\n\
                     # in a model file's [damper] model (its path, relative to that file).\n\
                     \n\
                     [damper]\n\
                     model = \"spencer\"\n\
                     \n\
                     [damper.parameters]\n\
                     {text}\n\
                     [identified]\n\
                     data = {:?}\n\
                     rate_hz = {:?}\n\
                     command = {unit:?}\n\
                     force_nrmse = {:?}    # RMS(model − measured force)/RMS(measured)\n\
                     levels = {levels:?}    # command: force NRMSE at each constant level\n",
                    data.display(),
                    data.display().to_string(),
                    m.fs_hz,
                    fit.nrmse,
                );
                std::fs::write(path, file)
                    .map_err(|e| bad_input(format!("--out {}: {e}", path.display())))?;
                let _ = writeln!(t, "wrote {}", path.display());
            }
            print_stdout(&format!("{t}[damper.parameters]\n{text}"));
            if let Some(path) = json {
                let v = serde_json::json!({"parameters": p, "force_nrmse": fit.nrmse, "levels": fit.levels});
                std::fs::write(path, serde_json::to_string_pretty(&v)?)
                    .map_err(|e| bad_input(format!("--json {}: {e}", path.display())))?;
            }
        }
    }
    Ok(())
}

/// The identified actuator as a file a model file's `[actuator] model` and
/// `[tracking] model` name: `[actuator]` as the plant and the compensators
/// read it, `[identified]` saying where it came from.
fn actuator_file(
    data: &std::path::Path,
    m: &identify::OutputError,
    c: &identify::ContinuousFit,
    simulation_error: f64,
) -> String {
    format!(
        "# The actuator of this rig, identified by `rths identify actuator {data}`\n\
         # (open-loop test: command → measured displacement). Name this file in a\n\
         # model file's [actuator] model (the plant, the emulator) or [tracking]\n\
         # model (the inverse, RIAC): its path, relative to that file.\n\
         \n\
         [actuator]\n\
         model = \"transfer-function\"\n\
         num = {num:?}         # b0, highest power of s first\n\
         den = {den:?}\n\
         delay_s = {delay:?}    # transport delay\n\
         \n\
         [identified]\n\
         data = {data_s:?}\n\
         rate_hz = {rate:?}         # the data's rate\n\
         hold_hz = {hold:?}         # the rate the command was held at\n\
         discrete_a = {a:?}    # output-error model y = q^-d B/A u at rate_hz\n\
         discrete_b = {b:?}\n\
         discrete_delay_steps = {d}\n\
         simulation_error = {simulation_error:?}    # RMS(simulated − measured)/RMS(measured)\n\
         band_hz = {band:?}\n\
         gain_error = {ge:?}    # largest |gain ratio − 1| of [actuator] against the discrete model over band_hz\n\
         phase_error_deg = {pe:?}\n",
        data = data.display(),
        data_s = data.display().to_string(),
        num = c.tf.num,
        den = c.tf.den,
        delay = c.delay_s,
        rate = m.fs_hz,
        hold = m.hold_hz,
        a = m.a,
        b = m.b,
        d = m.delay_steps,
        band = c.band_hz,
        ge = c.gain_error,
        pe = c.phase_error_deg,
    )
}
