//! The bad-input suite: every case must exit 2 with a message that
//! names the file, line or field and what was expected, never panic, and
//! leave no output that could pass for a complete result. Faults during a
//! run (exit 3) are in `tests/tests/{graph,faults,two_site}.rs`: garbage and
//! foreign-version samples injected on a topic are rejected and counted
//! (`graph::foreign_samples_on_a_topic_are_rejected_counted_and_harmless`), an
//! out-of-range command trips an interlock (`graph::interlock_…`).

use std::{
    path::{Path, PathBuf},
    process::Command,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rths-bad-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One bad input: the command line, what stderr must name, and an output
/// path that must not exist afterwards.
struct Case {
    what: &'static str,
    args: Vec<String>,
    env: Vec<(&'static str, PathBuf)>,
    needles: Vec<&'static str>,
    no_output: Option<PathBuf>,
}

fn case(what: &'static str, args: &[&str], needles: &[&'static str]) -> Case {
    Case {
        what,
        args: args.iter().map(|s| s.to_string()).collect(),
        env: Vec::new(),
        needles: needles.to_vec(),
        no_output: None,
    }
}

impl Case {
    fn env(mut self, k: &'static str, v: &Path) -> Self {
        self.env.push((k, v.to_path_buf()));
        self
    }

    fn no_output(mut self, p: &Path) -> Self {
        self.no_output = Some(p.to_path_buf());
        self
    }

    /// Runs the case; the problems found, empty when it behaves.
    fn check(&self) -> Vec<String> {
        let mut c = Command::new(env!("CARGO_BIN_EXE_rths"));
        c.args(&self.args).current_dir(root());
        for (k, v) in &self.env {
            c.env(k, v);
        }
        let o = c.output().expect("run rths");
        let err = String::from_utf8_lossy(&o.stderr);
        let mut bad = Vec::new();
        if o.status.code() != Some(2) {
            bad.push(format!("exit {:?}, expected 2", o.status.code()));
        }
        for n in &self.needles {
            if !err.contains(n) {
                bad.push(format!("message lacks {n:?}"));
            }
        }
        if err.contains("panicked") {
            bad.push("panicked".into());
        }
        if let Some(p) = &self.no_output
            && p.exists()
        {
            bad.push(format!("{} was written", p.display()));
        }
        if !bad.is_empty() {
            bad.push(format!("stderr: {}", err.trim()));
        }
        bad
    }
}

/// A shipped model file with `edit` applied, beside a copy of the structure
/// files so the relative reference resolves; returns its path.
fn model(dir: &Path, name: &str, base: &str, edit: impl Fn(String) -> String) -> String {
    let models = dir.join(format!("{name}/models"));
    let structures = dir.join(format!("{name}/structures"));
    std::fs::create_dir_all(&models).unwrap();
    std::fs::create_dir_all(&structures).unwrap();
    let f = "mck-eq-3.41.toml";
    std::fs::copy(
        root().join("configs/structures").join(f),
        structures.join(f),
    )
    .unwrap();
    let text = std::fs::read_to_string(root().join(format!("configs/models/{base}.toml"))).unwrap();
    let p = models.join(format!("{name}.toml"));
    std::fs::write(&p, edit(text)).unwrap();
    p.display().to_string()
}

/// `launch/all-simulated.toml` with `edit` applied and the model made absolute.
fn launch(dir: &Path, name: &str, base: &str, edit: impl Fn(String) -> String) -> String {
    let text = std::fs::read_to_string(root().join(format!("launch/{base}.toml")))
        .unwrap()
        .replace(
            "\"../configs",
            &format!("\"{}/configs", root().canonicalize().unwrap().display()),
        );
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, edit(text)).unwrap();
    p.display().to_string()
}

