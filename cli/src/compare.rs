//! `rths compare <reference> <candidate>`: the seed's evaluation criteria
//! (Table 3.1) per floor after its post-processing (Sec. 5.2), between any two
//! of a measurement table (CSV), an `rths simulate` output and a run log.

use std::path::{Path, PathBuf};

use anyhow::Result;
use rths_analysis::{
    criteria::{FloorCriteria, moving_normalized_rms_error},
    filter::Butterworth,
    sampling::TimeBase,
};
use rths_app::error::{bad_input, print_stdout};
use rths_models::sample::{MAX_FLOORS, Sample};
use rths_recording::table::{SIMULATE_TOPIC, Table, read_csv, read_mcap};

use crate::log;

#[derive(clap::Args)]
pub struct Args {
    /// Reference (e.g. the shake-table measurement): .csv or .mcap; or
    /// measured FRFs (a table with a column f and pairs like a2/f1, or a
    /// .uff), against a model or structure file as the candidate.
    reference: PathBuf,
    /// Candidate (e.g. the model or the RTHS run): .csv or .mcap; a model
    /// or structure file (.toml) against FRFs.
    candidate: PathBuf,
    #[command(flatten)]
    frf: crate::frf::FrfArgs,
    #[command(flatten)]
    post: PostProcessing,
    /// Window τ of the moving RMS error J7/J8 [s].
    #[arg(long, default_value_t = 1.0)]
    tau: f64,
    /// Write the criteria as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write an HTML report with SVG plots into this directory.
    #[arg(long)]
    report: Option<PathBuf>,
    /// The model that produced the candidate: record the error in the
    /// history ledger beside it.
    #[arg(long)]
    model: Option<PathBuf>,
}

/// The seed's post-processing (Sec. 5.2) as `compare` and `diagnose` take it.
#[derive(clap::Args)]
pub struct PostProcessing {
    /// Time window [s] "START,END" (the seed uses the strong motion: 2–5 s
    /// for El Centro). Default: all the records share.
    #[arg(long, value_parser = parse_window)]
    pub window: Option<(f64, f64)>,
    /// Low-pass cutoff [Hz] of the zero-phase Butterworth filter applied to
    /// both signals (seed: 50 Hz, 5th order).
    #[arg(long, default_value_t = 50.0)]
    pub cutoff: f64,
    /// Filter order.
    #[arg(long, default_value_t = 5)]
    pub order: usize,
    /// Compare the raw signals.
    #[arg(long)]
    pub no_filter: bool,
}

impl PostProcessing {
    /// (order, cutoff) of the low-pass, `None` with `--no-filter`.
    pub fn lowpass(&self) -> Option<(usize, f64)> {
        (!self.no_filter).then_some((self.order, self.cutoff))
    }

    /// Highest frequency a report's PSDs show at `fs` Hz: the cutoff.
    pub fn f_max_hz(&self, fs: f64) -> f64 {
        if self.no_filter {
            fs / 2.0
        } else {
            self.cutoff.min(fs / 2.0)
        }
    }
}

pub fn parse_window(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or("expected START,END in seconds")?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| "START is not a number")?,
        b.trim().parse().map_err(|_| "END is not a number")?,
    );
    if !(a.is_finite() && b.is_finite() && b > a) {
        return Err("END must be after START".into());
    }
    Ok((a, b))
}

