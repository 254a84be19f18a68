//! Lockstep across containers against the same graph on the host:
//! `cargo bench -p rths-tests --bench docker`.
//!
//! Builds the images (`docker/build`), then, in each round, runs the
//! compose deployment (three containers, mutual TLS over the wan bridge,
//! UDP to the stepped target over the lab bridge) and the same launch
//! file's sites and target as host processes on loopback addresses, with
//! the same static binary, for `RTHS_BENCH_SECONDS` of record (default
//! 10). Prints the steps per second of each and their ratio.

use std::process::{Command, Stdio};

use rths_recording::summary::RunSummary;
use rths_tests::{docker::*, *};

/// The deployment's sites and target as processes on this host, on
/// 127.0.0.10 / .20 (the wan) and 127.0.1.20 / .30 (the lab).
fn on_the_host(seconds: f64, round: u32) -> RunSummary {
    let dir = tmp(&format!("bench-docker-host-{round}"));
    let certs = dir.join("certs");
    make_certs(&certs, &["127.0.0.10".into(), "127.0.0.20".into()], None);
    let configs = root().join("configs");
    let file = deployment_variant(
        "docker/deployment.toml",
        "127.0.0",
        "127.0.1",
        "/rths/configs/models/rths-sa.toml",
        &[],
    )
    .replace("\"/rths/configs/", &format!("\"{}/", configs.display()))
    .replace("\"/certs", &format!("\"{}", certs.display()));
    let launch = dir.join("deployment.toml");
    std::fs::write(&launch, file).expect("launch file");
    let bin = root().join("target/x86_64-unknown-linux-gnu/release/rths");
    let l = launch.to_str().expect("path");
    let d = format!("{seconds}");
    let spawn = |args: &[&str]| {
        Command::new(&bin)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("rths")
    };
    let rec = dir.join("target.csv");
    let target = spawn(&[
        "target",
        l,
        "--mode",
        "lockstep",
        "--once",
        "--record",
        rec.to_str().expect("path"),
    ]);
    let phy = dir.join("physical");
    let physical = spawn(&[
        "launch",
        l,
        "--site",
        "physical",
        "--run",
        "host",
        "--duration",
        &d,
        "--out",
        phy.to_str().expect("path"),
    ]);
    let out = dir.join("out");
    let numerical = spawn(&[
        "launch",
        l,
        "--site",
        "numerical",
        "--run",
        "host",
        "--duration",
        &d,
        "--out",
        out.to_str().expect("path"),
    ]);
    for c in [numerical, physical, target] {
        let o = c.wait_with_output().expect("wait");
        assert!(o.status.success(), "{}", text(&o));
    }
    summary(&out)
}

fn main() {
    let seconds: f64 = std::env::var("RTHS_BENCH_SECONDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10.0);
    images(std::path::Path::new(env!("CARGO_BIN_EXE_rths-rogue")));
    for round in 0..2u32 {
        let d = Deployment::new(200 + round as u8, "bench", "lockstep", seconds, None, &[]);
        let o = d.up();
        assert!(o.status.success(), "{}", text(&o));
        let c = summary(&d.out());
        drop(d);
        let h = on_the_host(seconds, round);
        for s in [&c, &h] {
            assert_eq!(s.outcome, "completed");
            assert!(s.vs_in_process["max_relative"] <= 1e-9);
        }
        println!(
            "round {round}: lockstep, {} steps: containers {:.0} steps/s, host {:.0} steps/s, \
             containers / host {:.2}",
            c.steps,
            c.steps_per_s,
            h.steps_per_s,
            c.steps_per_s / h.steps_per_s
        );
    }
}
