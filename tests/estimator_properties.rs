//! Property tests of the estimator over the operating range, and its allocation-free
//! per-frame path.

use irland::estimate::geometry::CameraModel;
use irland::estimate::identify::Spot;
use irland::estimate::{Estimator, EstimatorConfig, Method, Observation};
use irland::sim::synthetic::{draw, OPERATING_HALF_ANGLE_DEG};
use proptest::prelude::*;
use rand::SeedableRng;

fn exact_observation(seed: u64, order: [usize; 4]) -> Option<(Observation, nalgebra::Vector3<f64>)> {
    let cam = CameraModel::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let c = draw(&cam, OPERATING_HALF_ANGLE_DEG, &mut rng)?;
    let mut spots = [None; 4];
    for (slot, &k) in order.iter().enumerate() {
        spots[slot] = Some(Spot { u_px: c.ideal_px[k].x, v_px: c.ideal_px[k].y });
    }
    Some((Observation { spots, ..Observation::default() }, c.centre_m))
}

fn permutation() -> impl Strategy<Value = [usize; 4]> {
    Just([0usize, 1, 2, 3]).prop_shuffle().prop_map(|v| [v[0], v[1], v[2], v[3]])
}

proptest! {
    #[test]
    fn noise_free_frames_recover_the_pose_in_any_slot_order(seed in 0u64..100_000, order in permutation()) {
        if let Some((obs, centre)) = exact_observation(seed, order) {
            let e = Estimator::new(centre_config()).estimate(&obs).expect("exact frames are valid");
            prop_assert!((e.position_m - centre).norm() < 1e-4, "error {} m", (e.position_m - centre).norm());
            let (reordered, _) = exact_observation(seed, [0, 1, 2, 3]).unwrap();
            let again = Estimator::new(centre_config()).estimate(&reordered).unwrap();
            prop_assert!((again.position_m - e.position_m).norm() < 1e-9);
        }
    }

    #[test]
    fn arbitrary_input_never_panics_nor_gives_non_finite_valid_poses(
        raw in proptest::collection::vec(proptest::option::of((-1e4f64..1e4, -1e4f64..1e4)), 4),
        nan_slot in 0usize..8,
        method in prop_oneof![Just(Method::Refined), Just(Method::Paper)],
    ) {
        let mut spots = [None; 4];
        for (i, s) in raw.iter().enumerate() {
            spots[i] = s.map(|(u, v)| Spot { u_px: u, v_px: v });
        }
        if nan_slot < 4 {
            spots[nan_slot] = Some(Spot { u_px: f64::NAN, v_px: 1.0 });
        }
        let obs = Observation { spots, attitude_rad: Some((0.0, 0.1)), ..Observation::default() };
        if let Ok(e) = Estimator::new(EstimatorConfig { method, ..centre_config() }).estimate(&obs) {
            prop_assert!(e.position_m.iter().all(|v| v.is_finite()) && e.yaw_rad.is_finite());
            prop_assert!(e.confidence >= 50.0);
        }
    }
}

#[test]
fn degenerate_geometry_is_an_error() {
    let est = Estimator::new(centre_config());
    let s = |u: f64, v: f64| Some(Spot { u_px: u, v_px: v });
    let collinear = Observation {
        spots: [s(100.0, 300.0), s(200.0, 300.0), s(300.0, 300.0), s(400.0, 300.0)],
        ..Default::default()
    };
    assert!(est.estimate(&collinear).is_err());
    let coincident = Observation {
        spots: [s(100.0, 300.0), s(100.0, 300.0), s(300.0, 200.0), s(400.0, 300.0)],
        ..Default::default()
    };
    assert!(est.estimate(&coincident).is_err());
    let empty = Observation::default();
    assert!(est.estimate(&empty).is_err());
}

