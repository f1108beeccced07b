//! Accuracy targets of the pose estimator on synthetic frames (see docs/estimator.md).
//! Run with `--nocapture` to see the numbers.

use irland::estimate::geometry::{camera_down_vector, CameraModel, Led};
use irland::estimate::p3p::PoseCandidate;
use irland::estimate::refine::{fisher_information, refine, Problem};
use irland::estimate::{Estimator, EstimatorConfig, Method, Observation};
use irland::sim::synthetic::{draw, Case};
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const CASES: usize = 2000;

fn cases(seed: u64) -> Vec<Case> {
    let cam = CameraModel::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    while out.len() < CASES {
        if let Some(c) = draw(&cam, irland::sim::synthetic::OPERATING_HALF_ANGLE_DEG, &mut rng) {
            out.push(c);
        }
    }
    out
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// The ML optimum on the same frame: Gauss–Newton started at the true pose.
fn oracle(case: &Case, slots: &[Option<irland_hal::camera::Blob>; 4], sigma_norm: f64) -> Vector3<f64> {
    let cam = CameraModel::default();
    // Match blobs to LEDs by nearness to the ideal image (the oracle knows the truth).
    let image: Vec<Vector2<f64>> = case
        .ideal_px
        .iter()
        .map(|p| {
            let b = slots.iter().flatten().min_by(|a, b| {
                let da = (Vector2::new(a.u_px as f64, a.v_px as f64) - p).norm();
                let db = (Vector2::new(b.u_px as f64, b.v_px as f64) - p).norm();
                da.total_cmp(&db)
            });
            let b = b.expect("four blobs");
            cam.normalize(b.u_px as f64, b.v_px as f64)
        })
        .collect();
    let world: Vec<_> = [Led::L, Led::R, Led::T, Led::F].iter().map(|l| l.position_m()).collect();
    let problem = Problem { world: &world, image: &image, sigma_norm, down_prior: None };
    let truth = PoseCandidate { rotation: case.camera_from_pattern, centre: case.centre_m };
    refine(&problem, truth, 20).expect("refines").pose.centre
}

struct Run {
    median_pct: f64,
    p95_pct: f64,
    oracle_median_pct: f64,
    oracle_p95_pct: f64,
    mse_over_crb: f64,
    rejected: usize,
}

fn run_refined(sigma_px: f64, seed: u64) -> Run {
    let cases = cases(seed);
    let cfg = EstimatorConfig { pixel_sigma_px: sigma_px, ..centre_config() };
    let est = Estimator::new(cfg);
    let sigma_eff = (sigma_px * sigma_px + 1.0 / 12.0).sqrt();
    let sigma_norm = sigma_eff / cfg.camera.focal_px;
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let (mut errs, mut oracle_errs) = (Vec::new(), Vec::new());
    let (mut sq, mut crb) = (0.0, 0.0);
    let mut rejected = 0;
    let world: Vec<_> = [Led::L, Led::R, Led::T, Led::F].iter().map(|l| l.position_m()).collect();
    for c in &cases {
        let slots = c.frame(sigma_px, &mut rng);
        let d = c.centre_m.norm();
        let image: Vec<_> = c.ideal_px.iter().map(|p| CameraModel::default().normalize(p.x, p.y)).collect();
        let fim = fisher_information(
            &Problem { world: &world, image: &image, sigma_norm, down_prior: None },
            &PoseCandidate { rotation: c.camera_from_pattern, centre: c.centre_m },
        )
        .unwrap();
        let cov = fim.cholesky().unwrap().inverse();
        let bound = cov[(0, 0)] + cov[(1, 1)] + cov[(2, 2)];
        oracle_errs.push((oracle(c, &slots, sigma_norm) - c.centre_m).norm() / d * 100.0);
        match est.estimate(&Observation::from_slots(slots)) {
            Ok(e) => {
                let err = (e.position_m - c.centre_m).norm();
                errs.push(err / d * 100.0);
                sq += err * err;
                crb += bound;
            }
            Err(_) => rejected += 1,
        }
    }
    Run {
        median_pct: percentile(&mut errs.clone(), 0.5),
        p95_pct: percentile(&mut errs, 0.95),
        oracle_median_pct: percentile(&mut oracle_errs.clone(), 0.5),
        oracle_p95_pct: percentile(&mut oracle_errs, 0.95),
        mse_over_crb: sq / crb,
        rejected,
    }
}

fn check_refined(sigma: f64) {
    let r = run_refined(sigma, 7);
    println!(
        "refined σ={sigma} px: median {:.2} % p95 {:.2} % | ML optimum median {:.2} % p95 {:.2} % | MSE/CRB {:.3} | rejected {}/{CASES}",
        r.median_pct, r.p95_pct, r.oracle_median_pct, r.oracle_p95_pct, r.mse_over_crb, r.rejected
    );
    assert!(r.median_pct <= 1.1 * r.oracle_median_pct, "median {} vs optimum {}", r.median_pct, r.oracle_median_pct);
    assert!(r.p95_pct <= 1.1 * r.oracle_p95_pct, "p95 {} vs optimum {}", r.p95_pct, r.oracle_p95_pct);
    assert!(r.mse_over_crb <= 1.1, "MSE/CRB = {}", r.mse_over_crb);
    assert!(r.rejected as f64 <= 0.02 * CASES as f64, "{} clean frames rejected", r.rejected);
}

#[test]
fn refined_reaches_the_ml_optimum_at_half_a_pixel() {
    check_refined(0.5);
}

#[test]
fn refined_reaches_the_ml_optimum_at_one_and_a_half_pixels() {
    check_refined(1.5);
}

#[test]
fn paper_method_is_within_five_percent_median() {
    let cases = cases(11);
    let est = Estimator::new(EstimatorConfig { method: Method::Paper, ..centre_config() });
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut errs = Vec::new();
    let mut rejected = 0;
    for c in &cases {
        match est.estimate(&Observation::from_slots(c.frame(0.5, &mut rng))) {
            Ok(e) => errs.push((e.position_m - c.centre_m).norm() / c.centre_m.norm() * 100.0),
            Err(_) => rejected += 1,
        }
    }
    let median = percentile(&mut errs.clone(), 0.5);
    let p95 = percentile(&mut errs, 0.95);
    println!("paper σ=0.5 px: median {median:.2} % p95 {p95:.2} % rejected {rejected}/{CASES}");
    assert!(median <= 5.0, "median {median} %");
}

#[test]
fn reflections_are_flagged() {
    let cases = cases(21);
    let est = Estimator::new(centre_config());
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let (mut flagged, mut bad_valid, mut clean_rejected) = (0, 0, 0);
    use rand::RngExt;
    for c in &cases {
        let clean = c.frame(0.5, &mut rng);
        if est.estimate(&Observation::from_slots(clean)).is_err() {
            clean_rejected += 1;
        }
        // One blob replaced by a reflection far (> 40 px) from every LED image.
        let mut slots = clean;
        let victim = rng.random_range(0..4);
        let spot = loop {
            let p = Vector2::new(rng.random_range(0.0..1023.0), rng.random_range(0.0..767.0));
            if c.ideal_px.iter().all(|q| (q - p).norm() > 40.0) {
                break p;
            }
        };
        slots[victim] = Some(irland_hal::camera::Blob { u_px: spot.x as u16, v_px: spot.y as u16, size: 3 });
        match est.estimate(&Observation::from_slots(slots)) {
            Err(_) => flagged += 1,
            Ok(e) if (e.position_m - c.centre_m).norm() > 0.2 * c.centre_m.norm() => bad_valid += 1,
            Ok(_) => {}
        }
    }
    let n = CASES as f64;
    println!(
        "reflections: flagged {:.1} %, valid with > 20 % error {:.2} % of all frames; clean frames rejected {:.2} %",
        100.0 * flagged as f64 / n,
        100.0 * bad_valid as f64 / n,
        100.0 * clean_rejected as f64 / n
    );
    assert!(flagged as f64 >= 0.9 * n);
    assert!(bad_valid as f64 <= 0.005 * n);
    assert!(clean_rejected as f64 <= 0.02 * n);
}

#[test]
fn three_blobs_with_the_imu_prior_are_rejected_or_within_ten_percent() {
    let cases = cases(31);
    let est = Estimator::new(centre_config());
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let (mut accepted, mut beyond) = (0, 0);
    use rand::RngExt;
    for c in &cases {
        let mut slots = c.frame(0.5, &mut rng);
        let drop = rng.random_range(0..4);
        slots[drop] = None;
        // The prior: the camera's true down vector, as IMU + servos would give it,
        // expressed as roll/pitch of a camera with zero servo angles, plus 1° noise.
        let down = c.camera_from_pattern * Vector3::new(0.0, 0.0, -1.0);
        let (pitch, roll) = down_to_roll_pitch(&down);
        let noise = 1f64.to_radians();
        let mut obs = Observation::from_slots(slots);
        obs.attitude_rad = Some((roll + rng.random_range(-noise..noise), pitch + rng.random_range(-noise..noise)));
        if let Ok(e) = est.estimate(&obs) {
            accepted += 1;
            if (e.position_m - c.centre_m).norm() > 0.1 * c.centre_m.norm() {
                beyond += 1;
            }
        }
        // Without the prior three blobs are always rejected.
        assert!(est.estimate(&Observation::from_slots(slots)).is_err());
    }
    println!("three blobs + IMU prior: accepted {accepted}/{CASES}, of those {beyond} beyond 10 % error");
    assert!(beyond as f64 <= 0.01 * accepted.max(1) as f64, "{beyond} of {accepted}");
}

/// One LED hidden: where the three blobs fit more than one pose, the tracking filter's
/// prediction picks the one that continues the track (a frame whose fit is too uncertain
/// is still refused); a prediction far from every fit gives no pose rather than the
/// nearest wrong one.
#[test]
fn a_track_picks_the_pose_of_three_blobs_that_fit_more_than_one() {
    use irland::estimate::EstimateError;
    let cases = cases(33);
    let est = Estimator::new(centre_config());
    let mut rng = ChaCha8Rng::seed_from_u64(34);
    let (mut ambiguous, mut still_ambiguous, mut resolved, mut beyond, mut off_track) = (0, 0, 0, 0, 0);
    for c in &cases {
        let obs = one_led_hidden(c, &mut rng);
        if est.estimate(&obs) != Err(EstimateError::Ambiguous) {
            continue;
        }
        ambiguous += 1;
        let d = c.centre_m.norm();
        let r = est.estimate(&Observation { predicted_position_m: Some(fresh_track(c, &mut rng)), ..obs });
        still_ambiguous += usize::from(r == Err(EstimateError::Ambiguous));
        if let Ok(e) = r {
            resolved += 1;
            if (e.position_m - c.centre_m).norm() > 0.1 * d {
                beyond += 1;
            }
        }
        // A track that has drifted off by a third of the distance.
        let far = c.centre_m + Vector3::new(0.0, d / 3.0, 0.0);
        match est.estimate(&Observation { predicted_position_m: Some(far), ..obs }) {
            Err(_) => off_track += 1,
            Ok(e) => assert!((e.position_m - far).norm() <= 0.1 * far.norm(), "a pose off the track: {e:?}"),
        }
    }
    println!(
        "three blobs, ambiguous: {ambiguous}/{CASES}; with a track {resolved} taken ({beyond} beyond 10 %), \
         {still_ambiguous} still ambiguous; {off_track} refused a wrong track"
    );
    assert!(ambiguous >= 50, "too few ambiguous frames to test: {ambiguous}");
    // The rest are refused for their own uncertainty (the coplanar L, T, R among them).
    assert!(resolved as f64 >= 0.3 * ambiguous as f64, "{resolved} of {ambiguous}");
    assert!(still_ambiguous as f64 <= 0.01 * ambiguous as f64, "{still_ambiguous} of {ambiguous}");
    assert!(beyond as f64 <= 0.01 * resolved as f64, "{beyond} of {resolved}");
    assert!(off_track as f64 >= 0.9 * ambiguous as f64, "{off_track} of {ambiguous}");
}

/// Three blobs whose pose is too uncertain on its own: continuing a fresh track (whose
/// gate keeps the pose within 10 % of the prediction) it may carry twice the σ from
/// 0.9 m out; closer, the narrow limit holds.
#[test]
fn on_a_track_a_three_spot_pose_may_be_less_certain() {
    use irland::estimate::EstimateError;
    let cases = cases(35);
    let est = Estimator::new(centre_config());
    let mut rng = ChaCha8Rng::seed_from_u64(36);
    let (mut uncertain, mut taken, mut beyond) = (0, 0, 0);
    let (mut uncertain_close, mut taken_close) = (0, 0);
    for c in &cases {
        let obs = one_led_hidden(c, &mut rng);
        if !matches!(est.estimate(&obs), Err(EstimateError::Uncertain { .. })) {
            continue;
        }
        let d = c.centre_m.norm();
        let on_track = est.estimate(&Observation { predicted_position_m: Some(fresh_track(c, &mut rng)), ..obs });
        if d < 0.9 {
            uncertain_close += 1;
            taken_close += usize::from(on_track.is_ok());
            continue;
        }
        uncertain += 1;
        if let Ok(e) = on_track {
            taken += 1;
            assert!(e.position_std_m.norm() <= 0.066 * d + 1e-12, "σ {:?} at {d} m", e.position_std_m);
            beyond += usize::from((e.position_m - c.centre_m).norm() > 0.1 * d);
        }
    }
    println!(
        "three blobs too uncertain alone: {uncertain}/{CASES} from 0.9 m, on a track {taken} taken \
         ({beyond} beyond 10 %); closer {uncertain_close}, {taken_close} taken"
    );
    assert!(uncertain >= 100, "too few uncertain frames to test: {uncertain}");
    assert!(taken as f64 >= 0.3 * uncertain as f64, "{taken} of {uncertain}");
    assert!(beyond as f64 <= 0.01 * taken as f64, "{beyond} of {taken}");
    assert!(uncertain_close >= 20, "too few close frames to test: {uncertain_close}");
    assert_eq!(taken_close, 0, "close in, {taken_close} of {uncertain_close} taken on a track");
}

/// A frame of `c` with one LED (drawn at random) hidden, and the exact IMU prior.
fn one_led_hidden(c: &Case, rng: &mut ChaCha8Rng) -> Observation {
    use rand::RngExt;
    let mut slots = c.frame(0.5, rng);
    slots[rng.random_range(0..4)] = None;
    let down = c.camera_from_pattern * Vector3::new(0.0, 0.0, -1.0);
    let (pitch, roll) = down_to_roll_pitch(&down);
    Observation { attitude_rad: Some((roll, pitch)), ..Observation::from_slots(slots) }
}

/// A fresh track's prediction: a few centimetres off the truth.
fn fresh_track(c: &Case, rng: &mut ChaCha8Rng) -> Vector3<f64> {
    use rand::RngExt;
    c.centre_m + Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 0.0) * 0.02
}

