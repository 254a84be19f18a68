//! The plant facing a lab's real-time target over UDP between two hosts: a
//! "lab" network namespace runs `rths target` (the emulator), the other
//! runs the graph with `launch/lab-target.toml`, whose plant has
//! `backend = "udp"`. Lockstep over UDP equals the simulated plant; a
//! realtime run completes with its counts; a frozen or restarted target
//! aborts the run cleanly after the plant has sent its safe state; garbage
//! and wrong-length datagrams are counted and change nothing.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Output, Stdio},
    time::{Duration, Instant},
};

use rths_recording::summary::RunSummary;
use rths_tests::*;

/// The plant's side (10.77.0.1) and the lab's target (10.77.0.2).
const PLANT: &str = "10.77.0.1:47701";
const TARGET: &str = "10.77.0.2:47700";

/// `launch/lab-target.toml` in `dir` for `model`, the target on the lab
/// host; `overrides` as [`launch_file_from`]'s.
fn lab_launch(dir: &Path, model: &Path, overrides: &[(&str, &str)]) -> PathBuf {
    let p = launch_file_from("launch/lab-target.toml", dir, model, overrides);
    let text = std::fs::read_to_string(&p)
        .expect("launch file")
        .replace("\"127.0.0.1:47700\"", &format!("{TARGET:?}"))
        .replace("\"127.0.0.1:47701\"", &format!("{PLANT:?}"));
    assert!(text.contains(TARGET) && text.contains(PLANT));
    std::fs::write(&p, text).expect("write launch file");
    p
}

/// `rths target <launch> --once` on the lab host, with `extra` options;
/// its record in `dir/target.csv`.
fn target(hosts: &Hosts, launch: &Path, dir: &Path, extra: &[&str]) -> Child {
    let child = Command::new("ip")
        .args(["netns", "exec", &hosts.b])
        .arg(rths_bin())
        .args(["target", launch.to_str().unwrap(), "--once", "--record"])
        .arg(dir.join("target.csv"))
        .args(["--duration", "60"])
        .args(extra)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rths target");
    // It binds its socket before it reads anything.
    std::thread::sleep(Duration::from_millis(300));
    child
}

/// `rths launch <launch>` on the plant's host.
fn launch(hosts: &Hosts, launch: &Path, dir: &Path, extra: &[&str]) -> Output {
    Command::new("ip")
        .args(["netns", "exec", &hosts.a])
        .arg(rths_bin())
        .args(["launch", launch.to_str().unwrap(), "--run", "lab", "--out"])
        .arg(dir.join("out"))
        .args(extra)
        .current_dir(root())
        .output()
        .expect("rths launch")
}

/// The target's output once it exited (it exits when the run is over).
fn finished(mut t: Child) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    while t.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = t.kill();
    let o = t.wait_with_output().expect("target output");
    String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr)
}

/// The commands the target recorded: (wall s, seq, damper command, enable).
fn record(dir: &Path) -> Vec<(f64, u64, f64, bool)> {
    let text = std::fs::read_to_string(dir.join("target.csv")).expect("target record");
    text.lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<&str>>())
        .filter(|v| v[1] == "command")
        .map(|v| {
            (
                v[0].parse().expect("wall_s"),
                v[2].parse().expect("seq"),
                v[7].parse().expect("damper_command"),
                v[8] == "1",
            )
        })
        .collect()
}

/// The plant backend's count `name` in the summary.
fn count(s: &RunSummary, name: &str) -> u64 {
    s.nodes["plant"].backend.get(name).copied().unwrap_or(0)
}

/// The shipped RTHS model at `rate_hz`, written to `dir`.
fn model_at(dir: &Path, rate_hz: f64) -> PathBuf {
    let rate = format!("rate_hz = {rate_hz:.1}");
    model_variant(
        dir,
        &format!("rths-sa-{rate_hz:.0}hz.toml"),
        &[("rate_hz = 5000.0", rate.as_str())],
    )
}

/// Lockstep against the stepped emulator, with the target's `faults`;
/// returns the summary after checking the run equals the in-process one.
fn lockstep(tag: u32, name: &str, faults: &[&str]) -> RunSummary {
    let _host = beside_others();
    let hosts = Hosts::new(tag);
    let dir = tmp(name);
    let model = root().join("configs/models/rths-sa.toml");
    let l = lab_launch(&dir, &model, &[("duration_s", "2.0")]);
    let mut extra = vec!["--stepped"];
    extra.extend_from_slice(faults);
    let t = target(&hosts, &l, &dir, &extra);
    let o = launch(&hosts, &l, &dir, &[]);
    let t_out = finished(t);
    println!("{}\n{t_out}", String::from_utf8_lossy(&o.stdout));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.join("out"));
    let rel = s.vs_in_process["max_relative"];
    assert!(rel <= 1e-9, "lockstep over UDP differs by {rel:e}");
    // Every command answered, and the target saw each once.
    let cmds = record(&dir);
    assert_eq!(cmds.len() as u64, count(&s, "sent"), "{t_out}");
    assert!(count(&s, "received") >= 10_001);
    // The run ended with the safe state: the last command disables it.
    assert!(!cmds.last().expect("commands").3);
    s
}

