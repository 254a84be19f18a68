//! Distributed-graph benchmark, written to stdout for BENCHMARKS.md:
//! the floors (a raw UDP loopback ping-pong, Zenoh ping-pong, one paced
//! thread, the host's vCPU stalls, a paced loop on every vCPU beside the
//! host's steal), lockstep steps/s at 5 kHz, and realtime
//! runs at 5 kHz with deadline misses, per-hop latency and where the misses
//! fall against the host's stalls.
//!
//! Run: `cargo bench -p rths-tests --bench graph` (builds the release `rths`).
//! `RTHS_BENCH_REALTIME_S` sets the realtime run length (default 60 s; the
//! interleaved rounds of the per-site FIFO variants run half of it);
//! `RTHS_BENCH_FLOORS_ONLY` stops after the floors. Each run is one shipped
//! launch file: one process per node, or one per site.

use std::{
    process::Command,
    time::{Duration, Instant},
};

use rths_messages::Mode;
use rths_node_runtime::session::{self, NODE_ZENOH_RUNTIME};
use rths_tests::*;
use zenoh::Wait;

/// Zenoh ping-pong between this process and a child (`RTHS_BENCH_PONG`), over
/// TCP loopback with the nodes' own session configuration. `Receive::Thread`
/// is a FIFO channel read by a thread (the blocking receive path);
/// `Receive::Callback` answers inside Zenoh's receive callback on both sides,
/// as a node does whose step runs when its inputs arrive.
fn zenoh_floor(round_trips: usize, receive: Receive) -> (f64, f64) {
    let (pa, pb) = (free_port(), free_port());
    let (ea, eb) = (format!("tcp/127.0.0.1:{pa}"), format!("tcp/127.0.0.1:{pb}"));
    let mut child = Command::new(std::env::current_exe().expect("exe"))
        .env("RTHS_BENCH_PONG", format!("{eb} {ea} {receive:?}"))
        .env("ZENOH_RUNTIME", NODE_ZENOH_RUNTIME)
        .spawn()
        .expect("pong");
    let s = session::open(&[ea], &[eb], None, Mode::Lockstep).expect("session");
    let ping = std::sync::Arc::new(
        s.declare_publisher("bench/ping")
            .express(true)
            .wait()
            .expect("pub"),
    );
    let warmup = 1000;
    let total = round_trips + warmup;
    let mut rtt = match receive {
        Receive::Thread => {
            let pong = s.declare_subscriber("bench/pong").wait().expect("sub");
            std::thread::sleep(Duration::from_millis(500));
            let mut rtt = Vec::with_capacity(total);
            for i in 0..total {
                let t = Instant::now();
                ping.put((i as u64).to_le_bytes().to_vec())
                    .wait()
                    .expect("put");
                pong.recv().expect("pong");
                rtt.push(t.elapsed().as_nanos() as f64);
            }
            rtt
        }
        Receive::Callback => {
            let (done_tx, done_rx) = std::sync::mpsc::channel();
            let state = std::sync::Mutex::new((Instant::now(), Vec::with_capacity(total)));
            let p = ping.clone();
            let _pong = s
                .declare_subscriber("bench/pong")
                .callback(move |_| {
                    let mut st = state.lock().expect("state");
                    let el = st.0.elapsed().as_nanos() as f64;
                    st.1.push(el);
                    if st.1.len() == total {
                        let _ = done_tx.send(std::mem::take(&mut st.1));
                        return;
                    }
                    st.0 = Instant::now();
                    p.put(vec![1u8; 8]).wait().expect("put");
                })
                .wait()
                .expect("sub");
            std::thread::sleep(Duration::from_millis(500));
            ping.put(vec![1u8; 8]).wait().expect("put");
            done_rx.recv().expect("round trips")
        }
    };
    ping.put(Vec::<u8>::new()).wait().expect("put");
    let _ = child.wait();
    let mut rtt = rtt.split_off(warmup);
    rtt.sort_by(f64::total_cmp);
    (rtt[rtt.len() / 2] / 1e3, rtt[rtt.len() * 99 / 100] / 1e3)
}

