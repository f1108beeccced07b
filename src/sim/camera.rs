//! The PixArt sensor as it sees the LEDs: projection through the world's own lens
//! (pinhole with radial distortion), pixel noise that grows as the blobs dim, the sensor's
//! sub-pixel bias on its native grid, integer output, the LEDs' emission cone and range,
//! blob merging, reflections far from and close to the LEDs, dropouts and the sensor's
//! slot bookkeeping.

use irland_hal::camera::{Blob, IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::RngExt;
use rand_distr::{Distribution, Normal};

use crate::estimate::geometry::CameraModel;

/// Sensor and LED model parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IrSensorParams {
    /// The lens as it is (the world's truth, not the stack's calibration).
    pub camera: CameraModel,
    /// Pixel noise 1σ at the tracking distance (`noise_reference_m`).
    pub pixel_noise_px: f64,
    /// Noise grows with the square of the distance past this (dimmer, smaller blobs);
    /// 0: the same everywhere.
    pub noise_reference_m: f64,
    /// Sub-pixel bias ("pixel locking"): amplitude in report units and phases, as a sine
    /// over each native pixel (8 report units).
    pub pixel_lock_px: f64,
    pub pixel_lock_phase: (f64, f64),
    /// Per frame: a deck reflection a few pixels below one LED's image.
    pub near_reflection_rate: f64,
    /// Largest range at which the LEDs are seen head-on (paper: 2.5 m).
    pub max_range_m: f64,
    pub min_range_m: f64,
    /// Off-axis angle at which an LED is lost at the maximum range (paper: ~45° cone).
    pub cone_half_angle_deg: f64,
    /// Exponent of the cosᵐ emission pattern (TSAL6200 half intensity at ±17°: m ≈ 15.5).
    pub emission_exponent: f64,
    /// Blobs closer than this merge into one (1–2 native pixels).
    pub merge_px: f64,
    pub spurious_blob_rate: f64,
    pub blob_dropout_rate: f64,
}

impl Default for IrSensorParams {
    fn default() -> Self {
        IrSensorParams {
            camera: CameraModel::default(),
            pixel_noise_px: 0.5,
            noise_reference_m: 0.0,
            pixel_lock_px: 0.0,
            pixel_lock_phase: (0.0, 0.0),
            near_reflection_rate: 0.0,
            max_range_m: 2.5,
            min_range_m: 0.15,
            cone_half_angle_deg: 45.0,
            emission_exponent: 15.5,
            merge_px: 8.0,
            spurious_blob_rate: 0.0,
            blob_dropout_rate: 0.0,
        }
    }
}

/// The direction the LEDs face (towards the UAV's side of the pattern).
const LED_AXIS: Vector3<f64> = Vector3::new(1.0, 0.0, 0.0);

/// Renders sensor frames and keeps the sensor's slot assignment between frames.
#[derive(Debug, Clone)]
pub struct IrSensor {
    pub params: IrSensorParams,
    /// Which LED (index into `Led::ALL`) or reflection (4) sits in each slot.
    slots: [Option<usize>; 4],
    /// An LED something stands in front of (index into `Led::ALL`): not imaged.
    pub hidden_led: Option<usize>,
}

impl IrSensor {
    pub fn new(params: IrSensorParams) -> Self {
        IrSensor { params, slots: [None; 4], hidden_led: None }
    }

    /// True when an LED at `led` is bright enough for a camera at `cam` (pattern frame).
    fn visible(&self, led: &Vector3<f64>, cam: &Vector3<f64>) -> bool {
        let d = cam - led;
        let dist = d.norm();
        if dist < self.params.min_range_m || dist > self.params.max_range_m {
            return false;
        }
        let cos_off = (d.dot(&LED_AXIS) / dist).max(0.0);
        let m = self.params.emission_exponent;
        // Irradiance ∝ cosᵐθ / d²; the threshold is set by the cone at the maximum range.
        let cone_cos = self.params.cone_half_angle_deg.to_radians().cos();
        (cos_off / cone_cos).powf(m) >= (dist / self.params.max_range_m).powi(2)
    }

