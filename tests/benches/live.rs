//! The live view's cost, written to stdout for BENCHMARKS.md: realtime runs
//! of the by-site graph at 5 kHz (`realtime_priority = 40`), alternating
//! without a view (`--no-live`) and with one and a client subscribed to
//! everything at 100 Hz (`rths live probe`), the deadline misses of each
//! and when the client's first sample arrived after the run's start.
//!
//! Run: `cargo bench -p rths-tests --bench live` (builds the release
//! `rths`). `RTHS_BENCH_REALTIME_S` sets each run's length (default 60 s),
//! `RTHS_BENCH_LIVE_ROUNDS` the pairs of runs (default 2).

use std::process::{Command, Stdio};

use rths_tests::{by_site_realtime, free_port, release_rths, root, summary, tmp};

fn main() {
    let (rths, seconds) = release_rths(60.0);
    let rounds: usize = std::env::var("RTHS_BENCH_LIVE_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    println!(
        "| round | view | deadline misses (all nodes) | node steps | misses | first live sample |"
    );
    println!("|---|---|---|---|---|---|");
    for round in 1..=rounds {
        for watched in [false, true] {
            let dir = tmp(&format!("live-bench-{round}-{watched}"));
            let launch = by_site_realtime(&dir, 5000.0, seconds);
            let port = free_port();
            let json = dir.join("probe.json");
            let probe = watched.then(|| {
                Command::new(&rths)
                    .args(["live", "probe", &format!("ws://127.0.0.1:{port}")])
                    .args([
                        "--seconds",
                        &format!("{}", seconds + 30.0),
                        "--connect-timeout",
                        "30",
                    ])
                    .args(["--json", json.to_str().unwrap()])
                    .stdout(Stdio::null())
                    .spawn()
                    .expect("rths live probe")
            });
            let mut cmd = Command::new(&rths);
            cmd.args([
                "launch",
                launch.to_str().unwrap(),
                "--run",
                &format!("bench{round}"),
            ])
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
            if watched {
                cmd.args(["--live", &format!("127.0.0.1:{port}")]);
            } else {
                cmd.arg("--no-live");
            }
            let st = cmd.status().expect("rths launch");
            let s = summary(&dir.join("out"));
            let misses: u64 = s.nodes.values().map(|n| n.counters.deadline_misses).sum();
            let steps: u64 = s.nodes.values().map(|n| n.counters.steps).sum();
            let first = probe.map_or("—".to_string(), |p| {
                let _ = p.wait_with_output();
                let v: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(&json).unwrap_or_default())
                        .unwrap_or_default();
                let t = &v["topics"]["/rths/numerical/response"];
                format!(
                    "{:.3} s ({} messages, {} lost)",
                    t["first_after_start_s"].as_f64().unwrap_or(f64::NAN),
                    t["messages"],
                    t["lost"]
                )
            });
            println!(
                "| {round} | {} | {misses} | {steps} | {:.3} % | {first} |{}",
                if watched {
                    "a client at 100 Hz"
                } else {
                    "none (--no-live)"
                },
                100.0 * misses as f64 / steps.max(1) as f64,
                if st.success() {
                    ""
                } else {
                    " (the run failed)"
                }
            );
        }
    }
}
