//! The compose deployment of `docker/compose.yaml`: the numerical site, the
//! physical site and the lab's target emulator as three containers, the
//! sites on a "wan" network with mutual TLS, the physical site and the
//! target on a "lab" network. Lockstep equals the in-process run; a killed
//! or partitioned physical site aborts the run cleanly and names it; the
//! target's own watchdog returns the actuator to zero when the physical
//! site dies; a stranger on the wan gets nothing and changes nothing. The
//! WAN coupling (docker/wan.toml) in realtime: a cut of the wan leaves each
//! site safe within its input timeout. The containers run as the invoking
//! user, own what they write, and get SCHED_FIFO for realtime_priority.
//!
//! Each test has its own compose project, subnets and folders (tag below)
//! and takes everything down when it ends, failed or not. They need a
//! running Docker engine and fail, saying so, without one.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rths_recording::summary::RunSummary;
use rths_tests::{docker::*, *};

/// Two cores: one deployment at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// This test's turn, once the images are built.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    let turn = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    images(std::path::Path::new(env!("CARGO_BIN_EXE_rths-rogue")));
    turn
}

/// The run went through completely and equals the in-process run of its
/// model to 1e-9.
fn assert_complete_and_equal(s: &RunSummary, steps: u64) {
    assert_eq!(s.outcome, "completed", "{s:?}");
    assert_eq!(s.steps, steps);
    assert_eq!(s.nodes["plant"].counters.steps, steps);
    for (k, v) in &s.topics {
        if v.gaps.is_some() {
            assert_eq!(v.gaps, Some(0), "{k}");
        }
    }
    let rel = s.vs_in_process["max_relative"];
    assert!(rel <= 1e-9, "the containers' run differs by {rel:e}");
}

/// The numerical site's log has every step from 0 to where the fault
/// stopped it, and the log file is complete.
fn assert_log_contiguous(d: &Deployment) -> usize {
    let responses = logged(&mcap_file(&d.out()), "numerical/response");
    assert!(!responses.is_empty(), "nothing logged");
    assert!(
        contiguous_from_zero(&steps(&responses)),
        "the log has holes before the fault"
    );
    responses.len()
}

/// The wall clock [s since the epoch].
fn wall_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A JSON value's first number under `key`, at any depth.
fn find(v: &serde_json::Value, key: &str) -> Option<f64> {
    match v {
        serde_json::Value::Object(m) => m
            .get(key)
            .and_then(serde_json::Value::as_f64)
            .or_else(|| m.values().find_map(|x| find(x, key))),
        serde_json::Value::Array(a) => a.iter().find_map(|x| find(x, key)),
        _ => None,
    }
}

/// How long after `fault_wall_s` the coordinator stopped the run: the run
/// began at the start's `t0_wall_ns` (the logged control message) less
/// the 0.5 s lead the launcher gives, plus its three sends (~0.1 s), and
/// the summary's `elapsed_s` runs from there to the fault's detection.
fn detected_after(d: &Deployment, s: &RunSummary, fault_wall_s: f64) -> f64 {
    let control = logged(&mcap_file(&d.out()), "control");
    let t0 = control
        .iter()
        .find_map(|m| find(&serde_json::Value::Object(m.clone()), "t0_wall_ns"))
        .expect("the start in the log")
        * 1e-9;
    t0 - 0.5 + 0.09 + s.elapsed_s - fault_wall_s
}

/// Every container exits 0 within `secs`.
fn assert_all_exit_zero(d: &Deployment, secs: u64) {
    for service in ["numerical", "physical", "target"] {
        assert_eq!(
            d.wait_exit(service, Duration::from_secs(secs)),
            Some(0),
            "{service}: {}",
            d.logs(service)
        );
    }
}

/// After a fault at `wall` (`since` on this clock) on the physical site:
/// the numerical site exits 3 naming the lost site, its launcher stopped
/// the run within the watchdog (half of input_timeout_s, 5 s), and the
/// log is contiguous; returns the steps logged.
fn assert_clean_abort(d: &Deployment, wall: f64, since: Instant, what: &str) -> usize {
    let code = d.wait_exit("numerical", Duration::from_secs(30));
    let exited = since.elapsed().as_secs_f64();
    let logs = d.logs("numerical");
    assert_eq!(code, Some(3), "{logs}");
    assert!(logs.contains("site physical lost"), "{logs}");
    let s = summary(&d.out());
    assert!(s.outcome.starts_with("aborted"), "{}", s.outcome);
    let after = detected_after(d, &s, wall);
    println!(
        "{logs}\nthe fault stopped the run {after:.2} s after the {what}; exit after {exited:.1} s"
    );
    assert!(
        (2.0..5.0).contains(&after),
        "detected {after:.2} s after the {what}"
    );
    let logged = assert_log_contiguous(d);
    assert!(
        logged > 100 && (logged as u64) < s.steps,
        "{logged} of {} steps logged",
        s.steps
    );
    logged
}