#[test]
fn lockstep_over_udp_equals_the_simulated_plant() {
    let s = lockstep(60, "lab-lockstep", &[]);
    for c in [
        "wrong_source",
        "wrong_length",
        "garbage",
        "out_of_order",
        "missing",
    ] {
        assert_eq!(count(&s, c), 0, "{c}");
    }
}

#[test]
fn garbage_wrong_lengths_and_stale_repeats_are_counted_and_change_nothing() {
    let s = lockstep(
        61,
        "lab-garbage",
        &[
            "--garbage-every",
            "50",
            "--wrong-length-every",
            "70",
            "--stale-every",
            "90",
        ],
    );
    // One of each about every 50, 70, 90 measurements of ~10 600.
    assert!(count(&s, "garbage") > 150, "{:?}", s.nodes["plant"].backend);
    assert!(count(&s, "wrong_length") > 100);
    assert!(count(&s, "out_of_order") + count(&s, "duplicate") > 80);
}

#[test]
fn realtime_at_1_khz_against_the_free_running_target_completes_with_counts() {
    let _host = realtime_alone();
    let hosts = Hosts::new(62);
    let dir = tmp("lab-realtime");
    let l = lab_launch(&dir, &model_at(&dir, 1000.0), &[("duration_s", "10.0")]);
    // 2 % of the target's measurements lost on the way.
    let t = target(&hosts, &l, &dir, &["--drop", "0.02"]);
    let o = launch(&hosts, &l, &dir, &["--mode", "realtime"]);
    let t_out = finished(t);
    println!("{}\n{t_out}", String::from_utf8_lossy(&o.stdout));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.join("out"));
    assert_eq!(s.nodes["plant"].counters.steps, 10_001);
    // About 200 of ~10 000 lost: counted from the gaps in the target's clock.
    let missing = count(&s, "missing");
    assert!((100..400).contains(&missing), "{missing} missing");
    let b = &s.nodes["plant"].backend;
    println!("plant backend: {b:?}");
    // The target ran at its own clock: about one measurement a step, each
    // new one taken, the steps without one held and counted.
    assert!(count(&s, "received") > 9_000, "{b:?}");
    assert!(count(&s, "sent") > 10_001, "{b:?}");
    for c in [
        "held",
        "late",
        "missing",
        "duplicate",
        "out_of_order",
        "wrong_length",
    ] {
        assert!(b.contains_key(c), "{c} missing: {b:?}");
    }
    assert!(t_out.contains("1 run(s)"), "{t_out}");
}

#[test]
fn a_frozen_target_aborts_the_run_within_its_timeout_after_the_safe_state_is_sent() {
    let _host = realtime_alone();
    let hosts = Hosts::new(63);
    let dir = tmp("lab-frozen");
    let l = lab_launch(&dir, &model_at(&dir, 1000.0), &[("duration_s", "10.0")]);
    let t = target(
        &hosts,
        &l,
        &dir,
        &["--freeze-at", "2", "--freeze-for", "1.5"],
    );
    let o = launch(&hosts, &l, &dir, &["--mode", "realtime"]);
    let t_out = finished(t);
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}\n{t_out}");
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("is silent"), "{err}");
    let s = summary(&dir.join("out"));
    // The plant stopped about 2 s into the run, its safe state begun within
    // target_timeout_ms (100) + 50 ms of the target's last measurement.
    let steps = s.nodes["plant"].counters.steps;
    assert!((1_500..3_500).contains(&steps), "{steps} steps");
    let silent = count(&s, "silent_before_safe_state_ms");
    assert!((100..=150).contains(&silent), "{silent} ms");
    // The target, back from its freeze, read the safe state: the damper
    // off and, last, the servo disabled.
    let cmds = record(&dir);
    let after: Vec<_> = cmds.iter().filter(|c| c.0 > 2.0).collect();
    assert!(
        after.iter().any(|c| c.2 == 0.0 && c.3),
        "no return to zero received"
    );
    assert!(!cmds.last().expect("commands").3, "not disabled");
    assert!(t_out.contains("frozen 1 time(s)"), "{t_out}");
}

#[test]
fn a_target_restart_mid_run_is_detected_and_aborts_cleanly() {
    let _host = realtime_alone();
    let hosts = Hosts::new(64);
    let dir = tmp("lab-restart");
    let l = lab_launch(&dir, &model_at(&dir, 1000.0), &[("duration_s", "10.0")]);
    let t = target(&hosts, &l, &dir, &["--restart-at", "2"]);
    let o = launch(&hosts, &l, &dir, &["--mode", "realtime"]);
    let t_out = finished(t);
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}\n{t_out}");
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("the target restarted"), "{err}");
    let s = summary(&dir.join("out"));
    assert!(s.log_complete);
    assert!(
        s.nodes["plant"].detail.contains("returned to 0"),
        "{}",
        s.nodes["plant"].detail
    );
    assert!(t_out.contains("restarted 1 time(s)"), "{t_out}");
}
