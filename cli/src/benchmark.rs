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
    /// Write an HTML report of the nominal run: J1–J9 on a card, the
    /// tracking with its synchronization subspace plot, the floors against
    /// the reference structure.
    #[arg(long)]
    report: Option<PathBuf>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct TrackingFile {
    tracking: TrackingSpec,
}

/// How one run ended.
enum Outcome {
    /// J1–J9.
    Done(Criteria),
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
            Ok(Run { xm, yn }) => {
                Outcome::Done(Criteria::new(&xm, [&yn[0], &yn[1], &yn[2]], xr_refs, dt))
            }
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
    let nominal_run = match run_rths(&model.file, &model.structure, &ground)? {
        Ok(r) => r,
        Err(why) => {
            return Err(fault(format!("{path}: the nominal plant stopped: {why}")));
        }
    };
    let nominal = Criteria::new(
        &nominal_run.xm,
        [&nominal_run.yn[0], &nominal_run.yn[1], &nominal_run.yn[2]],
        xr_refs,
        dt,
    );
    let rms_y1 = rms(&nominal_run.yn[0]);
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
            Outcome::Done(c) => {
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
        std::fs::write(p, serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(dir) = &args.report {
        let worst = out.get("trials_worst").cloned();
        let plots = report(dir, &path, &nominal_run, &xr, dt, &nominal.values(), worst)?;
        println!(
            "report: {} ({plots} plots)",
            dir.join("index.html").display()
        );
    }
    if stopped > 0 {
        return Err(fault(format!(
            "{stopped} of {} perturbed plants stopped (see above)",
            args.trials
        )));
    }
    Ok(())
}

/// The benchmark's report: J1–J9 of the nominal run (and the trials'
/// worst) on the card, the tracking (x_m against y_n1) over time and in
/// the synchronization subspace, the tracking error, and each floor
/// against the reference structure.
fn report(
    dir: &std::path::Path,
    path: &str,
    run: &Run,
    xr: &[Vec<f64>; 3],
    dt: f64,
    nominal: &[f64; 9],
    worst: Option<Value>,
) -> Result<usize> {
    use crate::report::{Card, Criterion, Figure, fit, peak_of, series, write_page};
    let n = run.xm.len().min(run.yn[0].len());
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
    let (u, k) = fit("m", peak_of(&run.yn[0]));
    let sc = |y: &[f64]| -> Vec<f64> { y[..n].iter().map(|v| v * k).collect() };
    let err: Vec<f64> = (0..n).map(|i| (run.xm[i] - run.yn[0][i]) * k).collect();
    let mut figs = vec![
        Figure::new(
            "tracking",
            "tracking: desired y_n1 and measured x_m",
            "t [s]",
            &format!("displacement [{u}]"),
            vec![
                series("desired y_n1", t.clone(), sc(&run.yn[0])),
                series("measured x_m", t.clone(), sc(&run.xm)),
            ],
            false,
        ),
        Figure::new(
            "synchronization",
            "synchronization subspace: measured against desired (a 45° line is perfect tracking; an ellipse, a delay)",
            &format!("desired y_n1 [{u}]"),
            &format!("measured x_m [{u}]"),
            vec![series("nominal", sc(&run.yn[0]), sc(&run.xm))],
            true,
        ),
        Figure::new(
            "tracking-error",
            "tracking error x_m − y_n1",
            "t [s]",
            &format!("error [{u}]"),
            vec![series("nominal", t.clone(), err)],
            false,
        ),
    ];
    for (f, (reference, rths)) in xr.iter().zip([&run.xm, &run.yn[1], &run.yn[2]]).enumerate() {
        figs.push(Figure::new(
            &format!("floor-{}", f + 1),
            &format!("floor {}: RTHS against the reference structure", f + 1),
            "t [s]",
            &format!("x{} [{u}]", f + 1),
            vec![
                series("reference x_r", t.clone(), sc(reference)),
                series("RTHS", t.clone(), sc(rths)),
            ],
            false,
        ));
    }
    let label = |name: &str| match name.strip_suffix("_ms") {
        Some(j) => format!("{j} [ms]"),
        None => format!("{name} [%]"),
    };
    let worst: Option<Vec<f64>> = worst.map(|w| {
        Criteria::NAMES
            .iter()
            .map(|n| w[n].as_f64().unwrap_or(f64::NAN))
            .collect()
    });
    let criteria = Criteria::NAMES
        .iter()
        .enumerate()
        .map(|(j, name)| Criterion {
            name: label(name),
            values: std::iter::once(nominal[j])
                .chain(worst.as_ref().map(|w| w[j]))
                .collect(),
            bound: None,
        })
        .collect();
    let card = Card {
        compared: vec![
            ("model".into(), path.into()),
            (
                "against".into(),
                "the reference structure under the same ground motion".into(),
            ),
        ],
        columns: std::iter::once("nominal".to_string())
            .chain(worst.as_ref().map(|_| "trials worst".to_string()))
            .collect(),
        unit: "ms, %".into(),
        bounds_from:
            "the benchmark (Silva et al. 2020) sets none: J1–J9 rank controllers against each other"
                .into(),
        criteria,
        verdict: None,
    };
    write_page(
        dir,
        &format!("rths benchmark: {path}"),
        &card,
        &[],
        "",
        &figs,
    )
}
