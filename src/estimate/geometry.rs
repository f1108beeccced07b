//! The LED pattern, the camera's pinhole model and the camera-mount chain.
//!
//! Frames (see `docs/conventions.md`):
//! - pattern frame: origin between L and R, x towards F (the UAV's side), z up;
//! - camera frame: x right, y down, z along the optical axis (image u right, v down);
//! - body frame: FRD (x forward, y right, z down), roll/pitch in the aerospace sense.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Half the L–R spacing and the offsets of T and F, metres.
pub const LED_OFFSET_M: f64 = 0.047;

/// Which LED of the pattern a spot belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Led {
    L,
    R,
    T,
    F,
}

impl Led {
    pub const ALL: [Led; 4] = [Led::L, Led::R, Led::T, Led::F];

    /// Position in the pattern frame, metres.
    pub fn position_m(self) -> Vector3<f64> {
        match self {
            Led::L => Vector3::new(0.0, -LED_OFFSET_M, 0.0),
            Led::R => Vector3::new(0.0, LED_OFFSET_M, 0.0),
            Led::T => Vector3::new(0.0, 0.0, LED_OFFSET_M),
            Led::F => Vector3::new(LED_OFFSET_M, 0.0, 0.0),
        }
    }
}

/// Calibrated pinhole camera with optional radial distortion (k1, k2 on normalised radius²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraModel {
    pub focal_px: f64,
    pub principal_u_px: f64,
    pub principal_v_px: f64,
    #[serde(default)]
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
}

/// Angle per pixel of the original system's calibration (paper, eq. 9).
pub const PAPER_RHO_RAD_PER_PX: f64 = 7.61e-4;

impl Default for CameraModel {
    fn default() -> Self {
        CameraModel {
            focal_px: 1.0 / PAPER_RHO_RAD_PER_PX,
            principal_u_px: 511.5,
            principal_v_px: 383.5,
            k1: 0.0,
            k2: 0.0,
        }
    }
}

impl CameraModel {
    fn has_distortion(&self) -> bool {
        self.k1 != 0.0 || self.k2 != 0.0
    }

    /// Pixel → undistorted normalised image coordinates (x/z, y/z).
    pub fn normalize(&self, u_px: f64, v_px: f64) -> Vector2<f64> {
        let xd = (u_px - self.principal_u_px) / self.focal_px;
        let yd = (v_px - self.principal_v_px) / self.focal_px;
        if !self.has_distortion() {
            return Vector2::new(xd, yd);
        }
        // Fixed-point inversion of the radial model; converges in a few steps for the
        // mild distortion of a 45° lens.
        let (mut x, mut y) = (xd, yd);
        for _ in 0..6 {
            let r2 = x * x + y * y;
            let scale = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
            x = xd / scale;
            y = yd / scale;
        }
        Vector2::new(x, y)
    }

    /// Point in camera coordinates → pixel, or `None` behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z <= 1e-9 {
            return None;
        }
        let x = p_cam.x / p_cam.z;
        let y = p_cam.y / p_cam.z;
        let r2 = x * x + y * y;
        let scale = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        Some(Vector2::new(
            self.principal_u_px + self.focal_px * x * scale,
            self.principal_v_px + self.focal_px * y * scale,
        ))
    }
}

fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Maps body (FRD) coordinates into camera coordinates for the given servo angles.
///
/// Pan is positive when the camera turns left (counter-clockwise seen from above), tilt is
/// positive when it looks down; at zero both the optical axis is the body's x axis.
pub fn camera_from_body(pan_rad: f64, tilt_rad: f64) -> Matrix3<f64> {
    // Optical axes at zero servo angles: cam x = body y, cam y = body z, cam z = body x.
    let optical = Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0);
    optical * rot_y(tilt_rad) * rot_z(pan_rad)
}

/// Maps level-frame (pattern-aligned heading, z up) coordinates into body FRD coordinates
/// for yaw ψ (counter-clockwise from the −x heading), roll φ and pitch θ.
pub fn body_from_pattern(yaw_rad: f64, roll_rad: f64, pitch_rad: f64) -> Matrix3<f64> {
    // Pattern (z up) → a frame with x forward, y right, z down whose forward points along
    // heading ψ + π (yaw 0 = facing the pattern from +x).
    let heading = yaw_rad + std::f64::consts::PI;
    let flip = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    // ZYX Euler, aerospace: v_body = Rx(φ)ᵀ Ry(θ)ᵀ Rz(ψ)ᵀ v_ned; heading is about z-down,
    // which is minus the angle about z-up.
    rot_x(roll_rad).transpose() * rot_y(pitch_rad).transpose() * rot_z(-heading).transpose() * flip
}

