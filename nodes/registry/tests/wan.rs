//! The WAN coupling in-process: a fixed link delay each way (`wan-delay`),
//! the structure's response against the local RTHS of the same model and
//! record (no link). Without delay the coupling passes every measurement
//! through and the run equals the local one exactly; across 150 ms the
//! Smith predictor holds the response within the criteria, with a model
//! 30 % off too, and the naive coupling does not.

use std::path::Path;

use rths_analysis::criteria::{FloorCriteria, normalized_rms_error, peak_error};
use rths_app::load;
use rths_graph::Registry;
use rths_models::sample::Sample;
use rths_nodes::{
    registry,
    sim::{Simulation, model_specs, wan_specs},
};

fn model(name: &str) -> load::Model {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    load::model(&p).expect("model")
}

fn wan_registry() -> Registry {
    registry().with_kind(&rths_node_wan::DELAY)
}

/// Every row of the run of `specs` on the model's record, its first
/// `seconds`; the fault, if one stopped it.
fn run(
    m: &load::Model,
    specs: &[rths_graph::NodeSpec],
    seconds: f64,
) -> (Vec<Sample>, Option<String>) {
    let mut accel = load::model_record(m).expect("record").accel;
    accel.truncate((seconds * m.file.run.rate_hz) as usize);
    let mut sim =
        Simulation::from_specs(&wan_registry(), specs, &m.file, &m.structure, accel).expect("sim");
    let mut rows = Vec::new();
    let outcome = sim.run(|s| rows.push(*s));
    sim.finish(&outcome);
    (rows, outcome.err().map(|f| f.message().to_string()))
}

/// The criteria of `actual` against `reference`: the average of J1–J6
/// over the floors, and the worst floor's displacement NRMS (J1) and
/// peak error (J2).
fn criteria(actual: &[Sample], reference: &[Sample]) -> (f64, f64, f64) {
    let n = actual.len().min(reference.len());
    let floors = reference[0].x.len();
    let col = |rows: &[Sample], f: usize, acc: bool| -> Vec<f64> {
        rows[..n]
            .iter()
            .map(|s| if acc { s.a[f] } else { s.x[f] })
            .collect()
    };
    let (mut avg, mut nrms, mut peak) = (0.0, 0.0f64, 0.0f64);
    for f in 0..floors {
        let (xa, xr) = (col(actual, f, false), col(reference, f, false));
        let (aa, ar) = (col(actual, f, true), col(reference, f, true));
        avg += FloorCriteria::new(Some((&xa, &xr)), Some((&aa, &ar))).average() / floors as f64;
        nrms = nrms.max(normalized_rms_error(&xa, &xr));
        peak = peak.max(peak_error(&xa, &xr));
    }
    (avg, nrms, peak)
}

fn coupling(pairs: &str) -> Option<toml::Value> {
    Some(
        toml::from_str::<toml::Table>(pairs)
            .expect("options")
            .into(),
    )
}

/// No delay: every answer is in before the structure steps, and the graph
/// with the coupling equals the local one, for a damper and for the
/// benchmark's linear specimen.
#[test]
fn without_delay_the_coupling_equals_the_local_rths_exactly() {
    for name in ["models/rths-sa.toml", "benchmark/case-1.toml"] {
        let m = model(name);
        let (local, _) = run(&m, &model_specs(&m.file), 10.0);
        let (wan, fault) = run(&m, &wan_specs(&m.file, None, None), 10.0);
        assert_eq!(fault, None);
        let peak = local.iter().fold(0.0f64, |p, s| p.max(s.x[0].abs()));
        let diff = local
            .iter()
            .zip(&wan)
            .map(|(a, b)| {
                (0..a.x.len())
                    .map(|f| (a.x[f] - b.x[f]).abs().max((a.a[f] - b.a[f]).abs()))
                    .fold(0.0, f64::max)
                    .max((a.fd - b.fd).abs())
            })
            .fold(0.0, f64::max);
        println!("{name}: max |difference| {diff:e}, peak x1 {peak:e}");
        assert!(peak > 1e-4, "{name}: the structure moved");
        assert_eq!(diff, 0.0, "{name}");
    }
}

