//! The fault matrix (issue 6): SIGKILL, then SIGSTOP, each node in turn
//! mid-run, and each site's process of the one-process-per-site layout. The run must stop within a bounded time with exit 3, the
//! summary must name the cause, and the MCAP must hold every step up to the
//! fault, contiguous from step 0 (the logger's own death is covered by
//! `graph.rs`). A stopped node is found by the peers' input watchdogs (2 s
//! here) or the launcher's heartbeat check.

use std::{
    process::Command,
    time::{Duration, Instant},
};

use rths_messages::NodeState;
use rths_tests::*;

#[test]
fn killing_or_stopping_any_node_aborts_the_run_and_keeps_the_log() {
    let _host = beside_others();
    let model = root().join("configs/models/rths-sa.toml");
    let mut matrix = String::from(
        "signal  node           abort after [s]   response steps kept   plant return to zero\n",
    );
    let nodes = ["ground-motion", "numerical", "actuator", "damper", "plant"];
    for (signal, node) in ["KILL", "STOP"]
        .iter()
        .flat_map(|s| nodes.iter().map(move |n| (*s, *n)))
    {
        let dir = tmp(&format!("{signal}-{node}"));
        let launch = launch_file(
            &dir,
            &model,
            &[
                ("duration_s", "30.0"),
                ("mode", "\"lockstep\""),
                ("input_timeout_s", "2.0"),
            ],
        );
        let run = format!("{}-{node}", signal.to_lowercase());
        let (o, took, mcap) = signal_mid_run(&dir, &launch, &run, signal, node);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(3), "{node}: {err}");
        assert!(
            err.contains(node),
            "{node}: the cause does not name it: {err}"
        );
        assert!(
            took < Duration::from_secs(20),
            "{signal} {node}: took {took:?}"
        );
        let s = summary(&dir.join("out"));
        assert!(s.outcome.starts_with("aborted"), "{node}: {}", s.outcome);
        // The plant (when it is not the node at fault) reached its safe
        // state: damper off, the actuator back at zero at a bounded speed.
        let safe = s.nodes["plant"].detail.clone();
        if node != "plant" {
            assert!(
                safe.contains("returned to 0"),
                "{signal} {node}: plant: {safe:?}"
            );
        }
        let ks = steps(&logged(&mcap, "numerical/response"));
        if node != "numerical" {
            assert!(ks.len() > 100, "{node}: {} steps", ks.len());
        }
        assert!(contiguous_from_zero(&ks), "{node}: gaps in the log");
        let ret = safe
            .split("returned to 0 ")
            .nth(1)
            .map_or("-".to_string(), |r| {
                r.split(" (").next().unwrap_or("").to_string()
            });
        matrix.push_str(&format!(
            "SIG{signal:<4} {node:<13} {:>15.2}   {:>19}   {ret}\n",
            took.as_secs_f64(),
            ks.len()
        ));
    }
    println!("{matrix}");
}

