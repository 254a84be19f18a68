//! The live view (issue 34) during realtime runs of the by-site graph at
//! 5 kHz, its logger in the numerical site's process beside the loop:
//! - a client receives every topic of the run at the view's rate, every
//!   node's status, its first sample well within 1 s of the start, and has
//!   its publish and its parameter change refused;
//! - a stalled client on a small receive buffer loses samples, and counts
//!   them, and a client killed mid-run vanishes, while the run completes on
//!   time, its log complete;
//! - the deadline misses with a client connected are those without a view
//!   (within the host's run-to-run spread);
//! - over TLS, a client that trusts the view's certificate receives it all
//!   and a plain `ws://` client gets nothing.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::Duration,
};

use rths_tests::{by_site_realtime, realtime_alone, rths_bin, spawn_launch, summary, tmp};
use serde_json::Value;

/// The by-site realtime launch at 5 kHz for `seconds`, its live view as
/// `live` (an inline TOML table).
fn launch(dir: &Path, seconds: f64, live: &str) -> PathBuf {
    let p = by_site_realtime(dir, 5000.0, seconds);
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, format!("live = {live}\n{text}")).unwrap();
    p
}

fn probe(url: &str, json: &Path, extra: &[&str]) -> Child {
    Command::new(rths_bin())
        .args([
            "live",
            "probe",
            url,
            "--seconds",
            "30",
            "--connect-timeout",
            "20",
        ])
        .args(["--json", json.to_str().unwrap()])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rths live probe")
}

fn finished(c: Child, json: &Path) -> Value {
    let o = c.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "probe: {}\n{}",
        String::from_utf8_lossy(&o.stderr),
        String::from_utf8_lossy(&o.stdout)
    );
    println!("{}", String::from_utf8_lossy(&o.stdout));
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

/// Runs the launch to its end; the exit code and the summary.
fn run_to_end(launch: &Path, run: &str) -> (Option<i32>, rths_recording::summary::RunSummary) {
    let o = spawn_launch(launch, run).wait_with_output().unwrap();
    let dir = launch.parent().unwrap();
    let s = summary(&dir.join("out"));
    println!(
        "exit {:?}, {} in {:.2} s: {}",
        o.status.code(),
        s.outcome,
        s.elapsed_s,
        String::from_utf8_lossy(&o.stderr).trim()
    );
    (o.status.code(), s)
}

fn misses(s: &rths_recording::summary::RunSummary) -> u64 {
    s.nodes.values().map(|n| n.counters.deadline_misses).sum()
}

