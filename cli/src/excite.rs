//! `rths excite <launch.toml> --test …`: the open-loop tests of a physical
//! substructure (seed Ch. 4 and 6.1.1) through its plant node's backend —
//! the simulated plant, a lab's target over UDP, any registered backend —
//! alone, before any RTHS: the `[limits]` interlocks live, the safe state
//! (damper off, actuator back to zero at the return speed) at the end and
//! on any fault. Writes the table `rths identify actuator` and `identify
//! damper` read (t, x_cmd, xd, fd, v_cmd).

use std::{
    fs::File,
    io::{BufWriter, Write},
    path::PathBuf,
    time::{Duration, Instant},
};

use anyhow::Result;
use rths_app::{
    Launch, bad_input,
    error::{fault, print_stdout},
    load,
};
use rths_graph::{BackendConfig, NodeSpec};
use rths_messages::Mode;
use rths_models::{
    assembly,
    damper::Kinematics,
    plant::{PlantBackend, Trial},
};
use rths_recording::table::CsvWriter;
use rths_validation::excitation::{self, Step};

use crate::launch::CliMode;

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Test {
    /// Band-limited random displacement at a constant damper command: the
    /// actuator's transfer function (`identify actuator`).
    Actuator,
    /// Sines at each amplitude and frequency under each constant damper
    /// command: the damper's characterization (`identify damper`).
    DamperSine,
    /// Random displacement under a random damper command: the damper's
    /// command dynamics (`identify damper`, η).
    DamperRandom,
}

#[derive(clap::Args)]
pub struct Args {
    /// Launch file whose plant node (and its backend) to drive.
    launch: PathBuf,
    #[arg(long, value_enum)]
    test: Test,
    /// Where to write the table (CSV); a stopped test keeps its samples
    /// under `<out>.partial`.
    #[arg(long)]
    out: PathBuf,
    /// The plant node (needed when the launch file has several).
    #[arg(long)]
    node: Option<String>,
    /// lockstep (each command answered before the next: `rths target
    /// --stepped`) or realtime (paced at the model's rate); default: the
    /// launch file's.
    #[arg(long, value_enum)]
    mode: Option<CliMode>,
    /// Random tests: length [s].
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Random tests: the displacement's band [Hz] (8th-order Butterworth).
    #[arg(long, default_value_t = 20.0)]
    band: f64,
    /// Random tests: the displacement's RMS [m] (1 mm in a 20 Hz band
    /// peaks near 0.3 m/s).
    #[arg(long, default_value_t = 0.001)]
    rms: f64,
    /// actuator: the constant damper command [V].
    #[arg(long, default_value_t = 0.0)]
    voltage: f64,
    /// damper-sine: frequencies [Hz].
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 2.0, 3.0, 4.0])]
    frequencies: Vec<f64>,
    /// damper-sine: amplitudes [m].
    #[arg(long, value_delimiter = ',', default_values_t = [0.0025, 0.005, 0.0075, 0.01])]
    amplitudes: Vec<f64>,
    /// damper-sine: damper commands [V].
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.5, 1.0, 1.5])]
    voltages: Vec<f64>,
    /// damper-sine: cycles of each sine (one ramps in, one out).
    #[arg(long, default_value_t = 5.0)]
    cycles: f64,
    /// damper-random: the largest damper command [V].
    #[arg(long, default_value_t = 1.7)]
    max_voltage: f64,
    /// damper-random: how long each damper command holds [s].
    #[arg(long, default_value_t = 0.2)]
    hold_s: f64,
    /// Seed of the random tests.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn run(args: &Args) -> Result<()> {
    let launch = Launch::load(&args.launch).map_err(bad_input)?;
    let file = launch.path.display().to_string();
    let registry = crate::registry();
    let specs = registry.specs(&launch)?;
    let spec = plant_node(&specs, args.node.as_deref(), &file)?;
    let model = load::model(&launch.model_path())?;
    let rate = model.file.run.rate_hz;
    let sub = crate::target::substructure(&model.file, spec)?;
    let steps = signal(args, rate).map_err(|e| bad_input(format!("rths excite: {e}")))?;
    let mode = match args.mode {
        Some(CliMode::Lockstep) => Mode::Lockstep,
        Some(CliMode::Realtime) => Mode::Realtime,
        None => launch.file.mode.into(),
    };
    // The plant node's own backend, configured as the node configures it.
    let name = spec.backend.as_deref().unwrap_or("sim");
    let backend = registry
        .backends()
        .iter()
        .find(|b| b.name == name)
        .copied()
        .ok_or_else(|| bad_input(format!("{}.backend: unknown backend {name:?}", spec.field)))?;
    let config = BackendConfig {
        section: spec.backend_section.clone(),
        field: format!("{}.{}", spec.field, backend.section.unwrap_or("backend")),
        mode,
        dt: 1.0 / rate,
        max_age_steps: launch.file.max_age_steps,
    };
    (backend.check)(&config)?;
    let sim = assembly::plant(&model.file, &sub)
        .map_err(|e| bad_input(format!("{}: {e}", model.path.display())))?;
    let opened: Box<dyn PlantBackend> = (backend.open)(&config, sim.backend().clone())?;
    let mut plant = sim.with_backend(opened);

    let mut partial = args.out.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let mut table =
        CsvWriter::new(
            BufWriter::new(File::create(&partial).map_err(|e| {
                bad_input(format!("--out {}: cannot create: {e}", args.out.display()))
            })?),
            &["t", "x_cmd", "xd", "fd", "v_cmd"],
        )?;
    eprintln!(
        "rths excite: {} test of {} ({} steps at {rate} Hz, {}) through backend {name}",
        test_name(args.test),
        spec.name,
        steps.len(),
        if mode == Mode::Realtime {
            "realtime"
        } else {
            "lockstep"
        }
    );
    let dt = 1.0 / rate;
    let start = Instant::now();
    let mut held = 0.0;
    let mut stopped = None;
    for (k, s) in steps.iter().enumerate() {
        if mode == Mode::Realtime {
            pace(start, k as f64 * dt);
        }
        let trial = Trial {
            actuator: Kinematics { x: s.x, v: s.v },
            damper_command: s.damper,
        };
        match plant.step(trial) {
            Ok(m) => {
                table.write_row(&[k as f64 * dt, s.x, m.xm, m.fd, s.damper])?;
                held = s.x;
            }
            Err(e) => {
                stopped = Some(format!("at step {k} (t = {:.4} s): {e}", k as f64 * dt));
                break;
            }
        }
    }
    let back = plant.return_to_zero(held);
    table.finish()?.flush()?;
    let safe = match &back {
        Ok(r) => format!(
            "safe state: damper 0 V; actuator returned from {:.6} m to 0 at ≤ {:.4} m/s in {:.3} s",
            r.from_m, r.peak_speed_m_s, r.seconds
        ),
        Err(e) => format!("safe state: damper 0 V; actuator held at {held:.6} m ({e})"),
    };
    if let Some(why) = stopped {
        return Err(fault(format!(
            "rths excite stopped {why}; {safe}; the samples before it are in {}",
            partial.display()
        )));
    }
    std::fs::rename(&partial, &args.out)
        .map_err(|e| bad_input(format!("--out {}: {e}", args.out.display())))?;
    print_stdout(&format!(
        "rths excite: {} steps in {:.1} s; {safe}; backend: {}\nwrote {}\n",
        steps.len(),
        start.elapsed().as_secs_f64(),
        plant.backend().describe(),
        args.out.display()
    ));
    Ok(())
}

