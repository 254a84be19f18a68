//! `rths benchmark`: the RTHS benchmark control problem (Silva et al.
//! 2020) on a model file of `configs/benchmark/`: the run in-process with
//! the model's tracking controller, the reference structure's response to
//! the same ground motion, and the criteria J1–J9, for the nominal plant
//! and for perturbed plants drawn from the model's uncertainty.

use std::path::PathBuf;

use anyhow::{Context, Result};
use rths_analysis::{benchmark::Criteria, criteria::rms};
use rths_app::{bad_input, fault, load};
use rths_models::{
    config::ModelFile, numerical::NumericalSubstructure, structure::Structure,
    tracking::TrackingSpec,
};
use rths_nodes::sim::Simulation;
use serde_json::{Map, Value, json};

#[derive(clap::Args)]
pub struct Args {
    /// A benchmark model file (configs/benchmark/case-N.toml).
    #[arg(long)]
    model: PathBuf,
    /// A file with a `[tracking]` table that replaces the model's
    /// (e.g. configs/benchmark/inverse.toml).
    #[arg(long)]
    tracking: Option<PathBuf>,
    /// Perturbed plants to run besides the nominal one.
    #[arg(long, default_value_t = 0)]
    trials: u64,
    /// Seed of the first perturbed plant (trial i draws with seed + i).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write J1–J9 of the nominal plant and of every trial as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct TrackingFile {
    tracking: TrackingSpec,
}

/// How one run ended.
enum Outcome {
    /// J1–J9 and the RMS of the desired displacement y_n1 [m].
    Done(Criteria, f64),
    /// An interlock tripped or the response went non-finite.
    Stopped(String),
}

/// One run: the measured specimen displacement x_m(t_k) and the
/// numerical floors y_n, k = 0…N−1.
struct Run {
    xm: Vec<f64>,
    yn: [Vec<f64>; 3],
}

/// The run of `file`, or why it stopped (an interlock, a divergence).
fn run_rths(
    file: &ModelFile,
    structure: &Structure,
    ground: &[f64],
) -> Result<Result<Run, String>> {
    let mut sim = Simulation::from_model(file, structure, ground.to_vec())?;
    let dt = sim.dt();
    let shift = usize::from(sim.reads_at_end_of_step());
    let n = ground.len();
    let mut xm = vec![0.0; shift];
    let mut yn: [Vec<f64>; 3] = std::array::from_fn(|_| Vec::with_capacity(n));
    for k in 0..n {
        let s = match sim.step() {
            Ok(s) => s,
            Err(e) => return Ok(Err(format!("{e} at t = {:.4} s", k as f64 * dt))),
        };
        if s.x
            .iter()
            .chain(&s.a)
            .chain([&s.xd])
            .any(|v| !v.is_finite())
        {
            return Ok(Err(format!(
                "unstable: non-finite response at t = {:.4} s",
                s.t
            )));
        }
        xm.push(s.xd);
        for (f, y) in yn.iter_mut().enumerate() {
            y.push(s.x[f]);
        }
    }
    xm.truncate(n);
    Ok(Ok(Run { xm, yn }))
}

/// The reference structure's floor displacements under `ground`, by the
/// same exact ZOH step as the numerical substructure.
fn reference(structure: &Structure, ground: &[f64], dt: f64) -> Result<[Vec<f64>; 3]> {
    let mut s = NumericalSubstructure::new(structure, dt, 0).map_err(bad_input)?;
    let mut xr: [Vec<f64>; 3] = std::array::from_fn(|_| Vec::with_capacity(ground.len()));
    for &ag in ground {
        let r = s.respond(&[0.0], ag);
        for (f, x) in xr.iter_mut().enumerate() {
            x.push(r.x[f]);
        }
    }
    Ok(xr)
}

/// J1–J9 under the benchmark's keys.
fn criteria_json(v: &[f64; 9]) -> Map<String, Value> {
    Criteria::NAMES
        .iter()
        .zip(v)
        .map(|(k, x)| (k.to_string(), json!(x)))
        .collect()
}

fn row(label: &str, v: &[f64; 9]) -> String {
    let cells: Vec<String> = v.iter().map(|x| format!("{x:6.2}")).collect();
    format!("{label:<14} {}", cells.join(" "))
}

