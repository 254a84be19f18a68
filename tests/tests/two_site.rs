//! The HIT–Purdue split on two hosts: `launch/two-site.toml` with the
//! numerical site and the physical site in two network namespaces joined by a
//! veth pair (10.77.0.1 ↔ 10.77.0.2), so the sites talk only over that link.
//! Lockstep results must equal the in-process run.

use std::process::{Command, Stdio};

use rths_tests::*;

/// Two namespaces and a veth pair, removed on drop.
struct Hosts {
    a: String,
    b: String,
}

fn ip(args: &[&str]) {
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
    fn new() -> Self {
        let id = std::process::id() % 100_000;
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

#[test]
fn two_site_lockstep_over_veth_equals_in_process() {
    let hosts = Hosts::new();
    let dir = tmp("two-site");
    let launch = root().join("launch/two-site.toml");
    let bin = rths_bin();
    let site = |ns: &str, name: &str, out: &std::path::Path| {
        Command::new("ip")
            .args(["netns", "exec", ns])
            .arg(&bin)
            .args([
                "launch",
                launch.to_str().unwrap(),
                "--site",
                name,
                "--run",
                "twosite",
                "--duration",
                "4",
                "--out",
            ])
            .arg(out)
            .current_dir(root())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("ip netns exec")
    };
    let (out_a, out_b) = (dir.join("numerical"), dir.join("physical"));
    let physical = site(&hosts.b, "physical", &out_b);
    let numerical = site(&hosts.a, "numerical", &out_a);
    let (on, op) = (
        numerical.wait_with_output().unwrap(),
        physical.wait_with_output().unwrap(),
    );
    let text = String::from_utf8_lossy(&on.stdout);
    println!("{text}");
    assert!(
        on.status.success(),
        "numerical site: {}",
        String::from_utf8_lossy(&on.stderr)
    );
    assert!(
        op.status.success(),
        "physical site: {}",
        String::from_utf8_lossy(&op.stderr)
    );
    let s = summary(&out_a);
    assert_eq!(s["steps"], 20_001);
    for (k, v) in s["topics"].as_object().unwrap() {
        if v.get("gaps").is_some() {
            assert_eq!(v["samples"], 20_001, "{k}");
            assert_eq!(v["gaps"], 0, "{k}");
        }
    }
    let rel = s["vs_in_process"]["max_relative"].as_f64().unwrap();
    assert!(
        rel <= 1e-9,
        "two-site run differs from the in-process run by {rel:e}"
    );
    // The plant really ran on the other host: its measurements crossed the veth.
    let plant = &s["nodes"]["plant"]["counters"];
    assert_eq!(plant["steps"], 20_001);
}
