//! The fault matrix (issue 6): SIGKILL, then SIGSTOP, each node in turn
//! mid-run. The run must stop within a bounded time with exit 3, the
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
        let child = spawn_launch(&launch, &run);
        let mcap = dir.join(format!("out/{run}.mcap"));
        let t = Instant::now();
        while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 100_000 {
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "{node}: the log never grew"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let pattern = format!(
            "node {node} --launch {}",
            dir.join(format!("out/{run}.launch.toml")).display()
        );
        assert!(
            Command::new("pkill")
                .args([&format!("-{signal}"), "-f", &pattern])
                .status()
                .unwrap()
                .success(),
            "{node}: no such process"
        );
        let killed_at = Instant::now();
        let o = child.wait_with_output().unwrap();
        let took = killed_at.elapsed();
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
