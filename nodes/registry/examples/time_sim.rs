use std::path::Path;
use rths_app::load;
use rths_nodes::sim::Simulation;
fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let names = if args.is_empty() { vec!["shake-table-sa.toml".to_string(), "shake-table-poff.toml".into(), "uncontrolled.toml".into()] } else { args };
    for name in &names {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../configs/models/{name}"));
        let m = load::model(&p).unwrap();
        let accel = load::model_record(&m).unwrap().accel;
        let mut best = f64::MAX;
        let reps: usize = std::env::var("REPS").ok().and_then(|r| r.parse().ok()).unwrap_or(15);
        for _ in 0..reps {
            let mut sim = Simulation::from_model(&m.file, &m.structure, accel.clone()).unwrap();
            let t = std::time::Instant::now();
            let mut acc = 0.0;
            sim.run(|s| acc += s.x[0]).unwrap();
            best = best.min(t.elapsed().as_secs_f64() * 1e9 / accel.len() as f64);
            std::hint::black_box(acc);
        }
        println!("{name}: {best:.1} ns/step");
    }
}