#[derive(Debug, Clone, Copy)]
enum Receive {
    Thread,
    Callback,
}

/// The child of [`zenoh_floor`]: echoes every ping until an empty one.
fn pong(args: &str) {
    let a: Vec<&str> = args.split(' ').collect();
    let s = session::open(
        &[a[0].to_string()],
        &[a[1].to_string()],
        None,
        Mode::Lockstep,
    )
    .expect("session");
    let p = s
        .declare_publisher("bench/pong")
        .express(true)
        .wait()
        .expect("pub");
    if a.get(2) == Some(&"Callback") {
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let _sub = s
            .declare_subscriber("bench/ping")
            .callback(move |smp| {
                if smp.payload().is_empty() {
                    let _ = done_tx.send(());
                } else {
                    p.put(smp.payload().clone()).wait().expect("put");
                }
            })
            .wait()
            .expect("sub");
        let _ = done_rx.recv();
        return;
    }
    let sub = s.declare_subscriber("bench/ping").wait().expect("sub");
    while let Ok(smp) = sub.recv() {
        if smp.payload().is_empty() {
            break;
        }
        p.put(smp.payload().clone()).wait().expect("put");
    }
}

/// A loop paced by the nodes' own [`Pacer`] at 5 kHz for `seconds` on this
/// thread, busy for `work` each step, at normal priority (spinning the last
/// 50 µs before a tick) or SCHED_FIFO 50 (no spinning, as the nodes under
/// `realtime_priority`), pinned to `cpu` if given. Returns (ticks, ticks
/// whose step ended more than one period late, wake-up lateness p50, p99,
/// max [µs]).
fn paced_loop(
    seconds: f64,
    fifo: bool,
    cpu: Option<usize>,
    work: Duration,
) -> (u64, u64, f64, f64, f64) {
    if let Some(cpu) = cpu {
        let _ = rths_host::sched::pin(Some(cpu));
    }
    let spin = if fifo {
        rths_host::sched::set_fifo(50).expect("SCHED_FIFO");
        Duration::ZERO
    } else {
        Duration::from_micros(50)
    };
    let rate_hz = 5000.0;
    let steps = (seconds * rate_hz) as u64;
    let start = rths_node_runtime::Start {
        steps,
        rate_hz,
        mode: rths_messages::Mode::Realtime,
        t0_wall_ns: rths_node_runtime::wall_ns() + 10_000_000,
        params: rths_messages::RunParams {
            max_age_steps: 2,
            ground_window: 64,
            lead_loop_delay: false,
        },
    };
    let pacer = rths_node_runtime::Pacer::new(start.ticks(), spin);
    let mut late = Vec::with_capacity(steps as usize);
    let mut misses = 0;
    for k in 0..steps {
        pacer.wait(k);
        let woke = Instant::now();
        late.push(rths_node_runtime::wall_ns().saturating_sub(pacer.ticks().due(k)) as f64 / 1e3);
        while woke.elapsed() < work {
            std::hint::spin_loop();
        }
        misses += u64::from(pacer.ticks().past_deadline(k, rths_node_runtime::wall_ns()));
    }
    late.sort_by(f64::total_cmp);
    let q = |f: f64| late[((late.len() - 1) as f64 * f) as usize];
    (steps, misses, q(0.5), q(0.99), q(1.0))
}

/// The pacing floor: one paced thread with no work and nothing else of the
/// project running.
fn tick_floor(seconds: f64, fifo: bool) -> (u64, u64, f64, f64, f64) {
    std::thread::spawn(move || paced_loop(seconds, fifo, None, Duration::ZERO))
        .join()
        .expect("tick floor")
}