#[test]
fn a_client_receives_every_topic_at_the_set_rate_and_cannot_publish() {
    let _host = realtime_alone();
    let dir = tmp("live-rate");
    let port = rths_tests::free_port();
    let l = launch(&dir, 4.0, &format!("{{ addr = \"127.0.0.1:{port}\" }}"));
    let json = dir.join("probe.json");
    let client = probe(&format!("ws://127.0.0.1:{port}"), &json, &["--try-publish"]);
    let (code, s) = run_to_end(&l, "liverate");
    assert_eq!(code, Some(0));
    let seen = finished(client, &json);
    assert_eq!(seen["server"], "rths liverate");
    let topics = seen["topics"].as_object().unwrap();
    // Every topic of the run log is in the view, under /rths/<topic>.
    let mut data = 0;
    for key in s.topics.keys() {
        let topic = rths_live::live_topic(key);
        let t = topics
            .get(&topic)
            .unwrap_or_else(|| panic!("{topic} not in the live view: {seen}"));
        if topic.starts_with("/rths/status/") {
            assert!(t["messages"].as_u64().unwrap() >= 2, "{topic}: {t}");
        } else if topic != "/rths/control" {
            data += 1;
            // 4 s at 100 Hz, none lost.
            let (n, rate) = (
                t["messages"].as_u64().unwrap(),
                t["rate_hz"].as_f64().unwrap(),
            );
            assert!((370..=402).contains(&n), "{topic}: {t}");
            assert!((rate - 100.0).abs() < 1.0, "{topic}: {t}");
            // Nothing lost once the client had subscribed: what it missed
            // is the topic's first bins, while its channel was advertised
            // and the client subscribed (within 0.2 s of the start).
            let first = t["first_t"].as_f64().unwrap();
            assert!(first < 0.2, "{topic}: {t}");
            let lost = t["lost"].as_f64().unwrap();
            assert!(lost <= (first * 100.0).round(), "{topic}: {t}");
        }
    }
    assert!(data >= 6, "{seen}");
    // The shipped layout plots only what the view serves: each of its
    // message paths (`/topic.field[i]`) resolves in the topic's messages.
    let layout: Value = serde_json::from_str(
        &std::fs::read_to_string(rths_tests::root().join("docs/foxglove/rths-live.json")).unwrap(),
    )
    .unwrap();
    let mut paths = Vec::new();
    for panel in layout["configById"].as_object().unwrap().values() {
        for p in panel["paths"].as_array().into_iter().flatten() {
            paths.push(p["value"].as_str().unwrap().to_string());
        }
        for key in ["xAxisPath"] {
            if let Some(v) = panel[key]["value"].as_str() {
                paths.push(v.to_string());
            }
        }
        if let Some(t) = panel["topicPath"].as_str() {
            paths.push(t.to_string());
        }
    }
    assert!(paths.len() >= 10, "{paths:?}");
    for p in &paths {
        let (topic, fields) = p.split_once('.').unwrap_or((p, ""));
        let mut v = topics
            .get(topic)
            .unwrap_or_else(|| panic!("layout path {p}: no topic {topic}"))["sample"]
            .clone();
        for f in fields.split('.').filter(|f| !f.is_empty()) {
            let (name, index) = match f.split_once('[') {
                Some((n, i)) => (n, i.trim_end_matches(']').parse::<usize>().ok()),
                None => (f, None),
            };
            v = v[name].clone();
            if let Some(i) = index {
                v = v[i].clone();
            }
        }
        assert!(v.is_number() || v.is_object(), "layout path {p}: {v}");
    }
    let first = topics["/rths/numerical/response"]["first_after_start_s"]
        .as_f64()
        .unwrap();
    assert!(first < 1.0, "first sample {first} s after the start");
    let refused: Vec<&str> = seen["refused"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(
        refused.iter().any(|r| r.contains("clientPublish"))
            && refused.iter().any(|r| r.contains("parameters")),
        "{refused:?}"
    );
}

#[test]
fn a_stalled_or_vanished_client_never_holds_up_the_run() {
    let _host = realtime_alone();
    let dir = tmp("live-slow");
    let port = rths_tests::free_port();
    let l = launch(&dir, 6.0, &format!("{{ addr = \"127.0.0.1:{port}\" }}"));
    let url = format!("ws://127.0.0.1:{port}");
    let (slow_json, gone_json) = (dir.join("slow.json"), dir.join("gone.json"));
    // Reads nothing for 4 s through a 4 KiB receive buffer.
    let slow = probe(&url, &slow_json, &["--stall", "4", "--recv-buffer", "4096"]);
    let mut gone = probe(&url, &gone_json, &[]);
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs(3));
        let _ = gone.kill();
        let _ = gone.wait();
    });
    let (code, s) = run_to_end(&l, "liveslow");
    killer.join().unwrap();
    assert_eq!(code, Some(0));
    assert!(s.log_complete);
    assert_eq!(s.outcome, "completed");
    // On time: a 6 s run, not one that waited for a client.
    assert!(s.elapsed_s < 7.5, "{} s", s.elapsed_s);
    let seen = finished(slow, &slow_json);
    let topics = seen["topics"].as_object().unwrap();
    let response = &topics["/rths/numerical/response"];
    // It missed what the server dropped while it stalled, and counted it.
    let lost = response["lost"].as_u64().unwrap();
    let got = response["messages"].as_u64().unwrap();
    assert!(lost > 0, "{response}");
    assert!((550..=602).contains(&(lost + got)), "{response}");
}

