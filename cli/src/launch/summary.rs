//! What the coordinator tells of a run when it ends: the run summary
//! ([`RunSummary`], beside the log), the same in words, the equality with
//! the in-process run of the same model, and the RTHS run against the
//! virtual shake table of the same case with its HTML report.

use std::{collections::BTreeMap, fmt::Write as _, path::PathBuf, time::Duration};

use anyhow::{Context, Result, bail};
use rths_app::{bad_input, error::describe, load};
use rths_host::steal;
use rths_messages::{Mode, Status, keys};
use rths_models::sample::Sample;
use rths_nodes::sim::Simulation;
use rths_recording::{
    runlog::{
        RunLog,
        analysis::{loop_latencies, tick_lateness},
        reader::seq_gaps,
    },
    summary::{
        FloorCriteriaPct, RunSummary, ShakeTableComparison, TickLatenessSummary, TopicCount,
    },
    table::Table,
};

use super::Plan;
use crate::compare::{self, PostProcessing};

/// How the run went, as the launcher saw it.
pub(super) struct Outcome<'a> {
    pub statuses: &'a BTreeMap<String, Status>,
    pub fault: Option<&'a str>,
    pub elapsed: Duration,
    pub host_steal: Option<&'a [steal::CpuSteal]>,
}

/// Writes `<run>.summary.json` (and, when the launch file names a shake
/// table, `<run>.report/index.html`) and returns the text to print.
pub(super) fn write(plan: &Plan, outcome: &Outcome) -> Result<String> {
    let Some(stem) = plan.log_stem() else {
        bail!("site {} runs no logger: no summary to write", plan.site);
    };
    let mcap = rths_recording::runlog::path(&plan.out, &stem);
    let bytes = std::fs::read(&mcap).with_context(|| format!("reading {}", mcap.display()))?;
    let logged = crate::log::read(&bytes, &mcap.display().to_string())?;
    let (steps, rate, mode) = (plan.steps, plan.rate_hz(), plan.mode());
    let elapsed = outcome.elapsed.as_secs_f64();
    // The rate of the steps the structure took, not of those planned: an
    // aborted run did fewer.
    let done = plan
        .structure_node()
        .and_then(|n| outcome.statuses.get(n))
        .map_or(steps, |s| s.counters.steps.min(steps));
    let steps_per_s = done as f64 / elapsed.max(1e-9);
    let mut text = String::new();
    let _ = writeln!(
        text,
        "run {}: {} in {elapsed:.2} s ({done} steps, {steps_per_s:.0} steps/s), log {}",
        plan.run,
        outcome
            .fault
            .map_or("completed".to_string(), |f| format!("ABORTED ({f})")),
        mcap.display()
    );
    let topics = topic_counts(&logged, &plan.run, &mut text);
    node_table(outcome.statuses, &mut text);
    let loops = loop_latencies(&logged);
    for (name, l) in &loops {
        let _ = writeln!(
            text,
            "loop {name}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} steps)",
            l.p50_ns as f64 / 1e3,
            l.p99_ns as f64 / 1e3,
            l.max_ns as f64 / 1e3,
            l.count
        );
    }
    // Realtime: each publisher's lateness against its own tick.
    let pacing = tick_lateness(&logged);
    for p in &pacing {
        let _ = writeln!(text, "{p}");
    }
    // The host's part in the misses: a vCPU its hypervisor held ran nothing.
    if let (Some(s), Mode::Realtime) = (outcome.host_steal, mode) {
        let _ = writeln!(text, "{}", steal::describe(s, rate, steps));
    }
    let table = crate::log::table(&logged, "log").ok();
    let vs_in_process = match &table {
        Some(t) => in_process(plan, t, &mut text)?,
        None => BTreeMap::new(),
    };
    let mut summary = RunSummary {
        run: plan.run.clone(),
        mode,
        steps,
        rate_hz: rate,
        outcome: outcome
            .fault
            .map_or("completed".to_string(), |f| format!("aborted: {f}")),
        elapsed_s: elapsed,
        steps_per_s,
        log_complete: logged.complete,
        topics,
        nodes: outcome.statuses.clone(),
        vs_in_process,
        loops: loops.into_iter().collect(),
        host_steal_ms: outcome.host_steal.map(|s| {
            s.iter()
                .map(|c| (format!("cpu{}", c.cpu), c.ns as f64 / 1e6))
                .collect()
        }),
        host_steal_resolution_ms: steal::tick_ns() as f64 / 1e6,
        pacing: "realtime: sleep to each tick (busy-waiting its last spin_us unless realtime_priority is set), the loop nodes of one process on one thread in dataflow order (ordered_ticks); lockstep: spin spin_us, then block".into(),
        tick_lateness: pacing
            .iter()
            .map(|p| {
                let l = &p.lateness;
                (
                    l.topic.clone(),
                    TickLatenessSummary {
                        samples: l.count,
                        p50_ns: l.p50_ns,
                        p99_ns: l.p99_ns,
                        max_ns: l.max_ns,
                        late: p.late,
                        bursts: p.bursts,
                    },
                )
            })
            .collect(),
        vs_shake_table: None,
        report: None,
    };
    // An aborted run is not a case of the study: nothing to compare.
    if let (Some(t), Some(shake), None) = (&table, plan.shake_table(), outcome.fault) {
        match vs_shake_table(plan, t, &shake, &mut text) {
            Ok((cmp, report)) => {
                summary.vs_shake_table = Some(cmp);
                summary.report = Some(report);
            }
            Err(e) => {
                let _ = writeln!(
                    text,
                    "no comparison with the virtual shake table: {}",
                    describe(&e)
                );
            }
        }
    }
    let path = RunSummary::path(&plan.out, &stem);
    std::fs::write(&path, summary.to_json())
        .with_context(|| format!("writing {}", path.display()))?;
    let _ = writeln!(text, "summary: {}", path.display());
    Ok(text)
}

