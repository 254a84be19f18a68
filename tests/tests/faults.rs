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

use rths_tests::*;

#[test]
fn killing_or_stopping_any_node_aborts_the_run_and_keeps_the_log() {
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
        assert!(
            s["outcome"].as_str().unwrap().starts_with("aborted"),
            "{node}: {}",
            s["outcome"]
        );
        // The plant (when it is not the node at fault) reached its safe
        // state: damper off, the actuator back at zero at a bounded speed.
        let safe = s["nodes"]["plant"]["detail"]
            .as_str()
            .unwrap_or("")
            .to_string();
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
        assert!(
            s["outcome"].as_str().unwrap().starts_with("aborted"),
            "{nodes}: {}",
            s["outcome"]
        );
        if nodes.contains("plant") {
            // The logger lived: every response up to the fault, from step 0.
            let ks = steps(&logged(&mcap, "numerical/response"));
            assert!(ks.len() > 100, "{nodes}: {} steps", ks.len());
            assert!(contiguous_from_zero(&ks), "{nodes}: gaps in the log");
        } else {
            let safe = s["nodes"]["plant"]["detail"].as_str().unwrap_or("");
            assert!(
                safe.contains("returned to 0"),
                "SIG{signal} {nodes}: plant: {safe:?}"
            );
        }
    }
}
