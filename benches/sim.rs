//! Simulation speed per core: whole flights of the built-in scenarios in the realistic
//! world, one after another on one thread, as `irland sim` runs them on each core.
//! `cargo bench --bench sim`. Besides criterion's time per batch, it prints the real-time
//! factor (simulated seconds per wall-clock second) over every batch it timed; the target
//! is ≥ 1000× (docs/simulation.md, "Speed").

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use irland::config::Config;
use irland::sim::flight::{run_flight, FlightOptions};
use irland::sim::scenario::Scenario;

/// Flights per timed batch: seeds 1–8, so that a batch holds a spread of flights.
const SEEDS: std::ops::RangeInclusive<u64> = 1..=8;

fn bench(c: &mut Criterion) {
    let cfg = Config::default();
    let mut group = c.benchmark_group("sim");
    group.sample_size(10).measurement_time(Duration::from_secs(15));
    for name in ["circle-cw", "rotate-cw"] {
        let scenario = Scenario::load(name).expect("built-in scenario");
        let (mut simulated_s, mut wall_s) = (0.0, 0.0);
        group.bench_function(format!("{name}: 8 flights on one core"), |b| {
            b.iter_custom(|iters| {
                let start = Instant::now();
                for _ in 0..iters {
                    for seed in SEEDS {
                        let r = run_flight(&scenario, &cfg, seed, FlightOptions::default());
                        assert!(r.sim_time_s > 0.0);
                        simulated_s += r.sim_time_s;
                    }
                }
                let elapsed = start.elapsed();
                wall_s += elapsed.as_secs_f64();
                elapsed
            })
        });
        println!("{name}: {:.0}× real time on one core ({simulated_s:.0} s simulated)", simulated_s / wall_s);
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
