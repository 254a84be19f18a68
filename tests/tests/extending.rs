//! A node kind and a plant backend of one's own (`tests/src/probe.rs`),
//! each its own file plus one registration (`tests/src/bin/rths-probe.rs`),
//! run by the stock command's code in-process and over Zenoh.

use std::path::{Path, PathBuf};

use rths_app::{Launch, load};
use rths_graph::Registry;
use rths_nodes::sim::Simulation;
use rths_recording::table::Table;
use rths_tests::*;

fn registry() -> Registry {
    rths_nodes::registry()
        .with_kind(&probe::SCALE)
        .with_backend(&probe::SPRING)
}

fn uncontrolled() -> PathBuf {
    root().join("configs/models/uncontrolled.toml")
}

/// `launch/all-simulated-by-site.toml` for `model` in `dir`, its damper
/// node left out (the model has none), each node entry passed to `edit`
/// and `extra` nodes added to the numerical site's process.
fn launch_with(
    dir: &Path,
    model: &Path,
    edit: impl Fn(&mut toml::Table),
    extra: &[&str],
) -> PathBuf {
    let p = launch_file_from(
        "launch/all-simulated-by-site.toml",
        dir,
        model,
        &[("duration_s", "4.0")],
    );
    let mut t: toml::Table = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    let nodes = t["nodes"].as_array_mut().unwrap();
    nodes.retain(|n| n["name"].as_str() != Some("damper"));
    let listen = nodes
        .iter()
        .find(|n| n["name"].as_str() == Some("numerical"))
        .map(|n| n["listen"].clone())
        .unwrap();
    for n in nodes.iter_mut() {
        edit(n.as_table_mut().unwrap());
    }
    for name in extra {
        let mut n = toml::Table::new();
        n.insert("name".into(), (*name).into());
        n.insert("site".into(), "local".into());
        n.insert("listen".into(), listen.clone());
        nodes.push(n.into());
    }
    std::fs::write(&p, toml::to_string(&t).unwrap()).unwrap();
    p
}

/// The launch file's graph run in-process with `registry`, backends as
/// the file names them.
fn in_process(launch: &Path) -> Table {
    let l = Launch::load(launch).unwrap();
    let m = load::model(&l.model_path()).unwrap();
    let mut accel = load::model_record(&m).unwrap().accel;
    accel.truncate(20_001);
    let r = registry();
    let specs = r.specs(&l).unwrap();
    let mut sim = Simulation::from_specs(&r, &specs, &m.file, &m.structure, accel).unwrap();
    let names = rths_models::sample::Sample::columns(sim.floors(), sim.substructures());
    let mut columns = vec![Vec::new(); names.len()];
    sim.run(|s| {
        for (c, v) in columns.iter_mut().zip(s.values()) {
            c.push(v);
        }
    })
    .unwrap();
    Table { names, columns }
}

/// `rths-probe launch` of `launch`, which must succeed; its log's table.
fn over_zenoh(launch: &Path) -> (String, Table) {
    let o = std::process::Command::new(bin("rths-probe"))
        .args(["launch", launch.to_str().unwrap()])
        .current_dir(root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    let out = launch.parent().unwrap().join("out");
    let mcap = mcap_file(&out);
    let table = run_log(&mcap)
        .table(&mcap.display().to_string())
        .expect("table");
    (stdout, table)
}

fn assert_bit_equal(a: &Table, b: &Table) {
    assert_eq!(a.names, b.names);
    assert_eq!(a.rows(), b.rows());
    for (name, (x, y)) in a.names.iter().zip(a.columns.iter().zip(&b.columns)) {
        for (k, (u, v)) in x.iter().zip(y).enumerate() {
            assert_eq!(u.to_bits(), v.to_bits(), "{name} at step {k}: {u} vs {v}");
        }
    }
}

/// A node kind of the tests' own between the ground motion and the
/// structure: the same numbers in-process and over Zenoh, and each floor's
/// response exactly half the run without it (the frame is linear; halving
/// is exact in floating point).
#[test]
fn a_node_kind_of_ones_own_runs_in_process_and_over_zenoh_alike() {
    let _host = beside_others();
    let dir = tmp("ext-kind");
    let launch = launch_with(
        &dir,
        &uncontrolled(),
        |n| {
            if n["name"].as_str() == Some("numerical") {
                let mut remap = toml::Table::new();
                remap.insert("ground/accel".into(), probe::SCALED.into());
                n.insert("remap".into(), remap.into());
            }
        },
        &["ground-scale"],
    );
    let want = in_process(&launch);
    let (stdout, got) = over_zenoh(&launch);
    assert!(
        stdout.contains("max |difference| / peak over all channels: 0.000e0"),
        "{stdout}"
    );
    assert_bit_equal(&want, &got);
    // Without the kind: the plain graph, twice the response.
    let plain_dir = tmp("ext-plain");
    let plain = in_process(&launch_with(&plain_dir, &uncontrolled(), |_| {}, &[]));
    let mut checked = 0;
    for f in 1..=3 {
        for q in ["x", "v", "a"] {
            let c = format!("{q}{f}");
            let (half, full) = (got.column(&c).unwrap(), plain.column(&c).unwrap());
            for (k, (h, p)) in half.iter().zip(full).enumerate() {
                assert_eq!(h.to_bits(), (0.5 * p).to_bits(), "{c} at step {k}");
            }
            checked += half.len();
        }
    }
    // The ground acceleration the numerical node used is the halved one.
    let (ag, ag_plain) = (got.column("ag").unwrap(), plain.column("ag").unwrap());
    assert!(ag.iter().zip(ag_plain).all(|(a, p)| *a == 0.5 * p));
    println!("{checked} floor values exactly half the plain run's");
}

/// A plant backend of the tests' own: a spring as the specimen. Over
/// Zenoh, its force is its stiffness times its displacement at every step,
/// and the run equals the in-process run on the same backend.
#[test]
fn a_plant_backend_of_ones_own_is_configured_by_its_table_and_runs_alike() {
    let _host = beside_others();
    let dir = tmp("ext-backend");
    let k = 2.0e5;
    let launch = launch_with(
        &dir,
        &uncontrolled(),
        |n| {
            if n["name"].as_str() == Some("plant") {
                n.insert("backend".into(), "spring".into());
                let mut spring = toml::Table::new();
                spring.insert("stiffness_N_m".into(), k.into());
                n.insert("spring".into(), spring.into());
            }
        },
        &[],
    );
    let want = in_process(&launch);
    let (_, got) = over_zenoh(&launch);
    assert_bit_equal(&want, &got);
    let (fd, xd) = (got.column("fd").unwrap(), got.column("xd").unwrap());
    assert!(
        fd.iter().any(|f| f.abs() > 10.0),
        "the spring carried force"
    );
    for (i, (f, x)) in fd.iter().zip(xd).enumerate() {
        assert_eq!(f.to_bits(), (k * x).to_bits(), "step {i}");
    }
    // A bad table is bad input naming its field.
    let bad = launch_with(
        &tmp("ext-bad"),
        &uncontrolled(),
        |n| {
            if n["name"].as_str() == Some("plant") {
                n.insert("backend".into(), "spring".into());
                let mut spring = toml::Table::new();
                spring.insert("stiffness_N_m".into(), (-1.0).into());
                n.insert("spring".into(), spring.into());
            }
        },
        &[],
    );
    let o = std::process::Command::new(bin("rths-probe"))
        .args(["launch", bad.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("spring.stiffness_N_m: a positive stiffness, got -1"),
        "{err}"
    );
}
