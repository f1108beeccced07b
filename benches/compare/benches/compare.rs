//! irland's refined estimator next to lambda-twist (P3P on L, R, F, T picking the branch)
//! and sqpnp (all four points) on the same frames; prints each one's median error too.

use criterion::{criterion_group, criterion_main, Criterion};
use cv_core::nalgebra as na21;
use cv_core::sample_consensus::Estimator as _;
use cv_core::{FeatureWorldMatch, WorldPoint};
use irland::estimate::{Estimator, EstimatorConfig};
use irland_estimator_compare::{frames, world, Frame};
use nalgebra::Vector3;

fn lambda_twist(lt: &lambda_twist::LambdaTwist, f: &Frame) -> Option<Vector3<f64>> {
    let w = world();
    let m = |i: usize| {
        let b = na21::Unit::new_normalize(na21::Vector3::new(f.image[i].x, f.image[i].y, 1.0));
        FeatureWorldMatch(b, WorldPoint(na21::Vector4::new(w[i].x, w[i].y, w[i].z, 1.0)))
    };
    let data = [m(0), m(1), m(3)];
    let t = (w[2], f.image[2]);
    lt.estimate(data.iter().cloned())
        .into_iter()
        .filter_map(|pose| {
            let iso = pose.0;
            let p = iso * na21::Point3::new(t.0.x, t.0.y, t.0.z);
            (p.z > 0.0).then(|| {
                let err = (p.x / p.z - t.1.x).powi(2) + (p.y / p.z - t.1.y).powi(2);
                let c = iso.inverse() * na21::Point3::origin();
                (err, Vector3::new(c.x, c.y, c.z))
            })
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

fn sqpnp(f: &Frame) -> Option<Vector3<f64>> {
    let w = world();
    let p3: Vec<glam::Vec3> = w.iter().map(|p| glam::Vec3::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    let p2: Vec<glam::Vec2> = f.image.iter().map(|p| glam::Vec2::new(p.x as f32, p.y as f32)).collect();
    let mut solver = sqpnp::Solver::<sqpnp::DefaultParameters>::new();
    if !solver.solve(&p3, &p2, None) {
        return None;
    }
    let s = solver.best_solution()?;
    let r = s.rotation_matrix();
    let t = s.translation();
    let c = -(r.transpose() * t);
    Some(Vector3::new(c.x as f64, c.y as f64, c.z as f64))
}

fn median_error(frames: &[Frame], f: impl Fn(&Frame) -> Option<Vector3<f64>>) -> f64 {
    let mut e: Vec<f64> = frames.iter().filter_map(|fr| f(fr).map(|c| (c - fr.truth).norm() / fr.truth.norm() * 100.0)).collect();
    e.sort_by(f64::total_cmp);
    e[e.len() / 2]
}

fn bench(c: &mut Criterion) {
    let frames = frames(1000);
    let est = Estimator::new(EstimatorConfig::default());
    let lt = lambda_twist::LambdaTwist::new();
    println!(
        "median error, % of distance: irland refined {:.2}, lambda-twist (L,R,F + T) {:.2}, sqpnp {:.2}",
        median_error(&frames, |f| est.estimate(&f.observation).ok().map(|e| e.position_m)),
        median_error(&frames, |f| lambda_twist(&lt, f)),
        median_error(&frames, sqpnp),
    );
    let mut i = 0;
    c.bench_function("irland refined (identification + P3P + refinement)", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            std::hint::black_box(est.estimate(&frames[i].observation)).ok()
        })
    });
    c.bench_function("lambda-twist 0.7 (P3P on L, R, F; T picks)", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            std::hint::black_box(lambda_twist(&lt, &frames[i]))
        })
    });
    c.bench_function("sqpnp 0.4 (four points)", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            std::hint::black_box(sqpnp(&frames[i]))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
