//! Issue 4 benchmark: the diagnosis of a 30 s record at 1 kHz with the full
//! candidate set (target < 30 s on the 2-core CI machine). The record is
//! El Centro at 50 % through the shake-table POFF model with a 6.4 ms time
//! offset and 1 % sensor noise.

use std::collections::BTreeMap;

use criterion::{Criterion, criterion_group, criterion_main};
use rths_models::{config::ModelFile, effects::Effect, ground_motion, structure::Structure};
use rths_validation::{
    diagnose::{Options, diagnose},
    lab,
    measured::Measured,
};

fn bench(c: &mut Criterion) {
    let model = ModelFile::from_toml(
        include_str!("../../configs/models/shake-table-poff.toml"),
        "shake-table-poff.toml",
    )
    .expect("model");
    let structure = Structure::mck_eq_3_41().symmetrized();
    let rate = 1000.0;
    let mut ag = ground_motion::elcentro()
        .scaled(0.5)
        .and_then(|r| r.resampled(rate))
        .expect("record")
        .accel;
    ag.resize(30_001, 0.0);
    let mut truth = model.clone();
    truth.effects.push(Effect::TimeOffset { seconds: 0.0064 });
    let mut samples = lab::run(&truth, &structure, &ag, rate).expect("synth");
    lab::add_noise(&mut samples, 0.01, 7);
    let mut channels = BTreeMap::new();
    for (j, name) in lab::columns(3).iter().enumerate().skip(1) {
        channels.insert(
            name.to_string(),
            samples.iter().map(|s| lab::row(s)[j]).collect(),
        );
    }
    let data = Measured::new(rate, channels, "bench").expect("data");
    let mut g = c.benchmark_group("diagnose");
    g.sample_size(10);
    g.bench_function("30 s at 1 kHz, all candidates", |b| {
        b.iter(|| {
            let d = diagnose(&model, &structure, &data, &Options::default()).expect("diagnose");
            assert_eq!(d.verdict, "time_offset");
            d.simulations
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
