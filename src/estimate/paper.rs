//! The original system's closed-form estimator (Wenzel et al., §5, eqs. 1–15).
//!
//! Position from L, F, R by intersecting two inscribed-angle circles in the plane z = 0,
//! height from the image offset of F, yaw from the bearing plus image and servo offsets,
//! and the confidence value that rejects outliers. Angles come from pixel distances times
//! ρ (the angle per pixel), exactly as in the paper; see `docs/estimator.md` for where the
//! paper leaves room and which reading is implemented.

use nalgebra::{Vector2, Vector3};

use super::geometry::LED_OFFSET_M;
use super::identify::{signed_offset_from_line, Identified};

/// Distances outside this range give zero distance confidence, metres.
pub const PLAUSIBLE_DISTANCE_M: (f64, f64) = (0.10, 3.0);

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PaperError {
    #[error("the angles α, β are too small or too large for the circle construction")]
    AnglesOutOfRange,
    #[error("the circles do not intersect")]
    NoIntersection,
    #[error("the height equation has no solution (|d·sin γ / b| > 1)")]
    HeightUndefined,
}

/// Intermediate image quantities of eq. (9) and the height step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageAngles {
    pub alpha_rad: f64,
    pub beta_rad: f64,
    /// Signed: positive when F appears below the L–R line (camera above the LED plane).
    pub gamma_rad: f64,
}

/// Eq. (9): α, β from the foot H of the perpendicular from F onto the line L–R; γ from F–H.
pub fn image_angles(id: &Identified, rho: f64) -> ImageAngles {
    let g = id.r - id.l;
    let t = (id.f - id.l).dot(&g) / g.norm_squared();
    let h = id.l + g * t;
    ImageAngles {
        alpha_rad: (h - id.l).norm() * rho * if t >= 0.0 { 1.0 } else { -1.0 },
        beta_rad: (id.r - h).norm() * rho * if t <= 1.0 { 1.0 } else { -1.0 },
        gamma_rad: signed_offset_from_line(id.l, id.r, id.f) * rho,
    }
}

/// Eqs. (1)–(8) for the case α ≤ β: the projection of P onto z = 0.
///
/// Circle k passes through L and R and sees them under α + β; circle r passes through R
/// and F and sees them under β. Both contain R, and eq. (3) picks their other intersection.
fn circles_intersection(alpha: f64, beta: f64) -> Result<Vector2<f64>, PaperError> {
    let ry = LED_OFFSET_M;
    let mkx = ry / (alpha + beta).tan();
    let rk2 = mkx * mkx + ry * ry;
    // Perpendicular bisector of R(0, ry) and F(ry, 0) runs along (1, 1)/√2 through S.
    let s = Vector2::new(0.5 * ry, 0.5 * ry);
    let fs = (0.5f64).sqrt() * ry;
    let mr = s + Vector2::new(1.0, 1.0) * (std::f64::consts::FRAC_1_SQRT_2 * fs / beta.tan());
    let dx = mr.x - mkx;
    let dy = mr.y; // M_k lies on the x axis
    let a = dx * dx + dy * dy;
    let b = mr.x * mkx - mr.y * ry - mkx * mkx;
    let disc = rk2 * a - b * b;
    if disc < 0.0 || a == 0.0 {
        return Err(PaperError::NoIntersection);
    }
    let py = -(b * mr.y + dx * disc.sqrt()) / a; // eq. (3)
    let under = rk2 - py * py;
    if under < 0.0 {
        return Err(PaperError::NoIntersection);
    }
    Ok(Vector2::new(mkx + under.sqrt(), py)) // eq. (4)
}

/// Position from eqs. (1)–(11). Returns P in metres in the pattern frame.
pub fn position(angles: &ImageAngles) -> Result<Vector3<f64>, PaperError> {
    let ImageAngles { alpha_rad: alpha, beta_rad: beta, gamma_rad: gamma } = *angles;
    let half_pi = std::f64::consts::FRAC_PI_2;
    if !(alpha > 0.0 && beta > 0.0 && alpha + beta < half_pi) {
        return Err(PaperError::AnglesOutOfRange);
    }
    // For β < α the construction is mirrored (y → −y, L ↔ R, α ↔ β), which is the
    // paper's circle l through L, F and P.
    let pxy = if beta < alpha {
        let m = circles_intersection(beta, alpha)?;
        Vector2::new(m.x, -m.y)
    } else {
        circles_intersection(alpha, beta)?
    };
    // Eqs. (10)–(11): d is the horizontal distance from F to P; of the two branches of
    // (10) the minus sign is the acute elevation of P seen from the pattern origin
    // (the plus sign would place P behind the pattern).
    let b = LED_OFFSET_M;
    let d = pxy.norm() - b;
    let arg = d * gamma.sin() / b;
    if !(-1.0..=1.0).contains(&arg) || d <= 0.0 {
        return Err(PaperError::HeightUndefined);
    }
    let delta = half_pi - arg.acos();
    let pz = delta.tan() * (b + d);
    Ok(Vector3::new(pxy.x, pxy.y, pz))
}