/// Reads a table from CSV, a MAT-file, an `rths simulate` MCAP, or a run
/// log MCAP.
pub fn read_table(path: &Path) -> Result<Table> {
    let source = path.display().to_string();
    if path.extension().is_some_and(|e| e == "toml") {
        return Err(bad_input(format!(
            "{source}: a TOML file (a model or structure?) where a measurement was expected: a table (.csv, .mat), a run log (.mcap) or measured FRFs (.csv, .uff)"
        )));
    }
    let bytes =
        std::fs::read(path).map_err(|e| bad_input(format!("{source}: cannot read: {e}")))?;
    let is_mcap = bytes.starts_with(mcap::MAGIC);
    let is_mat = rths_recording::mat::is_mat(&bytes);
    let mut table = if is_mat {
        rths_recording::mat::read(&bytes, &source).map_err(bad_input)?
    } else if is_mcap {
        match read_mcap(&bytes, Some(SIMULATE_TOPIC), &source) {
            Ok(t) => t,
            Err(_) => log::table(&log::read(&bytes, &source)?, &source)?,
        }
    } else {
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| bad_input(format!("{source}: neither MCAP nor UTF-8 text")))?;
        read_csv(text, &source).map_err(bad_input)?
    };
    let it = (table.names.iter())
        .position(|n| n == "t")
        .ok_or_else(|| bad_input(format!("{source}: no time column \"t\"")))?;
    let t = &table.columns[it];
    let n = t.len();
    let base = TimeBase::fit(t).map_err(|e| {
        // CSV rows count from the header (line 1); MCAP and MAT rows from 0.
        let at = if is_mcap || is_mat {
            format!("{source}: sample {}", e.row())
        } else {
            format!("{source}:{}", e.row() + 2)
        };
        bad_input(format!("{at}: {e}"))
    })?;
    if base.is_rounded() {
        eprintln!(
            "note: {source}: t is rounded ({:.2} % of a step at most); the rate fitted over {} rows is {:.6} Hz",
            100.0 * base.jitter,
            n,
            base.rate_hz()
        );
        table.columns[it] = base.times(n);
    }
    Ok(table)
}

/// A channel of the reference and the candidate, post-processed.
type Pair = (Vec<f64>, Vec<f64>);

/// Linear interpolation of `y(t)` at `at`.
fn resample(t: &[f64], y: &[f64], at: &[f64]) -> Vec<f64> {
    let dt = t[1] - t[0];
    at.iter()
        .map(|&x| {
            let pos = ((x - t[0]) / dt).max(0.0);
            let i = (pos.floor() as usize).min(t.len() - 2);
            let f = (pos - i as f64).min(1.0);
            y[i] + f * (y[i + 1] - y[i])
        })
        .collect()
}

/// The post-processed channels two tables share, and the criteria of
/// each floor (Table 3.1 after Sec. 5.2's post-processing).
pub struct Comparison {
    /// The compared window [s].
    pub window_s: (f64, f64),
    pub fs_hz: f64,
    /// Samples in the window.
    pub samples: usize,
    /// The floor channels both have.
    pub channels: Vec<String>,
    /// Each floor both have a channel of.
    pub floors: Vec<Floor>,
    /// Criteria average over the floors (a fraction).
    pub overall: f64,
    /// Each channel both have, filtered and windowed: (reference, candidate).
    pairs: Vec<(String, Pair)>,
    /// The candidate's floor-1 velocity on the window, when it has one.
    v1: Option<Vec<f64>>,
    t0_s: f64,
    filtered: Option<(usize, f64)>,
    tau_s: f64,
}

/// One floor's criteria: J1–J6 of Table 3.1 and the largest moving RMS
/// errors J7/J8 (fractions; NaN where the floor lacks the channel).
pub struct Floor {
    pub floor: usize,
    pub criteria: FloorCriteria,
    pub j7_max: f64,
    pub j8_max: f64,
}