/// Each channel's samples and sequence gaps.
fn topic_counts(logged: &RunLog, run: &str, text: &mut String) -> BTreeMap<String, TopicCount> {
    let _ = writeln!(text, "{:<36} {:>8} {:>5}", "topic", "samples", "gaps");
    let mut topics = BTreeMap::new();
    for (k, c) in &logged.channels {
        let short = keys::strip_run(k, run).unwrap_or(k);
        let n = c.messages.len();
        let gaps = seq_gaps(k, c);
        topics.insert(k.clone(), TopicCount { samples: n, gaps });
        let gaps = gaps.map_or("-".to_string(), |g| g.to_string());
        let _ = writeln!(text, "{short:<36} {n:>8} {gaps:>5}");
    }
    topics
}

/// Each node's counters and input latency.
fn node_table(statuses: &BTreeMap<String, Status>, text: &mut String) {
    let _ = writeln!(
        text,
        "{:<14} {:>7} {:>6} {:>6} {:>6} {:>6} {:>8}  input latency p50/p99/max [µs]",
        "node", "steps", "late", "stale", "miss", "rej", "deadline"
    );
    for (n, s) in statuses {
        let c = &s.counters;
        let lat: Vec<String> = s
            .latency
            .iter()
            .map(|l| {
                format!(
                    "{} {:.0}/{:.0}/{:.0}",
                    l.topic,
                    l.p50_ns as f64 / 1e3,
                    l.p99_ns as f64 / 1e3,
                    l.max_ns as f64 / 1e3
                )
            })
            .collect();
        let _ = writeln!(
            text,
            "{n:<14} {:>7} {:>6} {:>6} {:>6} {:>6} {:>8}  {}",
            c.steps,
            c.late,
            c.stale,
            c.missing,
            c.rejected,
            c.deadline_misses,
            lat.join("; ")
        );
    }
    for (n, s) in statuses.iter().filter(|(_, s)| !s.backend.is_empty()) {
        let counts: Vec<String> = s.backend.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let _ = writeln!(text, "{n} backend: {}", counts.join(", "));
    }
}

/// Runs `sim` in-process to its end, one row a step, or to the fault (an
/// interlock) that stops it; returns the table.
fn table_of(mut sim: Simulation) -> Table {
    let names = Sample::columns(sim.floors(), sim.substructures());
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut values = Vec::with_capacity(names.len());
    // An interlock ends the in-process run where it ended the RTHS run.
    let _ = sim.run(|s| {
        s.values_into(&mut values);
        for (c, v) in columns.iter_mut().zip(&values) {
            c.push(*v);
        }
    });
    Table { names, columns }
}

/// Runs `model` in-process on the ground motion `ag`; returns the table.
fn simulate_on(model: &load::Model, ag: &[f64]) -> Result<Table> {
    let sim = Simulation::from_model(&model.file, &model.structure, ag.to_vec())
        .map_err(|e| e.context(model.path.display().to_string()))?;
    Ok(table_of(sim))
}

