//! Nanoseconds per simulation step (target ≤ 200 ns for 3-DOF + Spencer +
//! LQG at 5 kHz), through the in-process executive, the very node steps
//! the graph runs: `cargo bench -p rths-nodes --bench step`.
//!
//! The seed's pure-simulation models (`configs/models/shake-table-sa.toml`
//! and `shake-table-poff.toml`: the MCK structure, Eq. 3.41, the HIT
//! Spencer damper, RK4 in 2 sub-steps, ideal tracking) on the whole El
//! Centro record at 50 %, 5 kHz.

use std::{
    hint::black_box,
    path::{Path, PathBuf},
};

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use rths_app::load;
use rths_nodes::sim::Simulation;

fn model(name: &str) -> load::Model {
    let p: PathBuf =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../configs/models/{name}"));
    load::model(&p).expect("model")
}

fn bench(c: &mut Criterion) {
    let cases = [
        ("sa_clipped_optimal", model("shake-table-sa.toml")),
        ("passive_off", model("shake-table-poff.toml")),
    ];
    let accel = load::model_record(&cases[0].1).expect("record").accel;
    let mut g = c.benchmark_group("el_centro_5khz_record");
    g.throughput(Throughput::Elements(accel.len() as u64));
    for (name, m) in &cases {
        g.bench_function(*name, |b| {
            b.iter_batched(
                || {
                    Simulation::from_model(&m.file, &m.structure, accel.clone())
                        .expect("simulation")
                },
                |mut sim| {
                    sim.run(|s| {
                        black_box(s);
                    })
                },
                BatchSize::LargeInput,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
