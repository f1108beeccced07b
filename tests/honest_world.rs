//! The simulated world owns its truth: the stack flies with the nominal configuration a
//! user writes and learns of the world only through the devices.

use irland::config::Config;
use irland::sim::flight::{run_flight, FlightOptions};
use irland::sim::montecarlo;
use irland::sim::scenario::Scenario;
use irland::sim::truth::{HeldNominal, WorldModel};
use irland::sim::world::WorldParams;

/// The circle with only the named parts of the world varying.
fn circle(model: WorldModel) -> Scenario {
    let mut s = Scenario::built_in("circle-cw").unwrap();
    s.world.model = model;
    s
}

#[test]
fn a_lens_two_percent_longer_than_calibrated_biases_the_estimate_and_the_flight_still_lands() {
    let s = circle(WorldModel::Ideal);
    let mut world = WorldParams::default();
    world.nominal.camera.focal_px *= 1.02;
    let cfg = Config::default();
    let opts = FlightOptions { world, ..FlightOptions::default() };
    let biased = run_flight(&s, &cfg, 5, opts);
    let exact = run_flight(&s, &cfg, 5, FlightOptions::default());
    assert!(biased.success, "{:?}", biased.failure);
    // A longer focal length images the pattern larger: the stack, calibrated shorter,
    // believes itself 2 % closer than it is (1.2 m → 2.4 cm) and flies that much farther.
    let tracking = |r: &irland::sim::flight::FlightResult| r.estimation.0[1].stats().mean.x_cm;
    let bias = tracking(&biased) - tracking(&exact);
    assert!((-3.2..=-1.6).contains(&bias), "estimate bias {bias:.2} cm");
    let flown = biased.control.0[1].stats().mean.x_cm - exact.control.0[1].stats().mean.x_cm;
    assert!((1.6..=3.2).contains(&flown), "flown {flown:.2} cm farther");
    // The stack's configuration did not change.
    assert_eq!(cfg.estimator.camera.focal_px, Config::default().estimator.camera.focal_px);
}

#[test]
fn realistic_flights_each_draw_their_own_world() {
    let s = circle(WorldModel::Realistic);
    let (a, _) = irland::sim::world::World::new(&s, WorldParams::default(), 1);
    let (b, _) = irland::sim::world::World::new(&s, WorldParams::default(), 2);
    let (ta, tb) = (a.flight_truth, b.flight_truth);
    assert_ne!(ta.camera, tb.camera);
    assert_ne!(ta.quad.mass_kg, tb.quad.mass_kg);
    assert_ne!(ta.start_offset_m, tb.start_offset_m);
    assert_ne!(ta.heading_drift_rps, tb.heading_drift_rps);
    // Held parts stay nominal.
    let mut held = s.clone();
    held.world.nominal = HeldNominal { camera: true, mass: true, ..HeldNominal::default() };
    let (c, _) = irland::sim::world::World::new(&held, WorldParams::default(), 1);
    assert_eq!(c.flight_truth.camera, WorldParams::default().nominal.camera);
    assert_eq!(c.flight_truth.quad.mass_kg, WorldParams::default().quad.mass_kg);
    assert_ne!(c.flight_truth.start_offset_m, nalgebra::Vector2::zeros(), "the start still varies");
}

#[test]
fn the_world_reads_no_stack_configuration() {
    // World, truth and sensor models are built from the scenario and their own physical
    // description; only `flight.rs` (which runs the stack) may read the stack's config.
    for file in ["world.rs", "truth.rs", "camera.rs", "quad.rs", "carrier.rs", "scenario.rs"] {
        let path = format!("{}/src/sim/{file}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap();
        for belief in ["crate::config", "MissionConfig", "EstimatorConfig", "StackConfig", "ControlConfig"] {
            assert!(!text.contains(belief), "{file} reads the stack's {belief}");
        }
    }
}

#[test]
fn a_noisier_camera_than_configured_is_found_not_told() {
    // 1.5 px of true noise against the stock 0.5 px setting: the estimator widens its own
    // gate, so the flights land and few frames are lost.
    let mut s = circle(WorldModel::Realistic);
    s.camera.pixel_noise_px = 1.5;
    let cfg = Config::default();
    assert_eq!(cfg.estimator.pixel_sigma_px, 0.5);
    let (summary, _) = montecarlo::run(&s, &cfg, 20, 3, &|_, _| {});
    assert!(summary.succeeded >= 19, "{}/20: {:?}", summary.succeeded, summary.failures);
    assert!(summary.phases["tracking"].std.y_cm < 6.0, "{:?}", summary.phases["tracking"].std);
}
