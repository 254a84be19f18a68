//! Distributed-graph benchmark (SPEC §7), written to stdout for BENCHMARKS.md:
//! a raw UDP loopback ping-pong as the floor, lockstep steps/s at 5 kHz, and
//! a realtime run at 5 kHz with deadline misses and per-hop latency.
//!
//! Run: `cargo bench -p rths-tests --bench graph` (builds the release `rths`).
//! `RTHS_BENCH_REALTIME_S` sets the realtime run length (default 60 s).

use std::{
    net::UdpSocket,
    process::Command,
    time::{Duration, Instant},
};

use rths_tests::*;

fn udp_floor(round_trips: usize) -> (f64, f64) {
    let a = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let b = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let (aa, ba) = (a.local_addr().expect("addr"), b.local_addr().expect("addr"));
    let echo = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        for _ in 0..round_trips {
            let (n, from) = b.recv_from(&mut buf).expect("recv");
            b.send_to(&buf[..n], from).expect("send");
        }
    });
    let _ = aa;
    let mut rtt = Vec::with_capacity(round_trips);
    let mut buf = [0u8; 64];
    for i in 0..round_trips {
        let t = Instant::now();
        a.send_to(&(i as u64).to_le_bytes(), ba).expect("send");
        a.recv(&mut buf).expect("recv");
        rtt.push(t.elapsed().as_nanos() as f64);
    }
    let _ = echo.join();
    rtt.sort_by(f64::total_cmp);
    (rtt[rtt.len() / 2] / 1e3, rtt[rtt.len() * 99 / 100] / 1e3)
}

fn launch(dir: &std::path::Path, mode: &str, seconds: f64) -> serde_json::Value {
    let model = root().join("configs/models/rths-sa.toml");
    let l = launch_file(
        dir,
        &model,
        &[
            ("duration_s", &format!("{seconds:.1}")),
            ("mode", &format!("{mode:?}")),
        ],
    );
    let bin = root().join("target/release/rths");
    let o = Command::new(&bin)
        .args(["launch", l.to_str().expect("path")])
        .output()
        .expect("run rths");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    summary(&dir.join("out"))
}

fn main() {
    let st = Command::new("cargo")
        .args(["build", "--release", "-p", "rths-cli", "--bin", "rths"])
        .current_dir(root())
        .status()
        .expect("cargo build");
    assert!(st.success());
    let rt_s: f64 = std::env::var("RTHS_BENCH_REALTIME_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60.0);

    let (p50, p99) = udp_floor(20_000);
    println!(
        "UDP loopback ping-pong (two threads, blocking sockets): RTT p50 {p50:.1} µs, p99 {p99:.1} µs"
    );

    let s = launch(&tmp("bench-lockstep"), "lockstep", 10.0);
    println!(
        "lockstep 10 s at 5 kHz: {:.0} steps/s",
        s["steps_per_s"].as_f64().unwrap_or(0.0)
    );

    let (p50b, p99b) = udp_floor(20_000);
    let s = launch(&tmp("bench-realtime"), "realtime", rt_s);
    println!("realtime outcome: {}", s["outcome"]);
    let steps = s["nodes"]["numerical"]["counters"]["steps"]
        .as_f64()
        .unwrap_or(1.0)
        .max(1.0);
    for (node, v) in s["nodes"].as_object().expect("nodes") {
        let misses = v["counters"]["deadline_misses"].as_f64().unwrap_or(0.0);
        println!(
            "realtime {rt_s} s at 5 kHz, {node}: deadline misses {misses} ({:.3} %)",
            100.0 * misses / steps
        );
    }
    println!(
        "UDP floor measured just before the realtime run: RTT p50 {p50b:.1} µs, p99 {p99b:.1} µs"
    );
    std::thread::sleep(Duration::from_millis(10));
}