#[test]
fn deadline_misses_do_not_rise_with_a_client_connected() {
    let _host = realtime_alone();
    let (a, b) = (tmp("live-off"), tmp("live-on"));
    let port = rths_tests::free_port();
    let off = launch(&a, 4.0, "{ enabled = false }");
    let on = launch(&b, 4.0, &format!("{{ addr = \"127.0.0.1:{port}\" }}"));
    let (code, quiet) = run_to_end(&off, "liveoff");
    assert_eq!(code, Some(0));
    let json = b.join("probe.json");
    let client = probe(&format!("ws://127.0.0.1:{port}"), &json, &[]);
    let (code, watched) = run_to_end(&on, "liveon");
    assert_eq!(code, Some(0));
    let seen = finished(client, &json);
    assert!(seen["topics"]["/rths/numerical/response"]["messages"].as_u64() > Some(300));
    let (m0, m1) = (misses(&quiet), misses(&watched));
    let node_steps: u64 = watched.nodes.values().map(|n| n.counters.steps).sum();
    println!(
        "deadline misses: {m0} without a view, {m1} with a client, of {node_steps} node steps"
    );
    // The view's cost is measured on 60 s runs (BENCHMARKS.md): within the
    // host's spread. Here, 4 s runs on this host vary between 300 and 1000
    // misses either way, so the test catches a view that holds the loop
    // (most steps late, or an overrun), not the 0.05 %.
    assert!(
        m1 <= 2 * m0 + node_steps / 100,
        "{m1} misses with a client against {m0} without, of {node_steps} node steps"
    );
}

#[test]
fn over_tls_a_client_that_trusts_the_view_receives_it() {
    let _host = realtime_alone();
    let dir = tmp("live-tls");
    // A site's CA and the view's certificate from it (127.0.0.1).
    let openssl = |args: &[&str]| rths_tests::openssl(&dir, args);
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:P-256",
        "-nodes",
    ];
    openssl(
        &[
            &["req", "-x509"][..],
            &ec,
            &["-days", "2", "-subj", "/CN=rths live CA"],
            &["-keyout", "ca.key", "-out", "ca.pem"],
        ]
        .concat(),
    );
    openssl(
        &[
            &["req"][..],
            &ec,
            &[
                "-subj",
                "/CN=127.0.0.1",
                "-keyout",
                "live.key",
                "-out",
                "live.csr",
            ],
        ]
        .concat(),
    );
    std::fs::write(
        dir.join("ext.cnf"),
        "subjectAltName=IP:127.0.0.1\nbasicConstraints=CA:FALSE\n",
    )
    .unwrap();
    openssl(&[
        "x509",
        "-req",
        "-in",
        "live.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-days",
        "2",
        "-extfile",
        "ext.cnf",
        "-out",
        "live.pem",
    ]);
    let (cert, key, ca) = (
        dir.join("live.pem"),
        dir.join("live.key"),
        dir.join("ca.pem"),
    );
    let port = rths_tests::free_port();
    let l = launch(
        &dir,
        3.0,
        &format!(
            "{{ addr = \"127.0.0.1:{port}\", cert = {:?}, key = {:?} }}",
            cert.display().to_string(),
            key.display().to_string()
        ),
    );
    let (json, plain_json) = (dir.join("tls.json"), dir.join("plain.json"));
    let client = probe(
        &format!("wss://127.0.0.1:{port}"),
        &json,
        &["--ca", ca.to_str().unwrap()],
    );
    let plain = probe(&format!("ws://127.0.0.1:{port}"), &plain_json, &[]);
    let (code, _) = run_to_end(&l, "livetls");
    assert_eq!(code, Some(0));
    let seen = finished(client, &json);
    let n = seen["topics"]["/rths/numerical/response"]["messages"].as_u64();
    assert!(n > Some(250), "{seen}");
    let o = plain.wait_with_output().unwrap();
    assert!(!o.status.success(), "a plain client was served over TLS");
}