#[test]
fn the_compose_deployment_in_lockstep_equals_the_in_process_run() {
    let _one = serial();
    // 6 s: past the strong motion (2–5 s) the shake table is compared on.
    let d = Deployment::new(1, "lockstep", "lockstep", 6.0, None, &[]);
    let t = Instant::now();
    let o = d.up();
    let wall = t.elapsed().as_secs_f64();
    let out = text(&o);
    println!("{out}");
    assert_all_exit_zero(&d, 30);
    // The usual summary: the comparisons with the in-process run and the
    // virtual shake table.
    assert!(out.contains("in-process"), "{out}");
    let s = summary(&d.out());
    assert_complete_and_equal(&s, 30_001);
    assert!(s.vs_shake_table.is_some(), "no shake-table comparison");
    // The plant's samples crossed the wan and its commands the lab network:
    // the target answered every one.
    let b = &s.nodes["plant"].backend;
    assert!(b.get("received").copied().unwrap_or(0) >= 30_001, "{b:?}");
    assert!(
        d.logs("target").contains("1 run(s)"),
        "{}",
        d.logs("target")
    );
    // The target is not reachable from the numerical site: they share no
    // network.
    let nets = |c: &str| d.inspect(&d.container(c), "{{json .NetworkSettings.Networks}}");
    assert!(!nets("numerical").contains(&d.network("lab")));
    assert!(!nets("target").contains(&d.network("wan")));
    println!(
        "{} steps in {:.2} s of run ({:.0} steps/s), {wall:.1} s from up to down",
        s.steps, s.elapsed_s, s.steps_per_s
    );
}

#[test]
fn killing_the_physical_site_aborts_within_the_watchdog_and_names_it() {
    let _one = serial();
    let d = Deployment::new(2, "kill", "lockstep", 10.0, None, &[]);
    d.up_detached();
    d.wait_started(Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(1500));
    let (killed, wall) = (Instant::now(), wall_s());
    let o = d.docker(&["kill", &d.container("physical")]);
    assert!(o.status.success(), "{}", text(&o));
    assert_clean_abort(&d, wall, killed, "kill");
}

#[test]
fn a_partition_of_the_wan_aborts_cleanly_and_the_next_run_succeeds() {
    let _one = serial();
    let d = Deployment::new(3, "partition", "lockstep", 10.0, None, &[]);
    d.up_detached();
    d.wait_started(Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(1500));
    let (physical, wan) = (d.container("physical"), d.network("wan"));
    let ids = |d: &Deployment| {
        ["numerical", "physical", "target"].map(|s| d.inspect(&d.container(s), "{{.Id}}"))
    };
    let before = ids(&d);
    let (cut, wall) = (Instant::now(), wall_s());
    let o = d.docker(&["network", "disconnect", &wan, &physical]);
    assert!(o.status.success(), "{}", text(&o));
    let first = assert_clean_abort(&d, wall, cut, "cut");
    // The physical site, cut off, aborts on its own watchdog; the target
    // returns to zero and ends its run. (Disconnecting the wan takes the
    // container's wan address away, which its own processes also meet on:
    // its launcher may first miss its own nodes rather than the other
    // site's.)
    let physical_code = d.wait_exit("physical", Duration::from_secs(60));
    let plogs = d.logs("physical");
    assert_eq!(physical_code, Some(3), "{plogs}");
    assert!(
        plogs.contains("lost") || plogs.contains("is silent"),
        "{plogs}"
    );
    assert_eq!(d.wait_exit("target", Duration::from_secs(30)), Some(0));

    // Heal the partition: the same address on the same network.
    let ip = format!("{}.20", d.wan);
    let o = d.docker(&["network", "connect", "--ip", &ip, &wan, &physical]);
    assert!(o.status.success(), "{}", text(&o));
    // Each site container is one run's launcher and ended with its run, so
    // the next run starts the same containers again: no container is made
    // anew, the addresses, volumes and certificates stay.
    let o = d.up();
    println!("{}", text(&o));
    assert_eq!(ids(&d), before, "compose re-created containers");
    assert_all_exit_zero(&d, 30);
    let s = summary(&d.out());
    assert_complete_and_equal(&s, 50_001);
    println!("first run: {first} steps logged before the cut; second run complete");
}

