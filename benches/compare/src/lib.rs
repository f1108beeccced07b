//! Frames shared by the comparison benchmark: the synthetic frames of irland's own
//! estimator tests (0.5 px noise, integer output, 45° aperture cone), already identified,
//! as normalised image points of L, R, T, F.

use irland::estimate::geometry::{CameraModel, Led};
use irland::estimate::identify::{collect, identify};
use irland::estimate::Observation;
use irland::sim::synthetic::{draw, OPERATING_HALF_ANGLE_DEG};
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;

pub struct Frame {
    pub observation: Observation,
    /// Normalised image points of L, R, T, F.
    pub image: [Vector2<f64>; 4],
    pub truth: Vector3<f64>,
}

pub fn world() -> [Vector3<f64>; 4] {
    [Led::L, Led::R, Led::T, Led::F].map(Led::position_m)
}

pub fn frames(n: usize) -> Vec<Frame> {
    let cam = CameraModel::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut out = Vec::new();
    while out.len() < n {
        let Some(c) = draw(&cam, OPERATING_HALF_ANGLE_DEG, &mut rng) else { continue };
        let slots = c.frame(0.5, &mut rng);
        let observation = Observation::from_slots(slots);
        let Ok(id) = identify(&collect(&observation.spots).0) else { continue };
        let image = [id.l, id.r, id.t, id.f].map(|p| cam.normalize(p.x, p.y));
        out.push(Frame { observation, image, truth: c.centre_m });
    }
    out
}
