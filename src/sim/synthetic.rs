//! Synthetic frames for measuring the estimator: the camera 0.2–2.5 m from the pattern
//! inside the 45° aperture (22.5° half-angle) cone around +x of the paper's operating
//! range, aimed at the pattern with a few degrees of error,
//! Gaussian pixel noise then integer output as the sensor does, slots shuffled.

use irland_hal::camera::Blob;
use nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};
use rand::RngExt;
use rand_distr::{Distribution, Normal};

use crate::estimate::geometry::{CameraModel, Led};

/// One synthetic case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Case {
    pub camera_from_pattern: Matrix3<f64>,
    pub centre_m: Vector3<f64>,
    /// Exact image points of L, R, T, F.
    pub ideal_px: [Vector2<f64>; 4],
}

impl Case {
    /// The four blobs with noise, rounded, in shuffled slots.
    pub fn frame<R: rand::Rng>(&self, sigma_px: f64, rng: &mut R) -> [Option<Blob>; 4] {
        let n = Normal::new(0.0, sigma_px.max(1e-12)).expect("σ ≥ 0");
        let mut blobs = self.ideal_px.map(|p| {
            let q = p + Vector2::new(n.sample(rng), n.sample(rng));
            Some(Blob {
                u_px: q.x.round().clamp(0.0, 1023.0) as u16,
                v_px: q.y.round().clamp(0.0, 767.0) as u16,
                size: 3,
            })
        });
        for i in (1..4).rev() {
            let j = rng.random_range(0..=i);
            blobs.swap(i, j);
        }
        blobs
    }
}

/// Half-angle of the operating cone (45° aperture).
pub const OPERATING_HALF_ANGLE_DEG: f64 = 22.5;

/// Draws a case inside a cone of `half_angle_deg` around +x; `None` when an LED leaves the image or two come closer than 4 px (the
/// sensor would merge them), as the reference study did.
pub fn draw<R: rand::Rng>(cam: &CameraModel, half_angle_deg: f64, rng: &mut R) -> Option<Case> {
    let dist = rng.random_range(0.2..2.5);
    // Uniform direction inside the cone.
    let cos_max = half_angle_deg.to_radians().cos();
    let c = rng.random_range(cos_max..1.0);
    let phi = rng.random_range(0.0..std::f64::consts::TAU);
    let s = (1.0 - c * c).sqrt();
    let centre = Vector3::new(c, s * phi.cos(), s * phi.sin()) * dist;
    // Look at the pattern origin, level, then a few degrees of aiming error.
    let forward = (-centre).normalize();
    let right = forward.cross(&Vector3::z()).try_normalize(1e-9)?;
    let down = forward.cross(&right);
    let look = Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
    let axis = Unit::new_normalize(Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    ));
    let err = Rotation3::from_axis_angle(&axis, rng.random_range(0.0..3f64.to_radians())).into_inner();
    let r = err * look;
    let mut ideal = [Vector2::zeros(); 4];
    for (i, led) in [Led::L, Led::R, Led::T, Led::F].iter().enumerate() {
        let p = cam.project(&(r * (led.position_m() - centre)))?;
        if !(0.0..=1023.0).contains(&p.x) || !(0.0..=767.0).contains(&p.y) {
            return None;
        }
        ideal[i] = p;
    }
    for i in 0..4 {
        for j in i + 1..4 {
            if (ideal[i] - ideal[j]).norm() < 4.0 {
                return None;
            }
        }
    }
    Some(Case { camera_from_pattern: r, centre_m: centre, ideal_px: ideal })
}
