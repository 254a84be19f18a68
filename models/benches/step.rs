//! Nanoseconds per simulation step (SPEC §7: ≤ 200 ns for 3-DOF + Spencer +
//! LQG at 5 kHz). Run: `cargo bench -p rths-models --bench step`.

use criterion::{Criterion, criterion_group, criterion_main};
use rths_models::{
    control::{ClippedOptimal, DamperController, LqgDesign, LqgWeights, Passive},
    damper::{DEFAULT_SUBSTEPS, Spencer, SpencerParams},
    ground_motion,
    sim::Simulation,
    structure::Structure,
};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let rate = 5000.0;
    let dt = 1.0 / rate;
    let record = ground_motion::elcentro()
        .scaled(0.5)
        .and_then(|r| r.resampled(rate))
        .expect("record");
    let s = Structure::mck_eq_3_41();
    let design = LqgDesign::new(&s, &LqgWeights::default()).expect("design");
    let make_sa = || {
        let ctl = DamperController::ClippedOptimal(Box::new(
            ClippedOptimal::new(&design, 1.7, dt).expect("co"),
        ));
        let d =
            Spencer::new(SpencerParams::hit_table_4_1(), DEFAULT_SUBSTEPS, 0.0).expect("damper");
        Simulation::new(&s, Some(d), ctl, dt).expect("sim")
    };
    let make_poff = || {
        let d =
            Spencer::new(SpencerParams::hit_table_4_1(), DEFAULT_SUBSTEPS, 0.0).expect("damper");
        Simulation::new(
            &s,
            Some(d),
            DamperController::Passive(Passive { voltage: 0.0 }),
            dt,
        )
        .expect("sim")
    };
    let n = record.accel.len() as u64;
    let mut g = c.benchmark_group("el_centro_5khz_record");
    g.throughput(criterion::Throughput::Elements(n));
    g.bench_function("sa_clipped_optimal", |b| {
        b.iter_batched(
            make_sa,
            |mut sim| {
                sim.run(black_box(&record.accel), |s| {
                    black_box(s);
                })
            },
            criterion::BatchSize::LargeInput,
        )
    });
    g.bench_function("passive_off", |b| {
        b.iter_batched(
            make_poff,
            |mut sim| {
                sim.run(black_box(&record.accel), |s| {
                    black_box(s);
                })
            },
            criterion::BatchSize::LargeInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
