//! `rths live probe`: connects to a run's live view as a Foxglove client
//! would, subscribes to everything and reports each topic's messages, rate
//! and losses, and what the server answered to a publish — the check that a
//! lab's view serves what the operator will watch, without a GUI.

use std::path::PathBuf;

use anyhow::Result;
use rths_app::{bad_input, error::print_stdout};
use rths_live::{DEFAULT_ADDR, DEFAULT_RATE_HZ, ProbeOptions, probe};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Subscribe to every topic of a live view and report what arrived.
    Probe(ProbeArgs),
}

#[derive(clap::Args)]
pub struct ProbeArgs {
    /// ws://HOST:PORT or wss://HOST:PORT.
    #[arg(default_value_t = format!("ws://{DEFAULT_ADDR}"))]
    url: String,
    /// Listen at most this long [s] (less when the run ends first).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Keep trying to connect this long [s].
    #[arg(long, default_value_t = 10.0)]
    connect_timeout: f64,
    /// Trust this PEM certificate for wss://.
    #[arg(long)]
    ca: Option<PathBuf>,
    /// The view's rate [Hz], to count lost samples.
    #[arg(long, default_value_t = DEFAULT_RATE_HZ)]
    rate: f64,
    /// Be a stalled client: read nothing this long after subscribing [s].
    #[arg(long, default_value_t = 0.0)]
    stall: f64,
    /// The socket's receive buffer [bytes] (a slow client).
    #[arg(long)]
    recv_buffer: Option<u32>,
    /// Try to publish a command and to set a parameter (both must be refused).
    #[arg(long)]
    try_publish: bool,
    /// Write what it saw as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(cmd: &Command) -> Result<()> {
    let Command::Probe(a) = cmd;
    if !(a.url.starts_with("ws://") || a.url.starts_with("wss://")) {
        return Err(bad_input(format!(
            "{}: expected ws://HOST:PORT or wss://HOST:PORT",
            a.url
        )));
    }
    for (name, v) in [
        ("--seconds", a.seconds),
        ("--connect-timeout", a.connect_timeout),
        ("--stall", a.stall),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad_input(format!("{name} {v}: expected seconds ≥ 0")));
        }
    }
    if !(a.rate.is_finite() && a.rate > 0.0) {
        return Err(bad_input(format!(
            "--rate {}: expected a positive rate [Hz]",
            a.rate
        )));
    }
    let seen = probe(&ProbeOptions {
        url: a.url.clone(),
        ca: a.ca.clone(),
        seconds: a.seconds,
        connect_timeout_s: a.connect_timeout,
        stall_s: a.stall,
        recv_buffer: a.recv_buffer,
        try_publish: a.try_publish,
        rate_hz: a.rate,
    })?;
    use std::fmt::Write as _;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "rths live probe: {} ({}), listened {:.1} s{}",
        a.url,
        seen.server,
        seen.listened_s,
        if seen.closed_by_server {
            ", closed by the server"
        } else {
            ""
        }
    );
    let _ = writeln!(
        t,
        "{:<36} {:>9} {:>9} {:>7} {:>9}",
        "topic", "messages", "rate Hz", "lost", "first s"
    );
    for (topic, s) in &seen.topics {
        let _ = writeln!(
            t,
            "{topic:<36} {:>9} {:>9.1} {:>7} {:>9}",
            s.messages,
            s.rate_hz,
            s.lost,
            s.first_after_start_s
                .map_or("-".into(), |f| format!("{f:.3}"))
        );
    }
    for r in &seen.refused {
        let _ = writeln!(t, "refused: {r}");
    }
    print_stdout(&t);
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&seen)?)
            .map_err(|e| bad_input(format!("--json {}: {e}", p.display())))?;
    }
    Ok(())
}
