use irland::estimate::geometry::CameraModel;
use irland::estimate::identify::Spot;
use irland::estimate::{Estimator, EstimatorConfig, Method, Observation};
use irland::sim::synthetic::draw;
use rand::SeedableRng;
fn main() {
    let cam = CameraModel::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let method = if std::env::args().nth(1).as_deref() == Some("paper") { Method::Paper } else { Method::Refined };
    let est = Estimator::new(EstimatorConfig { method, ..Default::default() });
    let mut reasons = std::collections::BTreeMap::<String, usize>::new();
    let mut by_elev = vec![(0usize, 0.0f64); 5];
    for _ in 0..4000 {
        let Some(c) = draw(&cam, irland::sim::synthetic::OPERATING_HALF_ANGLE_DEG, &mut rng) else { continue };
        let slots = c.frame(0.5, &mut rng);
        let obs = Observation {
            spots: slots.map(|s| s.map(|b| Spot { u_px: b.u_px as f64, v_px: b.v_px as f64 })),
            ..Default::default()
        };
        let elev = (c.centre_m.z / c.centre_m.norm()).asin().to_degrees();
        match est.estimate(&obs) {
            Err(e) => {
                let k = format!("{e}");
                let k = k.split(|c: char| c.is_ascii_digit()).next().unwrap().to_string();
                *reasons.entry(format!("{k} elev>{}", (elev / 15.0).floor() * 15.0)).or_default() += 1;
            }
            Ok(e) => {
                let b = ((elev + 45.0) / 18.0).floor().clamp(0.0, 4.0) as usize;
                by_elev[b].0 += 1;
                by_elev[b].1 += (e.position_m - c.centre_m).norm() / c.centre_m.norm();
            }
        }
    }
    for (k, v) in reasons {
        println!("{v:5} {k}");
    }
    for (i, (n, s)) in by_elev.iter().enumerate() {
        println!(
            "elev bin {} ({}..{}°): n {} mean err {:.2} %",
            i,
            -45 + 18 * i as i32,
            -27 + 18 * i as i32,
            n,
            100.0 * s / *n.max(&1) as f64
        );
    }
}
