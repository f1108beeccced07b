//! Per-frame cost of the estimators on the same synthetic frames (0.5 px noise, integer
//! output, shuffled slots, 45° aperture cone). `cargo bench --bench estimator`.

use criterion::{criterion_group, criterion_main, Criterion};
use irland::estimate::geometry::CameraModel;
use irland::estimate::{Estimator, EstimatorConfig, Method, Observation};
use irland::sim::synthetic::{draw, OPERATING_HALF_ANGLE_DEG};
use rand::SeedableRng;

fn frames() -> Vec<Observation> {
    let cam = CameraModel::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut out = Vec::new();
    while out.len() < 1000 {
        if let Some(c) = draw(&cam, OPERATING_HALF_ANGLE_DEG, &mut rng) {
            let slots = c.frame(0.5, &mut rng);
            out.push(Observation::from_slots(slots));
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    for (name, method) in [("refined", Method::Refined), ("paper", Method::Paper)] {
        let est = Estimator::new(EstimatorConfig { method, ..EstimatorConfig::default() });
        let mut i = 0;
        c.bench_function(&format!("{name} per frame (incl. identification)"), |b| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                std::hint::black_box(est.estimate(std::hint::black_box(&frames[i]))).ok()
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
