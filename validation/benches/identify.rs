//! Structure identification of an impact-hammer test, 3 floors × 10 hits
//! at 5 kHz, 16 s apart (target < 5 s on the 2-core CI machine): the hits
//! found, 30 FRFs of 80 000 samples averaged, the impulse responses, ERA
//! of order 12 on a 300 × 900 Hankel matrix and the stabilization diagram
//! (orders 2–12), then the MCK updating. The test is the seed's MCK frame
//! (Eq. 3.41) with 2 % noise, made in memory (the CSV is not read).

use criterion::{Criterion, criterion_group, criterion_main};
use rths_models::structure::Structure;
use rths_validation::modal::{
    self, HammerTest, Options,
    era::real_shape,
    hammer::{HammerPlan, hammer_test},
    update::{self, Method, ModalTable},
};

fn bench(c: &mut Criterion) {
    let truth = Structure::mck_eq_3_41();
    let plan = HammerPlan {
        floors: vec![0, 1, 2],
        hits: 10,
        rate_hz: 5000.0,
        spacing_s: 16.0,
        pulse_s: 0.003,
        peak_n: 200.0,
        noise: 0.02,
        seed: 1,
    };
    let table = hammer_test(&truth, &plan).expect("hammer test");
    let test = HammerTest {
        dt: 1.0 / plan.rate_hz,
        forces: table.forces.iter().cloned().enumerate().collect(),
        responses: table.accelerations.clone(),
    };
    let baseline = Structure::baseline_eq_3_39();
    let mut g = c.benchmark_group("identify");
    g.sample_size(10);
    g.bench_function("hammer 3 floors x 10 hits at 5 kHz, MCK", |b| {
        b.iter(|| {
            let id = modal::identify_hammer(std::slice::from_ref(&test), 3, &Options::default())
                .expect("identification");
            let table = ModalTable {
                frequencies_hz: id.modes.iter().map(|m| m.frequency_hz).collect(),
                damping: id.modes.iter().map(|m| m.damping).collect(),
                shapes: Some(id.modes.iter().map(|m| real_shape(&m.shape)).collect()),
            };
            update::update(&baseline, &table, Method::Mck, None).expect("update")
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
