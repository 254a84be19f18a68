//! Helpers for the graph tests: locate the `rths` binary, write launch files
//! with free ports, run commands with a deadline, read a run's summary and
//! log through `rths_recording`.

pub mod docker;
pub mod probe;

use rths_recording::{
    runlog::{Message, RunLog},
    summary::RunSummary,
};
use std::{
    net::TcpListener,
    path::{Path, PathBuf},
    process::{Command, Output},
    sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard},
};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .expect("workspace root")
}

/// The `rths` binary cargo built beside this test (target/<profile>/rths).
pub fn rths_bin() -> PathBuf {
    bin("rths")
}

/// The workspace binary `name` cargo built beside this test.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let dir = exe.parent().and_then(Path::parent).expect("target dir");
    let bin = dir.join(name);
    assert!(
        bin.exists(),
        "{} not built: run the workspace tests (cargo test --workspace)",
        bin.display()
    );
    bin
}

/// For the benches: builds the release `rths` and returns its path, and
/// the realtime run length `RTHS_BENCH_REALTIME_S` asks for (else
/// `default_s`).
pub fn release_rths(default_s: f64) -> (PathBuf, f64) {
    let st = Command::new("cargo")
        .args(["build", "--release", "-p", "rths-cli", "--bin", "rths"])
        .current_dir(root())
        .status()
        .expect("cargo build");
    assert!(st.success(), "cargo build --release failed");
    let seconds = std::env::var("RTHS_BENCH_REALTIME_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_s);
    (root().join("target/release/rths"), seconds)
}

pub fn rths(args: &[&str]) -> Output {
    Command::new(rths_bin())
        .args(args)
        .current_dir(root())
        .output()
        .expect("run rths")
}

/// The host, shared by the tests of one binary, which cargo runs in
/// parallel (the binaries it runs one after another).
static HOST: RwLock<()> = RwLock::new(());

/// Held by a test that runs a realtime graph: it runs alone in its binary.
///
/// A realtime run is judged by its timing, and one at `realtime_priority`
/// holds both CPUs at SCHED_FIFO. Side by side, two such runs starve each
/// other's Zenoh threads (CI saw the interlock test stop on a 543 ms
/// overrun beside the overrun test's 50 kHz graph), and a lockstep run's
/// CPU shows up as the realtime run's misses.
pub fn realtime_alone() -> RwLockWriteGuard<'static, ()> {
    HOST.write().unwrap_or_else(PoisonError::into_inner)
}

/// Held by a test that runs a lockstep graph: such tests run side by side,
/// never beside a realtime one ([`realtime_alone`]).
pub fn beside_others() -> RwLockReadGuard<'static, ()> {
    HOST.read().unwrap_or_else(PoisonError::into_inner)
}