/// Roll and pitch that make `camera_down_vector(roll, pitch, 0, 0)` equal `down`.
fn down_to_roll_pitch(down: &Vector3<f64>) -> (f64, f64) {
    // camera_down_vector = (sr·cp, cr·cp, −sp) in camera axes for zero servo angles.
    let pitch = (-down.z).asin();
    let roll = down.x.atan2(down.y);
    let check = camera_down_vector(roll, pitch, 0.0, 0.0);
    assert!((check - down).norm() < 1e-9, "{check:?} vs {down:?}");
    (pitch, roll)
}

/// Frames from a sensor noisier than configured, with reflections among them: the stack's
/// [`NoiseScale`] finds the noise, so clean frames pass and reflections are still caught.
#[test]
fn an_unknown_pixel_noise_is_found_online_and_reflections_are_still_rejected() {
    use irland::estimate::noise::NoiseScale;
    use rand::RngExt;
    let cases = cases(41);
    let est = Estimator::new(centre_config());
    for sigma_px in [0.5, 1.0, 1.5, 2.0] {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let mut scale = NoiseScale::default();
        let (mut clean, mut clean_rejected, mut fixed_rejected) = (0, 0, 0);
        let (mut reflections, mut flagged, mut gross) = (0, 0, 0);
        for (i, c) in cases.iter().cycle().take(3 * CASES).enumerate() {
            let mut slots = c.frame(sigma_px, &mut rng);
            let reflection = rng.random_bool(0.05);
            if reflection {
                let spot = loop {
                    let p = Vector2::new(rng.random_range(0.0..1023.0), rng.random_range(0.0..767.0));
                    if c.ideal_px.iter().all(|q| (q - p).norm() > 40.0) {
                        break p;
                    }
                };
                let victim = rng.random_range(0..4);
                slots[victim] = Some(irland_hal::camera::Blob { u_px: spot.x as u16, v_px: spot.y as u16, size: 3 });
            }
            let obs = Observation::from_slots(slots);
            let r = est.estimate_with_noise(&obs, scale.factor());
            scale.observe_result(&r);
            // The first pass over the cases is the warm-up.
            if i < CASES {
                continue;
            }
            if reflection {
                reflections += 1;
                match r {
                    Err(_) => flagged += 1,
                    Ok(e) if (e.position_m - c.centre_m).norm() > 0.2 * c.centre_m.norm() => gross += 1,
                    Ok(_) => {}
                }
            } else {
                clean += 1;
                clean_rejected += r.is_err() as u32;
                fixed_rejected += est.estimate(&obs).is_err() as u32;
            }
        }
        let pct = |n: u32, of: u32| 100.0 * n as f64 / of.max(1) as f64;
        println!(
            "σ {sigma_px} px (configured 0.5): factor {:.2}, clean rejected {:.2} % (fixed σ: {:.1} %), \
             reflections flagged {:.1} %, gross {:.2} %",
            scale.factor(),
            pct(clean_rejected, clean),
            pct(fixed_rejected, clean),
            pct(flagged, reflections),
            pct(gross, clean + reflections)
        );
        assert!(pct(clean_rejected, clean) <= 2.0, "σ {sigma_px}: {clean_rejected}/{clean} clean frames rejected");
        assert!(pct(flagged, reflections) >= 90.0, "σ {sigma_px}: {flagged}/{reflections} reflections flagged");
        assert!(pct(gross, clean + reflections) <= 0.5, "σ {sigma_px}: {gross} gross errors");
    }
}

/// The synthetic truths are camera centres: estimate those, not the pan/tilt axes.
fn centre_config() -> EstimatorConfig {
    EstimatorConfig { camera_ahead_of_axes_m: 0.0, ..Default::default() }
}