/// Starts `launch` as run `run`, sends `signal` to the process of `nodes`
/// (as `rths launch` started it) once the log has grown past 100 kB, and
/// waits for the launcher. Returns its output, the time from the signal to
/// its exit, and the run's MCAP.
fn signal_mid_run(
    dir: &std::path::Path,
    launch: &std::path::Path,
    run: &str,
    signal: &str,
    nodes: &str,
) -> (std::process::Output, Duration, std::path::PathBuf) {
    let child = spawn_launch(launch, run);
    let mcap = dir.join(format!("out/{run}.mcap"));
    let t = Instant::now();
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 100_000 {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "{nodes}: the log never grew"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let pattern = format!(
        "node {nodes} --launch {}",
        dir.join(format!("out/{run}.launch.toml")).display()
    );
    assert!(
        Command::new("pkill")
            .args([&format!("-{signal}"), "-f", &pattern])
            .status()
            .unwrap()
            .success(),
        "{nodes}: no such process"
    );
    let signalled = Instant::now();
    let o = child.wait_with_output().unwrap();
    (o, signalled.elapsed(), mcap)
}

/// One process per site (`launch/all-simulated-by-site.toml`): killing or
/// stopping the physical site's process (actuator and plant in one) aborts
/// the run with exit 3 naming one of them and keeps the log contiguous;
/// killing the numerical site's process (its logger included) still brings
/// the plant, in the other process, to its safe state.
#[test]
fn killing_or_stopping_a_site_process_aborts_the_run_safely() {
    let _host = beside_others();
    let model = root().join("configs/models/rths-sa.toml");
    for (signal, nodes) in [
        ("KILL", "actuator plant"),
        ("STOP", "actuator plant"),
        ("KILL", "ground-motion numerical damper logger"),
    ] {
        let dir = tmp(&format!("site-{signal}-{}", nodes.len()));
        let launch = launch_file_from(
            "launch/all-simulated-by-site.toml",
            &dir,
            &model,
            &[
                ("duration_s", "30.0"),
                ("mode", "\"lockstep\""),
                ("input_timeout_s", "2.0"),
            ],
        );
        let run = format!("site-{}-{}", signal.to_lowercase(), nodes.len());
        let (o, took, mcap) = signal_mid_run(&dir, &launch, &run, signal, nodes);
        let err = String::from_utf8_lossy(&o.stderr);
        println!(
            "SIG{signal} {nodes}: exit {:?} after {took:?}: {}",
            o.status.code(),
            err.trim()
        );
        assert_eq!(o.status.code(), Some(3), "{nodes}: {err}");
        assert!(
            nodes.split(' ').any(|n| err.contains(n)),
            "{nodes}: the cause names none of them: {err}"
        );
        assert!(
            took < Duration::from_secs(20),
            "SIG{signal} {nodes}: took {took:?}"
        );
        let s = summary(&dir.join("out"));
        assert!(s.outcome.starts_with("aborted"), "{nodes}: {}", s.outcome);
        if nodes.contains("plant") {
            // The logger lived: every response up to the fault, from step 0.
            let ks = steps(&logged(&mcap, "numerical/response"));
            assert!(ks.len() > 100, "{nodes}: {} steps", ks.len());
            assert!(contiguous_from_zero(&ks), "{nodes}: gaps in the log");
        } else {
            let safe = s.nodes["plant"].detail.as_str();
            assert!(
                safe.contains("returned to 0"),
                "SIG{signal} {nodes}: plant: {safe:?}"
            );
        }
    }
}

/// A realtime rate no host of this class holds (1 MHz, 1 µs a tick;
/// one process per site at SCHED_FIFO when permitted; a quiet host was
/// seen to hold 50 kHz for 4 s, and once 200 kHz for 1 s): the nodes fall behind their ticks, and the
/// first to end a step more than `max_lag_s` (0.1 s here) after its
/// deadline stops the run, exit 3, naming the overrun, or an interlock of
/// `[limits]` (velocity or stroke) does first: a loop that far behind runs
/// the damper force late, and in realtime a link's queue that the
/// overloaded site cannot drain drops samples rather than wait (the
/// actuator then tracks a held desired motion), either of which
/// destabilises the loop within about half a second. Both are the physical
/// side's safe stop. Without the limit the loop would catch up step after
/// step at its priority, starve its process's heartbeats and end on "node
/// … is silent", its log cut short. Here the plant reaches its safe state,
/// every node reports its end (a loop behind its ticks rests 1 ms in 20 so
/// its process's Zenoh threads read the abort) and the logger finishes the
/// MCAP.
#[test]
fn a_realtime_rate_the_host_cannot_hold_stops_on_the_overrun() {
    let _host = realtime_alone();
    let dir = tmp("overrun");
    let launch = by_site_realtime(&dir, 1_000_000.0, 1.0);
    let text = std::fs::read_to_string(&launch).unwrap();
    assert!(text.contains("max_lag_s = 0.5 "), "{text}");
    std::fs::write(
        &launch,
        text.replace("max_lag_s = 0.5 ", "max_lag_s = 0.1 "),
    )
    .unwrap();
    let o = spawn_launch(&launch, "overrun").wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("exit {:?}: {}", o.status.code(), err.trim());
    assert_eq!(o.status.code(), Some(3), "{err}");
    let s = summary(&dir.join("out"));
    let outcome = s.outcome.as_str();
    assert!(
        outcome.starts_with("aborted")
            && (outcome.contains("overrun")
                || outcome.contains("limits.velocity_m_s")
                || outcome.contains("limits.stroke_m")),
        "{outcome}"
    );
    assert!(s.log_complete);
    // Every node reported its end, none was killed: a site still catching
    // up at its SCHED_FIFO priority read the abort.
    for (n, v) in &s.nodes {
        assert!(
            matches!(v.state, NodeState::Done | NodeState::Failed),
            "{n} did not finish: {v:?}"
        );
    }
    let safe = s.nodes["plant"].detail.as_str();
    assert!(safe.contains("returned to 0"), "plant: {safe:?}");
    let ks = steps(&logged(&mcap_file(&dir.join("out")), "numerical/response"));
    // How far it got depends on the host (a stall while the sites start
    // trips it within 150 steps, seen under CI load); what it logged must
    // be every step from 0.
    assert!(!ks.is_empty(), "nothing logged");
    assert!(contiguous_from_zero(&ks), "gaps in the log");
}

/// The plant's stroke interlock trips in the physical site's process
/// (actuator and plant on its executive), in realtime: the plant leaves
/// the executive at once, reaches its safe state and reports the trip, and
/// the run stops on it within a second, not when the actuator, still
/// stepping on the same thread, has run its 10 s.
#[test]
fn an_interlock_inside_a_site_process_stops_the_run_at_once() {
    let _host = realtime_alone();
    let dir = tmp("site-interlock");
    // El Centro at 50 % needs ~7 mm of stroke; the limit is 2 mm.
    let model = model_variant(
        &dir,
        "rths-sa-1khz-2mm.toml",
        &[
            ("rate_hz = 5000.0", "rate_hz = 1000.0"),
            ("stroke_m = 0.075", "stroke_m = 0.002"),
        ],
    );
    let launch = by_site_realtime_of(&dir, &model, 10.0);
    let o = spawn_launch(&launch, "site-interlock")
        .wait_with_output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    let s = summary(&dir.join("out"));
    let outcome = s.outcome.as_str();
    assert!(outcome.contains("limits.stroke_m"), "{outcome}");
    let plant = &s.nodes["plant"];
    assert_eq!(plant.state, NodeState::Failed, "{plant:?}");
    let detail = plant.detail.as_str();
    assert!(detail.contains("returned to 0"), "plant: {detail:?}");
    let tripped = plant.counters.steps;
    let actuator = &s.nodes["actuator"];
    let after = actuator.counters.steps - tripped;
    println!("plant tripped after {tripped} steps; the actuator stepped {after} more");
    assert!(tripped < 9_000, "the limit did not trip: {plant:?}");
    assert_eq!(actuator.state, NodeState::Failed, "{actuator:?}");
    assert!(
        after < 1_000,
        "the site went on {after} steps after the trip"
    );
    let ks = steps(&logged(&mcap_file(&dir.join("out")), "plant/measurement/1"));
    assert_eq!(ks.len() as u64, tripped);
    assert!(contiguous_from_zero(&ks), "gaps in the log");
}