    /// Exact (noise-free) image positions of the LEDs at `leds_m`, `None` where not
    /// visible or hidden.
    pub fn ideal_image(
        &self,
        camera_from_pattern: &Matrix3<f64>,
        cam_pos: &Vector3<f64>,
        leds_m: &[Vector3<f64>; 4],
    ) -> [Option<Vector2<f64>>; 4] {
        std::array::from_fn(|i| {
            let p = leds_m[i];
            if self.hidden_led == Some(i) || !self.visible(&p, cam_pos) {
                return None;
            }
            let px = self.params.camera.project(&(camera_from_pattern * (p - cam_pos)))?;
            let inside = (0.0..=(IMAGE_WIDTH_PX - 1) as f64).contains(&px.x)
                && (0.0..=(IMAGE_HEIGHT_PX - 1) as f64).contains(&px.y);
            inside.then_some(px)
        })
    }

    /// One frame as the sensor reports it.
    pub fn render<R: rand::Rng>(
        &mut self,
        camera_from_pattern: &Matrix3<f64>,
        cam_pos: &Vector3<f64>,
        leds_m: &[Vector3<f64>; 4],
        rng: &mut R,
    ) -> [Option<Blob>; 4] {
        let ideal = self.ideal_image(camera_from_pattern, cam_pos, leds_m);
        let p = &self.params;
        let dim =
            if p.noise_reference_m > 0.0 { 0.75 + 0.25 * (cam_pos.norm() / p.noise_reference_m).powi(2) } else { 1.0 };
        let noise = Normal::new(0.0, (p.pixel_noise_px * dim).max(1e-9)).expect("σ > 0");
        let lock = |x: f64, phase: f64| p.pixel_lock_px * (std::f64::consts::TAU * x / 8.0 + phase).sin();
        let mut spots: [Option<Vector2<f64>>; 5] = [None; 5];
        for (i, q) in ideal.iter().enumerate() {
            spots[i] = q.map(|q| {
                let bias = Vector2::new(lock(q.x, p.pixel_lock_phase.0), lock(q.y, p.pixel_lock_phase.1));
                q + bias + Vector2::new(noise.sample(rng), noise.sample(rng))
            });
        }
        if p.near_reflection_rate > 0.0 && rng.random_bool(p.near_reflection_rate) {
            self.near_reflection(&mut spots, rng);
        }
        // Merging: the later of two close spots disappears into the earlier one.
        for i in 0..4 {
            for j in i + 1..4 {
                if let (Some(a), Some(b)) = (spots[i], spots[j]) {
                    if (a - b).norm() < self.params.merge_px {
                        spots[i] = Some((a + b) * 0.5);
                        spots[j] = None;
                    }
                }
            }
        }
        if self.params.blob_dropout_rate > 0.0 && rng.random_bool(self.params.blob_dropout_rate) {
            let present: Vec<usize> = (0..4).filter(|&i| spots[i].is_some()).collect();
            if !present.is_empty() {
                spots[present[rng.random_range(0..present.len())]] = None;
            }
        }
        if self.params.spurious_blob_rate > 0.0 && rng.random_bool(self.params.spurious_blob_rate) {
            // A reflection somewhere in the image, away from the LED images, taking the
            // slot of one real blob.
            let present: Vec<usize> = (0..4).filter(|&i| spots[i].is_some()).collect();
            for _ in 0..20 {
                let r = Vector2::new(rng.random_range(0.0..1023.0), rng.random_range(0.0..767.0));
                if spots.iter().flatten().all(|s| (s - r).norm() > 40.0) {
                    if let Some(&victim) = present.get(rng.random_range(0..present.len().max(1))) {
                        spots[victim] = None;
                    }
                    spots[4] = Some(r);
                    break;
                }
            }
        }
        self.assign_slots(&spots);
        let size = (6.0 / cam_pos.norm().max(0.1)).round().clamp(1.0, 15.0) as u8;
        self.slots.map(|s| {
            s.and_then(|k| spots[k]).map(|p| Blob {
                u_px: p.x.round().clamp(0.0, (IMAGE_WIDTH_PX - 1) as f64) as u16,
                v_px: p.y.round().clamp(0.0, (IMAGE_HEIGHT_PX - 1) as f64) as u16,
                size,
            })
        })
    }

