//! The HIT–Purdue split on two hosts: `launch/two-site.toml` with the
//! numerical site and the physical site in two network namespaces joined by a
//! veth pair (10.77.0.1 ↔ 10.77.0.2), so the sites talk only over that link.
//! Lockstep results must equal the in-process run; with `rths relay` between
//! the sites (delay, jitter, loss) lockstep still equals it or aborts cleanly,
//! and realtime counts the late and stale samples.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Output, Stdio},
};

use rths_messages::Mode;
use rths_recording::summary::RunSummary;
use rths_tests::*;

/// The tests share two cores: one two-site run at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// `launch/two-site.toml` written to `dir`: links over `proto`, the physical
/// site reaching the numerical one through a relay on its own loopback
/// (`via`), and the model made absolute.
/// `edits` are further (from, to) replacements.
fn two_site_variant(
    dir: &Path,
    proto: &str,
    via: bool,
    model: Option<&Path>,
    edits: &[(&str, &str)],
) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join("launch/two-site.toml"))
        .expect("two-site launch file")
        .replace("\"tcp/", &format!("\"{proto}/"));
    let model = model.map_or_else(
        || root().join("configs/models/rths-sa.toml"),
        Path::to_path_buf,
    );
    text = text.replace(
        "model = \"../configs/models/rths-sa.toml\"",
        &format!("model = {:?}", model.display().to_string()),
    );
    if via {
        text = text.replace(
            "launcher = \"tcp/10.77.0.2:47500\""
                .replace("tcp", proto)
                .as_str(),
            &format!("launcher = \"{proto}/10.77.0.2:47500\"\nvia = \"127.0.0.1\""),
        );
        assert!(
            text.contains("via = "),
            "no [sites.physical] launcher line to extend"
        );
    }
    for (from, to) in edits {
        assert!(text.contains(from), "two-site.toml has no {from:?}");
        text = text.replace(from, to);
    }
    let p = dir.join("two-site.toml");
    std::fs::write(&p, text).expect("write launch variant");
    p
}

/// Edits of `launch/two-site.toml` that give each site one process: the
/// nodes of a site listen on its first node's endpoint.
const ONE_PROCESS_PER_SITE: [(&str, &str); 4] = [
    ("tcp/10.77.0.1:47502\"", "tcp/10.77.0.1:47501\""),
    ("tcp/10.77.0.1:47504\"", "tcp/10.77.0.1:47501\""),
    ("tcp/10.77.0.1:47506\"", "tcp/10.77.0.1:47501\""),
    ("tcp/10.77.0.2:47505\"", "tcp/10.77.0.2:47503\""),
];

