//! `rths relay`: a fault-injecting relay in front of the other sites, for a
//! site whose launch-file entry has `via` (for kernels without netem).
//! For every endpoint of the other sites it listens on `via:port` and forwards
//! to the endpoint's own address, delaying, jittering and dropping as asked.

use std::{
    net::{SocketAddr, ToSocketAddrs},
    path::PathBuf,
    sync::{Arc, mpsc},
    thread,
    time::{Duration, Instant},
};

use anyhow::{Result, anyhow};
use rths_app::{
    Launch,
    error::{bad_input, print_stdout},
};
use rths_host::relay::{self, Impairment, RelayCounts};

#[derive(clap::Args)]
pub struct Args {
    /// Launch file of the deployment.
    launch: PathBuf,
    /// The site the relay serves: its `via` host is where the relay listens.
    #[arg(long)]
    site: String,
    /// One-way delay added to every datagram or chunk [ms].
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Uniform extra delay in [0, jitter] [ms]; reorders UDP datagrams.
    #[arg(long, default_value_t = 0.0)]
    jitter_ms: f64,
    /// Fraction of datagrams (UDP: dropped) or chunks (TCP: retransmitted
    /// after --rto-ms, holding up the stream behind them) lost, each way.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// TCP: the extra delay of a lost chunk [ms]. Linux's minimum RTO is
    /// 200 ms; fast retransmit on a busy stream takes about one round trip.
    #[arg(long, default_value_t = 200.0)]
    rto_ms: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this long [s] (default: until killed).
    #[arg(long)]
    duration: Option<f64>,
}

fn socket_addr(field: &str, s: &str) -> Result<SocketAddr> {
    s.to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .ok_or_else(|| bad_input(format!("{field}: {s:?} is not a host:port")))
}

pub fn run(args: &Args) -> Result<()> {
    let l = Launch::load(&args.launch).map_err(bad_input)?;
    let imp = Impairment {
        delay_s: args.delay_ms * 1e-3,
        jitter_s: args.jitter_ms * 1e-3,
        loss: args.loss,
        rto_s: args.rto_ms * 1e-3,
        seed: args.seed,
    };
    imp.validate().map_err(bad_input)?;
    let file = args.launch.display();
    let site = l.file.sites.get(&args.site).ok_or_else(|| {
        bad_input(format!(
            "{file}: --site {:?}: no such site in [sites]",
            args.site
        ))
    })?;
    let via = site.via.as_deref().ok_or_else(|| {
        bad_input(format!(
            "{file}: sites.{}.via is not set: the relay listens on that host",
            args.site
        ))
    })?;
    let counts = Arc::new(RelayCounts::default());
    let (failed_tx, failed) = mpsc::channel();
    for (s, endpoint) in l.all_endpoints() {
        if s == args.site {
            continue;
        }
        let (proto, addr) = endpoint
            .split('#')
            .next()
            .and_then(|e| e.split_once('/'))
            .ok_or_else(|| bad_input(format!("{file}: endpoint {endpoint:?} has no protocol")))?;
        let target = socket_addr(endpoint, addr)?;
        let listen = socket_addr(
            &format!("sites.{}.via", args.site),
            &format!("{via}:{}", target.port()),
        )?;
        let serve = match proto {
            "udp" => relay::udp,
            "tcp" => relay::tcp,
            other => {
                return Err(bad_input(format!(
                    "{file}: endpoint {endpoint:?}: the relay carries udp/ and tcp/ links, not {other}/"
                )));
            }
        };
        print_stdout(&format!("relay {proto} {listen} -> {target}\n"));
        let (c, tx, proto) = (counts.clone(), failed_tx.clone(), proto.to_string());
        thread::spawn(move || {
            if let Err(e) = serve(listen, target, imp, c) {
                let _ = tx.send(format!("relay {proto} {listen}: {e}"));
            }
        });
    }
    let t0 = Instant::now();
    let end = args
        .duration
        .map(|d| t0 + Duration::from_secs_f64(d.max(0.0)));
    loop {
        if let Ok(e) = failed.recv_timeout(Duration::from_secs(1)) {
            return Err(anyhow!(e));
        }
        print_stdout(&format!(
            "t {:.0} s: {}\n",
            t0.elapsed().as_secs_f64(),
            counts.line()
        ));
        if end.is_some_and(|e| Instant::now() >= e) {
            return Ok(());
        }
    }
}