/// Runs `openssl args…` in `dir` (certificates for the TLS tests; `.ci/run`
/// installs it); panics with its stderr when it fails.
pub fn openssl(dir: &Path, args: &[&str]) {
    let o = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("openssl is needed: .ci/run installs it");
    assert!(
        o.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A fresh temporary folder for one test.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rths-it-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// A TCP port nobody listens on right now.
///
/// Taken below the kernel's ephemeral range (32768–60999 on Linux), so that
/// no process's outgoing connection grabs it between this call and the
/// node's bind (a port from `bind(0)` is an ephemeral one and can be), and
/// never the same twice in one test process.
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    const LOW: u32 = 20_000;
    const SPAN: u32 = 12_000;
    // Each test process starts at its own place in the range.
    let start = std::process::id() % SPAN;
    for _ in 0..SPAN {
        let port = (LOW + (start + NEXT.fetch_add(1, Ordering::Relaxed)) % SPAN) as u16;
        if TcpListener::bind(("127.0.0.1", port)).is_ok()
            && std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok()
        {
            return port;
        }
    }
    panic!("no free port in {LOW}..{}", LOW + SPAN)
}

/// `launch/all-simulated.toml` with fresh ports, absolute paths and `model`
/// (absolute path) in `dir`; extra top-level `key = value` lines replace the
/// file's own.
pub fn launch_file(dir: &Path, model: &Path, overrides: &[(&str, &str)]) -> PathBuf {
    launch_file_from("launch/all-simulated.toml", dir, model, overrides)
}

/// [`launch_file`] from the shipped launch file `template`: each TCP endpoint
/// gets a fresh port and each Unix socket a path in `dir`, the same for every
/// node that shares it (one process), so parallel runs never meet.
pub fn launch_file_from(
    template: &str,
    dir: &Path,
    model: &Path,
    overrides: &[(&str, &str)],
) -> PathBuf {
    let text = std::fs::read_to_string(root().join(template)).expect("launch file");
    let mut ports = std::collections::BTreeMap::new();
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        let line = if (key == "launcher" || key == "listen") && line.contains("tcp/127.0.0.1:") {
            let port = ports
                .entry(line.trim().to_string())
                .or_insert_with(free_port);
            format!("{key} = \"tcp/127.0.0.1:{port}\"")
        } else if key == "listen"
            && let Some((_, path)) = line.split_once("\"unixsock-stream/")
        {
            let file = Path::new(path.split('"').next().unwrap_or(path)).file_name();
            let socket = dir.join(file.expect("socket file name"));
            format!("{key} = \"unixsock-stream/{}\"", socket.display())
        } else if key == "shake_table" {
            let rel = line.split('"').nth(1).expect("shake_table path");
            let abs = root()
                .join(template)
                .parent()
                .expect("launch dir")
                .join(rel);
            format!("shake_table = {:?}", abs.display().to_string())
        } else if key == "model" {
            format!("model = {:?}", model.display().to_string())
        } else if key == "out_dir" {
            format!("out_dir = {:?}", dir.join("out").display().to_string())
        } else if let Some((_, v)) = overrides.iter().find(|(k, _)| *k == key) {
            format!("{key} = {v}")
        } else {
            line.to_string()
        };
        out.push_str(&line);
        out.push('\n');
    }
    for (k, v) in overrides {
        if !text
            .lines()
            .any(|l| l.split('=').next().unwrap_or("").trim() == *k)
        {
            out.insert_str(0, &format!("{k} = {v}\n"));
        }
    }
    let p = dir.join("launch.toml");
    std::fs::write(&p, out).expect("write launch file");
    p
}

/// `launch/all-simulated-by-site.toml` in realtime for `seconds` with the
/// model at `rate_hz`, at `realtime_priority = 40`, written to `dir`.
pub fn by_site_realtime(dir: &Path, rate_hz: f64, seconds: f64) -> PathBuf {
    let rate = format!("rate_hz = {rate_hz:.1}");
    let m = model_variant(
        dir,
        &format!("rths-sa-{rate_hz:.0}hz.toml"),
        &[("rate_hz = 5000.0", rate.as_str())],
    );
    by_site_realtime_of(dir, &m, seconds)
}

/// [`by_site_realtime`] with the model file `model`.
pub fn by_site_realtime_of(dir: &Path, model: &Path, seconds: f64) -> PathBuf {
    let duration = format!("{seconds:.1}");
    launch_file_from(
        "launch/all-simulated-by-site.toml",
        dir,
        model,
        &[
            ("duration_s", duration.as_str()),
            ("mode", "\"realtime\""),
            ("realtime_priority", "40"),
        ],
    )
}