/// `rths launch <launch> --site <name>` inside namespace `ns`.
fn site(ns: &str, launch: &Path, name: &str, out: &Path, extra: &[&str]) -> Child {
    Command::new("ip")
        .args(["netns", "exec", ns])
        .arg(rths_bin())
        .args([
            "launch",
            launch.to_str().unwrap(),
            "--site",
            name,
            "--run",
            "twosite",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("ip netns exec")
}

/// Both sites' launchers, the physical one started first; returns
/// (numerical, physical) outputs.
fn run_sites(h: &Hosts, launch: &Path, dir: &Path, extra: &[&str]) -> (Output, Output) {
    let physical = site(&h.b, launch, "physical", &dir.join("physical"), extra);
    let numerical = site(&h.a, launch, "numerical", &dir.join("numerical"), extra);
    let on = numerical.wait_with_output().unwrap();
    let op = physical.wait_with_output().unwrap();
    println!("{}", String::from_utf8_lossy(&on.stdout));
    (on, op)
}

/// `rths relay` for the physical site, inside its namespace.
struct Relay(Child);

impl Relay {
    fn start(h: &Hosts, launch: &Path, impairment: &[&str]) -> Self {
        let c = Command::new("ip")
            .args(["netns", "exec", &h.b])
            .arg(rths_bin())
            .args(["relay", launch.to_str().unwrap(), "--site", "physical"])
            .args(impairment)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("rths relay");
        Relay(c)
    }

    /// Stops the relay; returns its output (the per-second counts).
    fn stop(mut self) -> String {
        let _ = self.0.kill();
        let o = self.0.wait_with_output().expect("relay output");
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    }

    /// The last "forwarded N dropped M reordered R retransmitted T" counts
    /// the relay printed.
    fn counts(text: &str) -> (u64, u64, u64, u64) {
        let line = text
            .lines()
            .rev()
            .find(|l| l.contains("forwarded"))
            .unwrap_or("");
        let n = |w: &str| {
            line.split_whitespace()
                .skip_while(|x| *x != w)
                .nth(1)
                .and_then(|v| v.parse().ok())
                .unwrap_or(0)
        };
        (
            n("forwarded"),
            n("dropped"),
            n("reordered"),
            n("retransmitted"),
        )
    }
}

/// Both sites' launchers succeeded.
fn assert_sites_ok(numerical: &Output, physical: &Output) {
    for (name, o) in [("numerical", numerical), ("physical", physical)] {
        assert!(
            o.status.success(),
            "{name} site: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

/// Every data topic complete and gap-free, and the run equal to the
/// in-process one.
fn assert_complete_and_equal(s: &RunSummary, steps: u64) {
    assert_eq!(s.steps, steps);
    for (k, v) in &s.topics {
        if v.gaps.is_some() {
            assert_eq!(v.samples as u64, steps, "{k}");
            assert_eq!(v.gaps, Some(0), "{k}");
        }
    }
    let rel = s.vs_in_process["max_relative"];
    assert!(
        rel <= 1e-9,
        "two-site run differs from the in-process run by {rel:e}"
    );
}

#[test]
fn two_site_lockstep_over_veth_equals_in_process() {
    let _host = beside_others();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(0);
    let dir = tmp("two-site");
    let launch = root().join("launch/two-site.toml");
    let (on, op) = run_sites(&hosts, &launch, &dir, &["--duration", "4"]);
    assert_sites_ok(&on, &op);
    let s = summary(&dir.join("numerical"));
    assert_complete_and_equal(&s, 20_001);
    // The plant really ran on the other host: its measurements crossed the veth.
    let plant = &s.nodes["plant"].counters;
    assert_eq!(plant.steps, 20_001);
}

/// TCP through a relay adding 1 ms ± 1 ms each way: every cross-site hop is
/// slow and jittery, but lockstep waits for step k, so the results are equal.
#[test]
fn lockstep_through_a_delaying_relay_equals_in_process() {
    let _host = beside_others();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(1);
    let dir = tmp("two-site-relay-tcp");
    let launch = two_site_variant(&dir, "tcp", true, None, &[]);
    let relay = Relay::start(&hosts, &launch, &["--delay-ms", "1", "--jitter-ms", "1"]);
    let (on, op) = run_sites(&hosts, &launch, &dir, &["--duration", "0.4"]);
    let text = relay.stop();
    assert_sites_ok(&on, &op);
    let s = summary(&dir.join("numerical"));
    assert_complete_and_equal(&s, 2_001);
    // Every cross-site sample went through the relay (≥ 3 crossings a step).
    let (forwarded, _, _, _) = Relay::counts(&text);
    assert!(
        forwarded >= 3 * 2_001,
        "relay forwarded only {forwarded}: {text}"
    );
    // Measured on the numerical side: plant → numerical crosses the relay.
    let lat = &s.nodes["numerical"].latency;
    let hop = lat
        .iter()
        .find(|l| l.topic == "plant/measurement/1")
        .unwrap();
    let p50 = hop.p50_ns as f64 * 1e-3;
    assert!(
        p50 >= 1000.0,
        "plant → numerical p50 {p50} µs through a 1–2 ms relay"
    );
}

/// UDP links through a relay dropping 1 % of the datagrams each way: Zenoh
/// does not retransmit over UDP, so a lockstep node sees a hole. The run must
/// then abort cleanly (exit 3, the loss named, the log contiguous up to the
/// fault); if no data sample happened to be lost it must equal the
/// in-process run. Never a silently wrong result.
#[test]
fn lockstep_over_lossy_udp_completes_equal_or_aborts_cleanly() {
    let _host = beside_others();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(2);
    let dir = tmp("two-site-relay-udp");
    let launch = two_site_variant(
        &dir,
        "udp",
        true,
        None,
        &[
            ("input_timeout_s = 5.0", "input_timeout_s = 2.0"),
            ("startup_timeout_s = 60.0", "startup_timeout_s = 20.0"),
        ],
    );
    let relay = Relay::start(&hosts, &launch, &["--loss", "0.01", "--seed", "3"]);
    let (on, op) = run_sites(&hosts, &launch, &dir, &["--duration", "2"]);
    let text = relay.stop();
    let (_, dropped, _, _) = Relay::counts(&text);
    println!("relay: {text}");
    let err = String::from_utf8_lossy(&on.stderr);
    let has_summary = std::fs::read_dir(dir.join("numerical")).is_ok_and(|d| {
        d.flatten()
            .any(|e| e.path().to_string_lossy().ends_with(".summary.json"))
    });
    match on.status.code() {
        Some(0) => {
            assert!(
                op.status.success(),
                "{}",
                String::from_utf8_lossy(&op.stderr)
            );
            assert_complete_and_equal(&summary(&dir.join("numerical")), 10_001);
        }
        // A lost declaration or start message: the run never got going (the
        // launcher names the nodes it did not hear from, or the nodes that
        // never started), and there is nothing to log.
        Some(3) if !has_summary => {
            assert!(
                ["not ready", "before start", "no progress"]
                    .iter()
                    .any(|w| err.contains(w)),
                "{err}"
            );
            assert_ne!(
                op.status.code(),
                Some(0),
                "the physical site must not report success"
            );
        }
        Some(3) => {
            let s = summary(&dir.join("numerical"));
            assert!(s.outcome.starts_with("aborted"), "{s:?}");
            assert!(
                err.contains("lost") || err.contains("silent") || err.contains("no "),
                "the abort must say what went missing: {err}"
            );
            let responses = logged(&mcap_file(&dir.join("numerical")), "numerical/response");
            assert!(
                contiguous_from_zero(&steps(&responses)),
                "log has holes before the fault"
            );
            assert_ne!(
                op.status.code(),
                Some(0),
                "the physical site must not report success"
            );
        }
        c => panic!("exit {c:?}, expected 0 or 3: {err}"),
    }
    assert!(dropped > 0, "the relay dropped nothing: {text}");
}

/// Realtime at 1 kHz over TCP through a relay with 2 ms + U(0, 2 ms) delay
/// each way and 0.2 % of the chunks lost and retransmitted 20 ms later: the
/// run keeps its wall-clock pace and reports the damage — inputs older than
/// `max_age_steps` counted stale when used and late when they arrive — while
/// TCP loses nothing, so the log has no gaps.
#[test]
fn realtime_through_a_delaying_lossy_relay_counts_late_and_stale_samples() {
    let _host = realtime_alone();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(3);
    let dir = tmp("two-site-relay-realtime");
    let model = model_variant(
        &dir,
        "rths-sa-1khz.toml",
        &[("rate_hz = 5000.0", "rate_hz = 1000.0")],
    );
    let launch = two_site_variant(&dir, "tcp", true, Some(&model), &[]);
    let relay = Relay::start(
        &hosts,
        &launch,
        &[
            "--delay-ms",
            "2",
            "--jitter-ms",
            "2",
            "--loss",
            "0.002",
            "--rto-ms",
            "20",
            "--seed",
            "5",
        ],
    );
    let (on, op) = run_sites(
        &hosts,
        &launch,
        &dir,
        &["--duration", "3", "--mode", "realtime"],
    );
    let text = relay.stop();
    let (forwarded, _, _, retransmitted) = Relay::counts(&text);
    println!("relay: forwarded {forwarded}, retransmitted {retransmitted}");
    assert_sites_ok(&on, &op);
    assert!(retransmitted > 0, "{text}");
    let s = summary(&dir.join("numerical"));
    assert_eq!(s.mode, Mode::Realtime);
    assert_eq!(s.steps, 3_001);
    // numerical ← plant/measurement and actuator ← numerical/desired cross
    // the relay: 2–4 ms is 2–4 steps at 1 kHz, beyond max_age_steps = 2.
    for node in ["numerical", "actuator"] {
        let c = &s.nodes[node].counters;
        println!("{node}: {c:?}");
        assert!(c.stale > 300, "{node}: {c:?}");
        assert!(c.late > 300, "{node}: {c:?}");
        assert_eq!(c.missing, 0, "{node}: TCP loses nothing: {c:?}");
    }
    // Every sample that crossed the relay is in the log.
    for (k, v) in &s.topics {
        if v.gaps.is_some() {
            assert_eq!(v.gaps, Some(0), "{k}");
        }
    }
}

/// A CA and, for each name, a certificate with that common name and the
/// namespaces' addresses as subject alternative names (openssl).
fn certificates(dir: &Path, names: &[&str]) -> PathBuf {
    let d = dir.join("certs");
    std::fs::create_dir_all(&d).unwrap();
    let openssl = |args: &[&str]| rths_tests::openssl(&d, args);
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    openssl(
        &[
            &["req", "-x509"][..],
            &ec,
            &[
                "-keyout",
                "ca.key",
                "-out",
                "ca.pem",
                "-days",
                "2",
                "-subj",
                "/CN=rths-test-ca",
            ],
        ]
        .concat(),
    );
    std::fs::write(
        d.join("ext.cnf"),
        "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n\
         subjectAltName=IP:10.77.0.1,IP:10.77.0.2,IP:127.0.0.1\n",
    )
    .unwrap();
    for n in names {
        let (key, csr, pem) = (format!("{n}.key"), format!("{n}.csr"), format!("{n}.pem"));
        openssl(
            &[
                &["req"][..],
                &ec,
                // `+` joins the names of a shared process; openssl reads it
                // as a multi-valued RDN unless escaped.
                &[
                    "-keyout",
                    &key,
                    "-out",
                    &csr,
                    "-subj",
                    &format!("/CN={}", n.replace('+', "\\+")),
                ],
            ]
            .concat(),
        );
        openssl(&[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            &pem,
            "-days",
            "2",
            "-extfile",
            "ext.cnf",
        ]);
    }
    d
}

/// `[security]` over the veth: mutual TLS and the ACL, in lockstep at 1 kHz,
/// with the physical site as one process (`actuator+plant`, one certificate
/// of that name) and the numerical site as one process per node.
/// A rogue peer with a certificate from the same CA (a lab machine that is
/// not part of the run) connects to the plant's endpoint and publishes forged
/// actuator commands beyond the stroke limit and damper voltages —
/// well-formed samples with the run id, the wire version and current step
/// numbers, which the plant would take and trip on — and a second one
/// without a client certificate cannot even connect. The run completes
/// without a trip and equals the in-process run, and the plant received no
/// sample beyond the run's own.
///
/// zenoh-link-tls 1.10.2 reads and writes one rustls stream from two tasks
/// at once (eclipse-zenoh/zenoh#2557): under this load it lost samples and,
/// on AVX-512 machines, corrupted memory (a node died of SIGILL within 2 s).
/// The workspace builds a patched copy (vendor/zenoh-link-tls) that splits
/// the stream; this test is what shows the patch holds.
#[test]
fn secure_two_site_run_rejects_a_rogue_peer() {
    let _host = beside_others();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(4);
    let dir = tmp("two-site-secure");
    let names = [
        "ground-motion",
        "numerical",
        "damper",
        "logger",
        "actuator+plant",
        "launcher-numerical",
        "launcher-physical",
        "rogue",
    ];
    let certs = certificates(&dir, &names);
    let model = model_variant(
        &dir,
        "rths-sa-1khz.toml",
        &[("rate_hz = 5000.0", "rate_hz = 1000.0")],
    );
    // The plant listens on the actuator's endpoint: one process.
    let plant = "tls/10.77.0.2:47503".to_string();
    let launch = two_site_variant(
        &dir,
        "tls",
        false,
        Some(&model),
        &[("\"tls/10.77.0.2:47505\"", &format!("{plant:?}"))],
    );
    let mut text = std::fs::read_to_string(&launch).unwrap();
    text += &format!(
        "\n[security]\nca = {:?}\ncerts = {:?}\nacl = true\n",
        certs.join("ca.pem").display().to_string(),
        certs.display().to_string()
    );
    std::fs::write(&launch, text).unwrap();

    let rogue = |args: &[String]| {
        Command::new("ip")
            .args(["netns", "exec", &hosts.b])
            .arg(env!("CARGO_BIN_EXE_rths-rogue"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("rths-rogue")
    };
    let extra = ["--duration", "3", "--mode", "lockstep"];
    let physical = site(&hosts.b, &launch, "physical", &dir.join("physical"), &extra);
    let numerical = site(
        &hosts.a,
        &launch,
        "numerical",
        &dir.join("numerical"),
        &extra,
    );
    let c = |f: &str| certs.join(f).display().to_string();
    let signed = rogue(&[
        plant.clone(),
        "twosite".into(),
        "10".into(),
        c("ca.pem"),
        c("rogue.pem"),
        c("rogue.key"),
    ]);
    let unsigned = rogue(&[plant, "twosite".into(), "10".into(), c("ca.pem")]);
    let on = numerical.wait_with_output().unwrap();
    let op = physical.wait_with_output().unwrap();
    let signed = signed.wait_with_output().unwrap();
    let unsigned = unsigned.wait_with_output().unwrap();
    println!("{}", String::from_utf8_lossy(&on.stdout));
    let (so, uo) = (
        String::from_utf8_lossy(&signed.stdout),
        String::from_utf8_lossy(&unsigned.stdout),
    );
    println!("rogue with a CA-signed certificate: {so}rogue without a certificate: {uo}");
    assert_sites_ok(&on, &op);
    assert_eq!(
        unsigned.status.code(),
        Some(4),
        "a peer without a certificate connected: {uo}"
    );
    let forged: u64 = so
        .split_whitespace()
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(
        forged > 1000,
        "the signed rogue did not get to publish: {so}"
    );
    let s = summary(&dir.join("numerical"));
    assert_eq!(s.steps, 3_001);
    let p = &s.nodes["plant"].counters;
    assert_eq!(p.steps, 3_001, "{p:?}");
    assert!(
        p.received <= 2 * 3_001,
        "the plant took samples that were not the run's: {p:?}"
    );
    assert_eq!(p.rejected, 0, "{p:?}");
    assert!(
        s.vs_in_process["max_relative"] <= 1e-9,
        "{:?}",
        s.vs_in_process
    );
}

/// Realtime at 1 kHz with 3 ms added each way between the sites: the
/// numerical substructure gets forces that are ~8 steps old, which lockstep
/// never sees. The actuator measures that loop delay (each desired sample's
/// age on arrival plus the age of the force it was computed from), reports
/// it in the run summary, and leads the desired motion by it. The RTHS
/// response then tracks the in-process run (the virtual shake table of the
/// same model) much more closely than with the lead switched off: by half
/// on a quiet host; on one whose stalls make the loop miss more than 5 % of
/// its deadlines, the lead must still lower the error.
///
/// Each site runs as one process (its nodes share a `listen` endpoint, as
/// in `launch/all-simulated-by-site.toml`): the delay under test is the
/// one between the sites, and two processes load the two cores less than
/// six, whose jitter no lead can absorb.
#[test]
fn realtime_compensator_absorbs_the_loop_delay_between_sites() {
    let _host = realtime_alone();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(5);
    let dir = tmp("two-site-loop-delay");
    let model = model_variant(
        &dir,
        "rths-sa-1khz.toml",
        &[("rate_hz = 5000.0", "rate_hz = 1000.0")],
    );
    let reference = dir.join("in-process.csv");
    let o = rths(&[
        "simulate",
        "--model",
        model.to_str().unwrap(),
        "--duration",
        "5",
        "--out",
        reference.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (mut errors, mut worst_misses) = (Vec::new(), 0.0_f64);
    for lead in [true, false] {
        let sub = dir.join(format!("lead-{lead}"));
        std::fs::create_dir_all(&sub).unwrap();
        let lead_line = format!("spin_us = 50\nlead_loop_delay = {lead}");
        let launch = two_site_variant(
            &sub,
            "tcp",
            true,
            Some(&model),
            &[
                &[("spin_us = 50", lead_line.as_str())],
                &ONE_PROCESS_PER_SITE[..],
            ]
            .concat(),
        );
        let relay = Relay::start(&hosts, &launch, &["--delay-ms", "3"]);
        let (on, op) = run_sites(
            &hosts,
            &launch,
            &sub,
            &["--duration", "5", "--mode", "realtime"],
        );
        relay.stop();
        assert_sites_ok(&on, &op);
        let s = summary(&sub.join("numerical"));
        let detail = s.nodes["actuator"].detail.clone();
        println!("lead {lead}: {detail}");
        // "desired A steps old … + force B steps old …": each crossing is
        // 3 ms = 3 steps plus the pacing and processing.
        // After "loop delay:": a stall's resync note before it also says
        // "desired" ("1 stall of the desired motion resynced …").
        let delay = detail
            .split("loop delay: ")
            .nth(1)
            .unwrap_or_else(|| panic!("no loop delay reported: {detail}"));
        let steps = |w: &str| -> u64 {
            let i = delay.find(w).unwrap() + w.len();
            delay[i..]
                .split_whitespace()
                .next()
                .unwrap()
                .parse()
                .unwrap()
        };
        let (a, b) = (steps("desired "), steps("force "));
        assert!((3..=6).contains(&a) && (3..=6).contains(&b), "{detail}");
        if lead {
            // The lead in force at the end is the loop delay it measured.
            let led: f64 = detail
                .split("led by ")
                .nth(1)
                .and_then(|r| r.split_whitespace().next())
                .and_then(|x| x.parse().ok())
                .unwrap_or_else(|| panic!("no lead reported: {detail}"));
            assert!((led - (a + b) as f64).abs() <= 1.0, "{detail}");
        }
        for n in ["ground-motion", "numerical", "actuator", "damper", "plant"] {
            let c = &s.nodes[n].counters;
            let missed = c.deadline_misses as f64 / c.steps as f64;
            worst_misses = worst_misses.max(missed);
        }
        let csv = sub.join("rths.csv");
        let o = rths(&[
            "log",
            "export",
            mcap_file(&sub.join("numerical")).to_str().unwrap(),
            "--csv",
            "--out",
            csv.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let json = sub.join("compare.json");
        let o = rths(&[
            "compare",
            reference.to_str().unwrap(),
            csv.to_str().unwrap(),
            "--window",
            "1,5",
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        errors.push(v["error"].as_f64().unwrap());
    }
    let (with, without) = (errors[0], errors[1]);
    println!(
        "RTHS vs in-process, criteria average: lead on {with:.2} %, lead off {without:.2} %; \
         worst node missed {:.1} % of its deadlines",
        worst_misses * 1e2
    );
    // The lead absorbs the loop's steady delay, not the host's jitter. When
    // the host stalls the loop (a node missing more than 5 % of its
    // deadlines; 0.1–0.2 % on a quiet host, 15–65 % on a busy CI VM), the
    // jitter's error, the same in both runs, hides what the lead removed,
    // and the lead must only reduce the error.
    let bound = if worst_misses <= 0.05 { 0.5 } else { 1.0 };
    assert!(
        with < bound * without,
        "the lead did not absorb the loop delay: {with:.2} % vs {without:.2} % \
         (required: < {bound} x; worst node missed {:.1} % of its deadlines)",
        worst_misses * 1e2
    );
}

/// `launch/wan.toml` between the namespaces: the numerical site at
/// 10.77.0.1, the physical site at 10.77.0.2, through `rths relay` on the
/// physical side's loopback (`relay`) or straight over the veth; the test
/// starts the relay itself, so the file's `[link]` goes.
fn wan_variant(dir: &Path, relay: bool) -> PathBuf {
    let text = std::fs::read_to_string(root().join("launch/wan.toml")).expect("wan launch file");
    let mut out = String::new();
    let mut in_link = false;
    for line in text.lines() {
        if line.starts_with('[') {
            in_link = line.trim() == "[link]";
        }
        if in_link {
            continue;
        }
        let line = line
            .replace("127.0.0.1", "10.77.0.1")
            .replace("127.0.0.3", "10.77.0.2");
        let line = match line.starts_with("via = ") {
            true if relay => "via = \"127.0.0.1\"".to_string(),
            true => continue,
            false => line,
        };
        out.push_str(&line);
        out.push('\n');
    }
    let model = root().join("configs/models/rths-sa.toml");
    let out = out.replace(
        "model = \"../configs/models/rths-sa.toml\"",
        &format!("model = {:?}", model.display().to_string()),
    );
    assert!(out.contains("10.77.0.2:47711") && !out.lines().any(|l| l == "[link]"));
    let p = dir.join("wan.toml");
    std::fs::write(&p, out).expect("write wan variant");
    p
}

/// The WAN coupling between two namespaces through a relay holding each
/// way 55–95 ms (150 ms mean round trip, as `launch/wan.toml`'s link), in
/// realtime: both sites complete, each logs its own side, and the floors
/// follow the in-process run (the local RTHS) within a few % of their peak.
#[test]
fn wan_coupling_between_namespaces_across_150_ms_follows_the_local_rths() {
    let _host = realtime_alone();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(5);
    let dir = tmp("wan-relay");
    let launch = wan_variant(&dir, true);
    let relay = Relay::start(
        &hosts,
        &launch,
        &["--delay-ms", "55", "--jitter-ms", "40", "--seed", "3"],
    );
    let (on, op) = run_sites(&hosts, &launch, &dir, &["--duration", "6"]);
    let text = relay.stop();
    println!("{}", String::from_utf8_lossy(&op.stdout));
    assert_sites_ok(&on, &op);
    let (forwarded, _, _, _) = Relay::counts(&text);
    assert!(
        forwarded > 10_000,
        "the sites' samples crossed the relay: {text}"
    );
    let s = summary(&dir.join("numerical"));
    assert_eq!((s.mode, s.steps), (Mode::Realtime, 30_001));
    for x in ["x1", "x2", "x3"] {
        let rel = s.vs_in_process[x];
        println!("{x}: max |difference| / peak {rel:.2e}");
        assert!(rel < 0.05, "{x}: {rel} of its peak off the local RTHS");
    }
    // The round trip the numerical site measured: 150 ms ± the jitter and
    // the playout's margin, at 5 kHz.
    let rt = s.nodes["wan-numerical-1"].backend["round_trip_steps"];
    assert!((750..4_000).contains(&rt), "round trip {rt} steps");
    // Each site's log is its own side's, complete.
    let p = summary(&dir.join("physical"));
    assert!(p.log_complete && s.log_complete);
    assert!(p.topics.keys().any(|k| k.ends_with("actuator/command/1")));
    assert!(!s.topics.keys().any(|k| k.ends_with("actuator/command/1")));
}

/// A partition in realtime: at 4 s into the run the veth link goes down
/// (silently: no FIN, no RST). Each site stops by itself on its input
/// watchdog (input_timeout_s = 1 s), without waiting for the other: the
/// physical site's loop ends, the plant at its safe state, within the
/// timeout + 50 ms of the cut, the numerical site within its timeout too;
/// both exit 3 and each keeps its log complete up to the end.
#[test]
fn a_cut_link_leaves_each_site_safe_within_its_input_timeout() {
    let _host = realtime_alone();
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let hosts = Hosts::new(6);
    let dir = tmp("wan-cut");
    let launch = wan_variant(&dir, false);
    let physical = site(&hosts.b, &launch, "physical", &dir.join("physical"), &[]);
    let numerical = site(&hosts.a, &launch, "numerical", &dir.join("numerical"), &[]);
    // Cut once the run is under way: the numerical site's log grows.
    let started = std::time::Instant::now();
    let log = dir.join("numerical/twosite.mcap");
    while std::fs::metadata(&log).map_or(0, |m| m.len()) < 2_000_000 {
        assert!(started.elapsed().as_secs() < 60, "the run never got going");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let dev = format!("vp{}", hosts.b.trim_start_matches("rths-phy-"));
    ip(&["-n", &hosts.b, "link", "set", &dev, "down"]);
    let cut_ns = rths_node_runtime::wall_ns();
    let on = numerical.wait_with_output().unwrap();
    let op = physical.wait_with_output().unwrap();
    for (name, o) in [("numerical", &on), ("physical", &op)] {
        println!("{name}: {}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(o.status.code(), Some(3), "{name} site");
    }
    let limit_ns = 1_050_000_000;
    let (phys_end, phys_whole) = last_wall_ns(&dir.join("physical"), "actuator/command/1");
    let (num_end, num_whole) = last_wall_ns(&dir.join("numerical"), "numerical/response");
    let after = |end: u64| end as f64 * 1e-9 - cut_ns as f64 * 1e-9;
    println!(
        "after the cut: the physical loop stopped at +{:.3} s, the numerical at +{:.3} s",
        after(phys_end),
        after(num_end)
    );
    assert!(phys_end > cut_ns && phys_end - cut_ns <= limit_ns);
    assert!(num_end > cut_ns && num_end - cut_ns <= limit_ns);
    assert!(phys_whole && num_whole, "a log with a gap");
    let p = summary(&dir.join("physical"));
    assert!(p.log_complete, "the physical site's log");
    let plant = &p.nodes["plant"].detail;
    assert!(plant.contains("safe state"), "plant: {plant}");
    // Named: the site's launcher misses the other site's heartbeats, or a
    // node its input.
    assert!(
        ["cut off", "wan/uplink", "silent"]
            .iter()
            .any(|w| p.outcome.contains(w)),
        "{}",
        p.outcome
    );
    let s = summary(&dir.join("numerical"));
    assert!(s.log_complete, "the numerical site's log");
}
