//! Realtime at 5 kHz over UDP to the target emulator:
//! `cargo bench -p rths-tests --bench lab_target`.
//!
//! Builds the release `rths`, then, in each round: the raw UDP loopback
//! floor, `rths target launch/lab-target.toml` free-running, and `rths
//! launch launch/lab-target.toml --mode realtime` for `RTHS_BENCH_REALTIME_S`
//! seconds (default 20). It prints the plant's tick round trip (command
//! sent to the measurement answering it) beside the UDP floor of the same
//! round, and each node's deadline misses beside the host's steal.

use std::{
    process::{Command, Stdio},
    time::Duration,
};

use rths_tests::*;

fn main() {
    let (bin, seconds) = release_rths(20.0);
    for round in 0..2 {
        let (p50, p99) = udp_floor(20_000);
        let dir = tmp("bench-lab-target");
        let model = root().join("configs/models/rths-sa.toml");
        let duration = format!("{seconds:.1}");
        let l = launch_file_from(
            "launch/lab-target.toml",
            &dir,
            &model,
            &[("duration_s", duration.as_str())],
        );
        let target = Command::new(&bin)
            .args(["target", l.to_str().expect("path"), "--once", "--record"])
            .arg(dir.join("target.csv"))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("rths target");
        std::thread::sleep(Duration::from_millis(300));
        let o = Command::new(&bin)
            .args(["launch", l.to_str().expect("path"), "--mode", "realtime"])
            .output()
            .expect("rths launch");
        let t = target.wait_with_output().expect("target");
        println!(
            "round {round}: {}",
            String::from_utf8_lossy(&t.stdout).trim()
        );
        if !o.status.success() {
            println!(
                "round {round}: the run aborted: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            continue;
        }
        let s = summary(&dir.join("out"));
        let b = &s.nodes["plant"].backend;
        let get = |k: &str| b.get(k).copied().unwrap_or(0);
        println!(
            "round {round}: UDP loopback floor RTT p50 {p50:.1} µs, p99 {p99:.1} µs; \
             plant ↔ target tick round trip p50 {} µs, p99 {} µs ({} commands, {} answers, {} steps held, {} late)",
            get("round_trip_p50_us"),
            get("round_trip_p99_us"),
            get("sent"),
            get("received"),
            get("held"),
            get("late")
        );
        let steps = s.steps.max(1) as f64;
        let misses: Vec<String> = s
            .nodes
            .iter()
            .filter(|(n, _)| n.as_str() != "logger")
            .map(|(n, st)| {
                let m = st.counters.deadline_misses;
                format!("{n} {m} ({:.3} %)", 100.0 * m as f64 / steps)
            })
            .collect();
        let steal: Vec<String> = s
            .host_steal_ms
            .iter()
            .flatten()
            .map(|(cpu, ms)| format!("{cpu} {ms:.0} ms ≈ {:.0} ticks", ms * 5.0))
            .collect();
        println!(
            "round {round}: deadline misses {}; host steal {}",
            misses.join(", "),
            steal.join(", ")
        );
    }
}