/// Eq. (12): ψ = ψ_d + ψ_v − ψ_s, with ψ_v from the horizontal offset of the pattern
/// (the midpoint of L and R) from the principal point.
pub fn yaw(p: &Vector3<f64>, id: &Identified, principal_u_px: f64, rho: f64, pan_rad: f64) -> f64 {
    let psi_d = p.y.atan2(p.x);
    let psi_v = (0.5 * (id.l.x + id.r.x) - principal_u_px) * rho;
    psi_d + psi_v - pan_rad
}

/// Eqs. (13)–(15): distance confidence c_d plus roll confidence c_r, 100 = perfect.
///
/// c_d: the distances implied by the pixel lengths of the pairs L–R, L–T and R–T (their
/// lengths foreshortened along the view direction, azimuth and elevation) are compared;
/// c_d = 50 minus their spread in percent of the smallest, and 0 outside the plausible
/// distance range. Foreshortened for the azimuth only, a steep view from above (the
/// climb off the deck) scored below 50 with a good pose.
/// c_r: roll read from the L→R line and from the line from the L–R midpoint to T
/// (nominally perpendicular); Δ_r is their difference in degrees, r their mean.
pub fn confidence(p: &Vector3<f64>, id: &Identified, rho: f64) -> f64 {
    let distance = p.norm();
    let c_d = if !(PLAUSIBLE_DISTANCE_M.0..=PLAUSIBLE_DISTANCE_M.1).contains(&distance) {
        0.0
    } else {
        let b = LED_OFFSET_M;
        let view = p / distance;
        // A pair's length as seen along the view: its part across the view direction.
        let across = |v: Vector3<f64>| (v.norm_squared() - v.dot(&view).powi(2)).max(0.0).sqrt();
        let implied = [
            across(Vector3::new(0.0, 2.0 * b, 0.0)) / ((id.r - id.l).norm() * rho),
            across(Vector3::new(0.0, b, b)) / ((id.t - id.l).norm() * rho),
            across(Vector3::new(0.0, -b, b)) / ((id.r - id.t).norm() * rho),
        ];
        let d_s = implied.iter().copied().fold(f64::INFINITY, f64::min);
        let d_l = implied.iter().copied().fold(0.0, f64::max);
        if d_s.is_finite() && d_s > 0.0 {
            (50.0 - 100.0 * (d_l - d_s) / d_s).max(0.0)
        } else {
            0.0
        }
    };
    let lr = id.r - id.l;
    let mid = (id.l + id.r) * 0.5;
    let up = id.t - mid;
    let r1 = lr.y.atan2(lr.x).to_degrees();
    let r2 = (up.y.atan2(up.x) + std::f64::consts::FRAC_PI_2).to_degrees();
    let delta_r = (r1 - r2).abs();
    let r = 0.5 * (r1 + r2);
    let c_r = if delta_r > 80.0 || !(-80.0..=80.0).contains(&r) { 0.0 } else { (50.0 - delta_r).max(0.0) };
    c_d + c_r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::geometry::{body_from_pattern, camera_from_body, CameraModel, Led};

    fn image_of(centre: Vector3<f64>, yaw: f64) -> Identified {
        let cam = CameraModel::default();
        let r = camera_from_body(0.0, 0.0) * body_from_pattern(yaw, 0.0, 0.0);
        let px = |l: Led| cam.project(&(r * (l.position_m() - centre))).unwrap();
        Identified { l: px(Led::L), r: px(Led::R), t: px(Led::T), f: px(Led::F) }
    }

    #[test]
    fn circle_step_matches_the_reflection_construction() {
        // The second intersection of two circles through R is R mirrored in the line
        // of centres; eq. (3) must agree with that.
        for &(alpha, beta) in &[(0.02, 0.05), (0.01, 0.012), (0.1, 0.3)] {
            let p = circles_intersection(alpha, beta).unwrap();
            let ry = LED_OFFSET_M;
            let mk = Vector2::new(ry / (alpha + beta).tan(), 0.0);
            let s = Vector2::new(0.5 * ry, 0.5 * ry);
            let mr = s + Vector2::new(1.0, 1.0) * (0.5 * ry / beta.tan());
            let r = Vector2::new(0.0, ry);
            let axis = (mr - mk).normalize();
            let foot = mk + axis * (r - mk).dot(&axis);
            let mirrored = foot * 2.0 - r;
            assert!((p - mirrored).norm() < 1e-9, "{p:?} vs {mirrored:?}");
        }
    }

    #[test]
    fn hand_computed_head_on_view() {
        // Camera at (1, 0, 0) looking at the origin: α = β = atan(47/1000)·… by symmetry,
        // P_y = 0 and the height is zero (F lies on the L–R line in the image).
        let id = image_of(Vector3::new(1.0, 0.0, 0.0), 0.0);
        let a = image_angles(&id, crate::estimate::geometry::PAPER_RHO_RAD_PER_PX);
        assert!((a.alpha_rad - a.beta_rad).abs() < 1e-12);
        assert!(a.gamma_rad.abs() < 1e-12);
        let p = position(&a).unwrap();
        assert!((p.y).abs() < 1e-9 && p.z.abs() < 1e-9);
        // The angles come from ρ·pixels, an approximation of atan; within 1 % here.
        assert!((p.x - 1.0).abs() < 0.01, "{p:?}");
    }

    #[test]
    fn recovers_positions_across_the_operating_range_within_five_percent() {
        for &(x, y, z) in &[(1.2f64, 0.0f64, 0.25f64), (0.8, 0.3, 0.2), (1.5, -0.5, 0.4), (0.5, 0.2, 0.1)] {
            let c = Vector3::new(x, y, z);
            let yaw = y.atan2(x);
            let id = image_of(c, yaw);
            let a = image_angles(&id, crate::estimate::geometry::PAPER_RHO_RAD_PER_PX);
            let p = position(&a).unwrap();
            let err = (p - c).norm() / c.norm();
            assert!(err < 0.05, "{c:?} → {p:?} ({:.1} %)", err * 100.0);
            let psi = yaw_of(&p, &id);
            // The paper's yaw inherits its position error (ψ_d = atan2(P_y, P_x)).
            assert!((psi - yaw).abs() < 0.035, "yaw {psi} vs {yaw}");
            let conf = confidence(&p, &id, crate::estimate::geometry::PAPER_RHO_RAD_PER_PX);
            assert!(conf > 80.0, "confidence {conf}");
        }
    }

    fn yaw_of(p: &Vector3<f64>, id: &Identified) -> f64 {
        yaw(p, id, 511.5, crate::estimate::geometry::PAPER_RHO_RAD_PER_PX, 0.0)
    }

    #[test]
    fn distorted_shape_scores_low_confidence() {
        let c = Vector3::new(1.0, 0.1, 0.2);
        let mut id = image_of(c, 0.1);
        id.t.x += 40.0; // T far off its place
        let p = position(&image_angles(&id, 7.61e-4)).unwrap_or(c);
        assert!(confidence(&p, &id, 7.61e-4) < 50.0);
    }

    #[test]
    fn a_clean_view_from_steeply_above_scores_as_valid() {
        // The climb off the deck: 0.65 m above the LEDs, 0.7 m in front, 0.3 m aside,
        // facing and looking down at the pattern.
        let cam = CameraModel::default();
        let c = Vector3::new(0.7f64, -0.3, 0.65);
        let (yaw, tilt) = (c.y.atan2(c.x), c.z.atan2(c.x.hypot(c.y)));
        let r = camera_from_body(0.0, tilt) * body_from_pattern(yaw, 0.0, 0.0);
        let px = |l: Led| cam.project(&(r * (l.position_m() - c))).unwrap();
        let id = Identified { l: px(Led::L), r: px(Led::R), t: px(Led::T), f: px(Led::F) };
        let rho = 1.0 / cam.focal_px;
        assert!(confidence(&c, &id, rho) >= 50.0, "{}", confidence(&c, &id, rho));
    }

    #[test]
    fn degenerate_angles_are_errors() {
        let a = ImageAngles { alpha_rad: 0.0, beta_rad: 0.0, gamma_rad: 0.0 };
        assert_eq!(position(&a), Err(PaperError::AnglesOutOfRange));
        let a = ImageAngles { alpha_rad: f64::NAN, beta_rad: 0.1, gamma_rad: 0.0 };
        assert_eq!(position(&a), Err(PaperError::AnglesOutOfRange));
    }
}
