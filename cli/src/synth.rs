//! `rths synth`: the virtual lab. A model plus effects plus seeded sensor
//! noise, written as a measurement table, to plan tests and to
//! test the diagnosis on data with a known hidden effect.

use std::path::PathBuf;

use anyhow::Result;
use rths_app::{
    error::{bad_input, print_stdout},
    load,
};
use rths_models::effects::Effect;
use rths_recording::table::CsvWriter;
use rths_validation::lab;

use crate::simulate::{Excitation, excitation};

#[derive(clap::Args)]
pub struct Args {
    /// Model file: the "true" lab (its [[effects]] included).
    #[arg(long)]
    model: Option<PathBuf>,
    /// An effect to add, `NAME:KEY=VALUE,…` with the model-file keys, e.g.
    /// `time_offset:seconds=0.006` or
    /// `sensor_highpass:channels=a1+a2+a3,cutoff_hz=0.5,order=2`. Repeatable.
    #[arg(long = "effect")]
    effects: Vec<String>,
    /// Output measurement table (.csv).
    #[arg(long)]
    out: PathBuf,
    /// Sensor noise: white, this fraction of each channel's RMS (ag, x, a,
    /// fd, xd; the command is exact).
    #[arg(long, default_value_t = 0.01)]
    noise: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Sample rate [Hz] (default: the model's run.rate_hz).
    #[arg(long)]
    rate: Option<f64>,
    /// Length [s] (default: the model's, else the record's).
    #[arg(long)]
    duration: Option<f64>,
    /// Ground motion (as for `rths simulate`).
    #[arg(long)]
    record: Option<String>,
    #[arg(long)]
    scale: Option<f64>,
    /// A displacement-controlled damper test instead of a shake-table run:
    /// columns t, xd, fd, v_cmd; one segment per command level.
    #[arg(long)]
    damper_test: bool,
    /// Command levels of the damper test [V].
    #[arg(long, value_delimiter = ',', default_value = "0,0.5,1.0,1.5")]
    levels: Vec<f64>,
    /// Seconds per damper-test level.
    #[arg(long, default_value_t = 4.0)]
    segment: f64,
    /// An open-loop actuator test instead (Sec. 6.1.1): 0–20 Hz band-limited
    /// white-noise command through this actuator model (hit-eq-6.1,
    /// purdue-off-eq-6.2a, purdue-on-eq-6.2b, purdue-avg-eq-6.2c); columns
    /// t, x_cmd, xd. Uses --rate (default 1000), --duration (default 30),
    /// --noise (on xd) and --seed.
    #[arg(long)]
    actuator_test: Option<String>,
    /// RMS of the actuator-test command [m].
    #[arg(long, default_value_t = 2e-3)]
    command_rms: f64,
    /// An impact-hammer test of the model's structure instead (Sec. 3.2.2):
    /// half-sine hits on each of --floors in turn, --hits each, the floors
    /// ringing out between them; columns t, f1…fn (the force at each
    /// floor, zero where it is not hit), a1…an (absolute accelerations).
    /// Uses --rate (default the model's), --noise (each channel's RMS) and
    /// --seed.
    #[arg(long)]
    hammer_test: bool,
    /// Hits per floor.
    #[arg(long, default_value_t = 10)]
    hits: usize,
    /// Floors to hit (from 1).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    floors: Vec<usize>,
    /// Time from one hit to the next [s].
    #[arg(long, default_value_t = 16.0)]
    hit_spacing: f64,
    /// Length of a hit [s] (a steel tip: 2–5 ms).
    #[arg(long, default_value_t = 0.003)]
    hit_length: f64,
    /// Mean peak force of a hit [N] (each ±20 %).
    #[arg(long, default_value_t = 200.0)]
    hit_force: f64,
    /// The model's FRFs instead, as a hammer or shaker test's H1 would
    /// give them with the hidden effects: --pairs on lines of --df up to
    /// --f-max, each line with complex noise of --noise × |H|; written as
    /// a table (.csv, --complex re-im or numpy) or UFF dataset 58 (.uff).
    #[arg(long)]
    frf: bool,
    /// FRF pairs, response/excitation: a2/f1 (acceleration at floor 2 per
    /// force at floor 1), v1/f1, x3/f2, a3/ag (per ground acceleration).
    /// Default: every floor's acceleration per force at floor 1.
    #[arg(long, value_delimiter = ',')]
    pairs: Vec<String>,
    /// FRF line spacing [Hz].
    #[arg(long, default_value_t = 0.05)]
    df: f64,
    /// Highest FRF line [Hz].
    #[arg(long, default_value_t = 25.0)]
    f_max: f64,
    /// How an FRF table writes complex values: re-im (two columns) or
    /// numpy (a+bj).
    #[arg(long)]
    complex: Option<String>,
}

/// The impact-hammer test table.
fn hammer_table(args: &Args, model_path: &std::path::Path) -> Result<()> {
    let model = load::model(model_path)?;
    let n = model.structure.dofs();
    if let Some(f) = args.floors.iter().find(|f| **f == 0 || **f > n) {
        return Err(bad_input(format!(
            "--floors: floor {f} of a structure with floors 1…{n}"
        )));
    }
    let plan = rths_validation::modal::hammer::HammerPlan {
        floors: args.floors.iter().map(|f| f - 1).collect(),
        hits: args.hits,
        rate_hz: args.rate.unwrap_or(model.file.run.rate_hz),
        spacing_s: args.hit_spacing,
        pulse_s: args.hit_length,
        peak_n: args.hit_force,
        noise: args.noise,
        seed: args.seed,
    };
    let table = rths_validation::modal::hammer::hammer_test(&model.structure, &plan)
        .map_err(|e| bad_input(format!("--hammer-test: {e}")))?;
    let names: Vec<String> = std::iter::once("t".to_string())
        .chain((1..=n).map(|i| format!("f{i}")))
        .chain((1..=n).map(|i| format!("a{i}")))
        .collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let file = std::fs::File::create(&args.out)
        .map_err(|e| bad_input(format!("--out {}: cannot create: {e}", args.out.display())))?;
    let mut w = CsvWriter::new(std::io::BufWriter::new(file), &refs)?;
    let mut row = vec![0.0; 1 + 2 * n];
    for k in 0..table.t.len() {
        row[0] = table.t[k];
        for i in 0..n {
            row[1 + i] = table.forces[i][k];
            row[1 + n + i] = table.accelerations[i][k];
        }
        w.write_row(&row)?;
    }
    use std::io::Write as _;
    w.finish()?.flush()?;
    print_stdout(&format!(
        "rths synth: impact-hammer test of {} ({n} floors): {} hit(s) on each of floors {:?}, \
         {} ms, ~{} N, every {} s; {} samples at {} Hz, noise {} % RMS\nwrote {}\n",
        model.file.structure.file,
        args.hits,
        args.floors,
        1e3 * args.hit_length,
        args.hit_force,
        args.hit_spacing,
        table.t.len(),
        plan.rate_hz,
        100.0 * args.noise,
        args.out.display()
    ));
    Ok(())
}

/// The open-loop actuator test table.
fn actuator_table(args: &Args, name: &str) -> Result<()> {
    let tf = rths_models::actuator::by_name(name)
        .map_err(|e| bad_input(format!("--actuator-test: {e}")))?
        .ok_or_else(|| bad_input("--actuator-test: name an actuator model, not \"none\""))?;
    let rate = args.rate.unwrap_or(1000.0);
    let duration = args.duration.unwrap_or(30.0);
    if !(rate.is_finite() && rate > 100.0 && duration.is_finite() && duration > 1.0) {
        return Err(bad_input("--rate must exceed 100 Hz and --duration 1 s"));
    }
    let (cmd, mut y) = lab::actuator_test(&tf, rate, duration, 20.0, args.command_rms, args.seed)
        .map_err(bad_input)?;
    if args.noise > 0.0 {
        let rms = (y.iter().map(|v| v * v).sum::<f64>() / y.len() as f64).sqrt();
        let (e, _) = lab::actuator_test(
            &tf,
            rate,
            duration,
            0.45 * rate,
            args.noise * rms,
            args.seed + 1,
        )
        .map_err(bad_input)?;
        for (v, n) in y.iter_mut().zip(e) {
            *v += n;
        }
    }
    let file = std::fs::File::create(&args.out)
        .map_err(|e| bad_input(format!("--out {}: cannot create: {e}", args.out.display())))?;
    let mut w = CsvWriter::new(std::io::BufWriter::new(file), &["t", "x_cmd", "xd"])?;
    for (k, (c, x)) in cmd.iter().zip(&y).enumerate() {
        w.write_row(&[k as f64 / rate, *c, *x])?;
    }
    use std::io::Write as _;
    w.finish()?.flush()?;
    print_stdout(&format!(
        "rths synth: actuator test of {name}, {} samples at {rate} Hz, command RMS {} mm, noise {} % RMS\nwrote {}\n",
        cmd.len(),
        1e3 * args.command_rms,
        100.0 * args.noise,
        args.out.display()
    ));
    Ok(())
}

/// The virtual lab's FRFs of a model or structure file with the hidden
/// effects.
fn frf_table(args: &Args, model_path: &std::path::Path) -> Result<()> {
    let s = crate::frf::subject(model_path)?;
    let mut effects = s.effects.clone();
    for spec in &args.effects {
        effects.push(parse_effect(spec)?);
    }
    let pairs: Vec<String> = if args.pairs.is_empty() {
        (1..=s.frame.dofs()).map(|i| format!("a{i}/f1")).collect()
    } else {
        args.pairs.clone()
    };
    let what = crate::frf::synth(
        &s.frame,
        &effects,
        &args.out,
        &crate::frf::SynthFrf {
            pairs: &pairs,
            df_hz: args.df,
            f_max_hz: args.f_max,
            noise: args.noise,
            seed: args.seed,
            form: args.complex.as_deref(),
        },
    )?;
    let names: Vec<String> = effects
        .iter()
        .map(|e| format!("{} {}", e.name(), rths_validation::diagnose::params_json(e)))
        .collect();
    print_stdout(&format!(
        "rths synth: {} {what}, effects: {}\nwrote {}\n",
        s.name,
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join("; ")
        },
        args.out.display()
    ));
    Ok(())
}