/// `configs/benchmark/case-1.toml` with `edit` applied and its structure
/// reference made absolute.
fn bench_model(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> String {
    let structure = root().join("configs/benchmark/structures/case-1.toml");
    let text = std::fs::read_to_string(root().join("configs/benchmark/case-1.toml"))
        .unwrap()
        .replace(
            "file = \"structures/case-1.toml\"",
            &format!("file = {:?}", structure.display().to_string()),
        );
    write(dir, &format!("{name}.toml"), &edit(text))
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// A measurement table of 1 s of POFF at 5 kHz (`rths simulate`), and an
/// MCAP of the same run.
fn tables(dir: &Path) -> (String, String) {
    let (csv, mcap) = (dir.join("run.csv"), dir.join("run.mcap"));
    for out in [&csv, &mcap] {
        let o = Command::new(env!("CARGO_BIN_EXE_rths"))
            .args([
                "simulate",
                "--model",
                "configs/models/shake-table-poff.toml",
            ])
            .args(["--duration", "1", "--out"])
            .arg(out)
            .current_dir(root())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    (csv.display().to_string(), mcap.display().to_string())
}

/// `csv` with `column` removed, or with one cell replaced.
fn edit_table(csv: &str, dir: &Path, name: &str, drop: Option<&str>, cell: Option<&str>) -> String {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    if let Some(c) = drop {
        let i = lines[0].iter().position(|h| h == c).unwrap();
        for l in &mut lines {
            l.remove(i);
        }
    }
    if let Some(v) = cell {
        lines[5][1] = v.to_string();
    }
    let out: Vec<String> = lines.iter().map(|l| l.join(",")).collect();
    write(dir, name, &(out.join("\n") + "\n"))
}

#[test]
fn every_bad_input_exits_2_naming_the_file_or_field() {
    let d = tmp("suite");
    let poff = "configs/models/shake-table-poff.toml";
    let (csv, mcap) = tables(&d);
    let nan = write(&d, "nan.csv", "t,a\n0,0\n0.01,0.1\n0.02,nan\n");
    let inf = write(&d, "inf.csv", "t,a\n0,0\n0.01,inf\n");
    let empty = write(&d, "empty.csv", "");
    let nonuniform = write(
        &d,
        "nonuniform.csv",
        "t,a\n0,0\n0.01,0.1\n0.03,0.2\n0.04,0\n",
    );
    let rows: String = (0..100)
        .map(|i| format!("{},{i}\n", f64::from(i) * 0.001))
        .collect();
    let x9 = write(&d, "x9.csv", &format!("t,x9\n{rows}"));
    let foreign = write(&d, "foreign.mcap", "this is not an MCAP file");
    let truncated = d.join("truncated.mcap");
    let bytes = std::fs::read(&mcap).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let truncated = truncated.display().to_string();
    let exported = d.join("exported.csv");
    // A short hammer test: one hit on each floor, 6 s apart.
    let hammer = d.join("hammer.csv").display().to_string();
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args([
            "synth",
            "--hammer-test",
            "--model",
            "configs/models/uncontrolled.toml",
            "--hits",
            "1",
            "--hit-spacing",
            "6",
            "--rate",
            "1000",
            "--out",
            &hammer,
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let no_records = tmp("no-records");
    let sfile_unit = {
        let m = model(&d, "unit", "shake-table-poff", |t| t);
        let s = Path::new(&m)
            .parent()
            .unwrap()
            .join("../structures/mck-eq-3.41.toml");
        let text = std::fs::read_to_string(&s)
            .unwrap()
            .replace("\"kN/m\"", "\"furlong\"");
        std::fs::write(&s, text).unwrap();
        m
    };
    let mut cases = vec![
        // Model and structure files.
        case(
            "model: missing field",
            &[
                "simulate",
                "--model",
                &model(&d, "missing", "shake-table-poff", |t| {
                    t.replace("rate_hz = 5000.0", "")
                }),
            ],
            &["missing.toml", "rate_hz"],
        ),
        case(
            "model: malformed TOML",
            &[
                "simulate",
                "--model",
                &model(&d, "malformed", "shake-table-poff", |t| {
                    t.replace("[run]", "[run")
                }),
            ],
            &["malformed.toml", "line"],
        ),
        case(
            "model: wrong type",
            &[
                "simulate",
                "--model",
                &model(&d, "type", "shake-table-poff", |t| {
                    t.replace("rate_hz = 5000.0", "rate_hz = \"fast\"")
                }),
            ],
            &["type.toml", "rate_hz", "expected f64"],
        ),
        case(
            "model: negative rate",
            &[
                "simulate",
                "--model",
                &model(&d, "rate", "shake-table-poff", |t| {
                    t.replace("rate_hz = 5000.0", "rate_hz = -5.0")
                }),
            ],
            &["rate.toml", "run.rate_hz"],
        ),
        case(
            "model: unknown damper model",
            &[
                "simulate",
                "--model",
                &model(&d, "damper", "shake-table-poff", |t| {
                    t.replace("model = \"spencer\"", "model = \"magic\"")
                }),
            ],
            &["damper.toml", "damper.model", "magic"],
        ),
        case(
            "model: tracking bandwidth above Nyquist",
            &[
                "simulate",
                "--model",
                &model(&d, "riac", "rths-sa-riac", |t| {
                    t.replace("# feedback_hz = 39.9", "feedback_hz = 4000.0")
                }),
            ],
            &["riac.toml", "tracking.feedback_hz", "below 2500 (Nyquist)"],
        ),
        case(
            "model: perturbation out of range",
            &[
                "simulate",
                "--model",
                &model(&d, "pert", "rths-sa-inverse", |t| {
                    t.replace("perturbation = 0.2", "perturbation = 1.5")
                }),
            ],
            &["pert.toml", "actuator.perturbation", "[0, 1)"],
        ),
        case(
            "model: transfer-function without den",
            &[
                "simulate",
                "--model",
                &model(&d, "tf-noden", "rths-sa", |t| {
                    t.replace(
                        "model = \"purdue-avg-eq-6.2c\"",
                        "model = \"transfer-function\"\nnum = [1.0]",
                    )
                }),
            ],
            &["tf-noden.toml", "actuator.num", "needs num and den"],
        ),
        case(
            "model: unstable transfer function",
            &[
                "simulate",
                "--model",
                &model(&d, "tf-unstable", "rths-sa", |t| {
                    t.replace(
                        "model = \"purdue-avg-eq-6.2c\"",
                        "model = \"transfer-function\"\nnum = [1.0]\nden = [1.0, -2.0, 100.0]",
                    )
                }),
            ],
            &["tf-unstable.toml", "actuator.den", "unstable"],
        ),
        case(
            "model: actuator delay out of range",
            &[
                "simulate",
                "--model",
                &model(&d, "tf-delay", "rths-sa", |t| {
                    t.replace(
                        "model = \"purdue-avg-eq-6.2c\"",
                        "model = \"purdue-avg-eq-6.2c\"\ndelay_s = -0.01",
                    )
                }),
            ],
            &["tf-delay.toml", "actuator.delay_s", "[0, 1] s"],
        ),
        case(
            "model: num beside a named actuator",
            &[
                "simulate",
                "--model",
                &model(&d, "tf-named", "rths-sa", |t| {
                    t.replace(
                        "model = \"purdue-avg-eq-6.2c\"",
                        "model = \"purdue-avg-eq-6.2c\"\nnum = [1.0]",
                    )
                }),
            ],
            &["tf-named.toml", "actuator.num", "transfer-function"],
        ),
        case(
            "model: a tracking model file that is not there",
            &[
                "simulate",
                "--model",
                &model(&d, "track-file", "rths-sa-inverse", |t| {
                    t.replace(
                        "model = \"purdue-avg-eq-6.2c\"   # designed",
                        "model = \"no-such-actuator.toml\"   # designed",
                    )
                }),
            ],
            &[
                "track-file.toml",
                "tracking.model",
                "no-such-actuator.toml",
                "cannot read",
            ],
        ),
        case(
            "model: an actuator file without [actuator]",
            &["simulate", "--model", &{
                let m = model(&d, "act-file", "rths-sa", |t| {
                    t.replace(
                        "model = \"purdue-avg-eq-6.2c\"",
                        "model = \"empty-actuator.toml\"",
                    )
                });
                let dir = Path::new(&m).parent().unwrap().to_path_buf();
                std::fs::write(
                    dir.join("empty-actuator.toml"),
                    "[identified]\nrate_hz = 5000.0\n",
                )
                .unwrap();
                m
            }],
            &["act-file.toml", "actuator.model", "no [actuator] table"],
        ),
        case(
            "model: tracking guard out of range",
            &[
                "simulate",
                "--model",
                &model(&d, "guard", "rths-sa-riac", |t| {
                    t.replace("[sensors]", "[tracking.guard]\ngrowth = 0.5\n\n[sensors]")
                }),
            ],
            &["guard.toml", "tracking.guard.growth"],
        ),
        case(
            "model: unknown tracking guard action",
            &[
                "simulate",
                "--model",
                &model(&d, "guard-act", "rths-sa-riac", |t| {
                    t.replace(
                        "[sensors]",
                        "[tracking.guard]\non_trip = \"pray\"\n\n[sensors]",
                    )
                }),
            ],
            &["guard-act.toml", "[tracking]", "pray", "abort"],
        ),
        case(
            "excite: a band above Nyquist",
            &[
                "excite",
                &launch(&d, "excite-band", "all-simulated", |t| t),
                "--test",
                "actuator",
                "--band",
                "4000",
                "--out",
                &d.join("excite-band.csv").display().to_string(),
            ],
            &["--band", "Nyquist"],
        )
        .no_output(&d.join("excite-band.csv")),
        case(
            "identify actuator: --out into a missing folder",
            &[
                "identify",
                "actuator",
                &{
                    let data = d.join("open-loop.csv");
                    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
                        .args(["excite", "launch/all-simulated.toml", "--test", "actuator"])
                        .args(["--duration", "4", "--out"])
                        .arg(&data)
                        .current_dir(root())
                        .output()
                        .unwrap();
                    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
                    data.display().to_string()
                },
                "--out",
                &d.join("no/such/dir/actuator.toml").display().to_string(),
            ],
            &["--out", "actuator.toml"],
        ),
        case(
            "model: negative interlock limit",
            &[
                "simulate",
                "--model",
                &model(&d, "limit", "rths-sa", |t| {
                    t.replace("stroke_m = 0.075", "stroke_m = -0.075")
                }),
            ],
            &["limit.toml", "limits.stroke_m"],
        ),
        case(
            "structure: wrong unit",
            &["simulate", "--model", &sfile_unit],
            &["mck-eq-3.41.toml", "stiffness_unit", "furlong"],
        ),
        case(
            "model: file does not exist",
            &["simulate", "--model", "configs/models/nope.toml"],
            &["nope.toml", "cannot read"],
        ),
        // Ground-motion records.
        case(
            "record: NaN",
            &[
                "simulate", "--model", poff, "--record", &nan, "--units", "g",
            ],
            &["nan.csv:4", "non-finite"],
        ),
        case(
            "record: inf",
            &[
                "simulate", "--model", poff, "--record", &inf, "--units", "g",
            ],
            &["inf.csv:3", "non-finite"],
        ),
        case(
            "record: empty file",
            &[
                "simulate", "--model", poff, "--record", &empty, "--units", "g",
            ],
            &["empty.csv", "at least two samples"],
        ),
        case(
            "record: non-uniform time (dt changes)",
            &[
                "simulate",
                "--model",
                poff,
                "--record",
                &nonuniform,
                "--units",
                "g",
            ],
            &["nonuniform.csv:4", "non-uniform time", "dt = 0.01 s"],
        ),
        case(
            "record: no unit",
            &["simulate", "--model", poff, "--record", &nan],
            &["ground_motion.units"],
        ),
        case(
            "record: unknown unit",
            &[
                "simulate", "--model", poff, "--record", &nan, "--units", "ft/s^2",
            ],
            &["ground_motion.units", "ft/s^2"],
        ),
        case(
            "record: unknown name",
            &["simulate", "--model", poff, "--record", "northridge"],
            &["ground_motion.record", "northridge"],
        ),
        case(
            "record: seed record not downloaded",
            &["simulate", "--model", poff, "--record", "kobe"],
            &["RSN 1119", "Takarazuka", "kobe.AT2"],
        )
        .env("RTHS_RECORDS", &no_records),
        // Outputs.
        case(
            "output: unknown format",
            &[
                "simulate",
                "--model",
                poff,
                "--out",
                &d.join("x.txt").display().to_string(),
            ],
            &["--out", ".csv, .mcap or .mat"],
        )
        .no_output(&d.join("x.txt")),
        // Measurement tables.
        case(
            "table: no floor channel",
            &["compare", &x9, &x9],
            &["x9.csv", "no floor channel"],
        ),
        case(
            "table: non-uniform time",
            &[
                "compare",
                &write(&d, "gap.csv", "t,x1\n0,1\n0.1,2\n0.3,3\n"),
                &csv,
            ],
            &["gap.csv", "non-uniform time"],
        ),
        case(
            "table: text in a number",
            &[
                "compare",
                &csv,
                &edit_table(&csv, &d, "text.csv", None, Some("abc")),
            ],
            &["text.csv:6", "ag", "not a number"],
        ),
        case(
            "table: no time column",
            &[
                "compare",
                &csv,
                &edit_table(&csv, &d, "not.csv", Some("t"), None),
            ],
            &["not.csv", "no time column"],
        ),
        case(
            "table: no excitation column for diagnose",
            &[
                "diagnose",
                "--model",
                poff,
                &edit_table(&csv, &d, "noag.csv", Some("ag"), None),
            ],
            &["noag.csv", "\"ag\""],
        ),
        case(
            "table: no command column for identify",
            &["identify", "actuator", &csv],
            &["run.csv", "x_cmd"],
        ),
        // Logs.
        case(
            "log: foreign file",
            &["log", "info", &foreign],
            &["foreign.mcap", "MCAP"],
        ),
        case(
            "log: foreign file, export",
            &["log", "export", &foreign, "--csv"],
            &["foreign.mcap"],
        ),
        case(
            "log: truncated",
            &["log", "info", &truncated],
            &["truncated.mcap", "ends early", "rths log recover"],
        ),
        case(
            "log: truncated, export",
            &[
                "log",
                "export",
                &truncated,
                "--csv",
                "--out",
                &exported.display().to_string(),
            ],
            &["truncated.mcap", "ends early"],
        )
        .no_output(&exported),
        case(
            "log: truncated, compare",
            &["compare", &csv, &truncated],
            &["truncated.mcap"],
        ),
        case(
            "log: missing",
            &["log", "info", &d.join("missing.mcap").display().to_string()],
            &["missing.mcap", "cannot read"],
        ),
        // Launch files.
        case(
            "launch: malformed",
            &[
                "launch",
                &launch(&d, "l-malformed", "all-simulated", |t| {
                    t.replace("[sites.local]", "[sites.local")
                }),
            ],
            &["l-malformed.toml"],
        ),
        case(
            "launch: --live not an address",
            &["launch", "launch/all-simulated.toml", "--live", "localhost"],
            &["--live localhost", "host:port"],
        ),
        case(
            "launch: [live] rate",
            &[
                "launch",
                &launch(&d, "l-live", "all-simulated", |t| {
                    format!("live = {{ rate_hz = 0.0 }}\n{t}")
                }),
            ],
            &["live.rate_hz", "positive"],
        ),
        case(
            "launch: [live] cert without key",
            &[
                "launch",
                &launch(&d, "l-live-tls", "all-simulated", |t| {
                    format!("live = {{ cert = \"live.pem\" }}\n{t}")
                }),
            ],
            &["l-live-tls.toml", "cert and key"],
        ),
        case(
            "live probe: not a WebSocket address",
            &["live", "probe", "http://127.0.0.1:8765"],
            &["http://127.0.0.1:8765", "ws://"],
        ),
        case(
            "log export: MAT to standard output",
            &["log", "export", &mcap, "--format", "mat"],
            &["--format mat", "--out"],
        ),
        case(
            "launch: unknown mode",
            &[
                "launch",
                &launch(&d, "l-mode", "all-simulated", |t| {
                    t.replace("mode = \"lockstep\"", "mode = \"fast\"")
                }),
            ],
            &["l-mode.toml", "mode"],
        ),
        case(
            "launch: unknown node",
            &[
                "launch",
                &launch(&d, "l-node", "all-simulated", |t| {
                    t.replace("name = \"plant\"", "name = \"plantx\"")
                }),
            ],
            &["l-node.toml", "plant"],
        ),
        case(
            "launch: unknown site",
            &[
                "launch",
                &launch(&d, "l-site", "all-simulated", |t| {
                    t.replacen("site = \"local\"", "site = \"mars\"", 1)
                }),
            ],
            &["l-site.toml", "site", "mars"],
        ),
        case(
            "launch: not an endpoint",
            &[
                "launch",
                &launch(&d, "l-endpoint", "all-simulated", |t| {
                    t.replacen("listen = \"tcp/127.0.0.1:47401\"", "listen = \"47401\"", 1)
                }),
            ],
            &["l-endpoint.toml", "listen"],
        ),
        case(
            "launch: a Unix socket at a relative path",
            &[
                "launch",
                &launch(&d, "l-socket", "all-simulated-by-site", |t| {
                    t.replace(
                        "unixsock-stream//tmp/rths-by-site-physical.sock",
                        "unixsock-stream/physical.sock",
                    )
                }),
            ],
            &["l-socket.toml", "nodes[4].listen", "absolute socket path"],
        ),
        case(
            "launch: model missing",
            &[
                "launch",
                &launch(&d, "l-model", "all-simulated", |t| {
                    t.replace("rths-sa.toml", "nope.toml")
                }),
            ],
            &["nope.toml", "cannot read"],
        ),
        case(
            "launch: via not a host",
            &[
                "launch",
                &launch(&d, "l-via", "two-site", |t| {
                    t.replace(
                        "launcher = \"tcp/10.77.0.2:47500\"",
                        "launcher = \"tcp/10.77.0.2:47500\"\nvia = \"tcp/1.2.3.4\"",
                    )
                }),
                "--site",
                "physical",
                "--run",
                "r",
            ],
            &["l-via.toml", "sites.physical.via"],
        ),
        case(
            "launch: one process on two sites",
            &[
                "launch",
                &launch(&d, "l-proc-sites", "two-site", |t| {
                    t.replace("tcp/10.77.0.2:47503", "tcp/10.77.0.1:47502")
                }),
                "--site",
                "physical",
                "--run",
                "r",
            ],
            &[
                "l-proc-sites.toml",
                "nodes[4].listen",
                "one process, on one site",
            ],
        ),
        // A process of several nodes has one certificate, named after it.
        case(
            "launch: [security] without a shared process's certificate",
            &[
                "launch",
                &launch(&d, "l-proc-tls", "all-simulated-by-site", |t| {
                    let _ = std::fs::write(d.join("ca.pem"), "");
                    let _ = std::fs::create_dir_all(d.join("certs"));
                    format!(
                        "{}\n[security]\nca = \"ca.pem\"\ncerts = \"certs\"\n",
                        t.replace("\"tcp/", "\"tls/")
                            .replace(
                                "unixsock-stream//tmp/rths-by-site-numerical.sock",
                                "tls/127.0.0.1:47411"
                            )
                            .replace(
                                "unixsock-stream//tmp/rths-by-site-physical.sock",
                                "tls/127.0.0.1:47412"
                            )
                    )
                }),
            ],
            &[
                "security.certs",
                "ground-motion+numerical+damper+logger.pem",
                "not found",
            ],
        ),
        case(
            "launch: two CPUs for one process",
            &[
                "launch",
                &launch(&d, "l-cpus", "all-simulated-by-site", |t| {
                    t.replace("name = \"plant\"", "name = \"plant\"\ncpu = 0")
                }),
            ],
            &["l-cpus.toml", "nodes[5].cpu", "actuator's 1"],
        ),
        case(
            "node: a CPU this host does not have",
            &[
                "node",
                "actuator",
                "plant",
                "--launch",
                &launch(&d, "l-cpu-absent", "all-simulated-by-site", |t| {
                    t.replace("cpu = 1", "cpu = 1000")
                        .replace("mode = \"lockstep\"", "mode = \"realtime\"")
                }),
                "--run",
                "r",
            ],
            &["l-cpu-absent.toml", "actuator", "cpu = 1000", "online"],
        ),
        case(
            "launch: realtime_priority out of range",
            &[
                "launch",
                &launch(&d, "l-rtprio", "all-simulated", |t| {
                    t.replace("realtime_priority = 0 ", "realtime_priority = 120 ")
                }),
            ],
            &["l-rtprio.toml", "realtime_priority", "1–99", "120"],
        ),
        case(
            "launch: max_lag_s not a positive time",
            &[
                "launch",
                &launch(&d, "l-lag", "all-simulated", |t| {
                    t.replace("max_lag_s = 0.5 ", "max_lag_s = -1.0 ")
                }),
            ],
            &["l-lag.toml", "max_lag_s", "positive time in s", "-1"],
        ),
        case(
            "launch: network_priority above realtime_priority",
            &[
                "launch",
                &launch(&d, "l-netprio", "all-simulated-by-site", |t| {
                    t.replace(
                        "realtime_priority = 50 ",
                        "realtime_priority = 50\nnetwork_priority = 60 ",
                    )
                }),
            ],
            &[
                "l-netprio.toml",
                "network_priority",
                "realtime_priority (50)",
                "60",
            ],
        ),
        case(
            "node: one node of a shared process started alone",
            &[
                "node",
                "plant",
                "--launch",
                "launch/all-simulated-by-site.toml",
                "--run",
                "r",
            ],
            &[
                "all-simulated-by-site.toml",
                "actuator, plant",
                "rths node actuator plant",
            ],
        ),
        // The logger cannot make its out_dir (a file is in the way): its
        // process exits 2 at once, its other nodes with it, instead of
        // waiting startup_timeout_s for a start that never comes (exit 3).
        case(
            "node: one node of a shared process fails at setup",
            &[
                "node",
                "ground-motion",
                "numerical",
                "damper",
                "logger",
                "--launch",
                &launch(&d, "l-proc-outdir", "all-simulated-by-site", |t| {
                    t.replace(
                        "out_dir = \"../out\"",
                        &format!("out_dir = {:?}", format!("{nan}/out")),
                    )
                    .replace("startup_timeout_s = 30.0", "startup_timeout_s = 120.0")
                }),
                "--run",
                "r",
            ],
            &["logger: error", "out_dir", "nan.csv/out"],
        ),
        case(
            "launch: --rtt-ms for one site",
            &[
                "launch",
                "launch/wan.toml",
                "--site",
                "numerical",
                "--run",
                "r",
                "--rtt-ms",
                "250",
            ],
            &["--rtt-ms", "no --site"],
        ),
        case(
            "launch: --rtt-ms below the link's jitter",
            &["launch", "launch/wan.toml", "--rtt-ms", "10"],
            &["--rtt-ms 10", "jitter_ms (40 ms)"],
        ),
        case(
            "launch: --site without --run",
            &["launch", "launch/two-site.toml", "--site", "numerical"],
            &["--run"],
        ),
        case(
            "launch: unknown --site",
            &[
                "launch",
                "launch/two-site.toml",
                "--site",
                "moon",
                "--run",
                "r",
            ],
            &["--site", "moon"],
        ),
        case(
            "launch: bad run id",
            &["launch", "launch/all-simulated.toml", "--run", "a/b"],
            &["--run"],
        ),
        // The lab's target: a layout that is not one, named by its field,
        // from `rths launch` and from `rths target` alike.
        case(
            "launch: udp plant without [target]",
            &[
                "launch",
                &launch(&d, "l-udp", "all-simulated", |t| {
                    t.replace("backend = \"sim\"", "backend = \"udp\"")
                }),
            ],
            &["l-udp.toml", "nodes[4]", "[target] table"],
        ),
        case(
            "launch: target layout with an unknown type",
            &[
                "launch",
                &launch(&d, "l-ty", "lab-target", |t| {
                    t.replace(
                        "{ field = \"time_s\", type = \"f64\" }",
                        "{ field = \"time_s\", type = \"f16\" }",
                    )
                }),
            ],
            &[
                "l-ty.toml",
                "target.command[2].type",
                "unknown type \"f16\"",
            ],
        ),
        case(
            "target: a field twice",
            &[
                "target",
                &launch(&d, "l-twice", "lab-target", |t| {
                    t.replace(
                        "{ field = \"force_N\", type = \"f64\" }",
                        "{ field = \"displacement_m\", type = \"f64\" }",
                    )
                }),
            ],
            &[
                "l-twice.toml",
                "target.measurement[3].field",
                "displacement_m appears twice",
            ],
        ),
        case(
            "target: a required field missing",
            &[
                "target",
                &launch(&d, "l-missing", "lab-target", |t| {
                    t.replace("  { field = \"enable\", type = \"f64\" },", "")
                }),
            ],
            &["target.command", "no field enable"],
        ),
        case(
            "target: a layout of another size than the target expects",
            &[
                "target",
                &launch(&d, "l-size", "lab-target", |t| {
                    t.replace("command_bytes = 48", "command_bytes = 44")
                }),
            ],
            &["target.command_bytes", "expects 44 bytes", "add up to 48"],
        ),
        case(
            "target: a fault option out of range",
            &["target", "launch/lab-target.toml", "--drop", "1.5"],
            &["--drop", "[0, 1)"],
        ),
        // Effects and the relay.
        case(
            "synth: unknown effect",
            &[
                "synth",
                "--model",
                poff,
                "--effect",
                "warp:k=1",
                "--out",
                &d.join("s1.csv").display().to_string(),
            ],
            &["--effect warp", "time_offset"],
        )
        .no_output(&d.join("s1.csv")),
        case(
            "synth: effect parameter of the wrong type",
            &[
                "synth",
                "--model",
                poff,
                "--effect",
                "time_offset:seconds=abc",
                "--out",
                &d.join("s2.csv").display().to_string(),
            ],
            &["time_offset:seconds=abc", "expected f64"],
        )
        .no_output(&d.join("s2.csv")),
        case(
            "relay: loss out of range",
            &[
                "relay",
                "launch/two-site.toml",
                "--site",
                "physical",
                "--loss",
                "2",
            ],
            &["--loss", "[0, 1)"],
        ),
        case(
            "benchmark: a specimen on a named actuator",
            &[
                "benchmark",
                "--model",
                &bench_model(&d, "bench-no-csi", |t| {
                    t.replace("model = \"csi\"", "model = \"hit-eq-6.1\"")
                }),
            ],
            &["actuator.model", "\"csi\""],
        ),
        case(
            "benchmark: a negative specimen damping ratio",
            &[
                "benchmark",
                "--model",
                &bench_model(&d, "bench-zeta", |t| {
                    t.replace("damping_ratio = 0.0097", "damping_ratio = -0.01")
                }),
            ],
            &["specimen.damping_ratio", "≥ 0"],
        ),
        case(
            "benchmark: a specimen heavier than its floor",
            &[
                "benchmark",
                "--model",
                &bench_model(&d, "bench-heavy", |t| {
                    t.replace("mass_kg = 29.13", "mass_kg = 2000.0")
                }),
            ],
            &["specimen", "not physical", "mass"],
        ),
        case(
            "benchmark: --trials without an uncertainty",
            &[
                "benchmark",
                "--trials",
                "3",
                "--model",
                &bench_model(&d, "bench-certain", |t| {
                    let (head, rest) = t.split_once("[actuator.uncertainty]").unwrap();
                    let (_, tail) = rest.split_once("[tracking]").unwrap();
                    format!("{head}[tracking]{tail}")
                }),
            ],
            &["--trials", "[actuator.uncertainty]"],
        ),
        case(
            "benchmark: a tracking file without ki",
            &[
                "benchmark",
                "--model",
                "configs/benchmark/case-1.toml",
                "--tracking",
                &write(&d, "pi.toml", "[tracking]\nkind = \"pi-lead\"\nkp = 2.0\n"),
            ],
            &["pi.toml", "ki"],
        ),
        case(
            "diagnose: a model file given as the measurement",
            &[
                "diagnose",
                "--model",
                "configs/models/five-story.toml",
                "configs/models/five-story.toml",
            ],
            &["five-story.toml", "measurement"],
        ),
        case(
            "simulate: a structure of nine DOFs",
            &["simulate", "--model", &{
                let n = 9;
                let rows = |f: &dyn Fn(usize, usize) -> f64| {
                    (0..n)
                        .map(|i| {
                            let r: Vec<String> =
                                (0..n).map(|j| format!("{:.1}", f(i, j))).collect();
                            format!("[{}]", r.join(", "))
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                let eye = |i: usize, j: usize| if i == j { 1000.0 } else { 0.0 };
                let k = |i: usize, j: usize| if i == j { 2e6 } else { 0.0 };
                write(
                    &d,
                    "nine.toml",
                    &format!(
                        "name = \"nine\"\nmass_unit = \"kg\"\nstiffness_unit = \"N/m\"\nmass = [{}]\nstiffness = [{}]\nmodal_damping = [{}]\n",
                        rows(&eye),
                        rows(&k),
                        vec!["0.02"; n].join(", ")
                    ),
                );
                let text = std::fs::read_to_string(root().join("configs/models/five-story.toml"))
                    .unwrap()
                    .replace(
                        "file = \"../structures/shear-5-story.toml\"",
                        &format!("file = {:?}", d.join("nine.toml").display().to_string()),
                    );
                write(&d, "nine-model.toml", &text)
            }],
            &["structure", "1 to 8 DOFs", "9 DOFs"],
        ),
        case(
            "identify structure: no force or ground column",
            &[
                "identify",
                "structure",
                &x9,
                "--structure",
                "configs/structures/baseline-eq-3.39.toml",
                "--out",
                &d.join("id-none.toml").display().to_string(),
            ],
            &["x9.csv", "neither a hammer test", "ag"],
        )
        .no_output(&d.join("id-none.toml")),
        case(
            "identify structure: a clipped hit",
            &[
                "identify",
                "structure",
                &{
                    let mut t = String::from("t,f1,a1,a2,a3\n");
                    for i in 0..20_000 {
                        let f = if (5_000..5_010).contains(&i) {
                            100.0
                        } else {
                            0.0
                        };
                        t.push_str(&format!("{},{f},0,0,0\n", f64::from(i) / 5000.0));
                    }
                    write(&d, "clipped.csv", &t)
                },
                "--structure",
                "configs/structures/baseline-eq-3.39.toml",
                "--out",
                &d.join("id-clipped.toml").display().to_string(),
            ],
            &["clipped", "1.000 s", "floor 1"],
        ),
        case(
            "identify structure: fewer modes than DOFs",
            &[
                "identify",
                "structure",
                &hammer,
                "--structure",
                "configs/structures/baseline-eq-3.39.toml",
                "--order",
                "2",
                "--out",
                &d.join("id-few.toml").display().to_string(),
            ],
            &["physical modes below", "3 DOFs"],
        )
        .no_output(&d.join("id-few.toml")),
        case(
            "identify structure: an order above the data's rank",
            &[
                "identify",
                "structure",
                &hammer,
                "--structure",
                "configs/structures/baseline-eq-3.39.toml",
                "--rows",
                "10",
                "--columns",
                "20",
                "--order",
                "40",
                "--out",
                &d.join("id-rank.toml").display().to_string(),
            ],
            &["order 40", "rank"],
        ),
        case(
            "identify structure: MCK weights of the wrong size",
            &[
                "identify",
                "structure",
                &hammer,
                "--structure",
                "configs/structures/baseline-eq-3.39.toml",
                "--weights",
                "1,1,1",
                "--out",
                &d.join("id-w.toml").display().to_string(),
            ],
            &["--weights", "3 values", "needs 9"],
        )
        .no_output(&d.join("id-w.toml")),
        case(
            "update structure: damping in percent",
            &[
                "update",
                "structure",
                "--structure",
                "configs/structures/baseline-eq-3.39.toml",
                "--frequencies",
                "2.88,8.10,12.34",
                "--damping",
                "0.57,0.21,0.15",
                "--out",
                &d.join("upd.toml").display().to_string(),
            ],
            &["--damping", "fractions"],
        ),
        case(
            "relay: site without via",
            &["relay", "launch/two-site.toml", "--site", "physical"],
            &["sites.physical.via"],
        ),
    ];
    // One failure report for the whole suite.
    let mut failures = Vec::new();
    for (i, c) in cases.iter_mut().enumerate() {
        let bad = c.check();
        println!(
            "{:>2}. {:<48} {}",
            i + 1,
            c.what,
            if bad.is_empty() { "ok" } else { "FAILED" }
        );
        if !bad.is_empty() {
            failures.push(format!("{}. {}: {}", i + 1, c.what, bad.join("; ")));
        }
    }
    assert!(cases.len() >= 20);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
