//! Commissioning a rig unlike the seed's: emulated actuators of 8–20 Hz,
//! ζ 0.6–1.0, with 0–3 steps of transport delay, driving the Spencer
//! damper. The seed's order (Ch. 4, 6.1): the open-loop test through the
//! target (`rths excite` against `rths target --stepped`), identification
//! (`identify actuator --out`), the inverse designed on the fitted model,
//! RTHS. Compensators designed on Eq. 6.2c instead either track or are
//! stopped by their own guard, never by `[limits]`.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::{Duration, Instant},
};

use nalgebra::Complex;
use rths_recording::table::read_csv;
use rths_tests::{beside_others, free_port, launch_file_from, root, rths, rths_bin, tmp};

/// The emulated rigs: (natural frequency [Hz], damping ratio, delay
/// [steps at 5 kHz]).
const RIGS: [(f64, f64, u32); 6] = [
    (8.0, 1.0, 3),
    (8.0, 0.6, 0),
    (12.0, 0.8, 2),
    (14.0, 0.7, 0),
    (20.0, 0.6, 1),
    (20.0, 1.0, 3),
];

/// `base` (a shipped model file) with its actuator replaced by the rig
/// ωₙ²/(s² + 2ζωₙs + ωₙ²) and its delay, the `[tracking]` lines edited by
/// `edit` and `extra` added before `[sensors]`.
fn rig(
    dir: &Path,
    base: &str,
    (f, zeta, steps): (f64, f64, u32),
    edit: &dyn Fn(&str) -> String,
    extra: &str,
) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/models").join(base)).unwrap();
    let start = text.find("[actuator]\n").expect("an [actuator]");
    let end = start + text[start..].find("\n\n").expect("end of [actuator]");
    let w = 2.0 * std::f64::consts::PI * f;
    let actuator = format!(
        "[actuator]\nmodel = \"transfer-function\"\nnum = [{:?}]\nden = [1.0, {:?}, {:?}]\ndelay_s = {:?}",
        w * w,
        2.0 * zeta * w,
        w * w,
        f64::from(steps) / 5000.0
    );
    let text = format!("{}{actuator}{}", &text[..start], &text[end..])
        .replace(
            "\"../structures/",
            &format!("\"{}/", root().join("configs/structures").display()),
        )
        .replace("[sensors]", &format!("{extra}[sensors]"));
    let path = dir.join(format!("{base}-{f}-{zeta}-{steps}.toml"));
    std::fs::write(&path, edit(&text)).unwrap();
    path
}

/// A 10 s run of `model`: its exit code, stderr, stdout and the tracking
/// error RMS(xd − x1)/RMS(x1) of what it wrote (the partial table of a
/// stopped run).
fn run(model: &Path) -> (i32, String, String, f64) {
    let (code, err, out, tracking, _) = run_table(model);
    (code, err, out, tracking)
}

