//! Pan/tilt loop: keeps the pattern centred in the image.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::estimate::geometry::body_from_pattern;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PanTiltConfig {
    /// Fraction of the image offset corrected per second.
    pub gain_per_s: f64,
    pub pan_limit_deg: f64,
    pub tilt_min_deg: f64,
    pub tilt_max_deg: f64,
    /// Servo angles held when the pattern is not seen, degrees (pan, tilt).
    pub safe_pan_deg: f64,
    pub safe_tilt_deg: f64,
}

impl Default for PanTiltConfig {
    fn default() -> Self {
        PanTiltConfig {
            gain_per_s: 20.0,
            pan_limit_deg: 60.0,
            tilt_min_deg: -10.0,
            tilt_max_deg: 60.0,
            safe_pan_deg: 0.0,
            safe_tilt_deg: 10.0,
        }
    }
}

#[derive(Debug, Clone)]
pub struct PanTiltController {
    cfg: PanTiltConfig,
    command: (f64, f64),
    last_s: Option<f64>,
}

impl PanTiltController {
    pub fn new(cfg: PanTiltConfig) -> Self {
        PanTiltController {
            cfg,
            command: (cfg.safe_pan_deg.to_radians(), cfg.safe_tilt_deg.to_radians()),
            last_s: None,
        }
    }

    pub fn command(&self) -> (f64, f64) {
        self.command
    }

    /// New gain and limits; the current command is kept, within the new limits.
    pub fn set_config(&mut self, cfg: PanTiltConfig) {
        self.cfg = cfg;
        let p = cfg.pan_limit_deg.to_radians();
        self.command.0 = self.command.0.clamp(-p, p);
        self.command.1 = self.command.1.clamp(cfg.tilt_min_deg.to_radians(), cfg.tilt_max_deg.to_radians());
    }

    /// Updates from the pattern's image offset from the principal point, as angles
    /// (right and down positive), measured at servo angles `measured`.
    pub fn step(&mut self, offset_rad: Option<(f64, f64)>, measured: (f64, f64), now_s: f64) -> (f64, f64) {
        let dt = self.last_s.map_or(0.0, |t| (now_s - t).clamp(0.0, 0.05));
        self.last_s = Some(now_s);
        if let Some((right, down)) = offset_rad.filter(|(a, b)| a.is_finite() && b.is_finite()) {
            let k = (self.cfg.gain_per_s * dt).min(1.0);
            // Pattern right of centre → turn right (pan is positive to the left);
            // below centre → tilt further down. Aim from the measured angles so a slow
            // servo does not make the command run away.
            let pan = measured.0 - right;
            let tilt = measured.1 + down;
            self.command.0 += k * (pan - self.command.0);
            self.command.1 += k * (tilt - self.command.1);
        }
        let p = self.cfg.pan_limit_deg.to_radians();
        self.command.0 = self.command.0.clamp(-p, p);
        self.command.1 = self.command.1.clamp(self.cfg.tilt_min_deg.to_radians(), self.cfg.tilt_max_deg.to_radians());
        self.command
    }
}

/// Servo angles (pan, tilt) that put the pattern's origin on the optical axis, seen from
/// a UAV at `position_m` (pattern frame) with yaw, roll and pitch as the estimator takes
/// them; the camera's offset from the servo axes (centimetres) is left out.
pub fn aim_at_pattern(position_m: &Vector3<f64>, yaw_rad: f64, roll_rad: f64, pitch_rad: f64) -> (f64, f64) {
    let to_pattern = body_from_pattern(yaw_rad, roll_rad, pitch_rad) * -position_m;
    // Body FRD: pan turns the camera left, tilt down (see `camera_from_body`).
    let pan = -to_pattern.y.atan2(to_pattern.x);
    let tilt = to_pattern.z.atan2(to_pattern.x.hypot(to_pattern.y));
    (pan, tilt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::geometry::camera_from_body;

    #[test]
    fn an_aim_puts_the_pattern_on_the_optical_axis() {
        for (p, yaw, roll, pitch) in [
            (Vector3::new(1.2, 0.0, 0.3), 0.0, 0.0, 0.0),
            (Vector3::new(1.5, -1.1, 0.2), 0.3, 0.05, -0.04),
            (Vector3::new(-0.4, 2.0, 1.0), -2.0, 0.0, 0.1),
        ] {
            let (pan, tilt) = aim_at_pattern(&p, yaw, roll, pitch);
            let in_camera = camera_from_body(pan, tilt) * body_from_pattern(yaw, roll, pitch) * -p;
            let off_axis = in_camera.x.hypot(in_camera.y).atan2(in_camera.z);
            assert!(off_axis < 1e-9, "{p:?} yaw {yaw}: {off_axis} rad off the axis");
        }
    }

    #[test]
    fn turns_towards_the_pattern_and_respects_limits() {
        let mut c = PanTiltController::new(PanTiltConfig::default());
        c.step(None, (0.0, 0.0), 0.0);
        let (pan, tilt) = c.step(Some((0.1, 0.05)), (0.0, 10f64.to_radians()), 0.01);
        assert!(pan < 0.0 && tilt > 10f64.to_radians());
        for i in 0..1000 {
            c.step(Some((1.0, 1.0)), c.command(), 0.02 + i as f64 * 0.01);
        }
        let (pan, tilt) = c.command();
        assert!((pan + 60f64.to_radians()).abs() < 1e-9 && (tilt - 60f64.to_radians()).abs() < 1e-9);
        let before = c.command();
        assert_eq!(c.step(Some((f64::NAN, 0.0)), before, 20.0), before);
    }
}