/// Direction of gravity in camera coordinates from IMU roll/pitch and servo angles.
pub fn camera_down_vector(roll_rad: f64, pitch_rad: f64, pan_rad: f64, tilt_rad: f64) -> Vector3<f64> {
    let (sr, cr) = roll_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    let down_body = Vector3::new(-sp, sr * cp, cr * cp);
    camera_from_body(pan_rad, tilt_rad) * down_body
}

/// Yaw of the UAV body (counter-clockwise from facing the pattern along −x) given the
/// rotation from pattern to camera coordinates and the servo angles.
pub fn body_yaw_from_camera(camera_from_pattern: &Matrix3<f64>, pan_rad: f64, tilt_rad: f64) -> f64 {
    let pattern_from_body = camera_from_pattern.transpose() * camera_from_body(pan_rad, tilt_rad);
    let forward = pattern_from_body * Vector3::new(1.0, 0.0, 0.0);
    wrap_angle(forward.y.atan2(forward.x) - std::f64::consts::PI)
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut w = a.rem_euclid(two_pi);
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx_eq::*;

    mod approx_eq {
        pub fn close(a: f64, b: f64, tol: f64) -> bool {
            (a - b).abs() <= tol
        }
    }

    #[test]
    fn level_camera_sees_gravity_along_its_y_axis() {
        let d = camera_down_vector(0.0, 0.0, 0.0, 0.0);
        assert!(close(d.x, 0.0, 1e-12) && close(d.y, 1.0, 1e-12) && close(d.z, 0.0, 1e-12));
    }

    #[test]
    fn camera_tilted_fully_down_looks_along_gravity() {
        let d = camera_down_vector(0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(close(d.z, 1.0, 1e-12), "{d:?}");
    }

    #[test]
    fn down_vector_agrees_with_the_full_rotation_chain() {
        for &(yaw, roll, pitch, pan, tilt) in &[(0.3, 0.1, -0.2, 0.4, 0.3), (-1.0, -0.3, 0.25, -0.5, 0.1)] {
            let r = camera_from_body(pan, tilt) * body_from_pattern(yaw, roll, pitch);
            let via_chain = r * Vector3::new(0.0, 0.0, -1.0);
            let direct = camera_down_vector(roll, pitch, pan, tilt);
            assert!((via_chain - direct).norm() < 1e-12, "{via_chain:?} vs {direct:?}");
        }
    }

    #[test]
    fn body_yaw_round_trips_through_the_camera_rotation() {
        for &(yaw, roll, pitch, pan, tilt) in &[(0.3, 0.1, -0.2, 0.4, 0.3), (-2.0, 0.0, 0.0, 0.0, 0.0)] {
            let r = camera_from_body(pan, tilt) * body_from_pattern(yaw, roll, pitch);
            let back = body_yaw_from_camera(&r, pan, tilt);
            assert!(close(wrap_angle(back - yaw), 0.0, 1e-9), "{back} vs {yaw}");
        }
    }

    #[test]
    fn facing_the_pattern_puts_the_origin_on_the_optical_axis() {
        // UAV at +x facing −x with yaw 0: the pattern origin is straight ahead.
        let r = camera_from_body(0.0, 0.0) * body_from_pattern(0.0, 0.0, 0.0);
        let c = Vector3::new(1.0, 0.0, 0.0);
        let p = r * (Vector3::zeros() - c);
        assert!(close(p.x, 0.0, 1e-12) && close(p.y, 0.0, 1e-12) && p.z > 0.0, "{p:?}");
        // R (+y) is on the UAV's right, so right in the image.
        let pr = r * (Led::R.position_m() - c);
        assert!(pr.x > 0.0);
        // T (up) appears up in the image (negative camera y).
        let pt = r * (Led::T.position_m() - c);
        assert!(pt.y < 0.0);
    }

    #[test]
    fn distortion_round_trips() {
        let cam = CameraModel { k1: -0.08, k2: 0.01, ..CameraModel::default() };
        let p = Vector3::new(0.2, -0.15, 1.0);
        let px = cam.project(&p).unwrap();
        let n = cam.normalize(px.x, px.y);
        assert!(close(n.x, 0.2, 1e-9) && close(n.y, -0.15, 1e-9), "{n:?}");
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        assert!(close(wrap_angle(3.0 * std::f64::consts::PI), std::f64::consts::PI, 1e-12));
        assert!(close(wrap_angle(-0.5), -0.5, 1e-12));
    }
}
