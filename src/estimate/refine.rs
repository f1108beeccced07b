//! Gauss–Newton/Levenberg–Marquardt refinement of the pose on the reprojection error,
//! with an optional gravity-direction prior from the IMU and servo angles.
//!
//! Unknowns: the camera centre C (pattern frame) and a left rotation increment δ,
//! `p_cam = exp([δ]×) R (p − C)`. Residuals are in normalised image units divided by the
//! pixel noise, so the cost is a χ² and (JᵀJ)⁻¹ is the pose covariance.

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector2, Vector3, Vector6};

use super::p3p::PoseCandidate;

/// What the refinement is given for one frame.
pub struct Problem<'a> {
    /// Pattern points, metres.
    pub world: &'a [Vector3<f64>],
    /// Matching undistorted normalised image points.
    pub image: &'a [Vector2<f64>],
    /// Standard deviation of one normalised coordinate (pixel σ / focal length).
    pub sigma_norm: f64,
    /// Measured gravity direction in camera coordinates and its angular σ, if known.
    pub down_prior: Option<(Vector3<f64>, f64)>,
}

/// Result of a refinement.
#[derive(Debug, Clone, Copy)]
pub struct Refined {
    pub pose: PoseCandidate,
    /// Sum of squared whitened residuals (χ²).
    pub chi2: f64,
    /// Covariance of (C, δ).
    pub covariance: Matrix6<f64>,
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// χ² of a pose, or infinity when a point is behind the camera.
pub fn cost(p: &Problem, pose: &PoseCandidate) -> f64 {
    let mut chi2 = 0.0;
    for (w, m) in p.world.iter().zip(p.image) {
        let pc = pose.rotation * (w - pose.centre);
        if pc.z <= 1e-6 {
            return f64::INFINITY;
        }
        let r = Vector2::new(pc.x / pc.z, pc.y / pc.z) - m;
        chi2 += r.norm_squared() / (p.sigma_norm * p.sigma_norm);
    }
    if let Some((down, sigma)) = p.down_prior {
        let r = pose.rotation * Vector3::new(0.0, 0.0, -1.0) - down;
        chi2 += r.norm_squared() / (sigma * sigma);
    }
    chi2
}

fn normal_equations(p: &Problem, pose: &PoseCandidate) -> Option<(Matrix6<f64>, Vector6<f64>)> {
    let mut h = Matrix6::zeros();
    let mut g = Vector6::zeros();
    let inv_s = 1.0 / p.sigma_norm;
    for (w, m) in p.world.iter().zip(p.image) {
        let pc = pose.rotation * (w - pose.centre);
        if pc.z <= 1e-6 {
            return None;
        }
        let iz = 1.0 / pc.z;
        let x = pc.x * iz;
        let y = pc.y * iz;
        // d(x,y)/d p_cam
        let dproj = nalgebra::Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
        let dc = -pose.rotation;
        let dd = -skew(&pc);
        let mut j = nalgebra::Matrix2x6::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(dproj * dc));
        j.fixed_view_mut::<2, 3>(0, 3).copy_from(&(dproj * dd));
        j *= inv_s;
        let r = (Vector2::new(x, y) - m) * inv_s;
        h += j.transpose() * j;
        g += j.transpose() * r;
    }
    if let Some((down, sigma)) = p.down_prior {
        let rz = pose.rotation * Vector3::new(0.0, 0.0, -1.0);
        let r = (rz - down) / sigma;
        let jd = -skew(&rz) / sigma;
        let mut j = nalgebra::Matrix3x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&jd);
        h += j.transpose() * j;
        g += j.transpose() * r;
    }
    Some((h, g))
}

fn apply(pose: &PoseCandidate, step: &Vector6<f64>) -> PoseCandidate {
    let dc = step.fixed_rows::<3>(0).into_owned();
    let dr = step.fixed_rows::<3>(3).into_owned();
    PoseCandidate { rotation: Rotation3::from_scaled_axis(dr).into_inner() * pose.rotation, centre: pose.centre + dc }
}

/// Refines `start` with damped Gauss–Newton; `None` if the problem is degenerate.
pub fn refine(p: &Problem, start: PoseCandidate, max_iterations: usize) -> Option<Refined> {
    let mut pose = start;
    let mut chi2 = cost(p, &pose);
    if !chi2.is_finite() {
        return None;
    }
    let mut damping = 1e-6;
    for _ in 0..max_iterations {
        let (h, g) = normal_equations(p, &pose)?;
        let mut improved = false;
        for _ in 0..4 {
            let mut hd = h;
            for i in 0..6 {
                hd[(i, i)] *= 1.0 + damping;
            }
            let step = -hd.cholesky()?.solve(&g);
            let candidate = apply(&pose, &step);
            let c = cost(p, &candidate);
            if c < chi2 {
                let converged = chi2 - c < 1e-10 * (1.0 + chi2) || step.norm() < 1e-10;
                pose = candidate;
                chi2 = c;
                damping = (damping * 0.1).max(1e-9);
                improved = true;
                if converged {
                    let (h, _) = normal_equations(p, &pose)?;
                    return finish(pose, chi2, h);
                }
                break;
            }
            damping *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let (h, _) = normal_equations(p, &pose)?;
    finish(pose, chi2, h)
}

fn finish(pose: PoseCandidate, chi2: f64, h: Matrix6<f64>) -> Option<Refined> {
    let covariance = h.cholesky()?.inverse();
    Some(Refined { pose, chi2, covariance })
}

/// Fisher information of the four-point problem at the true pose (for the Cramér–Rao
/// bound): (JᵀJ)/σ² with the same parameterisation as the refinement.
pub fn fisher_information(p: &Problem, truth: &PoseCandidate) -> Option<Matrix6<f64>> {
    normal_equations(p, truth).map(|(h, _)| h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::geometry::Led;

    #[test]
    fn converges_from_a_perturbed_start_to_the_exact_pose() {
        let world: Vec<_> = Led::ALL.iter().map(|l| l.position_m()).collect();
        let rotation = Rotation3::from_euler_angles(1.7, -0.05, -1.6).into_inner();
        let centre = Vector3::new(1.0, -0.2, 0.3);
        let truth = PoseCandidate { rotation, centre };
        let image: Vec<_> = world
            .iter()
            .map(|w| {
                let pc = rotation * (w - centre);
                Vector2::new(pc.x / pc.z, pc.y / pc.z)
            })
            .collect();
        let problem = Problem { world: &world, image: &image, sigma_norm: 1e-3, down_prior: None };
        let start = PoseCandidate {
            rotation: Rotation3::from_scaled_axis(Vector3::new(0.02, -0.01, 0.03)).into_inner() * rotation,
            centre: centre + Vector3::new(0.05, -0.03, 0.02),
        };
        let r = refine(&problem, start, 20).unwrap();
        assert!((r.pose.centre - truth.centre).norm() < 1e-8, "{:?}", r.pose.centre);
        assert!(r.chi2 < 1e-10);
    }
}