/// Realtime at 1 kHz against the free-running emulator: the physical site is
/// killed, so the target's commands stop without a safe state. Its own
/// watchdog (200 ms) holds and returns the actuator to zero at the
/// model's return speed (5 mm/s), and its record shows when.
#[test]
fn the_targets_watchdog_returns_the_actuator_to_zero_when_the_physical_site_dies() {
    let _one = serial();
    let d = Deployment::new(4, "target-watchdog", "realtime", 10.0, Some(1000.0), &[]);
    d.up_detached();
    d.wait_started(Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(2500));
    let o = d.docker(&["kill", &d.container("physical")]);
    assert!(o.status.success(), "{}", text(&o));
    // --once: the target exits once its run is over (held, back at zero).
    let code = d.wait_exit("target", Duration::from_secs(30));
    let tlogs = d.logs("target");
    println!("{tlogs}");
    assert_eq!(code, Some(0), "{tlogs}");
    assert!(tlogs.contains("watchdog 1 time(s)"), "{tlogs}");
    assert_eq!(d.wait_exit("numerical", Duration::from_secs(30)), Some(3));

    let record = std::fs::read_to_string(d.out().join("target.csv")).expect("target record");
    let rows: Vec<Vec<&str>> = record
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let at = |event: &str| rows.iter().position(|r| r[1] == event);
    let (w, z) = (
        at("watchdog").expect("no watchdog row"),
        at("zero").expect("no zero row"),
    );
    assert!(z > w, "back at zero before the watchdog fired");
    let last_command = rows[..w]
        .iter()
        .rposition(|r| r[1] == "command")
        .expect("commands");
    let num = |r: usize, c: usize| -> f64 { rows[r][c].parse().expect("number") };
    // The last command was a running one: no safe state came.
    assert_eq!(rows[last_command][8], "1", "the plant disabled the target");
    assert!(rows[w + 1..].iter().all(|r| r[1] != "command"));
    let silent = num(w, 0) - num(last_command, 0);
    let x = num(w, 9);
    let back = num(z, 0) - num(w, 0);
    println!(
        "commands stopped; watchdog after {:.0} ms at x = {:.2} mm; back at zero {back:.3} s later",
        silent * 1e3,
        x * 1e3
    );
    assert!((0.2..0.3).contains(&silent), "watchdog after {silent} s");
    assert_eq!(num(z, 9), 0.0);
    // |x| at 5 mm/s, on the target's own 1 kHz clock.
    let expected = x.abs() / 0.005;
    assert!(
        (back - expected).abs() <= 0.05 + 0.1 * expected,
        "back at zero in {back:.3} s, expected {expected:.3} s"
    );
}

/// A container on the wan with a certificate from another CA (it trusts the
/// run's CA, which is public) tries both sites' endpoints for the whole
/// run, listening to every key and publishing forged commands beyond the
/// stroke limit. It never gets a link; the run completes and equals the
/// in-process run, and the plant took no sample but the run's.
#[test]
fn a_rogue_container_with_a_foreign_certificate_gets_nothing_and_changes_nothing() {
    let _one = serial();
    let d = Deployment::new(5, "rogue", "lockstep", 4.0, None, &[]);
    let foreign = d.dir.join("foreign");
    make_certs(&foreign, &[format!("{}.66", d.wan)], Some("rogue"));
    std::fs::copy(d.dir.join("certs/ca.pem"), foreign.join("run-ca.pem")).expect("ca");
    d.up_detached();
    let rogues: Vec<String> = [(".10", "47501"), (".20", "47503")]
        .iter()
        .enumerate()
        .map(|(i, (host, port))| {
            let name = format!("{}_rogue_{i}", d.project);
            d.adopt(&name);
            let ip = format!("{}.{}", d.wan, 66 + i);
            let endpoint = format!("tls/{}{host}:{port}", d.wan);
            let mount = format!("{}:/rogue:ro", foreign.display());
            let o = d.docker(&[
                "run",
                "-d",
                "--name",
                &name,
                "--network",
                &d.network("wan"),
                "--ip",
                &ip,
                "-v",
                &mount,
                &rogue_image(),
                &endpoint,
                &d.run,
                "15",
                "/rogue/run-ca.pem",
                "/rogue/rogue.pem",
                "/rogue/rogue.key",
            ]);
            assert!(o.status.success(), "{}", text(&o));
            name
        })
        .collect();
    assert_all_exit_zero(&d, 120);
    for r in &rogues {
        let code = d.docker(&["wait", r]);
        let said = text(&d.docker(&["logs", r]));
        println!("{r}: {said}");
        assert_eq!(
            String::from_utf8_lossy(&code.stdout).trim(),
            "4",
            "the rogue connected: {said}"
        );
        assert!(said.contains("never connected"), "{said}");
    }
    let s = summary(&d.out());
    assert_complete_and_equal(&s, 20_001);
    let p = &s.nodes["plant"].counters;
    assert!(p.received <= 2 * 20_001, "{p:?}");
    assert_eq!(p.rejected, 0, "{p:?}");
}