pub fn run(args: &Args) -> Result<()> {
    let mut model = load::model(&args.model)?;
    let path = model.path.display().to_string();
    if let Some(t) = &args.tracking {
        let text =
            std::fs::read_to_string(t).map_err(|e| bad_input(format!("{}: {e}", t.display())))?;
        let f: TrackingFile = toml::from_str(&text)
            .map_err(|e| bad_input(format!("{}: {}", t.display(), e.to_string().trim_end())))?;
        model.file.tracking = Some(f.tracking);
    }
    let has_uncertainty = model
        .file
        .actuator
        .as_ref()
        .is_some_and(|a| a.uncertainty.is_some());
    if model.file.linear_specimen().is_none() {
        return Err(bad_input(format!(
            "{path}: the benchmark needs a linear specimen ([specimen] kind = \"linear\") on the \"csi\" actuator"
        )));
    }
    if model.structure.dofs() < 3 {
        return Err(bad_input(format!(
            "{path}: J4–J9 judge floors 1 to 3; the structure has {} floors",
            model.structure.dofs()
        )));
    }
    if args.trials > 0 && !has_uncertainty {
        return Err(bad_input(format!(
            "{path}: --trials needs the model's [actuator.uncertainty]"
        )));
    }
    let dt = 1.0 / model.file.run.rate_hz;
    let record = load::model_record(&model)?;
    let steps = load::run_steps(&model, &record, None) as usize;
    let mut ground = record.accel.clone();
    ground.resize(steps, 0.0);
    let xr = reference(&model.structure, &ground, dt)?;
    let xr_refs = [&xr[0][..], &xr[1][..], &xr[2][..]];

    let evaluate = |file: &ModelFile| -> Result<Outcome> {
        Ok(match run_rths(file, &model.structure, &ground)? {
            Ok(Run { xm, yn }) => Outcome::Done(
                Criteria::new(&xm, [&yn[0], &yn[1], &yn[2]], xr_refs, dt),
                rms(&yn[0]),
            ),
            Err(why) => Outcome::Stopped(why),
        })
    };

    println!(
        "{}: {} steps at {} Hz ({:.2} s), record {} ×{}",
        path,
        steps,
        model.file.run.rate_hz,
        steps as f64 * dt,
        record.name,
        model.file.ground_motion.scale.unwrap_or(1.0)
    );
    println!(
        "{:<14} {}",
        "",
        Criteria::NAMES.map(|n| format!("{n:>6}")).join(" ")
    );
    let (nominal, rms_y1) = match evaluate(&model.file)? {
        Outcome::Done(c, r) => (c, r),
        Outcome::Stopped(why) => {
            return Err(fault(format!("{path}: the nominal plant stopped: {why}")));
        }
    };
    println!("{}", row("nominal", &nominal.values()));
    let sigma = model.file.sensors.map_or(0.0, |s| s.displacement_std);
    let floor = 100.0 * sigma / rms_y1;
    println!("J2 and J4 floor of the LVDT noise alone ({sigma:.2e} m): {floor:.2} %");

    let mut out = criteria_json(&nominal.values());
    out.insert("model".into(), json!(path));
    out.insert(
        "tracking".into(),
        json!(format!("{:?}", model.file.tracking)),
    );
    out.insert("J2_noise_floor".into(), json!(floor));
    let mut trials = Vec::new();
    let mut done: Vec<[f64; 9]> = Vec::new();
    let mut stopped = 0;
    for i in 0..args.trials {
        let seed = args.seed + i;
        let mut file = model.file.clone();
        if let Some(a) = file.actuator.as_mut() {
            a.draw_seed = Some(seed);
        }
        let (p, s) = file
            .csi_plant()
            .map_err(|e| bad_input(format!("{path}: {e}")))?
            .context("the model has no csi plant")?;
        let mut t = Map::new();
        t.insert("seed".into(), json!(seed));
        t.insert(
            "plant".into(),
            json!({"beta1": p.beta1, "beta2": p.beta2, "a3": p.a3, "k_e": s.stiffness}),
        );
        match evaluate(&file)? {
            Outcome::Done(c, _) => {
                println!("{}", row(&format!("trial {seed}"), &c.values()));
                done.push(c.values());
                t.extend(criteria_json(&c.values()));
                t.insert("status".into(), json!("ok"));
            }
            Outcome::Stopped(why) => {
                println!("trial {seed:<8} stopped: {why}");
                stopped += 1;
                t.insert("status".into(), json!(why));
            }
        }
        trials.push(Value::Object(t));
    }
    if !done.is_empty() {
        let mean: [f64; 9] =
            std::array::from_fn(|j| done.iter().map(|v| v[j]).sum::<f64>() / done.len() as f64);
        let worst: [f64; 9] =
            std::array::from_fn(|j| done.iter().map(|v| v[j]).fold(0.0, f64::max));
        println!("{}", row("trials mean", &mean));
        println!("{}", row("trials worst", &worst));
        out.insert("trials_mean".into(), Value::Object(criteria_json(&mean)));
        out.insert("trials_worst".into(), Value::Object(criteria_json(&worst)));
    }
    if args.trials > 0 {
        println!(
            "{} of {} perturbed plants completed, {stopped} stopped",
            done.len(),
            args.trials
        );
    }
    out.insert("trials".into(), Value::Array(trials));
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&Value::Object(out))?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if stopped > 0 {
        return Err(fault(format!(
            "{stopped} of {} perturbed plants stopped (see above)",
            args.trials
        )));
    }
    Ok(())
}