/// Compares `candidate` with `reference` (both with a uniform `t`) on the
/// window (default: their overlap), after the low-pass of `post`; J7/J8
/// over `tau_s`. `names` label them in messages.
pub fn compare(
    reference: &Table,
    candidate: &Table,
    names: (&str, &str),
    post: &PostProcessing,
    tau_s: f64,
) -> Result<Comparison> {
    let (rt, ct) = (reference, candidate);
    let (rtime, ctime) = (
        rt.column("t").unwrap_or_default(),
        ct.column("t").unwrap_or_default(),
    );
    let fs = 1.0 / (rtime[1] - rtime[0]);
    let lo = rtime[0].max(ctime[0]);
    let hi = rtime[rtime.len() - 1].min(ctime[ctime.len() - 1]);
    let (w0, w1) = post.window.unwrap_or((lo, hi));
    if w0 < lo - 1e-9 || w1 > hi + 1e-9 {
        return Err(bad_input(format!(
            "--window {w0},{w1}: outside the overlap of the two records ({lo:.3}–{hi:.3} s)"
        )));
    }
    let idx: Vec<usize> = (0..rtime.len())
        .filter(|&i| rtime[i] >= w0 - 1e-9 && rtime[i] <= w1 + 1e-9)
        .collect();
    if idx.len() < 16 {
        return Err(bad_input(
            "the compared window has fewer than 16 samples".to_string(),
        ));
    }
    let filter = match post.lowpass() {
        None => None,
        Some((order, cutoff)) => Some(
            Butterworth::low_pass(order, cutoff, fs)
                .map_err(|e| bad_input(format!("--cutoff/--order: {e}")))?,
        ),
    };
    // Filter on the full overlap, then window (keeps edge transients out).
    let same_grid = rtime.len() == ctime.len()
        && rtime
            .iter()
            .zip(ctime)
            .all(|(a, b)| (a - b).abs() <= 1e-12 * a.abs().max(1.0));
    let prepare = |r: &[f64], c: &[f64]| -> (Vec<f64>, Vec<f64>) {
        let c = if same_grid {
            c.to_vec()
        } else {
            resample(ctime, c, rtime)
        };
        let (r, c) = match &filter {
            Some(f) => (f.filtfilt(r), f.filtfilt(&c)),
            None => (r.to_vec(), c),
        };
        (
            idx.iter().map(|&i| r[i]).collect(),
            idx.iter().map(|&i| c[i]).collect(),
        )
    };
    // Every channel a comparison may post-process: each floor's x and a,
    // up to the most floors a sample carries, and the damper's fd and xd.
    let pairs: Vec<(String, Pair)> = Sample::channel_names_of(MAX_FLOORS)
        .into_iter()
        .filter_map(|n| {
            let p = prepare(rt.column(&n)?, ct.column(&n)?);
            Some((n, p))
        })
        .collect();
    let pair = |name: &str| pairs.iter().find(|(n, _)| *n == name).map(|(_, p)| p);
    let tau_n = ((tau_s * fs).round() as usize).max(1);
    let mut floors = Vec::new();
    let mut channels = Vec::new();
    for f in 1..=MAX_FLOORS {
        let d = pair(&format!("x{f}"));
        let a = pair(&format!("a{f}"));
        if d.is_some() {
            channels.push(format!("x{f}"));
        }
        if a.is_some() {
            channels.push(format!("a{f}"));
        }
        if d.is_none() && a.is_none() {
            continue;
        }
        let c = FloorCriteria::new(
            d.map(|(r, c)| (c.as_slice(), r.as_slice())),
            a.map(|(r, c)| (c.as_slice(), r.as_slice())),
        );
        let max_of = |p: Option<&Pair>| {
            p.map_or(f64::NAN, |(r, c)| {
                moving_normalized_rms_error(c, r, tau_n)
                    .into_iter()
                    .filter(|v| v.is_finite())
                    .fold(0.0, f64::max)
            })
        };
        floors.push(Floor {
            floor: f,
            criteria: c,
            j7_max: max_of(d),
            j8_max: max_of(a),
        });
    }
    if floors.is_empty() {
        return Err(bad_input(format!(
            "{} and {} share no floor channel (x1, x2, …, a1, a2, …): nothing to compare",
            names.0, names.1
        )));
    }
    let overall: Vec<f64> = floors
        .iter()
        .map(|f| f.criteria.average())
        .filter(|v| v.is_finite())
        .collect();
    let overall = overall.iter().sum::<f64>() / overall.len().max(1) as f64;
    // Floor-1 velocity of the candidate (an `rths simulate` table has it).
    let v1 = ct.column("v1").map(|c| prepare(rtime, c).1);
    Ok(Comparison {
        window_s: (w0, w1),
        fs_hz: fs,
        samples: idx.len(),
        channels,
        floors,
        overall,
        pairs,
        v1,
        t0_s: rtime[idx[0]],
        filtered: post.lowpass(),
        tau_s,
    })
}

