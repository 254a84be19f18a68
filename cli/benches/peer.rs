//! The linear 3-DOF run against a peer tool, side by side:
//! `cargo bench -p rths-cli --bench peer`.
//!
//! - rths, the library: `Simulation::run` of
//!   `configs/models/uncontrolled.toml` (the MCK frame, Eq. 3.41, no
//!   damper) on El Centro at 50 %, 5 kHz, every sample kept in a buffer;
//!   and the same model on the baseline shear building (Eq. 3.39).
//! - rths, end to end: the `rths simulate` command of that model file, as
//!   a user runs it (its own timing of the run, every row through its
//!   statistics; and the wall time of the whole process).
//! - openseespy (from PyPI, optional): Newmark average acceleration on that
//!   shear building under the same ground motion (`peer_opensees.py`),
//!   without recorders and with Node recorders of displacement, velocity
//!   and acceleration.
//!
//! Rounds alternate between the two, since the host moves the speed of both
//! more between runs than within one; each round prints the ratio. The
//! peak floor displacements of the shear building from both tools must
//! agree: the same problem, solved by both.

use std::{
    hint::black_box,
    path::{Path, PathBuf},
    process::Command,
    time::Instant,
};

use rths_models::{
    config::{ModelFile, StructureFile},
    ground_motion,
    sample::Sample,
    structure::Structure,
};
use rths_nodes::sim::Simulation;

const RATE_HZ: f64 = 5000.0;
const ROUNDS: usize = 3;
/// `rths simulate` runs per round; the median is the round's.
const COMMANDS: usize = 5;
/// Record runs per rths round; its median is the round's.
const REPEATS: usize = 21;

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

/// `uncontrolled.toml` and its structure file (MCK, Eq. 3.41).
fn uncontrolled() -> (ModelFile, Structure) {
    let read = |p: PathBuf| std::fs::read_to_string(&p).expect("config file");
    let model = ModelFile::from_toml(
        &read(configs().join("models/uncontrolled.toml")),
        "uncontrolled.toml",
    )
    .expect("model");
    let structure =
        StructureFile::from_toml(&read(configs().join("structures/mck-eq-3.41.toml")), "mck")
            .and_then(|s| s.structure("mck"))
            .expect("structure");
    (model, structure)
}

/// ns per step of the whole record, the median of [`REPEATS`] runs, every
/// sample kept; and the last run's samples.
fn rths(model: &ModelFile, structure: &Structure, ag: &[f64]) -> (f64, Vec<Sample>) {
    let mut kept: Vec<Sample> = Vec::with_capacity(ag.len());
    let mut times = Vec::with_capacity(REPEATS);
    for _ in 0..REPEATS {
        let mut sim = Simulation::from_model(model, structure, ag.to_vec()).expect("simulation");
        kept.clear();
        let t = Instant::now();
        sim.run(|s| kept.push(*s)).expect("no interlock");
        times.push(t.elapsed().as_secs_f64() * 1e9 / ag.len() as f64);
        black_box(&kept);
    }
    times.sort_by(f64::total_cmp);
    (times[REPEATS / 2], kept)
}

/// `rths simulate --model configs/models/uncontrolled.toml` (the release
/// binary the bench profile builds), the median of [`COMMANDS`] runs: the
/// ns a step it reports for its run and the wall time of the whole process
/// [ms].
fn rths_simulate() -> (f64, f64) {
    let model = configs().join("models/uncontrolled.toml");
    let mut per_step = Vec::with_capacity(COMMANDS);
    let mut wall = Vec::with_capacity(COMMANDS);
    for _ in 0..COMMANDS {
        let t = Instant::now();
        let o = Command::new(env!("CARGO_BIN_EXE_rths"))
            .args(["simulate", "--model"])
            .arg(&model)
            .output()
            .expect("rths simulate");
        wall.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // "…, 155901 steps at 5000 Hz = 31.18 s simulated in 8.1 ms (…)"
        let text = String::from_utf8_lossy(&o.stdout);
        let num_before = |s: &str, tail: &str| -> f64 {
            let head = s.split(tail).next().unwrap_or("");
            head.rsplit(' ')
                .next()
                .unwrap_or("")
                .parse()
                .unwrap_or(f64::NAN)
        };
        let steps = num_before(&text, " steps at ");
        let ms = num_before(&text, " ms (");
        per_step.push(ms * 1e6 / steps);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(per_step), median(wall))
}

