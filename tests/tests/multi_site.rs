//! Several physical substructures at several labs (`launch/three-site.toml`:
//! the numerical site and two labs, an MR damper across story 1 at one and
//! a second across story 2 at the other): in lockstep the graph equals the
//! in-process run of the same graph; the second damper cuts the peak drift
//! of both stories against one damper, in-process and over the graph; in
//! realtime at 1 kHz the three sites complete, every step of every node,
//! with their deadline misses reported.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
};

use rths_app::load;
use rths_messages::{Mode, NodeState};
use rths_nodes::sim::Simulation;
use rths_recording::{summary::RunSummary, table::Table};
use rths_tests::*;

/// Three sites' runs use every core: one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

fn two_dampers() -> PathBuf {
    root().join("configs/models/rths-sa-two-dampers.toml")
}

/// The three sites of `launch`, each its own `rths launch --site`, with the
/// same run id; returns each site's exit code and output once all ended.
fn run_three_sites(launch: &Path, run: &str) -> Vec<(String, i32, String)> {
    let sites = ["lab1", "lab2", "numerical"];
    let children: Vec<(String, Child)> = sites
        .iter()
        .map(|site| {
            let c = Command::new(rths_bin())
                .args(["launch", &launch.display().to_string(), "--site", site])
                .args(["--run", run])
                .current_dir(root())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .expect("start rths launch");
            (site.to_string(), c)
        })
        .collect();
    children
        .into_iter()
        .map(|(site, c)| {
            let o = c.wait_with_output().expect("rths launch");
            let text = format!(
                "{}{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
            (site, o.status.code().unwrap_or(-1), text)
        })
        .collect()
}

/// `launch/three-site.toml` with fresh ports in `dir`, `overrides` applied.
fn three_site(dir: &Path, model: &Path, overrides: &[(&str, &str)]) -> PathBuf {
    launch_file_from("launch/three-site.toml", dir, model, overrides)
}

/// Each story's peak drift [m]: story 1 is x1, story s is x_s − x_{s−1}.
fn peak_drifts(x: &[Vec<f64>]) -> Vec<f64> {
    (0..x.len())
        .map(|s| {
            (0..x[s].len())
                .map(|k| (x[s][k] - if s == 0 { 0.0 } else { x[s - 1][k] }).abs())
                .fold(0.0, f64::max)
        })
        .collect()
}

/// The floor displacements of `model`'s in-process run over `steps` steps.
fn in_process_floors(model: &Path, steps: usize) -> Vec<Vec<f64>> {
    let m = load::model(model).expect("model");
    let mut accel = load::model_record(&m).expect("record").accel;
    accel.truncate(steps);
    let n = accel.len();
    let mut sim = Simulation::from_model(&m.file, &m.structure, accel).expect("simulation");
    let mut x = vec![Vec::with_capacity(n); sim.floors()];
    sim.run(|s| {
        for (f, v) in x.iter_mut().zip(s.x.iter()) {
            f.push(*v);
        }
    })
    .expect("no interlock");
    x
}

fn floors_of(t: &Table) -> Vec<Vec<f64>> {
    (1..=3)
        .map(|f| t.column(&format!("x{f}")).expect("x column").to_vec())
        .collect()
}

#[test]
fn three_sites_in_lockstep_equal_the_in_process_run_and_two_dampers_cut_both_stories_drift() {
    let _host = beside_others();
    let _serial = serial();
    let dir = tmp("three-site");
    let launch = three_site(&dir, &two_dampers(), &[("duration_s", "6.0")]);
    let results = run_three_sites(&launch, &format!("three-{}", std::process::id()));
    for (site, code, text) in &results {
        assert_eq!(*code, 0, "site {site}:\n{text}");
    }
    let out = dir.join("out");
    let s: RunSummary = summary(&out);
    let steps = 30_001;
    assert_eq!(s.steps, steps);
    // Every topic of both substructures, every step, no gap.
    for topic in [
        "numerical/desired/1",
        "numerical/desired/2",
        "actuator/command/1",
        "actuator/command/2",
        "plant/measurement/1",
        "plant/measurement/2",
        "damper/command/1",
        "damper/command/2",
        "numerical/response",
        "ground/accel",
    ] {
        let (_, c) = s
            .topics
            .iter()
            .find(|(k, _)| k.ends_with(&format!("/{topic}")))
            .unwrap_or_else(|| panic!("no {topic} in {:?}", s.topics.keys()));
        assert_eq!((c.samples, c.gaps), (steps as usize, Some(0)), "{topic}");
    }
    for node in ["plant-lab1", "plant-lab2", "actuator-lab1", "actuator-lab2"] {
        assert_eq!(s.nodes[node].counters.steps, steps, "{node}");
    }
    // Equal to the in-process run of the same graph, bit for bit.
    let worst = s.vs_in_process["max_relative"];
    println!("three sites vs in-process: max |difference| / peak {worst:e}");
    assert!(worst <= 1e-12, "{:?}", s.vs_in_process);
    assert_eq!(worst, 0.0);

    // The second damper (lab 2) cuts the peak drift of story 1 and of its
    // own story 2 against the seed's one damper, over the graph…
    let table = {
        let mcap = mcap_file(&out);
        let log = run_log(&mcap);
        log.table(&mcap.display().to_string()).expect("table")
    };
    assert!(
        table.names.contains(&"fd_2".to_string()),
        "{:?}",
        table.names
    );
    let graph = peak_drifts(&floors_of(&table));
    let one = peak_drifts(&in_process_floors(
        &root().join("configs/models/rths-sa.toml"),
        steps as usize,
    ));
    // …and in-process, over the whole record.
    let two_full = peak_drifts(&in_process_floors(&two_dampers(), usize::MAX));
    let one_full = peak_drifts(&in_process_floors(
        &root().join("configs/models/rths-sa.toml"),
        usize::MAX,
    ));
    let mm = |d: &[f64]| {
        d.iter()
            .map(|v| format!("{:.3}", 1e3 * v))
            .collect::<Vec<_>>()
    };
    println!(
        "peak story drifts [mm], 6 s: one damper {:?}, two over the graph {:?}; whole record: one {:?}, two {:?}",
        mm(&one),
        mm(&graph),
        mm(&one_full),
        mm(&two_full)
    );
    for story in 0..2 {
        // A physical cut, not a rounding: at least 5 % of the drift.
        assert!(graph[story] < 0.95 * one[story], "story {}", story + 1);
        assert!(
            two_full[story] < 0.95 * one_full[story],
            "story {}",
            story + 1
        );
    }
}

#[test]
fn three_sites_in_realtime_at_1_khz_complete_every_step() {
    let _host = realtime_alone();
    let _serial = serial();
    let dir = tmp("three-site-rt");
    let m = dir.join("two-dampers-1khz.toml");
    let text = std::fs::read_to_string(two_dampers())
        .expect("model")
        .replace("rate_hz = 5000.0", "rate_hz = 1000.0")
        .replace(
            "file = \"../structures/mck-eq-3.41.toml\"",
            &format!(
                "file = {:?}",
                root()
                    .join("configs/structures/mck-eq-3.41.toml")
                    .display()
                    .to_string()
            ),
        );
    std::fs::write(&m, text).expect("model variant");
    // Each site's loop at SCHED_FIFO, the numerical site on CPU 0 and the
    // labs on CPU 1, as a host with a CPU per site would give them.
    let launch = three_site(
        &dir,
        &m,
        &[
            ("duration_s", "10.0"),
            ("mode", "\"realtime\""),
            ("realtime_priority", "40"),
        ],
    );
    let text = std::fs::read_to_string(&launch).expect("launch");
    let pinned: String = text
        .lines()
        .map(|l| {
            let cpu = match l.trim() {
                "site = \"numerical\"" => Some(0),
                "site = \"lab1\"" | "site = \"lab2\"" => Some(1),
                _ => None,
            };
            match cpu {
                Some(c) => format!("{l}\ncpu = {c}\n"),
                None => format!("{l}\n"),
            }
        })
        .collect();
    std::fs::write(&launch, pinned).expect("pinned launch");
    let results = run_three_sites(&launch, &format!("three-rt-{}", std::process::id()));
    for (site, code, text) in &results {
        assert_eq!(*code, 0, "site {site}:\n{text}");
    }
    let s = summary(&dir.join("out"));
    assert_eq!(s.mode, Mode::Realtime);
    let ticks = s.steps as f64;
    // The ticks each CPU's steal covered, at the run rate. This VM's host
    // also stalls its vCPUs for a few ms at a time below the steal
    // counter's 10 ms resolution (every node of a site is late together
    // then): the test bounds the misses loosely, far below what a broken
    // schedule gives (a stage waiting on another site's step misses most
    // ticks), and prints them for BENCHMARKS.md's comparison with the
    // machine's own floor.
    let steal_ticks: f64 = s
        .host_steal_ms
        .as_ref()
        .map_or(0.0, |m| m.values().fold(0.0f64, |a, &b| a.max(b)))
        * 1e-3
        * s.rate_hz;
    for (name, st) in &s.nodes {
        if name == "logger" {
            continue;
        }
        let misses = st.counters.deadline_misses as f64;
        println!(
            "{name}: {} steps, {misses} misses ({:.3} %), steal covers {steal_ticks:.0} ticks",
            st.counters.steps,
            100.0 * misses / ticks
        );
        assert_eq!(st.counters.steps, s.steps, "{name}");
        assert!(
            misses <= steal_ticks + 0.01 * ticks,
            "{name}: {misses} misses, steal {steal_ticks:.0} ticks"
        );
    }
    for (topic, t) in &s.tick_lateness {
        println!("tick lateness {topic}: {t:?}");
    }
    // Both labs' loops ran: the numerical node read both measurements.
    for i in [1, 2] {
        let topic = format!("plant/measurement/{i}");
        let lat = &s.nodes["numerical"].latency;
        assert!(
            lat.iter().any(|l| l.topic == topic && l.count > 9000),
            "{topic}: {lat:?}"
        );
    }
}

/// `rths launch <file>` of a file with several sites and no `--site` runs
/// every site on this host, each its own launcher under one run id: the
/// same run, equal to the in-process one.
#[test]
fn every_site_of_a_file_runs_on_one_host_from_one_command() {
    let _host = beside_others();
    let _serial = serial();
    let dir = tmp("three-site-one-command");
    let launch = three_site(&dir, &two_dampers(), &[("duration_s", "1.0")]);
    let o = Command::new(rths_bin())
        .args(["launch", &launch.display().to_string()])
        .current_dir(root())
        .output()
        .expect("rths launch");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("sites lab1, lab2, numerical on this host"),
        "{err}"
    );
    let s: RunSummary = summary(&dir.join("out"));
    assert_eq!(s.steps, 5_001);
    assert_eq!(
        s.vs_in_process["max_relative"], 0.0,
        "{:?}",
        s.vs_in_process
    );
    for (n, st) in &s.nodes {
        assert_eq!(st.state, NodeState::Done, "{n}: {}", st.detail);
    }
}