impl Comparison {
    /// The criteria table, as `rths compare` prints it.
    pub fn table(&self, names: (&str, &str)) -> String {
        use std::fmt::Write as _;
        let pct = |v: f64| {
            if v.is_finite() {
                format!("{:8.2}", 100.0 * v)
            } else {
                format!("{:>8}", "-")
            }
        };
        let (w0, w1) = self.window_s;
        let mut t = String::new();
        let _ = writeln!(
            t,
            "rths compare: reference {} vs candidate {}\nwindow {w0:.3}–{w1:.3} s ({} samples at {:.0} Hz), {}; J7/J8 over τ = {} s",
            names.0,
            names.1,
            self.samples,
            self.fs_hz,
            self.filtered
                .map_or("unfiltered".to_string(), |(order, cutoff)| format!(
                    "{order}th-order Butterworth {cutoff} Hz, zero-phase"
                )),
            self.tau_s
        );
        let _ = writeln!(t, "channels compared: {}", self.channels.join(", "));
        let header: String = self
            .floors
            .iter()
            .map(|f| format!("  floor {}", f.floor))
            .collect();
        let _ = writeln!(t, "{:<14}{header}", "criterion [%]");
        let names = [
            "J1 rms disp",
            "J2 peak disp",
            "J3 rms accel",
            "J4 peak accel",
            "J5 disp/range",
            "J6 accel/range",
        ];
        let row = |v: &dyn Fn(&Floor) -> f64| -> String {
            self.floors
                .iter()
                .map(|f| format!(" {}", pct(v(f))))
                .collect()
        };
        for (j, name) in names.iter().enumerate() {
            let _ = writeln!(t, "{name:<14}{}", row(&|f| f.criteria.j[j]));
        }
        let _ = writeln!(t, "{:<14}{}", "J7 max", row(&|f| f.j7_max));
        let _ = writeln!(t, "{:<14}{}", "J8 max", row(&|f| f.j8_max));
        let _ = writeln!(t, "{:<14}{}", "average", row(&|f| f.criteria.average()));
        let _ = writeln!(
            t,
            "criteria average over floors: {:.2} %",
            100.0 * self.overall
        );
        t
    }

    /// The summary card of the comparison: the two sides (role, what) and
    /// the criteria per floor against the seed's Table 6.1 bounds.
    pub fn card(&self, compared: [(&str, &str); 2]) -> crate::report::Card {
        use rths_analysis::criteria::{TABLE_6_1_AVERAGE_BOUND, TABLE_6_1_BOUNDS};
        let per = |v: &dyn Fn(&Floor) -> f64| -> Vec<f64> {
            self.floors.iter().map(|f| 100.0 * v(f)).collect()
        };
        let names = [
            "J1 RMS displacement",
            "J2 peak displacement",
            "J3 RMS acceleration",
            "J4 peak acceleration",
            "J5 displacement / range",
            "J6 acceleration / range",
        ];
        let mut criteria: Vec<crate::report::Criterion> = names
            .iter()
            .enumerate()
            .map(|(j, name)| crate::report::Criterion {
                name: (*name).into(),
                values: per(&|f| f.criteria.j[j]),
                bound: Some(100.0 * TABLE_6_1_BOUNDS[j]),
            })
            .collect();
        criteria.push(crate::report::Criterion {
            name: "average J1–J6".into(),
            values: per(&|f| f.criteria.average()),
            bound: Some(100.0 * TABLE_6_1_AVERAGE_BOUND),
        });
        for (name, v) in [
            (
                "J7 max moving RMS displacement",
                &(|f: &Floor| f.j7_max) as &dyn Fn(&Floor) -> f64,
            ),
            ("J8 max moving RMS acceleration", &|f: &Floor| f.j8_max),
        ] {
            criteria.push(crate::report::Criterion {
                name: name.into(),
                values: per(v),
                bound: None,
            });
        }
        crate::report::Card {
            compared: compared
                .iter()
                .map(|(r, w)| (r.to_string(), w.to_string()))
                .chain([(
                    "window".to_string(),
                    format!("{:.2}–{:.2} s at {} Hz", self.window_s.0, self.window_s.1, self.fs_hz),
                )])
                .collect(),
            columns: self.floors.iter().map(|f| format!("floor {}", f.floor)).collect(),
            unit: "%".into(),
            bounds_from: "each criterion's largest value in the seed's Table 6.1, over the RTHS runs it verified against the shake table (three records, passive-off, passive-on and semi-active, floors 1–3)".into(),
            criteria,
            verdict: None,
        }
    }