/// The image's tag, the compose files' default and `docker/build`'s agree
/// with the workspace version, so the README's two commands meet.
#[test]
fn the_compose_file_runs_the_image_docker_build_tags() {
    let tag = image();
    for file in ["docker/compose.yaml", "docker/three-site.yaml"] {
        let compose = std::fs::read_to_string(root().join(file)).expect("compose");
        assert!(
            compose.contains(&format!("${{RTHS_IMAGE:-{tag}}}")),
            "{file} does not default to {tag}"
        );
    }
}

/// `docker/three-site.yaml`: the numerical site and two labs, each lab's
/// plant facing its own target emulator on its own lab network. Lockstep
/// equals the in-process run of the same graph; each target answered its
/// plant's every command, and no lab reaches the other's target.
#[test]
fn three_sites_in_containers_in_lockstep_equal_the_in_process_run() {
    let _one = serial();
    let d = Deployment::three_site(6, "three-site", "lockstep", 4.0);
    let o = d.up();
    let out = text(&o);
    println!("{out}");
    for service in ["numerical", "lab1", "lab2", "target1", "target2"] {
        assert_eq!(
            d.wait_exit(service, Duration::from_secs(30)),
            Some(0),
            "{service}: {}",
            d.logs(service)
        );
    }
    let s = summary(&d.out());
    assert_eq!(s.outcome, "completed", "{s:?}");
    let steps = 20_001;
    assert_eq!(s.steps, steps);
    for (k, v) in &s.topics {
        if v.gaps.is_some() {
            assert_eq!(v.gaps, Some(0), "{k}");
        }
    }
    let rel = s.vs_in_process["max_relative"];
    assert!(rel <= 1e-12, "the containers' run differs by {rel:e}");
    for (plant, target) in [("plant-lab1", "target1"), ("plant-lab2", "target2")] {
        assert_eq!(s.nodes[plant].counters.steps, steps, "{plant}");
        let b = &s.nodes[plant].backend;
        assert!(
            b.get("received").copied().unwrap_or(0) >= steps,
            "{plant}: {b:?}"
        );
        assert!(d.logs(target).contains("1 run(s)"), "{}", d.logs(target));
    }
    let nets = |c: &str| d.inspect(&d.container(c), "{{json .NetworkSettings.Networks}}");
    assert!(!nets("lab1").contains(&d.network("lab2")));
    assert!(!nets("lab2").contains(&d.network("lab1")));
    assert!(!nets("numerical").contains(&d.network("lab1")));
    println!(
        "three sites in containers: {} steps in {:.2} s ({:.0} steps/s), max |difference| / peak {rel:e}",
        s.steps, s.elapsed_s, s.steps_per_s
    );
}