fn test_name(t: Test) -> &'static str {
    match t {
        Test::Actuator => "actuator",
        Test::DamperSine => "damper-sine",
        Test::DamperRandom => "damper-random",
    }
}

/// The plant node named `node`, or the launch file's only one.
fn plant_node<'a>(specs: &'a [NodeSpec], node: Option<&str>, file: &str) -> Result<&'a NodeSpec> {
    let plants: Vec<&NodeSpec> = specs
        .iter()
        .filter(|s| s.kind == "plant")
        .filter(|s| node.is_none_or(|n| n == s.name))
        .collect();
    match (plants.as_slice(), node) {
        ([one], _) => Ok(one),
        ([], Some(n)) => Err(bad_input(format!(
            "--node {n}: {file} has no plant node {n:?}"
        ))),
        ([], None) => Err(bad_input(format!("{file}: no plant node to drive"))),
        (more, _) => {
            let names: Vec<&str> = more.iter().map(|s| s.name.as_str()).collect();
            Err(bad_input(format!(
                "{file}: several plant nodes {names:?}: pass --node NAME"
            )))
        }
    }
}

fn signal(args: &Args, rate: f64) -> Result<Vec<Step>, rths_validation::Error> {
    match args.test {
        Test::Actuator => excitation::random(
            rate,
            args.duration,
            args.band,
            args.rms,
            args.voltage,
            args.seed,
        ),
        Test::DamperSine => excitation::sines(
            rate,
            &args.frequencies,
            &args.amplitudes,
            &args.voltages,
            args.cycles,
        ),
        Test::DamperRandom => excitation::random_damper(
            rate,
            args.duration,
            args.band,
            args.rms,
            args.max_voltage,
            args.hold_s,
            args.seed,
        ),
    }
}

/// Sleeps until `t` seconds after `start`, spinning the last 100 µs.
fn pace(start: Instant, t: f64) {
    let due = start + Duration::from_secs_f64(t);
    loop {
        let now = Instant::now();
        if now >= due {
            return;
        }
        let left = due - now;
        if left > Duration::from_micros(100) {
            std::thread::sleep(left - Duration::from_micros(100));
        } else {
            std::hint::spin_loop();
        }
    }
}