/// `NAME:KEY=VALUE,…` → an effect, through the model file's TOML keys.
pub fn parse_effect(spec: &str) -> Result<Effect> {
    let (name, rest) = spec.split_once(':').unwrap_or((spec, ""));
    let mut text = format!("effect = {:?}\n", name.trim());
    for kv in rest.split(',').filter(|s| !s.trim().is_empty()) {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| bad_input(format!("--effect {spec}: {kv:?} is not KEY=VALUE")))?;
        let (k, v) = (k.trim(), v.trim());
        let value = if k == "channels" {
            let items: Vec<String> = v.split('+').map(|c| format!("{:?}", c.trim())).collect();
            format!("[{}]", items.join(", "))
        } else if k == "floors" {
            format!(
                "[{}]",
                v.split('+').map(str::trim).collect::<Vec<_>>().join(", ")
            )
        } else if v.parse::<f64>().is_ok() {
            v.to_string()
        } else {
            format!("{v:?}")
        };
        text.push_str(&format!("{k} = {value}\n"));
    }
    let e: Effect = toml::from_str(&text).map_err(|e| {
        bad_input(format!(
            "--effect {spec}: {}; effects are {}",
            e.message().trim(),
            rths_models::effects::NAMES.join(", ")
        ))
    })?;
    e.validate(&format!("--effect {name}")).map_err(bad_input)?;
    Ok(e)
}