/// 150 ms round trip (75 ms each way) on the whole El Centro record: the
/// Smith predictor with the plant's own model, and with a model 30 % off
/// that it learns; the naive coupling beside them, which the stability
/// monitor stops (and, the monitor off, is far off or trips the plant's
/// interlock); 250 ms.
#[test]
fn across_150_ms_the_prediction_holds_the_response_and_naive_coupling_does_not() {
    let m = model("models/rths-sa.toml");
    let seconds = 40.0;
    let (local, _) = run(&m, &model_specs(&m.file), seconds);
    let case = |options: &str, one_way_ms: f64| {
        let specs = wan_specs(&m.file, coupling(options), Some(one_way_ms));
        let (rows, fault) = run(&m, &specs, seconds);
        let c = criteria(&rows, &local);
        println!(
            "{one_way_ms} ms each way [{options}]: criteria average {:.2} %, worst floor NRMS {:.2} %, peak {:.2} %, {} of {} steps{}",
            100.0 * c.0,
            100.0 * c.1,
            100.0 * c.2,
            rows.len(),
            local.len(),
            fault.as_deref().map_or(String::new(), |f| format!(": {f}"))
        );
        (c, rows.len(), fault)
    };
    let (smith, n, fault) = case("", 75.0);
    assert_eq!((n, fault), (local.len(), None));
    assert!(
        smith.0 <= 0.05 && smith.1 <= 0.10 && smith.2 <= 0.15,
        "{smith:?}"
    );
    let detuned =
        "[model_error]\nalpha_a = 1.3\nalpha_b = 0.7\nc0a = 0.7\nc0b = 1.3\nA = 1.3\ngamma = 0.7";
    let (off, n, fault) = case(detuned, 75.0);
    assert_eq!((n, fault), (local.len(), None));
    assert!(off.0 <= 0.10 && off.1 <= 0.10, "{off:?}");
    let (_, n, fault) = case("scheme = \"naive\"", 75.0);
    let f = fault.expect("the monitor stops the naive coupling");
    assert!(
        f.contains("stability monitor") && n < local.len() / 2,
        "{f}"
    );
    let (naive, n, fault) = case("scheme = \"naive\"\nenergy_ratio = 1e9", 75.0);
    assert!(
        fault.is_some_and(|f| f.contains("interlock")) || (n == local.len() && naive.0 > 0.5),
        "{naive:?}"
    );
    let (slow, n, fault) = case("", 125.0);
    assert_eq!((n, fault), (local.len(), None));
    assert!(slow.0 <= 0.15 && slow.1 <= 0.15, "{slow:?}");
}

/// The benchmark's linear specimen (mass, spring and dashpot at a DOF)
/// across 150 ms: its model is linear in its parts, and the prediction
/// holds the response as for the damper.
#[test]
fn across_150_ms_the_linear_specimen_holds_too() {
    let m = model("benchmark/case-1.toml");
    let (local, _) = run(&m, &model_specs(&m.file), 40.0);
    for (options, bound) in [
        ("", 0.05),
        (
            "[model_error]\nstiffness_N_per_m = 1.3\nmass_kg = 0.7",
            0.10,
        ),
    ] {
        let (rows, fault) = run(&m, &wan_specs(&m.file, coupling(options), Some(75.0)), 40.0);
        let c = criteria(&rows, &local);
        println!(
            "[{options}]: {c:?}, {} of {} steps {fault:?}",
            rows.len(),
            local.len()
        );
        assert_eq!((rows.len(), fault), (local.len(), None));
        assert!(c.0 <= bound && c.1 <= 0.10, "{c:?}");
    }
}