/// The floor under the shipped layout: one SCHED_FIFO 50 loop pinned to each
/// vCPU at once (as each site's loop is), busy `work` each step, and the
/// host's steal on each vCPU meanwhile. Prints each vCPU's misses, then the
/// ticks each vCPU's steal covered.
fn vcpu_loop_floor(seconds: f64, work: Duration) {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let before = rths_host::steal::read();
    let loops: Vec<_> = (0..cpus)
        .map(|cpu| std::thread::spawn(move || paced_loop(seconds, true, Some(cpu), work)))
        .collect();
    let results: Vec<_> = loops
        .into_iter()
        .map(|t| t.join().expect("vCPU loop floor"))
        .collect();
    let steal = before
        .zip(rths_host::steal::read())
        .map(|(b, a)| rths_host::steal::since(&b, &a));
    for (cpu, (n, m, p50, p99, max)) in results.iter().enumerate() {
        println!(
            "loop floor, vCPU {cpu}, one SCHED_FIFO 50 loop pinned to each vCPU at 5 kHz for {seconds} s, {} µs of work a step: {m} of {n} ticks missed ({:.3} %); wake-up lateness p50 {p50:.1} µs, p99 {p99:.1} µs, max {max:.1} µs",
            work.as_micros(),
            100.0 * *m as f64 / *n as f64,
        );
    }
    if let (Some(s), Some((n, ..))) = (steal, results.first()) {
        println!(
            "loop floor, {} µs of work a step, meanwhile: {}",
            work.as_micros(),
            rths_host::steal::describe(&s, 5000.0, *n)
        );
    }
}