/// The peer's round: (ns/step without recorders, with them, peak
/// displacements), or why it did not run.
fn opensees(ag_file: &Path, out: &Path) -> Result<(f64, f64, [f64; 3]), String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/peer_opensees.py");
    let o = Command::new("python3")
        .arg(&script)
        .arg(ag_file)
        .arg((1.0 / RATE_HZ).to_string())
        .arg("1")
        .arg(out)
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    let text = String::from_utf8_lossy(&o.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with('{'))
        .ok_or_else(|| format!("no result: {}", String::from_utf8_lossy(&o.stderr)))?;
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
    if let Some(why) = v["missing"].as_str() {
        return Err(format!(
            "openseespy is not installed ({why}); `pip install openseespy` (it needs libblas3 and liblapack3)"
        ));
    }
    let num = |k: &str, i: usize| v[k][i].as_f64().unwrap_or(f64::NAN);
    Ok((
        num("bare_ns", 0),
        num("recorded_ns", 0),
        [num("peak_m", 0), num("peak_m", 1), num("peak_m", 2)],
    ))
}

fn main() {
    let record = ground_motion::elcentro()
        .scaled(0.5)
        .and_then(|r| r.resampled(RATE_HZ))
        .expect("record")
        .baseline_corrected();
    let ag = record.accel;
    let (model, mck) = uncontrolled();
    let shear = Structure::baseline_eq_3_39();
    let dir = std::env::temp_dir().join(format!("rths-peer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let ag_file = dir.join("ag.txt");
    let text: Vec<String> = ag.iter().map(|a| format!("{a:e}")).collect();
    std::fs::write(&ag_file, text.join("\n")).expect("ground motion file");
    println!(
        "El Centro 1940 NS at 50 %, {} steps at {RATE_HZ} Hz; rths: median of {REPEATS} runs a round, every sample kept",
        ag.len()
    );
    let mut peer_peak = None;
    let mut rths_peak = [0.0; 3];
    for round in 0..ROUNDS {
        let (t_mck, _) = rths(&model, &mck, &ag);
        let (t_shear, samples) = rths(&model, &shear, &ag);
        let (t_command, wall_ms) = rths_simulate();
        for s in &samples {
            for (p, x) in rths_peak.iter_mut().zip(s.x) {
                *p = f64::max(*p, x.abs());
            }
        }
        print!(
            "round {round}: rths {t_mck:.1} ns/step (uncontrolled.toml, MCK), {t_shear:.1} ns/step (shear building); `rths simulate` {t_command:.1} ns/step ({wall_ms:.0} ms for the whole command)"
        );
        match opensees(&ag_file, &dir) {
            Ok((bare, recorded, peak)) => {
                println!(
                    "; openseespy Newmark {bare:.0} ns/step bare, {recorded:.0} with recorders: \
                     rths is {:.0}× / {:.0}× as fast, `rths simulate` {:.0}× / {:.0}×",
                    bare / t_mck,
                    recorded / t_mck,
                    bare / t_command,
                    recorded / t_command
                );
                peer_peak = Some(peak);
            }
            Err(why) => {
                println!("; the peer did not run: {why}");
                break;
            }
        }
    }
    if let Some(peer) = peer_peak {
        println!("peak floor displacements of the shear building, rths / openseespy [mm]:");
        for (f, (a, b)) in rths_peak.iter().zip(peer).enumerate() {
            let rel = (a - b).abs() / b;
            println!(
                "  floor {}: {:.4} / {:.4} ({:.3} % apart)",
                f + 1,
                a * 1e3,
                b * 1e3,
                100.0 * rel
            );
            // Exact ZOH against Newmark at 5 kHz: far below 1 % for modes
            // under 12 Hz. More means the two solved different problems.
            assert!(rel < 0.01, "floor {}: the tools disagree", f + 1);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
