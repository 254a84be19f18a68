//! `rths study`: the seed's Ch. 6 verification in one command — for each
//! record (El Centro; Kobe and Morgan Hill when their AT2 files are present)
//! and each control case (POFF, PON, SA), the virtual shake table (the full
//! in-process model) against the RTHS model with that case's controller,
//! compared with `rths compare` (Table 6.1's criteria), written as a table
//! and one report per run.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Parser;
use rths_app::error::{bad_input, print_stdout};

#[derive(clap::Args)]
pub struct Args {
    /// The RTHS model: its structure, damper, actuator, tracking, sensors and
    /// limits are kept, its controller is replaced by each case's.
    #[arg(long, default_value = "configs/models/rths-sa-inverse.toml")]
    rths: PathBuf,
    /// Folder of the shake-table models (shake-table-poff/pon/sa.toml).
    #[arg(long, default_value = "configs/models")]
    models: PathBuf,
    /// Records to run (known names); missing AT2 files are skipped.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "elcentro,kobe,morgan-hill"
    )]
    records: Vec<String>,
    /// Length of each run [s] (default: the whole record).
    #[arg(long)]
    duration: Option<f64>,
    /// Comparison window [s] (the seed's strong motion for El Centro: 2–5 s).
    #[arg(long, default_value = "2,5")]
    window: String,
    /// Output folder: table.md, one CSV pair and one report per run.
    #[arg(long, default_value = "out/study")]
    out: PathBuf,
    /// Run each RTHS case as a lockstep node graph over Zenoh with this
    /// launch file's nodes, sites and endpoints (the model, record and mode
    /// are the study's) instead of in-process; the run log is exported and
    /// compared like the in-process table.
    #[arg(long)]
    graph: Option<PathBuf>,
}

#[derive(Parser)]
struct Simulate {
    #[command(flatten)]
    a: crate::simulate::Args,
}

#[derive(Parser)]
struct LaunchCmd {
    #[command(flatten)]
    a: crate::launch::Args,
}

#[derive(Parser)]
struct Compare {
    #[command(flatten)]
    a: crate::compare::Args,
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// One RTHS case over the graph: `launch` with the case's model, in
/// lockstep, logged under `dir/graph`, exported to `out_csv`.
fn graph_run(
    launch: &Path,
    model: &Path,
    dir: &Path,
    run: &str,
    duration: Option<&String>,
    out_csv: &Path,
) -> Result<()> {
    let name = launch.display();
    let text = std::fs::read_to_string(launch)
        .map_err(|e| bad_input(format!("--graph {name}: cannot read: {e}")))?;
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e| bad_input(format!("--graph {name}: {e}")))?;
    let base = launch.parent().unwrap_or(Path::new("."));
    let abs = |p: &Path| std::path::absolute(p).map(|p| s(&p));
    let graph_dir = dir.join("graph");
    doc["model"] = toml_edit::value(abs(model)?);
    doc["mode"] = toml_edit::value("lockstep");
    doc["out_dir"] = toml_edit::value(abs(&graph_dir)?);
    // The study compares its runs itself, case by case.
    doc.remove("shake_table");
    doc.remove("shake_table_window_s");
    // The copy lives in `dir`: keep [security] paths pointing where they did.
    if let Some(sec) = doc.get_mut("security").and_then(|t| t.as_table_mut()) {
        for key in ["ca", "certs"] {
            if let Some(p) = sec.get(key).and_then(|v| v.as_str()).map(|p| base.join(p)) {
                sec[key] = toml_edit::value(abs(&p)?);
            }
        }
    }
    let copy = dir.join("launch.toml");
    std::fs::write(&copy, doc.to_string())?;
    let mut argv = vec!["launch".to_string(), s(&copy), "--run".into(), run.into()];
    if let Some(d) = duration {
        argv.extend(["--duration".into(), d.clone()]);
    }
    crate::launch::run(&LaunchCmd::try_parse_from(argv).map_err(bad_input)?.a)?;
    crate::log::run(&crate::log::Command::Export {
        mcap: graph_dir.join(format!("{run}.mcap")),
        csv: true,
        format: None,
        out: Some(out_csv.to_path_buf()),
    })
}

/// The RTHS model text with `case`'s controller and `record`, file
/// references made absolute.
fn variant(rths: &Path, case_model: &Path, record: &str) -> Result<String> {
    let read = |p: &Path| -> Result<toml_edit::DocumentMut> {
        std::fs::read_to_string(p)
            .map_err(|e| bad_input(format!("{}: cannot read: {e}", p.display())))?
            .parse()
            .map_err(|e| bad_input(format!("{}: {e}", p.display())))
    };
    let mut doc = read(rths)?;
    let case = read(case_model)?;
    doc["controller"] = case["controller"].clone();
    if let Some(f) = doc
        .get("structure")
        .and_then(|t| t.get("file"))
        .and_then(|f| f.as_str())
    {
        let abs = std::path::absolute(rths.parent().unwrap_or(Path::new(".")).join(f))?;
        doc["structure"]["file"] = toml_edit::value(s(&abs));
    }
    doc["ground_motion"]["record"] = toml_edit::value(record);
    if let Some(k) = rths_models::ground_motion::known(record) {
        doc["ground_motion"]["scale"] = toml_edit::value(k.seed_scale);
    }
    Ok(doc.to_string())
}