pub fn run(args: &Args) -> Result<()> {
    if !(args.noise.is_finite() && (0.0..1.0).contains(&args.noise)) {
        return Err(bad_input(format!(
            "--noise: must be a fraction in [0, 1), got {}",
            args.noise
        )));
    }
    if let Some(name) = &args.actuator_test {
        return actuator_table(args, name);
    }
    let Some(model_path) = &args.model else {
        return Err(bad_input(
            "--model is required (except with --actuator-test)",
        ));
    };
    if args.hammer_test {
        return hammer_table(args, model_path);
    }
    if args.frf {
        return frf_table(args, model_path);
    }
    let mut model = load::model(model_path)?;
    for spec in &args.effects {
        model.file.effects.push(parse_effect(spec)?);
    }
    let rate = args.rate.unwrap_or(model.file.run.rate_hz);
    if !(rate.is_finite() && rate > 0.0) {
        return Err(bad_input(format!("--rate: must be positive, got {rate}")));
    }
    let wrap = |e: rths_validation::Error| match e {
        rths_validation::Error::Run(m) => rths_app::fault(m),
        other => bad_input(format!("{}: {other}", model_path.display())),
    };
    let all = lab::columns(model.structure.dofs());
    let (mut samples, columns, what): (_, Vec<&str>, String) = if args.damper_test {
        if args.levels.is_empty() || args.levels.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(bad_input(
                "--levels: give non-negative voltages, e.g. 0,0.5,1.0",
            ));
        }
        if !(args.segment.is_finite() && args.segment >= 1.0) {
            return Err(bad_input(format!(
                "--segment: must be at least 1 s, got {}",
                args.segment
            )));
        }
        (
            lab::damper_test(&model.file, rate, &args.levels, args.segment).map_err(wrap)?,
            vec!["t", "xd", "fd", "v_cmd"],
            format!(
                "damper test, levels {:?} V, {} s each",
                args.levels, args.segment
            ),
        )
    } else {
        let Excitation {
            record,
            scale,
            ground,
        } = excitation(
            &model,
            args.record.as_deref(),
            args.scale,
            None,
            rate,
            args.duration,
        )?;
        (
            lab::run(&model.file, &model.structure, &ground, rate).map_err(wrap)?,
            all.iter().map(String::as_str).collect(),
            format!("{} scaled {}", record.name, scale.unwrap_or(1.0)),
        )
    };
    lab::add_noise(&mut samples, args.noise, args.seed);
    let file = std::fs::File::create(&args.out)
        .map_err(|e| bad_input(format!("--out {}: cannot create: {e}", args.out.display())))?;
    let mut w = CsvWriter::new(std::io::BufWriter::new(file), &columns)?;
    for s in &samples {
        let row = lab::row(s);
        let values: Vec<f64> = columns
            .iter()
            .map(|c| row[all.iter().position(|x| x == c).unwrap_or(0)])
            .collect();
        w.write_row(&values)?;
    }
    use std::io::Write as _;
    w.finish()?.flush()?;
    let effects: Vec<String> = model
        .file
        .effects
        .iter()
        .map(|e| format!("{} {}", e.name(), rths_validation::diagnose::params_json(e)))
        .collect();
    print_stdout(&format!(
        "rths synth: {} ({what}), {} samples at {rate} Hz, noise {} % RMS (seed {}), effects: {}\nwrote {}\n",
        model.file.name,
        samples.len(),
        100.0 * args.noise,
        args.seed,
        if effects.is_empty() {
            "none".to_string()
        } else {
            effects.join("; ")
        },
        args.out.display()
    ));
    Ok(())
}