/// The run summary of the only run in `out`.
pub fn summary(out: &Path) -> RunSummary {
    let p = std::fs::read_dir(out)
        .expect("out dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with(".summary.json"))
        .unwrap_or_else(|| panic!("no summary in {}", out.display()));
    let text = std::fs::read_to_string(&p).expect("summary");
    RunSummary::from_json(&text, &p.display().to_string()).expect("a run summary")
}

/// The only `*.mcap` in `out`.
pub fn mcap_file(out: &Path) -> PathBuf {
    std::fs::read_dir(out)
        .expect("out dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap_or_else(|| panic!("no mcap in {}", out.display()))
}

/// Max |a − b| / peak|a| per column of two CSV tables with the same columns.
pub fn max_relative_difference(a: &Path, b: &Path) -> Vec<(String, f64)> {
    let read = |p: &Path| {
        let text = std::fs::read_to_string(p).expect("csv");
        rths_recording::table::read_csv(&text, &p.display().to_string()).expect("csv table")
    };
    let (ta, tb) = (read(a), read(b));
    assert_eq!(ta.names, tb.names);
    assert_eq!(ta.rows(), tb.rows(), "row counts differ");
    ta.names
        .iter()
        .zip(ta.columns.iter().zip(&tb.columns))
        .map(|(n, (ca, cb))| {
            let peak = ca.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let diff = ca
                .iter()
                .zip(cb)
                .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
            (n.clone(), if peak > 0.0 { diff / peak } else { diff })
        })
        .collect()
}

/// Starts `rths launch <launch> --run <run>` in the background, output piped.
pub fn spawn_launch(launch: &Path, run: &str) -> std::process::Child {
    Command::new(rths_bin())
        .args(["launch", &launch.display().to_string(), "--run", run])
        .current_dir(root())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start rths launch")
}

/// `configs/models/rths-sa.toml` with `(from, to)` text replacements, written
/// to `dir/name` with its structure reference made absolute.
pub fn model_variant(dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let structure = root().join("configs/structures/mck-eq-3.41.toml");
    let mut text = std::fs::read_to_string(root().join("configs/models/rths-sa.toml"))
        .expect("model file")
        .replace(
            "file = \"../structures/mck-eq-3.41.toml\"",
            &format!("file = {:?}", structure.display().to_string()),
        );
    for (from, to) in edits {
        assert!(text.contains(from), "model file has no {from:?}");
        text = text.replace(from, to);
    }
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write model variant");
    p
}

/// The run log at `mcap_path`, read as `rths log` reads it.
pub fn run_log(mcap_path: &Path) -> RunLog {
    let bytes = std::fs::read(mcap_path).expect("read mcap");
    rths_recording::runlog::read(&bytes, &mcap_path.display().to_string()).expect("a run log")
}

/// Every message of the channel whose topic ends with `suffix`, in log
/// order; the log must be complete.
pub fn logged(mcap_path: &Path, suffix: &str) -> Vec<Message> {
    let log = run_log(mcap_path);
    assert!(log.complete, "{}: {:?}", mcap_path.display(), log.problem);
    log.channels
        .into_iter()
        .filter(|(k, _)| k.ends_with(suffix))
        .flat_map(|(_, c)| c.messages)
        .collect()
}

/// The step indices `k` of logged messages.
pub fn steps(messages: &[Message]) -> Vec<u64> {
    messages
        .iter()
        .map(|m| m["k"].as_u64().expect("k"))
        .collect()
}

/// Whether `ks` is 0, 1, 2, … without a hole.
pub fn contiguous_from_zero(ks: &[u64]) -> bool {
    ks.iter().enumerate().all(|(i, k)| *k == i as u64)
}

/// The newest publisher wall clock [ns] among the logged samples of the
/// topic ending in `suffix`, and whether its steps run 0, 1, 2, … unbroken.
pub fn last_wall_ns(out: &Path, suffix: &str) -> (u64, bool) {
    let m = logged(&mcap_file(out), suffix);
    let last = m.iter().filter_map(|m| m["wall_ns"].as_u64()).max();
    (
        last.expect("samples logged"),
        contiguous_from_zero(&steps(&m)),
    )
}

/// Two hosts for a test: network namespaces `a` (10.77.0.1) and `b`
/// (10.77.0.2) joined by a veth pair, removed on drop.
pub struct Hosts {
    pub a: String,
    pub b: String,
}

/// Runs `ip` (iproute2) with `args`; a failure fails the test.
pub fn ip(args: &[&str]) {
    let o = Command::new("ip")
        .args(args)
        .output()
        .expect("ip (iproute2) is needed: .ci/run installs it");
    assert!(
        o.status.success(),
        "ip {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

impl Hosts {
    /// `tag` keeps the namespaces of parallel tests apart.
    pub fn new(tag: u32) -> Self {
        let id = std::process::id() % 10_000 * 10 + tag;
        let (a, b) = (format!("rths-num-{id}"), format!("rths-phy-{id}"));
        let h = Hosts {
            a: a.clone(),
            b: b.clone(),
        };
        ip(&["netns", "add", &a]);
        ip(&["netns", "add", &b]);
        let (va, vb) = (format!("vn{id}"), format!("vp{id}"));
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
        ip(&["link", "set", &va, "netns", &a]);
        ip(&["link", "set", &vb, "netns", &b]);
        for (ns, dev, addr) in [(&a, &va, "10.77.0.1/24"), (&b, &vb, "10.77.0.2/24")] {
            ip(&["-n", ns, "addr", "add", addr, "dev", dev]);
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        h
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// UDP loopback ping-pong between two threads: the floor under any middleware.
/// Returns the round trip's p50 and p99 [µs].
pub fn udp_floor(round_trips: usize) -> (f64, f64) {
    use std::{net::UdpSocket, time::Instant};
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