/// docker/wan.toml in realtime at 1 kHz against the free-running target: the
/// physical site's wan interface goes down at about 5 s (a pulled cable).
/// Each site stops by itself within its input timeout (1 s) + 50 ms of the
/// cut, exit 3: the physical site's plant in its safe state, which reached
/// the target over the lab network (its last command disables it), the
/// numerical site's loop stopped; each log complete and unbroken up to
/// there.
#[test]
fn a_cut_wan_leaves_each_container_site_safe_within_its_input_timeout() {
    let _one = serial();
    let d = Deployment::wan(7, "wan-cut", 10.0, 1000.0);
    d.up_detached();
    d.wait_started(Duration::from_secs(60));
    // The run starts 0.5 s after the launcher says so: cut at about 5 s.
    std::thread::sleep(Duration::from_millis(4500));
    d.cut("physical", "wan", &format!("{}.20", d.wan));
    let cut_ns = rths_node_runtime::wall_ns();
    for service in ["numerical", "physical"] {
        let code = d.wait_exit(service, Duration::from_secs(30));
        println!("{service}: {}", d.logs(service));
        assert_eq!(code, Some(3), "{service}");
    }
    assert_eq!(d.wait_exit("target", Duration::from_secs(30)), Some(0));
    let physical = d.out().join("physical");
    let (phys_end, phys_whole) = last_wall_ns(&physical, "actuator/command/1");
    let (num_end, num_whole) = last_wall_ns(&d.out(), "numerical/response");
    let after = |end: u64| (end as f64 - cut_ns as f64) * 1e-9;
    println!(
        "after the cut: the physical loop stopped at +{:.3} s, the numerical at +{:.3} s",
        after(phys_end),
        after(num_end)
    );
    for (site, end) in [("physical", phys_end), ("numerical", num_end)] {
        assert!(
            (0.0..=1.05).contains(&after(end)),
            "{site}: +{:.3} s",
            after(end)
        );
    }
    assert!(phys_whole && num_whole, "a log with a gap");
    let p = summary(&physical);
    assert!(p.log_complete, "the physical site's log");
    assert!(p.outcome.starts_with("aborted"), "{}", p.outcome);
    let plant = &p.nodes["plant"].detail;
    assert!(plant.contains("safe state"), "plant: {plant}");
    let s = summary(&d.out());
    assert!(s.log_complete, "the numerical site's log");
    assert!(s.outcome.starts_with("aborted"), "{}", s.outcome);
    // The plant's safe state reached the target: its last command disables.
    let record = std::fs::read_to_string(d.out().join("target.csv")).expect("target record");
    let last = record
        .lines()
        .rfind(|l| l.split(',').nth(1) == Some("command"))
        .expect("commands");
    assert_eq!(last.split(',').nth(8), Some("0"), "last command: {last}");
}

/// Realtime at 1 kHz with `realtime_priority = 50`: every process of both
/// sites runs as the user docker/build chose (never root), each site's
/// loop thread is SCHED_FIFO at 50 as the kernel sees it from the host,
/// nothing says it was refused, and every file in out/ is that user's.
#[test]
fn the_containers_run_as_the_invoking_user_and_their_loops_get_sched_fifo() {
    let _one = serial();
    let edit = ("spin_us = 50", "spin_us = 50\nrealtime_priority = 50");
    let mut d = Deployment::new(8, "rtprio", "realtime", 4.0, Some(1000.0), &[edit]);
    if realtime_budget() {
        d = d.with_env("RTHS_CPU_RT_RUNTIME", "300ms");
    }
    let (uid, gid) = d.user;
    assert_ne!(uid, 0, "docker/build chose root");
    d.up_detached();
    d.wait_started(Duration::from_secs(60));
    let mut fifo: std::collections::BTreeMap<&str, u32> = Default::default();
    let t = Instant::now();
    while fifo.len() < 2 && t.elapsed() < Duration::from_secs(3) {
        for service in ["numerical", "physical"] {
            for pid in process_tree(d.host_pid(service)) {
                // A process that has exited in between has no uid to check.
                if let Some(owner) = process_uid(pid) {
                    assert_eq!(owner, uid, "{service}: process {pid}");
                }
                if let Some(prio) = fifo_priority(pid) {
                    let top = fifo.entry(service).or_default();
                    *top = (*top).max(prio);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_all_exit_zero(&d, 60);
    println!("SCHED_FIFO priorities seen: {fifo:?}; every process uid {uid}");
    for service in ["numerical", "physical"] {
        assert_eq!(fifo.get(service), Some(&50), "{service}: {fifo:?}");
        let logs = d.logs(service);
        assert!(!logs.contains("SCHED_FIFO refused"), "{logs}");
        let user = d.inspect(&d.container(service), "{{.Config.User}}");
        assert_eq!(user, format!("{uid}:{gid}"));
    }
    let s = summary(&d.out());
    assert_eq!(s.outcome, "completed", "{s:?}");
    let mut files = vec![d.out()];
    let mut n = 0;
    while let Some(p) = files.pop() {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(&p).expect("metadata");
        assert_eq!((m.uid(), m.gid()), (uid, gid), "{}", p.display());
        if m.is_dir() {
            files.extend(
                std::fs::read_dir(&p)
                    .expect("dir")
                    .filter_map(|e| Some(e.ok()?.path())),
            );
        }
        n += 1;
    }
    println!("{n} files and folders in out/, all {uid}:{gid}");
}