pub fn run(args: &Args) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .map_err(|e| bad_input(format!("--out {}: {e}", args.out.display())))?;
    let mut table = String::from(
        "| record | case | floor 1 [%] | floor 2 [%] | floor 3 [%] | criteria average [%] |\n|---|---|---|---|---|---|\n",
    );
    let mut skipped = Vec::new();
    let mut aborted = 0;
    let duration = args.duration.map(|d| d.to_string());
    for record in &args.records {
        if rths_models::ground_motion::known(record).is_none() {
            return Err(bad_input(format!(
                "--records {record}: not a known record (elcentro, kobe, morgan-hill)"
            )));
        }
        for (case, file) in [
            ("POFF", "shake-table-poff.toml"),
            ("PON", "shake-table-pon.toml"),
            ("SA", "shake-table-sa.toml"),
        ] {
            let dir = args.out.join(format!("{record}-{case}"));
            std::fs::create_dir_all(&dir)?;
            let case_model = args.models.join(file);
            let rths_model = dir.join("rths.toml");
            std::fs::write(&rths_model, variant(&args.rths, &case_model, record)?)?;
            let (table_csv, rths_csv) = (dir.join("shake-table.csv"), dir.join("rths.csv"));
            let mut outcome = Ok(());
            for (model, out) in [(&case_model, &table_csv), (&rths_model, &rths_csv)] {
                if let (Some(l), true) = (&args.graph, out == &rths_csv) {
                    let run = format!("study-{record}-{case}");
                    if let Err(e) = graph_run(l, model, &dir, &run, duration.as_ref(), out) {
                        outcome = Err(e);
                    }
                    break;
                }
                let mut argv = vec![
                    "simulate".to_string(),
                    "--model".into(),
                    s(model),
                    "--record".into(),
                    record.clone(),
                    "--out".into(),
                    s(out),
                ];
                if let Some(d) = &duration {
                    argv.extend(["--duration".into(), d.clone()]);
                }
                let sim = Simulate::try_parse_from(&argv).map_err(bad_input)?;
                if let Err(e) = crate::simulate::run(&sim.a) {
                    outcome = Err(e);
                    break;
                }
            }
            match outcome {
                Ok(()) => {}
                // A missing optional record is skipped.
                Err(e)
                    if rths_models::ground_motion::known(record)
                        .is_some_and(|k| k.download.is_some())
                        && format!("{e}").contains("is not bundled") =>
                {
                    skipped.push(format!("{record}: {e}"));
                    break;
                }
                // A run aborted by an interlock or divergence is reported as
                // such, never as a result; the study goes on and exits 3.
                Err(e) if rths_app::error::exit_code(&e) == 3 => {
                    table.push_str(&format!(
                        "| {record} | {case} | aborted | aborted | aborted | aborted: {} |\n",
                        rths_app::error::describe(&e).replace('|', "/")
                    ));
                    aborted += 1;
                    continue;
                }
                Err(e) => return Err(e),
            }
            let json = dir.join("compare.json");
            let argv = [
                "compare".to_string(),
                s(&table_csv),
                s(&rths_csv),
                "--window".into(),
                args.window.clone(),
                "--json".into(),
                s(&json),
                "--report".into(),
                s(&dir.join("report")),
            ];
            crate::compare::run(&Compare::try_parse_from(argv).map_err(bad_input)?.a)?;
            let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json)?)?;
            let floor = |i: usize| {
                v["floors"][i]["average"]
                    .as_f64()
                    .map_or("-".to_string(), |x| format!("{x:.3}"))
            };
            table.push_str(&format!(
                "| {record} | {case} | {} | {} | {} | {:.3} |\n",
                floor(0),
                floor(1),
                floor(2),
                v["error"].as_f64().unwrap_or(f64::NAN)
            ));
        }
    }
    let how = args.graph.as_ref().map_or(String::from("in-process"), |l| {
        format!("as a lockstep graph over Zenoh ({})", l.display())
    });
    let mut text = format!(
        "# RTHS ({}, {how}) against the virtual shake table\n\nCriteria average of J1–J6 per floor (seed Table 3.1), window {} s, 50 Hz zero-phase low-pass.\n\n{table}",
        args.rths.display(),
        args.window
    );
    for s in &skipped {
        text.push_str(&format!("\nskipped {s}\n"));
    }
    std::fs::write(args.out.join("table.md"), &text)?;
    print_stdout(&format!(
        "{text}\nwrote {}\n",
        args.out.join("table.md").display()
    ));
    if aborted > 0 {
        return Err(rths_app::fault(format!(
            "{aborted} run(s) aborted (see {})",
            args.out.join("table.md").display()
        )));
    }
    Ok(())
}