/// The RTHS run against the in-process run of the same graph (the launch
/// file's nodes, every plant simulated) on the same record: max
/// |difference| / peak per channel.
fn in_process(plan: &Plan, logged: &Table, text: &mut String) -> Result<BTreeMap<String, f64>> {
    let n = logged.rows();
    let ag: Vec<f64> = (0..n)
        .map(|k| plan.record.accel.get(k).copied().unwrap_or(0.0))
        .collect();
    let m = &plan.model;
    let sim = Simulation::from_launch(crate::registry(), &plan.launch, &m.file, &m.structure, ag)
        .map_err(|e| e.context(m.path.display().to_string()))?;
    let want = table_of(sim);
    let _ = writeln!(
        text,
        "RTHS run vs the in-process run of the same graph ({n} steps):"
    );
    let mut comparison = BTreeMap::new();
    let (mut worst, mut worst_name, mut structure) = (0.0f64, String::new(), 0.0f64);
    for (j, name) in want.names.iter().enumerate().skip(1) {
        let peak = want.columns[j].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = want.columns[j]
            .iter()
            .zip(&logged.columns[j])
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        let rel = if peak > 0.0 { diff / peak } else { diff };
        if rel > worst {
            (worst, worst_name) = (rel, format!(" ({name})"));
        }
        if name.starts_with(['x', 'v', 'a']) && name[1..].parse::<u32>().is_ok() {
            structure = structure.max(rel);
        }
        comparison.insert(name.to_string(), rel);
    }
    let _ = writeln!(
        text,
        "  max |difference| / peak over all channels: {worst:.3e}{worst_name}; floor responses x, v, a: {structure:.3e}"
    );
    if plan.mode() == Mode::Realtime {
        let _ = writeln!(
            text,
            "  (realtime is not expected to be equal: the loop's delay shifts every channel, and a switched command such as v_cmd differs by its peak wherever a switch moves)"
        );
        // By the seed's criteria, as against a shake table: the in-process
        // run of the graph is the local RTHS, and a long link's coupling
        // stands or falls by how far from it the run ends.
        let post = PostProcessing {
            window: None,
            cutoff: 50.0,
            order: 5,
            no_filter: false,
        };
        let names = ("in-process run (local RTHS)", "this run");
        match compare::compare(&want, logged, names, &post, 1.0) {
            Ok(c) => {
                let _ = writeln!(
                    text,
                    "RTHS run vs the in-process run of the same graph (Table 6.1 criteria, in %):"
                );
                text.push_str(&c.table(names));
            }
            Err(e) => {
                let _ = writeln!(text, "  no criteria against it: {}", describe(&e));
            }
        }
    }
    comparison.insert("max_relative".into(), worst);
    Ok(comparison)
}

/// The RTHS run against the virtual shake table of the same case: the
/// launch file's shake-table model run in-process on the ground motion the
/// RTHS run had, compared with the seed's criteria (Table 6.1) after its
/// post-processing, and the HTML report of it beside the log.
fn vs_shake_table(
    plan: &Plan,
    logged: &Table,
    shake: &super::ShakeTable,
    text: &mut String,
) -> Result<(ShakeTableComparison, PathBuf)> {
    let model = load::model(&shake.model)?;
    let ag = logged.column("ag").unwrap_or_default();
    let reference = simulate_on(&model, ag)?;
    // A run shorter than the window is compared over the part it covers.
    let end = logged
        .column("t")
        .and_then(|t| t.last().copied())
        .unwrap_or(0.0);
    let window = match shake.window_s {
        Some((a, _)) if a >= end => {
            return Err(bad_input(format!(
                "the run ends at {end:.3} s, before the window's start {a} s"
            )));
        }
        Some((a, b)) => Some((a, b.min(end))),
        None => None,
    };
    let post = PostProcessing {
        window,
        cutoff: 50.0,
        order: 5,
        no_filter: false,
    };
    let names = (
        format!("virtual shake table ({})", shake.model.display()),
        format!("RTHS run {}", plan.run),
    );
    let c = compare::compare(&reference, logged, (&names.0, &names.1), &post, 1.0)?;
    let table = c.table((&names.0, &names.1));
    let dir = plan.out.join(format!("{}.report", plan.run));
    let plots = c.write_report(
        &dir,
        &format!("RTHS run {} vs the virtual shake table", plan.run),
        &table,
        ("shake table", "RTHS"),
        (&names.0, &names.1),
    )?;
    let index = dir.join("index.html");
    let _ = writeln!(
        text,
        "RTHS run vs the virtual shake table of the same case (Table 6.1 criteria, in %):"
    );
    text.push_str(&table);
    let _ = writeln!(text, "report: {} ({plots} plots)", index.display());
    let floors = c
        .floors
        .iter()
        .map(|f| {
            let j = |i: usize| 100.0 * f.criteria.j[i];
            FloorCriteriaPct {
                floor: f.floor,
                j1: j(0),
                j2: j(1),
                j3: j(2),
                j4: j(3),
                j5: j(4),
                j6: j(5),
            }
        })
        .collect();
    Ok((
        ShakeTableComparison {
            reference: shake.model.clone(),
            window_s: [c.window_s.0, c.window_s.1],
            floors,
            average_pct: 100.0 * c.overall,
        },
        index,
    ))
}