/// [`run`], and the path of the table it wrote.
fn run_table(model: &Path) -> (i32, String, String, f64, PathBuf) {
    let out = model.with_extension("csv");
    let o = rths(&[
        "simulate",
        "--model",
        model.to_str().unwrap(),
        "--duration",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    let table = if out.exists() {
        out
    } else {
        out.with_extension("csv.partial")
    };
    let t = read_csv(&std::fs::read_to_string(&table).unwrap(), "run").unwrap();
    let (x1, xd) = (t.column("x1").unwrap(), t.column("xd").unwrap());
    let e: f64 = x1.iter().zip(xd).map(|(a, b)| (a - b).powi(2)).sum();
    let r: f64 = x1.iter().map(|a| a * a).sum();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        (e / r).sqrt(),
        table,
    )
}

/// `rths args…`, which must succeed; its stdout.
fn ok(args: &[&str]) -> String {
    let o = rths(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The coefficients `key = [..]` or `key = x` of the `[actuator]` table
/// `rths identify actuator --out` wrote.
fn coefficients(text: &str, key: &str) -> Vec<f64> {
    let t: toml::Table = text.parse().unwrap();
    match &t["actuator"][key] {
        toml::Value::Array(a) => a.iter().map(|v| v.as_float().unwrap()).collect(),
        v => vec![v.as_float().unwrap()],
    }
}

/// H(j2πf)·e^{−j2πfτ} of num/den (highest power first).
fn response(num: &[f64], den: &[f64], delay_s: f64, f: f64) -> Complex<f64> {
    let s = Complex::new(0.0, 2.0 * std::f64::consts::PI * f);
    let horner = |c: &[f64]| c.iter().fold(Complex::new(0.0, 0.0), |acc, &v| acc * s + v);
    horner(num) / horner(den) * (-s * delay_s).exp()
}

/// `launch/lab-target.toml` for `model` with fresh target ports, and
/// `extra` overrides.
fn lab_launch(dir: &Path, model: &Path, extra: &[(&str, &str)]) -> PathBuf {
    let (address, listen) = (
        format!("\"127.0.0.1:{}\"", free_port()),
        format!("\"127.0.0.1:{}\"", free_port()),
    );
    let mut overrides = vec![("address", address.as_str()), ("listen", listen.as_str())];
    overrides.extend_from_slice(extra);
    launch_file_from("launch/lab-target.toml", dir, model, &overrides)
}

/// `rths target <launch> --once` with `args`, recording into `record`,
/// given half a second to bind.
fn spawn_target(launch: &str, record: &Path, args: &[&str]) -> Child {
    let target = Command::new(rths_bin())
        .args(["target", launch, "--once", "--record"])
        .arg(record)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("rths target");
    std::thread::sleep(Duration::from_millis(500));
    target
}

/// The open-loop test, identification and RTHS of the seed's order on
/// three emulated rigs: the target emulates the rig (the launch file's
/// model, its [actuator] the rig's), `rths excite` drives it in lockstep
/// over UDP, `identify actuator --out` fits it, and the fixed inverse
/// designed on that file runs the RTHS.
#[test]
fn open_loop_test_identify_and_rths_on_the_fitted_model() {
    let _host = beside_others();
    let dir = tmp("commission");
    for r in [(8.0, 1.0, 3), (12.0, 0.8, 2), (20.0, 0.6, 1)] {
        let (f0, zeta, steps) = r;
        let tag = format!("{f0}-{zeta}-{steps}");
        let truth = rig(&dir, "rths-sa-inverse.toml", r, &|t| t.to_string(), "");
        let launch = lab_launch(&dir, &truth, &[]);
        let l = launch.to_str().unwrap();
        let record = dir.join(format!("target-{tag}.csv"));
        let mut target = spawn_target(l, &record, &["--stepped"]);
        let data = dir.join(format!("open-loop-{tag}.csv"));
        let excited = ok(&[
            "excite",
            l,
            "--test",
            "actuator",
            "--duration",
            "30",
            "--out",
            data.to_str().unwrap(),
        ]);
        assert!(excited.contains("backend: udp"), "{excited}");
        let deadline = Instant::now() + Duration::from_secs(10);
        while target.try_wait().unwrap().is_none() {
            assert!(
                Instant::now() < deadline,
                "the target did not end with the test"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let fitted = dir.join(format!("actuator-{tag}.toml"));
        println!(
            "{}",
            ok(&[
                "identify",
                "actuator",
                data.to_str().unwrap(),
                "--out",
                fitted.to_str().unwrap(),
            ])
            .lines()
            .rev()
            .nth(1)
            .unwrap_or("")
        );
        // The fit against the rig over 1–20 Hz.
        let text = std::fs::read_to_string(&fitted).unwrap();
        let (num, den) = (coefficients(&text, "num"), coefficients(&text, "den"));
        let delay = coefficients(&text, "delay_s")[0];
        let w = 2.0 * std::f64::consts::PI * f0;
        let (mut gain, mut phase) = (0.0f64, 0.0f64);
        for k in 2..=40 {
            let f = 0.5 * k as f64;
            let g = response(&num, &den, delay, f)
                / response(
                    &[w * w],
                    &[1.0, 2.0 * zeta * w, w * w],
                    f64::from(steps) / 5000.0,
                    f,
                );
            gain = gain.max((g.norm() - 1.0).abs());
            phase = phase.max(g.arg().to_degrees().abs());
        }
        // The inverse designed on the file, by its path.
        let name = fitted.file_name().unwrap().to_str().unwrap().to_string();
        let designed = rig(
            &dir,
            "rths-sa-inverse.toml",
            r,
            &|t| {
                t.replace(
                    "model = \"purdue-avg-eq-6.2c\"",
                    &format!("model = {name:?}"),
                )
                .replace("adapt = true", "adapt = false")
            },
            "",
        );
        let (code, err, _, tracking, table) = run_table(&designed);
        let shake = dir.join("shake-table.csv");
        if !shake.exists() {
            ok(&[
                "simulate",
                "--model",
                "configs/models/shake-table-sa.toml",
                "--duration",
                "10",
                "--out",
                shake.to_str().unwrap(),
            ]);
        }
        let json = dir.join(format!("compare-{tag}.json"));
        ok(&[
            "compare",
            shake.to_str().unwrap(),
            table.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ]);
        let criteria: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let average = criteria["error"].as_f64().unwrap();
        println!(
            "rig {tag}: fit within {:.2} % and {:.2}° over 1–20 Hz; RTHS tracking {:.2} %, criteria average {average:.2} % against the shake table",
            100.0 * gain,
            phase,
            100.0 * tracking
        );
        assert!(gain < 0.02 && phase < 2.0, "rig {tag}: {gain} {phase}");
        assert_eq!(code, 0, "rig {tag}: {err}");
        if f0 == 8.0 {
            // The same RTHS as a lockstep graph against the emulated rig
            // over UDP: equal to the in-process run above.
            let launch = lab_launch(&dir, &designed, &[]);
            let l = launch.to_str().unwrap();
            let mut target = spawn_target(l, &dir.join("target-rths.csv"), &["--stepped"]);
            ok(&["launch", l, "--duration", "10"]);
            let _ = target.wait();
            let s = rths_tests::summary(&dir.join("out"));
            assert_eq!(s.outcome, "completed");
            let difference = s.vs_in_process["max_relative"];
            println!("rig {tag}: the lockstep RTHS over UDP vs in-process: {difference:e}");
            assert!(difference < 1e-9, "{difference}");
        }
        assert!(tracking <= 0.03, "rig {tag}: tracking {tracking}");
        assert!(average <= 2.0, "rig {tag}: criteria average {average} %");
    }
}

#[test]
fn compensators_designed_on_eq_6_2c_track_or_stop_themselves_never_the_limits() {
    let _host = beside_others();
    let dir = tmp("guard");
    let mut stopped = 0;
    for base in ["rths-sa-inverse.toml", "rths-sa-riac.toml"] {
        for r in RIGS {
            let model = rig(&dir, base, r, &|t| t.to_string(), "");
            let (code, err, _, tracking) = run(&model);
            println!(
                "{base} on {r:?}: exit {code}, tracking {:.1} %{}",
                100.0 * tracking,
                err.lines()
                    .next()
                    .map_or(String::new(), |l| format!(": {l}"))
            );
            assert!(!err.contains("interlock"), "{base} {r:?}: {err}");
            match code {
                0 => assert!(tracking <= 0.10, "{base} {r:?}: {tracking}"),
                3 => {
                    assert!(err.contains("tracking guard"), "{base} {r:?}: {err}");
                    stopped += 1;
                }
                _ => panic!("{base} {r:?}: exit {code}: {err}"),
            }
        }
    }
    // The slow rigs do drive these compensators away: the guard acted.
    assert!(stopped >= 3, "only {stopped} runs needed the guard");
}

#[test]
fn with_a_fallback_the_guard_hands_over_to_the_delay_polynomial_and_the_run_completes() {
    let _host = beside_others();
    let dir = tmp("fallback");
    let fallback = "[tracking.guard]\non_trip = \"fallback\"\n\n";
    let mut fell_back = 0;
    for base in ["rths-sa-inverse.toml", "rths-sa-riac.toml"] {
        for r in &RIGS[..2] {
            let model = rig(&dir, base, *r, &|t| t.to_string(), fallback);
            let (code, err, out, tracking) = run(&model);
            println!(
                "{base} on {r:?}: exit {code}, tracking {:.1} %",
                100.0 * tracking
            );
            assert_eq!(code, 0, "{base} {r:?}: {err}");
            if out.contains("fell back to the delay polynomial") {
                fell_back += 1;
                // The delay polynomial over Eq. 6.2c's delay leaves the
                // slow rig's lag: bounded, not a runaway.
                assert!(tracking < 0.6, "{base} {r:?}: {tracking}");
            }
        }
    }
    assert!(fell_back >= 2, "the guard fell back in {fell_back} runs");
}

#[test]
fn compensators_designed_on_the_rigs_own_model_track_within_3_percent() {
    let _host = beside_others();
    let dir = tmp("own-model");
    let own = |t: &str| {
        t.replace(
            "model = \"purdue-avg-eq-6.2c\"",
            "model = \"plant\"                ",
        )
        .replace("adapt = true", "adapt = false")
    };
    for base in ["rths-sa-inverse.toml", "rths-sa-riac.toml"] {
        for r in RIGS {
            let model = rig(&dir, base, r, &own, "");
            let (code, err, _, tracking) = run(&model);
            println!("{base} on {r:?}: tracking {:.2} %", 100.0 * tracking);
            assert_eq!(code, 0, "{base} {r:?}: {err}");
            assert!(tracking <= 0.03, "{base} {r:?}: {tracking}");
        }
    }
}

/// The damper's characterization through the plant's backend (the seed's
/// sines at constant commands, Sec. 4.2), `identify damper --out`, and a
/// model file whose `[damper] model` names that file: its RTHS runs as the
/// one on the damper's own parameters.
#[test]
fn the_identified_damper_file_runs_as_the_damper_it_was_identified_on() {
    let _host = beside_others();
    let dir = tmp("damper-id");
    let launch = rths_tests::launch_file(&dir, &root().join("configs/models/rths-sa.toml"), &[]);
    let data = dir.join("damper-sine.csv");
    ok(&[
        "excite",
        launch.to_str().unwrap(),
        "--test",
        "damper-sine",
        "--frequencies",
        "1,2.5",
        "--amplitudes",
        "0.005",
        "--voltages",
        "0,1",
        "--out",
        data.to_str().unwrap(),
    ]);
    let fitted = dir.join("damper.toml");
    ok(&[
        "identify",
        "damper",
        data.to_str().unwrap(),
        "--out",
        fitted.to_str().unwrap(),
    ]);
    // rths-sa with its [damper] (model and parameters) replaced by the file.
    let text = std::fs::read_to_string(root().join("configs/models/rths-sa.toml")).unwrap();
    let start = text.find("[damper]\n").expect("a [damper]");
    let end = start
        + text[start..]
            .find("\n[controller]")
            .expect("[controller] after it");
    let own = format!(
        "{}[damper]\nmodel = \"damper.toml\"\nsubsteps = 2\n{}",
        &text[..start],
        &text[end..]
    )
    .replace(
        "\"../structures/",
        &format!("\"{}/", root().join("configs/structures").display()),
    );
    let model = dir.join("rths-sa-identified-damper.toml");
    std::fs::write(&model, own).unwrap();
    let (reference, candidate) = (dir.join("reference.csv"), dir.join("identified.csv"));
    for (m, out) in [
        (root().join("configs/models/rths-sa.toml"), &reference),
        (model, &candidate),
    ] {
        ok(&[
            "simulate",
            "--model",
            m.to_str().unwrap(),
            "--duration",
            "10",
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    let table = |p: &Path| read_csv(&std::fs::read_to_string(p).unwrap(), "run").unwrap();
    let (a, b) = (table(&reference), table(&candidate));
    let nrmse = |c: &str| {
        let (x, y) = (a.column(c).unwrap(), b.column(c).unwrap());
        let e: f64 = x.iter().zip(y).map(|(p, q)| (p - q).powi(2)).sum();
        (e / x.iter().map(|p| p * p).sum::<f64>()).sqrt()
    };
    let (force, drift) = (nrmse("fd"), nrmse("x1"));
    println!(
        "identified damper: force NRMSE {:.2} %, floor-1 displacement NRMSE {:.2} % against the damper's own parameters",
        100.0 * force,
        100.0 * drift
    );
    assert!(force < 0.03 && drift < 0.01, "{force} {drift}");
}

/// The pid of the `rths node actuator plant` process of run `run`.
fn physical_process(run: &str) -> Option<u32> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
        let has = |s: &str| args.contains(&s.as_bytes());
        (has("node") && has("actuator") && has("plant") && has(run)).then_some(pid)
    })
}

/// Realtime at 5 kHz for 60 s against the free-running emulator: the
/// physical site's process stopped (SIGSTOP) for 60, 100 and 150 ms. The
/// desired motion jumps ahead meanwhile; the actuator slews its command
/// back at half the velocity limit instead of jumping, and the run
/// completes without an interlock.
#[test]
fn stalls_of_the_physical_host_resync_instead_of_tripping_the_velocity_interlock() {
    let _alone = rths_tests::realtime_alone();
    let dir = tmp("stall");
    // The target's own watchdog (200 ms as shipped) is not under test: a
    // 150 ms stop, with the time to spawn `kill` on a loaded host, comes
    // near it, and the watchdog ending the run is a different safe path.
    let launch = lab_launch(
        &dir,
        &root().join("configs/models/rths-sa.toml"),
        &[("duration_s", "60.0"), ("watchdog_ms", "1000.0")],
    );
    let l = launch.to_str().unwrap();
    let mut target = spawn_target(l, &dir.join("target.csv"), &[]);
    let run = "stall-test";
    let graph = Command::new(rths_bin())
        .args(["launch", l, "--mode", "realtime", "--run", run])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rths launch");
    let started = Instant::now();
    let pid = loop {
        if let Some(p) = physical_process(run) {
            break p;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "no physical process"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    // A signal that finds no process means the run has ended: stop
    // stalling and let the assertions below say how it ended.
    let signal = |s: &str| {
        Command::new("kill")
            .args([s, &pid.to_string()])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|st| st.success())
    };
    let mut stalls = 0;
    for (at_s, stall_ms) in [(10.0, 60), (25.0, 100), (40.0, 150)] {
        let due = started + Duration::from_secs_f64(at_s);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        if !signal("-STOP") {
            break;
        }
        std::thread::sleep(Duration::from_millis(stall_ms));
        signal("-CONT");
        stalls += 1;
    }
    let out = graph.wait_with_output().expect("launch output");
    let _ = target.wait();
    let logs: String = std::fs::read_dir(dir.join("out"))
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "log"))
        .map(|e| {
            format!(
                "--- {}\n{}",
                e.path().display(),
                std::fs::read_to_string(e.path()).unwrap_or_default()
            )
        })
        .collect();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stalls == 3,
        "{stalls} of 3 stalls made; {stderr}\n{logs}"
    );
    assert!(!stderr.contains("interlock"), "{stderr}\n{logs}");
    let s = rths_tests::summary(&dir.join("out"));
    assert_eq!(s.outcome, "completed");
    let detail = &s.nodes["actuator"].detail;
    println!("actuator: {detail}");
    let resynced: u64 = detail
        .split(" stall")
        .next()
        .and_then(|n| n.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(resynced >= 3, "{detail}");
}
