//! The distributed graph on one host: lockstep equals the in-process run,
//! the MCAP is complete and valid, realtime mode completes with its counts,
//! and a killed logger leaves a recoverable file.

use std::{
    process::Command,
    time::{Duration, Instant},
};

use rths_messages::{Mode, NodeState};
use rths_tests::*;

/// Graph runs use every core: run them one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// `rths launch` that must succeed; returns its stdout.
fn launch_ok(launch: &std::path::Path) -> String {
    let o = rths(&["launch", launch.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

/// `rths log export --csv` of a run log.
fn export_csv(mcap: &std::path::Path, out: &std::path::Path) {
    let o = rths(&[
        "log",
        "export",
        mcap.to_str().unwrap(),
        "--csv",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `rths simulate` of `model` for `seconds` into a CSV table.
fn simulate_csv(model: &std::path::Path, seconds: f64, out: &std::path::Path) {
    let o = rths(&[
        "simulate",
        "--model",
        model.to_str().unwrap(),
        "--duration",
        &seconds.to_string(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn model() -> std::path::PathBuf {
    root().join("configs/models/rths-sa.toml")
}

#[test]
fn lockstep_graph_equals_in_process_simulation() {
    let _host = beside_others();
    lockstep_10_s_equals_in_process("launch/all-simulated.toml", "lockstep");
}

/// One process per site (nodes sharing an endpoint share a process and its
/// session): the same numbers as one process per node, and as in-process.
#[test]
fn lockstep_graph_of_one_process_per_site_equals_in_process_simulation() {
    let _host = beside_others();
    let out = lockstep_10_s_equals_in_process("launch/all-simulated-by-site.toml", "by-site");
    let logs: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".log"))
        .collect();
    assert_eq!(logs.len(), 2, "one log per process: {logs:?}");
    for p in ["actuator+plant", "ground-motion+numerical+damper+logger"] {
        assert!(
            logs.iter().any(|l| l.ends_with(&format!(".{p}.log"))),
            "{p}: {logs:?}"
        );
    }
}

/// El Centro, 10 s at 5 kHz through the lockstep graph of launch file
/// `template`: every data topic complete, every logged channel equal to
/// `rths simulate` within 1e-9, the MCAP valid. Returns the out folder.
fn lockstep_10_s_equals_in_process(template: &str, name: &str) -> std::path::PathBuf {
    let _serial = serial();
    let dir = tmp(name);
    let launch = launch_file_from(
        template,
        &dir,
        &model(),
        &[("duration_s", "10.0"), ("mode", "\"lockstep\"")],
    );
    println!("{}", launch_ok(&launch));
    let out = dir.join("out");
    let s = summary(&out);
    assert_eq!(s.steps, 50_001);
    // Every data topic: one sample per step, no sequence gaps.
    let topics = &s.topics;
    let data: Vec<_> = topics.iter().filter(|(_, v)| v.gaps.is_some()).collect();
    assert_eq!(data.len(), 6, "{topics:?}");
    for (k, v) in data {
        assert_eq!(v.samples, 50_001, "{k}");
        assert_eq!(v.gaps, Some(0), "{k}");
    }
    // Independently of the launcher's own comparison: export the log and
    // compare it with `rths simulate` of the same model, channel by channel.
    let mcap = mcap_file(&out);
    let exported = dir.join("rths.csv");
    export_csv(&mcap, &exported);
    let simulated = dir.join("sim.csv");
    simulate_csv(&model(), 10.0, &simulated);
    for (name, rel) in max_relative_difference(&simulated, &exported) {
        assert!(rel <= 1e-9, "channel {name}: relative difference {rel:e}");
    }
    assert!(s.vs_in_process["max_relative"] <= 1e-9);

    // The MCAP reads back with the mcap crate: summary, statistics and
    // chunk indexes present and consistent with the messages.
    let bytes = std::fs::read(&mcap).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    let stats = summary.stats.expect("statistics");
    let n = mcap::MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<Vec<_>, _>>()
        .expect("every message reads back")
        .len() as u64;
    assert_eq!(stats.message_count, n);
    assert!(!summary.chunk_indexes.is_empty());
    assert!(n >= 6 * 50_001);
    out
}

/// The compensators fed by the plant's measurement (the adaptive inverse and
/// RIAC) see it in the actuator node exactly as in-process.
#[test]
fn lockstep_graph_with_measurement_fed_tracking_equals_in_process() {
    let _host = beside_others();
    for model in ["rths-sa-inverse", "rths-sa-riac"] {
        lockstep_equals_in_process(model);
    }
}

/// The RTHS benchmark's loop over the graph: the CSI plant read at the end
/// of its step, the force fed back to the numerical node one sample late,
/// the 18-bit DAQ, and both compensators fed by the plant's measurement
/// (the sample PI + lead, the inverse with PI feedback): lockstep equals
/// the in-process run.
#[test]
fn lockstep_graph_of_the_benchmark_equals_in_process() {
    let _host = beside_others();
    let case = root().join("configs/benchmark/case-1.toml");
    let text = std::fs::read_to_string(&case).unwrap().replace(
        "file = \"structures/case-1.toml\"",
        &format!(
            "file = {:?}",
            root()
                .join("configs/benchmark/structures/case-1.toml")
                .display()
                .to_string()
        ),
    );
    let (head, rest) = text.split_once("[tracking]").unwrap();
    let (_, tail) = rest.split_once("[daq]").unwrap();
    let inverse = std::fs::read_to_string(root().join("configs/benchmark/inverse.toml")).unwrap();
    let inverse = &inverse[inverse.find("[tracking]").unwrap()..];
    for (name, model) in [
        ("benchmark-sample", text.clone()),
        ("benchmark-inverse", format!("{head}{inverse}\n[daq]{tail}")),
    ] {
        let dir = tmp(name);
        let m = dir.join(format!("{name}.toml"));
        std::fs::write(&m, model).unwrap();
        lockstep_equals_in_process_at(&m, &dir);
    }
}

/// A structure of another size over the graph: the five-story building's
/// responses cross the wire with their five floors, and the lockstep run
/// equals the in-process one on every channel.
#[test]
fn lockstep_graph_of_a_five_story_structure_equals_in_process() {
    let _host = beside_others();
    let dir = tmp("five-story");
    let m = root().join("configs/models/five-story.toml");
    lockstep_equals_in_process_at(&m, &dir);
    let exported = std::fs::read_to_string(dir.join("rths.csv")).unwrap();
    assert!(
        exported.starts_with("t,ag,x1,x2,x3,x4,x5,v1,"),
        "{}",
        &exported[..80]
    );
}

/// Lockstep run of shipped model `model` against `rths simulate` of it.
fn lockstep_equals_in_process(model: &str) {
    let dir = tmp(model);
    let m = root().join(format!("configs/models/{model}.toml"));
    lockstep_equals_in_process_at(&m, &dir);
}

/// 3 s of model `m` in lockstep (without the seed's shake-table
/// comparison) against `rths simulate` of it, in `dir`.
fn lockstep_equals_in_process_at(m: &std::path::Path, dir: &std::path::Path) {
    let _serial = serial();
    let launch = launch_file(dir, m, &[("duration_s", "3.0"), ("mode", "\"lockstep\"")]);
    let text = std::fs::read_to_string(&launch).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("shake_table"))
        .collect();
    std::fs::write(&launch, kept.join("\n")).unwrap();
    launch_ok(&launch);
    let out = dir.join("out");
    assert!(summary(&out).vs_in_process["max_relative"] <= 1e-9);
    let (exported, simulated) = (dir.join("rths.csv"), dir.join("sim.csv"));
    export_csv(&mcap_file(&out), &exported);
    simulate_csv(m, 3.0, &simulated);
    for (name, rel) in max_relative_difference(&simulated, &exported) {
        assert!(rel <= 1e-9, "channel {name}: relative difference {rel:e}");
    }
}

/// Structure effects act in the numerical node and plant effects in the plant
/// node, through the same library code as `rths simulate`: the graph with
/// effects equals the in-process run with them, and differs from the
/// nominal one. Recorded-channel effects are refused (exit 2).
#[test]
fn lockstep_graph_applies_structure_and_plant_effects() {
    let _host = beside_others();
    let _serial = serial();
    let dir = tmp("effects");
    let effects = "[[effects]]\neffect = \"story_stiffness\"\nstory = 2\nfactor = 0.9\n\n\
                   [[effects]]\neffect = \"friction\"\nfloor = 1\nforce_N = 20.0\n\n\
                   [[effects]]\neffect = \"actuator_dynamics\"\ndelay_s = 0.0013\ngain = 0.98\n\n\
                   [[effects]]\neffect = \"damper_voltage_lag\"\neta = 40.0\n\n[controller]";
    let m = model_variant(&dir, "rths-sa-effects.toml", &[("[controller]", effects)]);
    let launch = launch_file(&dir, &m, &[("duration_s", "3.0"), ("mode", "\"lockstep\"")]);
    launch_ok(&launch);
    let out = dir.join("out");
    let s = summary(&out);
    assert!(s.vs_in_process["max_relative"] <= 1e-9);
    let exported = dir.join("rths.csv");
    let mcap = mcap_file(&out);
    export_csv(&mcap, &exported);
    let (with, nominal) = (dir.join("with.csv"), dir.join("nominal.csv"));
    simulate_csv(&m, 3.0, &with);
    simulate_csv(&model(), 3.0, &nominal);
    for (name, rel) in max_relative_difference(&with, &exported) {
        assert!(rel <= 1e-9, "channel {name}: relative difference {rel:e}");
    }
    let moved = max_relative_difference(&nominal, &exported)
        .into_iter()
        .filter(|(n, _)| n.starts_with('x'))
        .map(|(_, r)| r)
        .fold(0.0, f64::max);
    assert!(moved > 0.01, "the effects changed x by only {moved:e}");

    let sensor = model_variant(
        &dir,
        "rths-sa-sensor.toml",
        &[(
            "[controller]",
            "[[effects]]\neffect = \"time_offset\"\nseconds = 0.005\n\n[controller]",
        )],
    );
    let launch = launch_file(&dir, &sensor, &[("duration_s", "1.0")]);
    let o = rths(&["launch", launch.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("time_offset"));
}

#[test]
fn realtime_graph_at_1_khz_completes_with_counts() {
    let _host = realtime_alone();
    let _serial = serial();
    let dir = tmp("realtime");
    // The RTHS model at a 1 kHz run rate.
    let m = model_variant(
        &dir,
        "rths-sa-1khz.toml",
        &[("rate_hz = 5000.0", "rate_hz = 1000.0")],
    );
    let launch = launch_file(
        &dir,
        &m,
        &[("duration_s", "10.0"), ("mode", "\"realtime\"")],
    );
    println!("{}", launch_ok(&launch));
    let s = summary(&dir.join("out"));
    assert_eq!(s.mode, Mode::Realtime);
    assert_eq!(s.steps, 10_001);
    // Wall-clock paced: 10 s of simulated time take at least 10 s.
    assert!(s.elapsed_s >= 9.9, "{}", s.elapsed_s);
    for node in ["ground-motion", "numerical", "actuator", "damper", "plant"] {
        let c = &s.nodes[node].counters;
        assert_eq!(c.steps, 10_001, "{node}");
        println!("{node}: {c:?}");
    }
    // The host's steal beside the misses: every CPU of this host, each a
    // small share of the run (this graph leaves each CPU idle most of the
    // time: idle time read by mistake would be more than half of it).
    let steal = s.host_steal_ms.as_ref().expect("host_steal_ms");
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    assert!(steal.len() >= cpus, "{steal:?}");
    let run_ms = 1e3 * s.elapsed_s;
    for (cpu, &ms) in steal {
        assert!(
            (0.0..=0.25 * run_ms).contains(&ms),
            "{cpu}: {ms} of {run_ms} ms"
        );
    }
    // The loop really ran: the structure responded to the ground motion.
    let lat = &s.nodes["numerical"].latency;
    assert!(
        lat.iter()
            .any(|l| l.topic == "plant/measurement/1" && l.count > 9000)
    );
    // Tick lateness from the log: every sample of every data topic, most
    // published within their period, and a sample published a period late
    // means its step ended late, so its publisher counted a deadline miss.
    for (topic, node) in [
        ("ground/accel", "ground-motion"),
        ("numerical/desired/1", "numerical"),
        ("numerical/response", "numerical"),
        ("actuator/command/1", "actuator"),
        ("damper/command/1", "damper"),
        ("plant/measurement/1", "plant"),
    ] {
        let t = &s.tick_lateness[topic];
        println!("tick lateness {topic}: {t:?}");
        assert_eq!(t.samples, 10_001, "{topic}");
        assert!(t.p50_ns < 1_000_000, "{topic}: {t:?}");
        let (late, bursts) = (t.late, t.bursts);
        let misses = s.nodes[node].counters.deadline_misses;
        assert!(
            bursts <= late && late <= misses,
            "{topic}: {t:?}, {node} missed {misses}"
        );
    }
    // `rths log info` prints the same table from the MCAP alone.
    let mcap = mcap_file(&dir.join("out"));
    let o = rths(&["log", "info", mcap.to_str().unwrap()]);
    let info = String::from_utf8_lossy(&o.stdout);
    assert_eq!(info.matches("tick lateness ").count(), 6, "{info}");
    let t = &s.tick_lateness["plant/measurement/1"];
    assert!(
        info.contains(&format!(
            "tick lateness plant/measurement/1: p50 {:.0} µs",
            t.p50_ns as f64 / 1e3
        )),
        "{info}"
    );
}

/// `realtime_priority`: each process's loop thread, which runs its loop
/// nodes' steps, runs SCHED_FIFO at that priority and the processes' other
/// threads (Zenoh's, the heartbeats) one below it, while the logger's
/// thread, in the same process, runs the normal scheduler at nice +10. Read
/// from /proc while the run goes on; the run still completes. Each
/// process's threads run on the CPU the launch file gives it. And the nodes
/// of one process run each tick in dataflow order: the numerical node
/// integrates step k with ground sample k, never an older one, so the
/// logged `ag` is the record's.
#[test]
fn realtime_priority_puts_the_loop_in_sched_fifo_and_leaves_the_logger_out() {
    let _host = realtime_alone();
    let _serial = serial();
    let dir = tmp("rt-priority");
    let launch = by_site_realtime(&dir, 1000.0, 4.0);
    let run = format!("rt-priority-{}", std::process::id());
    let mut child = spawn_launch(&launch, &run);
    // (thread name, policy, rt priority, nice) of every node thread.
    let mut seen: Vec<(String, u64, u64, i64, String)> = Vec::new();
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(30) && matches!(child.try_wait(), Ok(None)) {
        seen = node_threads(&run);
        if seen.iter().any(|(n, ..)| n == "logger") && seen.iter().any(|(n, ..)| n == "plant") {
            std::thread::sleep(Duration::from_millis(1500)); // the run has started
            seen = node_threads(&run);
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let find = |name: &str| {
        seen.iter()
            .find(|(n, ..)| n == name)
            .unwrap_or_else(|| panic!("no thread {name}: {seen:?}"))
            .clone()
    };
    const SCHED_FIFO: u64 = 1;
    // Each site's loop nodes run on its process's one loop thread, on the
    // launch file's CPU: the numerical site's on 0, the physical's on 1.
    let mut loops: Vec<_> = seen
        .iter()
        .filter(|(n, ..)| n == "loop")
        .map(|(_, policy, prio, _, cpus)| (*policy, *prio, cpus.as_str()))
        .collect();
    loops.sort_by_key(|l| l.2);
    assert_eq!(
        loops,
        [(SCHED_FIFO, 40, "0"), (SCHED_FIFO, 40, "1")],
        "{seen:?}"
    );
    for node in ["ground-motion", "numerical", "damper", "actuator", "plant"] {
        find(node);
    }
    let (_, policy, prio, nice, cpus) = find("logger");
    assert_eq!((policy, prio, nice), (0, 0, 10), "logger: {seen:?}");
    let own = std::fs::read_to_string("/proc/self/status").unwrap();
    let own = own
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"));
    assert_eq!(
        Some(cpus.as_str()),
        own.map(str::trim),
        "the logger runs on any CPU: {seen:?}"
    );
    let s = summary(&dir.join("out"));
    assert_eq!(s.nodes["numerical"].counters.steps, 4001, "{s:?}");
    assert_eq!(s.vs_in_process["ag"], 0.0, "{:?}", s.vs_in_process);
    // Every other thread of both processes (Zenoh's, the status heartbeats,
    // the nodes' own, which wait for the loop to return them) but the
    // logger's, one priority below the loop's (network_priority by
    // default), so a sample arriving mid-tick waits for the tick's steps.
    // The live view's threads (its runtime's and its feed) are the
    // logger's: normal policy, its nice, any CPU.
    let live: Vec<_> = seen
        .iter()
        .filter(|(n, ..)| n.starts_with("rths-live"))
        .collect();
    assert!(!live.is_empty(), "no live view threads: {seen:?}");
    assert!(
        live.iter().all(
            |(_, p, prio, nice, c)| (*p, *prio, *nice, c.as_str()) == (0, 0, 10, cpus.as_str())
        ),
        "the live view runs as the logger does: {seen:?}"
    );
    let others: Vec<_> = seen
        .iter()
        .filter(|(n, ..)| !n.starts_with("logger") && !n.starts_with("rths-live") && n != "loop")
        .collect();
    assert!(
        others.iter().any(|(n, ..)| n.ends_with("-status")) && others.len() > 5,
        "{seen:?}"
    );
    assert!(
        others
            .iter()
            .all(|(_, p, prio, ..)| (*p, *prio) == (SCHED_FIFO, 39)),
        "{seen:?}"
    );
}

/// Without the privilege for SCHED_FIFO (no CAP_SYS_NICE, rtprio limit 0) a
/// realtime run with `realtime_priority` goes on at normal priority, and
/// each process says so once, in its log, naming the priority it was
/// refused: not once more for each of its loop nodes.
#[test]
fn realtime_without_the_privilege_runs_at_normal_priority_and_says_so_once() {
    let _host = realtime_alone();
    let _serial = serial();
    let dir = tmp("rt-unprivileged");
    let launch = by_site_realtime(&dir, 1000.0, 2.0);
    let run = format!("rt-unprivileged-{}", std::process::id());
    let o = Command::new("setpriv")
        .args(["--bounding-set=-sys_nice", "--inh-caps=-sys_nice"])
        .arg(rths_bin())
        .args(["launch", launch.to_str().unwrap(), "--run", &run])
        .current_dir(root())
        .output()
        .expect("setpriv (util-linux)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.join("out"));
    assert_eq!(s.nodes["numerical"].counters.steps, 2001, "{s:?}");
    for process in ["ground-motion+numerical+damper+logger", "actuator+plant"] {
        let log = std::fs::read_to_string(dir.join("out").join(format!("{run}.{process}.log")))
            .unwrap_or_default();
        let warnings: Vec<&str> = log
            .lines()
            .filter(|l| l.contains("SCHED_FIFO refused"))
            .collect();
        assert_eq!(warnings.len(), 1, "{process}: {log}");
        assert!(
            warnings[0].contains("network_priority = 39"),
            "{process}: {log}"
        );
    }
}

/// (name, policy, rt_priority, nice, allowed CPUs) of every thread of the
/// node processes of run `run`, from /proc/<pid>/task/<tid>/stat and status.
fn node_threads(run: &str) -> Vec<(String, u64, u64, i64, String)> {
    let mut out = Vec::new();
    for p in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let cmd = std::fs::read(p.path().join("cmdline")).unwrap_or_default();
        let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
        if !(args.iter().any(|a| *a == b"node") && args.contains(&run.as_bytes())) {
            continue;
        }
        for t in std::fs::read_dir(p.path().join("task"))
            .into_iter()
            .flatten()
            .flatten()
        {
            let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
            let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
                continue;
            };
            let name = stat[open + 1..close].to_string();
            // Fields after "pid (comm)": state is field 3, so field n is at n − 3.
            let f: Vec<&str> = stat[close + 1..].split_whitespace().collect();
            let num = |n: usize| {
                f.get(n - 3)
                    .and_then(|v| v.parse::<i64>().ok())
                    .unwrap_or(-1)
            };
            let status = std::fs::read_to_string(t.path().join("status")).unwrap_or_default();
            let cpus = status
                .lines()
                .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
                .unwrap_or("")
                .trim()
                .to_string();
            out.push((name, num(41) as u64, num(40) as u64, num(19), cpus));
        }
    }
    out
}

#[test]
fn killed_logger_leaves_a_recoverable_log() {
    let _host = beside_others();
    let _serial = serial();
    let dir = tmp("kill-logger");
    let launch = launch_file(
        &dir,
        &model(),
        &[("duration_s", "30.0"), ("mode", "\"lockstep\"")],
    );
    let child = spawn_launch(&launch, "killtest");
    let out = dir.join("out");
    let mcap = out.join("killtest.mcap");
    // Wait until the logger has flushed a few seconds of data.
    let t = Instant::now();
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 200_000 {
        assert!(t.elapsed() < Duration::from_secs(60), "the log never grew");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let pattern = format!(
        "node logger --launch {}",
        out.join("killtest.launch.toml").display()
    );
    let kill_wall_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let k = Command::new("pkill")
        .args(["-KILL", "-f", &pattern])
        .status()
        .unwrap();
    assert!(k.success(), "no logger process matched {pattern}");
    let killed_at = Instant::now();
    let o = child.wait_with_output().unwrap();
    // The launcher notices, aborts the run and exits with the fault code.
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(killed_at.elapsed() < Duration::from_secs(15));
    assert!(String::from_utf8_lossy(&o.stderr).contains("logger"));

    let recovered = dir.join("recovered.mcap");
    let o = rths(&[
        "log",
        "recover",
        mcap.to_str().unwrap(),
        "--out",
        recovered.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let responses = logged(&recovered, "numerical/response");
    let mut ks = steps(&responses);
    // Everything up to the last flush (every second): the newest recovered
    // sample was published at most flush period + one write before the kill,
    // and every step from 0 is there without a hole.
    let newest = responses
        .iter()
        .map(|r| r["wall_ns"].as_u64().unwrap())
        .max()
        .unwrap();
    let lost_s = kill_wall_ns.saturating_sub(newest) as f64 * 1e-9;
    println!(
        "recovered {} responses; newest published {lost_s:.3} s before the kill",
        ks.len()
    );
    assert!(lost_s <= 1.5, "lost {lost_s} s of data");
    assert!(ks.len() > 1000, "only {} responses recovered", ks.len());
    ks.dedup();
    assert!(
        contiguous_from_zero(&ks),
        "recovered steps are not contiguous from 0"
    );
    assert!(
        mcap::Summary::read(&std::fs::read(&recovered).unwrap())
            .unwrap()
            .is_some()
    );
}

#[test]
fn foreign_samples_on_a_topic_are_rejected_counted_and_harmless() {
    let _host = beside_others();
    use rths_messages::{Body, Envelope, Header, PlantMeasurement, encode, keys};
    use zenoh::Wait;
    let _serial = serial();
    let dir = tmp("garbage");
    let launch = launch_file(
        &dir,
        &model(),
        &[("duration_s", "4.0"), ("mode", "\"lockstep\"")],
    );
    let child = spawn_launch(&launch, "garbage");
    // A rogue session in the mesh publishing on the plant's measurement key:
    // bytes that are not a sample, a sample of the next wire version, and a sample
    // of another run.
    let endpoints: Vec<String> = std::fs::read_to_string(&launch)
        .unwrap()
        .lines()
        .filter_map(|l| {
            l.split_once(" = ")
                .filter(|(k, _)| *k == "listen")
                .map(|(_, v)| v.trim_matches('"').to_string())
        })
        .collect();
    let session = rths_node_runtime::session::open(
        &[format!("tcp/127.0.0.1:{}", free_port())],
        &endpoints,
        None,
        rths_messages::Mode::Lockstep,
    )
    .unwrap();
    let key = keys::topic("garbage", &keys::topics::measurement(1));
    let mut other_version = encode(&Envelope {
        header: Header {
            run: "garbage".into(),
            publisher: "rogue".into(),
            seq: 0,
            k: 0,
            t: 0.0,
            wall_ns: 0,
        },
        body: Body::Measurement(PlantMeasurement { fd: 1e6, xm: 1.0 }),
    });
    other_version[2..4].copy_from_slice(&(rths_messages::WIRE_VERSION + 1).to_le_bytes());
    let other_run = encode(&Envelope {
        header: Header {
            run: "other".into(),
            publisher: "rogue".into(),
            seq: 0,
            k: 1,
            t: 0.0,
            wall_ns: 0,
        },
        body: Body::Measurement(PlantMeasurement { fd: 1e6, xm: 1.0 }),
    });
    let payloads = [b"\x00garbage\xff".to_vec(), other_version, other_run];
    let t = Instant::now();
    let mut sent = 0;
    while t.elapsed() < Duration::from_secs(3) {
        for p in &payloads {
            session.put(&key, p.clone()).wait().unwrap();
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(session);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.join("out"));
    let rejected = s.nodes["numerical"].counters.rejected;
    println!("sent {sent} foreign samples; numerical rejected {rejected}");
    assert!(
        rejected > 0,
        "the numerical node counted no rejected samples"
    );
    // Nothing foreign was used: the run still equals the in-process one.
    assert!(s.vs_in_process["max_relative"] <= 1e-9);
}

#[test]
fn interlock_aborts_the_run_keeps_the_log_and_names_the_limit() {
    let _host = beside_others();
    let _serial = serial();
    let dir = tmp("interlock");
    // The RTHS model with a 2 mm stroke limit: El Centro at 50 % needs ~7 mm.
    let m = model_variant(
        &dir,
        "rths-sa-2mm.toml",
        &[("stroke_m = 0.075", "stroke_m = 0.002")],
    );
    let launch = launch_file(
        &dir,
        &m,
        &[("duration_s", "10.0"), ("mode", "\"lockstep\"")],
    );
    let o = rths(&["launch", launch.to_str().unwrap(), "--run", "interlock"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("limits.stroke_m"), "{err}");
    let s = summary(&dir.join("out"));
    assert!(s.outcome.contains("limits.stroke_m"), "{}", s.outcome);
    let plant = &s.nodes["plant"];
    assert_eq!(plant.state, NodeState::Failed);
    // The plant's report says what tripped and where it left the actuator.
    let detail = plant.detail.as_str();
    println!("plant: {detail}");
    assert!(detail.contains("safe state: damper 0 V"), "{detail}");
    // Every sample up to the trip is in the log, without a hole.
    let ks = steps(&logged(&mcap_file(&dir.join("out")), "plant/measurement/1"));
    assert!(
        !ks.is_empty() && ks.len() < 50_001,
        "{} measurements",
        ks.len()
    );
    assert!(contiguous_from_zero(&ks));
    // The same model in process trips at the same step.
    let csv = dir.join("sim.csv");
    let o = rths(&[
        "simulate",
        "--model",
        m.to_str().unwrap(),
        "--duration",
        "10",
        "--out",
        csv.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("limits.stroke_m")
            && err.contains(&format!("the {} samples before it", ks.len())),
        "{err}"
    );
    assert!(
        !csv.exists(),
        "an aborted run must not leave a table under the final name"
    );
}

#[test]
fn stopped_node_is_detected_and_the_run_aborts_cleanly() {
    let _host = beside_others();
    let _serial = serial();
    let dir = tmp("sigstop");
    let launch = launch_file(
        &dir,
        &model(),
        &[
            ("duration_s", "30.0"),
            ("mode", "\"lockstep\""),
            ("input_timeout_s", "2.0"),
        ],
    );
    let child = spawn_launch(&launch, "sigstop");
    let mcap = dir.join("out/sigstop.mcap");
    let t = Instant::now();
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 100_000 {
        assert!(t.elapsed() < Duration::from_secs(60), "the log never grew");
        std::thread::sleep(Duration::from_millis(100));
    }
    // Freeze the actuator controller: its peers stop receiving commands.
    let pattern = format!(
        "node actuator --launch {}",
        dir.join("out/sigstop.launch.toml").display()
    );
    assert!(
        Command::new("pkill")
            .args(["-STOP", "-f", &pattern])
            .status()
            .unwrap()
            .success()
    );
    let stopped_at = Instant::now();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    let took = stopped_at.elapsed();
    println!("aborted {:.1} s after SIGSTOP: {err}", took.as_secs_f64());
    assert_eq!(o.status.code(), Some(3), "{err}");
    // The plant's watchdog names the silent publisher within its timeout
    // (2 s) plus the launcher's clean-up.
    assert!(err.contains("actuator"), "{err}");
    assert!(took < Duration::from_secs(20), "took {took:?}");
    let s = summary(&dir.join("out"));
    assert!(s.outcome.starts_with("aborted"));
    // The log holds the run up to the fault, contiguous from step 0.
    let ks = steps(&logged(&mcap, "numerical/response"));
    assert!(ks.len() > 100 && contiguous_from_zero(&ks));
}