#[test]
fn the_per_frame_path_does_not_allocate() {
    let cam = CameraModel::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut frames = Vec::new();
    while frames.len() < 200 {
        if let Some(c) = draw(&cam, OPERATING_HALF_ANGLE_DEG, &mut rng) {
            let slots = c.frame(0.5, &mut rng);
            let mut o = Observation::from_slots(slots);
            if frames.len() % 2 == 1 {
                o.spots[0] = None; // three spots
                o.attitude_rad = Some((0.01, 0.02));
            }
            frames.push(o);
        }
    }
    for method in [Method::Refined, Method::Paper] {
        let est = Estimator::new(EstimatorConfig { method, ..centre_config() });
        let mut valid = 0;
        let info = allocation_counter::measure(|| {
            for f in &frames {
                valid += est.estimate(f).is_ok() as usize;
            }
        });
        assert_eq!(info.count_total, 0, "{method:?} allocated");
        assert!(valid > 50, "{method:?}: only {valid} valid frames");
    }
}

#[test]
fn the_control_loop_step_allocates_only_on_state_changes() {
    use irland::control_loop::{CameraInput, ControlLoop, LoopConfig, LoopInput, TelemetryInput};
    use irland::estimate::geometry::{body_from_pattern, camera_from_body};
    use irland::stack::StackConfig;
    // Motors found running in the air with the pattern in view: the loop takes over at
    // tracking and holds it.
    let mut cfg = StackConfig::default();
    cfg.mission.auto_approach_s = -1.0;
    let mut control = ControlLoop::new(
        cfg,
        LoopConfig {
            exit_after_landing: false,
            max_run_s: 0.0,
            camera_stale_s: 0.04,
            use_flight_mode: true,
            imu_signs: Default::default(),
        },
    );
    let cam = CameraModel::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    use rand::RngExt;
    let (mut quiet_steps, mut transition_allocations) = (0, 0);
    for i in 0..3000 {
        // A UAV holding the tracking position, camera level, facing the pattern.
        let centre = nalgebra::Vector3::new(1.2 + rng.random_range(-0.002..0.002), 0.0, 0.23);
        let r = camera_from_body(0.0, 0.19) * body_from_pattern(0.0, 0.0, 0.0);
        let mut slots = [None; 4];
        for (k, led) in irland::estimate::geometry::Led::ALL.iter().enumerate() {
            let p = cam.project(&(r * (led.position_m() - centre))).unwrap();
            slots[k] = Some(irland_hal::camera::Blob { u_px: p.x.round() as u16, v_px: p.y.round() as u16, size: 3 });
        }
        let t = i as f64 * 0.004;
        let input = LoopInput {
            now_s: t,
            camera: CameraInput::Frame(irland_hal::camera::IrFrame {
                t_sample_s: t,
                slots,
                repeated: false,
                mount_rad: Some((0.0, 0.19)),
            }),
            telemetry: TelemetryInput {
                imu_t_s: t,
                attitude_rad: Some((0.0, 0.0)),
                heading_rad: Some(0.0),
                flying: true,
                serial_switch_on: Some(true),
                battery_v: Some(12.0),
                link_ok: true,
                flight_mode: Some(0x61),
                ..TelemetryInput::default()
            },
            servo_rad: (0.0, 0.19),
            servo_errors: 0,
            requests: Vec::new(),
        };
        let mut out = None;
        let info = allocation_counter::measure(|| out = Some(control.step(input)));
        let out = out.unwrap();
        if out.stack.transition.is_none() {
            assert_eq!(info.count_total, 0, "step {i} in {} allocated", out.stack.state);
            quiet_steps += 1;
        } else {
            transition_allocations += info.count_total;
        }
    }
    assert!(quiet_steps > 2900);
    assert_eq!(control.stack().state(), irland::mission::State::Tracking);
    assert!(transition_allocations > 0, "the counter counts: a state change's reason is allocated");
}

/// The synthetic truths are camera centres: estimate those, not the pan/tilt axes.
fn centre_config() -> EstimatorConfig {
    EstimatorConfig { camera_ahead_of_axes_m: 0.0, ..Default::default() }
}