    /// A reflection of one LED on the deck, 3–16 px below its image: closer than the
    /// merge distance it pulls the blob's centroid; farther it is a fifth blob and takes
    /// another LED's slot.
    fn near_reflection<R: rand::Rng>(&self, spots: &mut [Option<Vector2<f64>>; 5], rng: &mut R) {
        let present: Vec<usize> = (0..4).filter(|&i| spots[i].is_some()).collect();
        if present.len() < 2 {
            return;
        }
        let source = present[rng.random_range(0..present.len())];
        let at =
            spots[source].expect("present") + Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(3.0..16.0));
        let src = spots[source].expect("present");
        if (at - src).norm() < self.params.merge_px {
            // A dimmer image (a third of the LED's) merges into the centroid.
            spots[source] = Some(src + (at - src) * 0.25);
        } else {
            let others: Vec<usize> = present.iter().copied().filter(|&i| i != source).collect();
            spots[others[rng.random_range(0..others.len())]] = None;
            spots[4] = Some(at);
        }
    }

    /// Slot bookkeeping: sources keep their slot; new ones take the first free slot.
    fn assign_slots(&mut self, spots: &[Option<Vector2<f64>>; 5]) {
        for s in self.slots.iter_mut() {
            if s.is_some_and(|k| spots[k].is_none()) {
                *s = None;
            }
        }
        for (k, sp) in spots.iter().enumerate() {
            if sp.is_some() && !self.slots.contains(&Some(k)) {
                if let Some(free) = self.slots.iter_mut().find(|s| s.is_none()) {
                    *free = Some(k);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::geometry::{body_from_pattern, camera_from_body};
    use rand::SeedableRng;

    fn leds() -> [Vector3<f64>; 4] {
        crate::sim::truth::Nominal::default().leds_m
    }

    fn facing(cam: Vector3<f64>) -> Matrix3<f64> {
        let yaw = cam.y.atan2(cam.x);
        let tilt = (cam.z / (cam.x * cam.x + cam.y * cam.y).sqrt()).atan();
        camera_from_body(0.0, tilt) * body_from_pattern(yaw, 0.0, 0.0)
    }

    #[test]
    fn sees_all_four_in_the_operating_range_and_none_behind() {
        let s = IrSensor::new(IrSensorParams::default());
        let c = Vector3::new(1.2, 0.1, 0.25);
        assert_eq!(s.ideal_image(&facing(c), &c, &leds()).iter().flatten().count(), 4);
        let far = Vector3::new(2.6, 0.0, 0.2);
        assert_eq!(s.ideal_image(&facing(far), &far, &leds()).iter().flatten().count(), 0);
        let side = Vector3::new(0.5, 1.5, 0.2); // ~72° off the LED axis
        assert_eq!(s.ideal_image(&facing(side), &side, &leds()).iter().flatten().count(), 0);
    }

    #[test]
    fn a_hidden_led_is_not_imaged_and_the_others_are() {
        let mut s = IrSensor::new(IrSensorParams::default());
        let c = Vector3::new(1.2, 0.1, 0.25);
        let all = s.ideal_image(&facing(c), &c, &leds());
        s.hidden_led = Some(2);
        let some = s.ideal_image(&facing(c), &c, &leds());
        assert_eq!(some[2], None);
        assert_eq!([some[0], some[1], some[3]], [all[0], all[1], all[3]]);
    }

    #[test]
    fn slots_stay_with_their_sources() {
        let mut s = IrSensor::new(IrSensorParams { pixel_noise_px: 0.0, ..IrSensorParams::default() });
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let c = Vector3::new(1.2, 0.0, 0.25);
        let a = s.render(&facing(c), &c, &leds(), &mut rng);
        let b = s.render(&facing(c), &Vector3::new(1.21, 0.01, 0.25), &leds(), &mut rng);
        assert_eq!(a.iter().flatten().count(), 4);
        for (p, q) in a.iter().zip(&b) {
            let (p, q) = (p.unwrap(), q.unwrap());
            let d = (p.u_px as f64 - q.u_px as f64).abs() + (p.v_px as f64 - q.v_px as f64).abs();
            assert!(d < 20.0, "slot moved to another LED: {p:?} → {q:?}");
        }
    }

    #[test]
    fn reflections_replace_a_blob_far_from_the_leds() {
        let mut s = IrSensor::new(IrSensorParams { spurious_blob_rate: 1.0, ..IrSensorParams::default() });
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let c = Vector3::new(1.2, 0.0, 0.25);
        let ideal = s.ideal_image(&facing(c), &c, &leds());
        let f = s.render(&facing(c), &c, &leds(), &mut rng);
        assert_eq!(f.iter().flatten().count(), 4);
        let far = f.iter().flatten().filter(|b| {
            let p = Vector2::new(b.u_px as f64, b.v_px as f64);
            ideal.iter().flatten().all(|q| (q - p).norm() > 30.0)
        });
        assert_eq!(far.count(), 1);
    }
}