/// The host's floor: one SCHED_FIFO 50 thread pinned to each vCPU reads the
/// clock in a tight loop, 400 ms of every 500 ms (below the kernel's RT
/// throttling), until `seconds` of busy time. No guest thread of normal
/// priority can preempt it, so a gap of more than 300 µs between two reads is
/// a stall of the vCPU itself (the hypervisor held it, or an interrupt ran
/// that long): a loop node whose timer sat on that vCPU woke that late.
/// Returns the stalls of each vCPU as (start [wall ns], length [ns]).
fn stall_floor(seconds: f64) -> Vec<Vec<(u64, u64)>> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads: Vec<_> = (0..cpus)
        .map(|cpu| {
            std::thread::spawn(move || {
                let _ = rths_host::sched::pin(Some(cpu));
                rths_host::sched::set_fifo(50).expect("SCHED_FIFO");
                let mut stalls = Vec::new();
                for _ in 0..(seconds / 0.4).ceil() as u32 {
                    let mut last = rths_node_runtime::wall_ns();
                    let end = last + 400_000_000;
                    while last < end {
                        let now = rths_node_runtime::wall_ns();
                        if now - last > 300_000 {
                            stalls.push((last, now - last));
                        }
                        last = now;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                stalls
            })
        })
        .collect();
    threads
        .into_iter()
        .map(|t| t.join().expect("stall floor"))
        .collect()
}

/// The phase [ms] of a 100 ms wall-clock grid that holds the most of the
/// instants `starts` [wall ns] within ±1 ms, and how many it holds: a
/// periodic source outside the guest shows as most instants on one phase.
fn grid_phase(starts: impl Iterator<Item = u64>) -> (usize, u32) {
    let mut phase = [0u32; 100];
    for start in starts {
        phase[((start / 1_000_000) % 100) as usize] += 1;
    }
    (0..100)
        .map(|p| (p, phase[p] + phase[(p + 1) % 100] + phase[(p + 99) % 100]))
        .max_by_key(|&(_, n)| n)
        .unwrap_or((0, 0))
}

/// Prints [`stall_floor`]: per vCPU the stalls per second, their sizes and
/// the 5 kHz ticks they cover (the misses a node on that vCPU cannot avoid),
/// how many hit every vCPU at once, and how many fall on one phase of a
/// 100 ms wall-clock grid. Returns that phase [ms] over all vCPUs.
fn print_stall_floor(seconds: f64) -> usize {
    let per_cpu = stall_floor(seconds);
    let period_ns = 200_000;
    for (cpu, stalls) in per_cpu.iter().enumerate() {
        let mut len: Vec<u64> = stalls.iter().map(|s| s.1).collect();
        len.sort_unstable();
        let ticks: u64 = len.iter().map(|l| l.div_ceil(period_ns)).sum();
        let total: u64 = len.iter().sum();
        let (phase, on_grid) = grid_phase(stalls.iter().map(|s| s.0));
        let others: Vec<&Vec<(u64, u64)>> = per_cpu
            .iter()
            .enumerate()
            .filter(|(c, _)| *c != cpu)
            .map(|(_, s)| s)
            .collect();
        let together = stalls
            .iter()
            .filter(|(a, la)| {
                others
                    .iter()
                    .all(|o| o.iter().any(|(b, lb)| *b < a + la && *a < b + lb))
            })
            .count();
        println!(
            "host stall floor, vCPU {cpu}, FIFO busy for {seconds} s: {} stalls > 0.3 ms ({:.1}/s), length p50 {:.2} ms, max {:.2} ms, {:.3} % of the time; {together} on every vCPU at once; {on_grid} within ±1 ms of phase {phase} ms of a 100 ms grid; they cover {ticks} ticks at 5 kHz = {:.3} % of a 5 kHz node's deadlines",
            len.len(),
            len.len() as f64 / seconds,
            len.get(len.len() / 2).map_or(0.0, |l| *l as f64 / 1e6),
            len.last().map_or(0.0, |l| *l as f64 / 1e6),
            100.0 * total as f64 / (seconds * 1e9),
            100.0 * ticks as f64 / (seconds * 5000.0)
        );
    }
    grid_phase(per_cpu.iter().flatten().map(|s| s.0)).0
}

/// The due times [wall ns] of the ticks at which the ground-motion player's
/// deadline misses begin in the realtime run logged in `out` (a sample
/// published more than one period after its tick, after one on time). The
/// player has no inputs, so its lateness is the pacing's alone.
fn miss_bursts(out: &std::path::Path) -> Vec<u64> {
    let mcap = mcap_file(out);
    let ticks = rths_recording::runlog::analysis::realtime_ticks(&run_log(&mcap))
        .expect("a realtime Start in the log");
    let mut late_before = false;
    let mut bursts = Vec::new();
    for m in logged(&mcap, "ground/accel") {
        let (k, wall) = (
            m["k"].as_u64().unwrap_or(0),
            m["wall_ns"].as_u64().unwrap_or(0),
        );
        let late = ticks.past_deadline(k, wall);
        if late && !late_before {
            bursts.push(ticks.due(k));
        }
        late_before = late;
    }
    bursts
}

/// CPU time [s] of this process's waited-for children (the launcher and,
/// through it, every node): /proc/self/stat cutime + cstime, 100 ticks/s.
fn children_cpu_s() -> (f64, f64) {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = after
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    // Fields after the command: state is skipped by the parse, so cutime and
    // cstime (fields 16 and 17 of stat) are at 12 and 13 here.
    (
        f.get(12).copied().unwrap_or(0.0) / 100.0,
        f.get(13).copied().unwrap_or(0.0) / 100.0,
    )
}

/// One run of the shipped launch file `template` in `mode` for `seconds`,
/// with extra launch-file settings `extra`; prints its CPU and output.
fn launch(
    dir: &std::path::Path,
    template: &str,
    mode: &str,
    seconds: f64,
    extra: &[(&str, &str)],
) -> rths_recording::summary::RunSummary {
    let model = root().join("configs/models/rths-sa.toml");
    let (duration, mode_q) = (format!("{seconds:.1}"), format!("{mode:?}"));
    let mut settings = vec![("duration_s", duration.as_str()), ("mode", mode_q.as_str())];
    settings.extend_from_slice(extra);
    let l = launch_file_from(template, dir, &model, &settings);
    let bin = root().join("target/release/rths");
    let (u0, s0) = children_cpu_s();
    let o = Command::new(&bin)
        .args(["launch", l.to_str().expect("path")])
        .output()
        .expect("run rths");
    let (u1, s1) = children_cpu_s();
    let steps = (seconds * 5000.0).round() + 1.0;
    println!(
        "{mode}: CPU of the launcher and all nodes: user {:.2} s, system {:.2} s = {:.0} µs of CPU per step",
        u1 - u0,
        s1 - s0,
        1e6 * (u1 - u0 + s1 - s0) / steps
    );
    println!("{}", String::from_utf8_lossy(&o.stdout));
    // A realtime run that falls behind can trip an interlock (exit 3): that
    // is a result to report, not a benchmark failure.
    assert!(
        matches!(o.status.code(), Some(0 | 3)),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    if !o.status.success() {
        println!("{mode} run aborted: {}", String::from_utf8_lossy(&o.stderr));
    }
    summary(&dir.join("out"))
}

fn main() {
    if let Ok(a) = std::env::var("RTHS_BENCH_PONG") {
        return pong(&a);
    }
    let (_, rt_s) = release_rths(60.0);

    let (p50, p99) = udp_floor(20_000);
    println!(
        "UDP loopback ping-pong (two threads, blocking sockets): RTT p50 {p50:.1} µs, p99 {p99:.1} µs"
    );

    for receive in [Receive::Thread, Receive::Callback] {
        let (zp50, zp99) = zenoh_floor(20_000, receive);
        println!(
            "Zenoh ping-pong, two processes over TCP loopback (the nodes' session), answered in a {receive:?}: RTT p50 {zp50:.1} µs, p99 {zp99:.1} µs"
        );
    }
    for fifo in [false, true] {
        let (n, m, p50, p99, max) = tick_floor(10.0, fifo);
        println!(
            "pacing floor, one thread at 5 kHz for 10 s ({}): {m} of {n} ticks missed ({:.3} %); wake-up lateness p50 {p50:.1} µs, p99 {p99:.1} µs, max {max:.1} µs",
            if fifo {
                "SCHED_FIFO 50, no spin"
            } else {
                "normal priority, 50 µs spin"
            },
            100.0 * m as f64 / n as f64
        );
    }
    let _ = print_stall_floor(10.0);
    // No work, the site loop's own (about 40 µs a tick), and the loop with its
    // process's receive thread (about 80 µs a tick on its vCPU).
    for work_us in [0, 40, 80] {
        vcpu_loop_floor(10.0, Duration::from_micros(work_us));
    }
    if std::env::var_os("RTHS_BENCH_FLOORS_ONLY").is_some() {
        return;
    }

    // Lockstep: one process per node, one per site (the sites over a Unix
    // socket, as shipped) and one per site over TCP loopback, interleaved
    // (this machine's speed drifts; only ratios within a round count).
    const PER_NODE: &str = "launch/all-simulated.toml";
    const PER_SITE: &str = "launch/all-simulated-by-site.toml";
    let dir = tmp("bench-variants");
    let shipped = std::fs::read_to_string(root().join(PER_SITE)).expect("launch file");
    let tcp_text = shipped
        .replace(
            "unixsock-stream//tmp/rths-by-site-numerical.sock",
            "tcp/127.0.0.1:47411",
        )
        .replace(
            "unixsock-stream//tmp/rths-by-site-physical.sock",
            "tcp/127.0.0.1:47412",
        );
    assert!(
        tcp_text.contains("tcp/127.0.0.1:47412"),
        "{PER_SITE} changed"
    );
    let variant = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write launch file");
        p.to_str().expect("path").to_string()
    };
    let over_tcp = variant("by-site-tcp.toml", &tcp_text);
    let layouts = [PER_NODE, PER_SITE, over_tcp.as_str()];
    let mut ratios = Vec::new();
    for round in 0..3 {
        let mut sps = [0.0; 3];
        for i in 0..3 {
            let j = (i + round) % 3;
            let s = launch(&tmp("bench-lockstep"), layouts[j], "lockstep", 10.0, &[]);
            sps[j] = s.steps_per_s;
            println!(
                "lockstep 10 s at 5 kHz, {}: {:.0} steps/s",
                layouts[j], sps[j]
            );
        }
        ratios.push((sps[1] / sps[0], sps[1] / sps[2]));
    }
    println!(
        "lockstep by round, one process per site / one per node, and the sites over a Unix socket / over TCP: {ratios:.2?}"
    );

    // Realtime: each deployment at normal priority and at SCHED_FIFO 50.
    for (template, extra) in [
        (PER_NODE, &[("realtime_priority", "0")][..]),
        (PER_NODE, &[("realtime_priority", "50")][..]),
        (PER_SITE, &[("realtime_priority", "0")][..]),
    ] {
        realtime(template, extra, rt_s);
    }
    // One process per site at FIFO 50 as shipped (Unix socket between the
    // sites, Zenoh's threads one below the loop's), over TCP loopback, and
    // the earlier layout (TCP, no CPUs, no tick order, one priority):
    // interleaved rounds of half the length, since
    // between two runs the host's stalls move the miss rate more than these
    // settings do.
    let unpinned: Vec<&str> = tcp_text
        .lines()
        .filter(|l| !l.starts_with("cpu ="))
        .collect();
    let unpinned = variant("by-site-tcp-unpinned.toml", &unpinned.join("\n"));
    let fifo = [("realtime_priority", "50")];
    let earlier = [
        ("realtime_priority", "50"),
        ("network_priority", "50"),
        ("ordered_ticks", "false"),
    ];
    let variants = [
        ("as shipped", PER_SITE, &fifo[..]),
        ("over TCP loopback", over_tcp.as_str(), &fifo[..]),
        (
            "TCP, not pinned, not ordered, one priority",
            unpinned.as_str(),
            &earlier[..],
        ),
    ];
    for round in 0..3 {
        let mut worst = Vec::new();
        for i in 0..variants.len() {
            let (label, template, extra) = variants[(i + round) % variants.len()];
            let (lo, hi) = realtime(template, extra, rt_s / 2.0);
            println!(
                "realtime round {round}, per site FIFO 50, {label}: deadline misses per node {lo:.3}–{hi:.3} %"
            );
            worst.push((label, hi));
        }
        println!("realtime round {round}, worst node's misses by variant: {worst:.3?}");
    }
    std::thread::sleep(Duration::from_millis(10));
}

/// One realtime run of `template` at 5 kHz for `seconds`, after the UDP and
/// host-stall floors; prints where ground-motion's misses fall and each
/// node's misses, and returns the lowest and highest node's [%].
fn realtime(template: &str, extra: &[(&str, &str)], seconds: f64) -> (f64, f64) {
    let (p50b, p99b) = udp_floor(20_000);
    println!(
        "UDP floor measured just before the next realtime run: RTT p50 {p50b:.1} µs, p99 {p99b:.1} µs"
    );
    let host_phase = print_stall_floor(5.0);
    let dir = tmp("bench-realtime");
    let s = launch(&dir, template, "realtime", seconds, extra);
    println!("realtime {template} {extra:?}: outcome {}", s.outcome);
    // An aborted run's log may end mid-chunk (`rths log recover` reads it);
    // its counters are still the summary's.
    if s.log_complete {
        let bursts = miss_bursts(&dir.join("out"));
        let (phase, on_grid) = grid_phase(bursts.iter().copied());
        println!(
            "realtime {template} {extra:?}: ground-motion's deadline misses begin {} times; {on_grid} of them within ±1 ms of phase {phase} ms of a 100 ms wall-clock grid (the host stalls just before: phase {host_phase} ms)",
            bursts.len()
        );
    } else {
        println!("realtime {template} {extra:?}: the log ends early; miss bursts not analysed");
    }
    let steps = s
        .nodes
        .get("numerical")
        .map_or(1.0, |n| n.counters.steps as f64)
        .max(1.0);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (node, v) in &s.nodes {
        let misses = v.counters.deadline_misses as f64;
        let pct = 100.0 * misses / steps;
        println!(
            "realtime {seconds} s at 5 kHz, {template} {extra:?}, {node}: deadline misses {misses} ({pct:.3} %)"
        );
        if node != "logger" {
            (lo, hi) = (lo.min(pct), hi.max(pct));
        }
    }
    (lo, hi)
}
