//! A rogue Zenoh peer for the access-control test: connects to one endpoint
//! and publishes well-formed, forged samples (right run id, wire version and
//! key, publisher field "actuator") of actuator commands — 0.2 m, beyond the
//! stroke interlock, so one that got through would stop the run — and
//! damper voltages for every step, as fast as it can, for `seconds`.
//!
//! `rths-rogue <connect> <run> <seconds> [<ca> [<cert> <key>]]`: with a CA
//! only, it speaks TLS but has no client certificate; with a certificate it
//! is a peer the CA signed that is not one of the run's processes; with a
//! certificate from another CA, a stranger. It also listens to every key
//! of the run. Prints "published N received M"; exits 4 if it never
//! connected.

use std::{
    sync::mpsc,
    time::{Duration, Instant},
};

use rths_messages::{ActuatorCommand, Body, DamperCommand, Envelope, Header, encode_into, keys};
use rths_node_runtime::session;
use zenoh::Wait;

fn main() {
    zenoh::init_log_from_env_or("error");
    let a: Vec<String> = std::env::args().skip(1).collect();
    let (connect, run, seconds) = (
        a[0].clone(),
        a[1].clone(),
        a[2].parse::<f64>().unwrap_or(5.0),
    );
    let listen = connect.split('/').next().unwrap_or("tcp").to_string() + "/127.0.0.1:0";
    let mut c = session::config(&[listen], &[connect], None, rths_messages::Mode::Lockstep)
        .expect("config");
    if let Some(ca) = a.get(3) {
        let mut tls = format!("{{root_ca_certificate: {ca:?}");
        if let (Some(cert), Some(key)) = (a.get(4), a.get(5)) {
            tls += &format!(
                ", enable_mtls: true, connect_certificate: {cert:?}, connect_private_key: {key:?}, listen_certificate: {cert:?}, listen_private_key: {key:?}"
            );
        }
        tls += "}";
        c.insert_json5("transport/link/tls", &tls)
            .expect("tls config");
    }
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(zenoh::open(c).wait());
    });
    // zenoh's open may return before (or without) the link: wait for a peer.
    let t0 = Instant::now();
    let connected = rx
        .recv_timeout(Duration::from_secs(10))
        .ok()
        .and_then(Result::ok)
        .filter(|s| {
            while t0.elapsed() < Duration::from_secs(10) {
                if s.info().peers_zid().wait().next().is_some() {
                    return true;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            false
        });
    let Some(s) = connected else {
        println!("never connected");
        std::process::exit(4);
    };
    let received = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let counter = received.clone();
    let _listen = s
        .declare_subscriber(keys::everything(&run))
        .callback(move |_| {
            counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .wait()
        .expect("subscriber");
    let cmd = s
        .declare_publisher(keys::topic(&run, &keys::topics::command(1)))
        .wait()
        .expect("publisher");
    let volt = s
        .declare_publisher(keys::topic(&run, &keys::topics::damper_command(1)))
        .wait()
        .expect("publisher");
    let (t0, mut n, mut buf) = (Instant::now(), 0u64, Vec::new());
    while t0.elapsed().as_secs_f64() < seconds {
        let k = n % 10_001;
        let header = |publisher: &str| Header {
            run: run.clone(),
            publisher: publisher.to_string(),
            seq: k,
            k,
            t: k as f64 * 2e-4,
            wall_ns: 0,
        };
        let forged = [
            (
                &cmd,
                Envelope {
                    header: header("actuator"),
                    body: Body::Command(ActuatorCommand { x: 0.2, v: 0.4 }),
                },
            ),
            (
                &volt,
                Envelope {
                    header: header("damper"),
                    body: Body::DamperCommand(DamperCommand { v: 1.7, fc: 0.0 }),
                },
            ),
        ];
        for (p, env) in forged {
            encode_into(&env, &mut buf);
            if p.put(buf.clone()).wait().is_ok() {
                n += 1;
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    println!(
        "published {n} received {}",
        received.load(std::sync::atomic::Ordering::Relaxed)
    );
}
