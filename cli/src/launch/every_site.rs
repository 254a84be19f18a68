//! `rths launch FILE` of a launch file with several sites, without
//! `--site`: every site on this host, each its own `rths launch --site`
//! with one run id, behind `rths relay` when the file has `[link]` (the
//! emulated long link, in front of the site with `via`). The exit code is
//! the worst site's.

use std::{
    fs::File,
    path::Path,
    process::{Child, Command, Stdio},
    thread,
    time::Duration,
};

use anyhow::{Context, Result, anyhow};
use rths_app::{Launch, bad_input, fault, launch::Link};

use super::{Args, run_id};

/// Runs every site of `launch` on this host and waits for all of them.
pub(super) fn run(args: &Args, launch: &Launch) -> Result<()> {
    let delay = delay_ms(args, launch)?;
    let exe = std::env::current_exe().context("locating the rths executable")?;
    let run = run_id(args, launch)?;
    let out = args.out.clone().unwrap_or_else(|| launch.out_dir());
    std::fs::create_dir_all(&out)
        .map_err(|e| bad_input(format!("out dir {}: {e}", out.display())))?;
    let mut relay = match &launch.file.link {
        Some(link) => Some(start_relay(&exe, args, launch, link, delay, &out, &run)?),
        None => None,
    };
    let names: Vec<&str> = launch.file.sites.keys().map(String::as_str).collect();
    let mut sites = Vec::new();
    for site in &names {
        let mut c = Command::new(&exe);
        c.arg("launch")
            .arg(&args.launch)
            .args(["--site", site, "--run", &run])
            .arg("--out")
            .arg(&out);
        if let Some(m) = args.mode {
            c.args(["--mode", m.name()]);
        }
        if let Some(a) = &args.live {
            c.args(["--live", a]);
        }
        if args.no_live {
            c.arg("--no-live");
        }
        if let Some(d) = args.duration {
            c.args(["--duration", &d.to_string()]);
        }
        let child = c.spawn().with_context(|| format!("starting site {site}"))?;
        sites.push((*site, child));
    }
    eprintln!(
        "rths launch: run {run}: sites {} on this host{}",
        names.join(", "),
        relay_note(launch, delay)
    );
    let mut worst = (0, "");
    for (site, mut child) in sites {
        let code = child.wait().map(|s| s.code().unwrap_or(3)).unwrap_or(3);
        if rank(code) > rank(worst.0) {
            worst = (code, site);
        }
    }
    if let Some(r) = relay.as_mut() {
        let _ = r.kill();
        let _ = r.wait();
    }
    match worst {
        (0, _) => Ok(()),
        (2, site) => Err(bad_input(format!(
            "run {run}: site {site} refused its input"
        ))),
        (3, site) => Err(fault(format!("run {run}: site {site} aborted"))),
        (code, site) => Err(anyhow!("run {run}: site {site} exited with {code}")),
    }
}

/// 3 (a fault) over 2 (bad input) over any other failure over 0.
fn rank(code: i32) -> u8 {
    match code {
        0 => 0,
        3 => 3,
        2 => 2,
        _ => 1,
    }
}

/// The link's one-way delay [ms]: `[link] delay_ms`, or from `--rtt-ms`
/// (the mean round trip, 2 · delay + jitter).
fn delay_ms(args: &Args, launch: &Launch) -> Result<f64> {
    let Some(link) = &launch.file.link else {
        return Ok(0.0);
    };
    match args.rtt_ms {
        None => Ok(link.delay_ms),
        Some(rtt) if rtt.is_finite() && rtt >= link.jitter_ms => Ok((rtt - link.jitter_ms) / 2.0),
        Some(rtt) => Err(bad_input(format!(
            "--rtt-ms {rtt}: a round trip of at least the link's jitter_ms ({} ms)",
            link.jitter_ms
        ))),
    }
}

fn relay_note(launch: &Launch, delay: f64) -> String {
    match &launch.file.link {
        Some(l) => format!(
            ", over an emulated link: {delay} ms + [0, {}] ms each way (mean round trip {:.0} ms), loss {}",
            l.jitter_ms,
            2.0 * delay + l.jitter_ms,
            l.loss
        ),
        None => String::new(),
    }
}

/// Starts `rths relay` for the site with `via`, its output in
/// `<out>/<run>.relay.log`, and gives it a moment to listen.
fn start_relay(
    exe: &Path,
    args: &Args,
    launch: &Launch,
    link: &Link,
    delay: f64,
    out: &Path,
    run: &str,
) -> Result<Child> {
    // The file's validation requires a site with `via` beside `[link]`.
    let Some((site, _)) = launch.file.sites.iter().find(|(_, s)| s.via.is_some()) else {
        return Err(bad_input("link: no site has `via`"));
    };
    let log_path = out.join(format!("{run}.relay.log"));
    let log =
        File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let mut child = Command::new(exe)
        .arg("relay")
        .arg(&args.launch)
        .args(["--site", site])
        .args(["--delay-ms", &delay.to_string()])
        .args(["--jitter-ms", &link.jitter_ms.to_string()])
        .args(["--loss", &link.loss.to_string()])
        .args(["--rto-ms", &link.rto_ms.to_string()])
        .args(["--seed", &link.seed.to_string()])
        .stdout(log.try_clone()?)
        .stderr(log)
        .stdin(Stdio::null())
        .spawn()
        .context("starting rths relay")?;
    thread::sleep(Duration::from_millis(300));
    if let Some(status) = child.try_wait()? {
        return Err(bad_input(format!(
            "rths relay exited ({status}) before the sites started: see {}",
            log_path.display()
        )));
    }
    Ok(child)
}