    /// The HTML report of the comparison in `dir` (its `index.html`), the
    /// two sides labelled `labels` and named `names`; returns how many
    /// plots it drew.
    pub fn write_report(
        &self,
        dir: &Path,
        title: &str,
        table: &str,
        labels: (&str, &str),
        names: (&str, &str),
    ) -> Result<usize> {
        let pair = |name: &str| self.pairs.iter().find(|(n, _)| *n == name).map(|(_, p)| p);
        let mut damper = Vec::new();
        if let (Some((xr, xc)), Some((fr, fc))) = (pair("xd"), pair("fd")) {
            damper.push((labels.0, xr.as_slice(), fr.as_slice()));
            damper.push((labels.1, xc.as_slice(), fc.as_slice()));
        }
        let f_max_hz = self
            .filtered
            .map_or(self.fs_hz / 2.0, |(_, cutoff)| cutoff.min(self.fs_hz / 2.0));
        crate::report::write(
            dir,
            &crate::report::Report {
                title,
                reference_label: labels.0,
                card: self.card([(labels.0, names.0), (labels.1, names.1)]),
                text: Vec::new(),
                table: table.to_string(),
                fs_hz: self.fs_hz,
                f_max_hz,
                t0_s: self.t0_s,
                channels: self
                    .pairs
                    .iter()
                    .filter(|(n, _)| crate::report::is_floor_channel(n))
                    .map(|(n, (r, c))| crate::report::Channel {
                        name: n,
                        unit: crate::report::unit(n),
                        reference: r,
                        candidates: vec![(labels.1, c.as_slice())],
                    })
                    .collect(),
                damper,
                velocity: self.v1.as_deref(),
            },
        )
    }

    /// The criteria as JSON (percent; `null` where a floor lacks a channel).
    pub fn json(&self, names: (&str, &str)) -> serde_json::Value {
        let num = |v: f64| {
            if v.is_finite() {
                serde_json::json!(100.0 * v)
            } else {
                serde_json::Value::Null
            }
        };
        serde_json::json!({
            "reference": names.0,
            "candidate": names.1,
            "window_s": [self.window_s.0, self.window_s.1],
            "filter": self.filtered.map(|(order, cutoff)| serde_json::json!({"kind": "butterworth", "order": order, "cutoff_hz": cutoff, "zero_phase": true})),
            "tau_s": self.tau_s,
            "channels": self.channels,
            "floors": self.floors.iter().map(|f| (f.floor, &f.criteria, f.j7_max, f.j8_max)).map(|(f, c, d, a)| serde_json::json!({
                "floor": f,
                "J1": num(c.j[0]), "J2": num(c.j[1]), "J3": num(c.j[2]),
                "J4": num(c.j[3]), "J5": num(c.j[4]), "J6": num(c.j[5]),
                "J7_max": num(d), "J8_max": num(a),
                "average": num(c.average()),
            })).collect::<Vec<_>>(),
            "error": num(self.overall),
        })
    }
}

pub fn run(args: &Args) -> Result<()> {
    if crate::frf::is_frf(&args.reference) {
        return crate::frf::compare(
            &args.reference,
            &args.candidate,
            &args.frf,
            args.json.as_deref(),
            args.report.as_deref(),
        );
    }
    let (rt, ct) = (read_table(&args.reference)?, read_table(&args.candidate)?);
    let (rname, cname) = (
        args.reference.display().to_string(),
        args.candidate.display().to_string(),
    );
    let names = (rname.as_str(), cname.as_str());
    let c = compare(&rt, &ct, names, &args.post, args.tau)?;
    let t = c.table(names);
    print_stdout(&t);
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&c.json(names))?)
            .map_err(|e| bad_input(format!("--json {}: {e}", p.display())))?;
    }
    if let Some(dir) = &args.report {
        let title = format!("rths compare: {rname} vs {cname}");
        let plots = c.write_report(
            dir,
            &title,
            &t,
            ("reference", "candidate"),
            (&rname, &cname),
        )?;
        print_stdout(&format!(
            "report: {} ({plots} plots)\n",
            dir.join("index.html").display()
        ));
    }
    if let Some(m) = &args.model {
        let model = rths_app::load::model(m)?;
        crate::history::append(
            m,
            &model.file,
            crate::history::Measurement {
                data: &args.reference,
                command: "compare",
                error: 100.0 * c.overall,
                unit: "%",
                verdict: None,
            },
        )?;
    }
    Ok(())
}
