//! Gauss–Newton/Levenberg–Marquardt refinement of the pose on the reprojection error,
//! with an optional gravity-direction prior from the IMU and servo angles.
//!
//! Unknowns: the camera centre C (pattern frame) and a left rotation increment δ,
//! `p_cam = exp([δ]×) R (p − C)`. Residuals are in normalised image units divided by the
//! pixel noise, so the cost is a χ² and (JᵀJ)⁻¹ is the pose covariance.

use nalgebra::{Matrix6, Rotation3, Vector2, Vector3};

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
    /// Variances of the camera centre's x, y, z (diagonal of (JᵀJ)⁻¹), m².
    pub position_variance_m2: Vector3<f64>,
}

/// Cholesky factor of a 6×6 symmetric positive-definite matrix. Written out because the
/// generic factorisation and inverse cost ~0.4 µs of the 1.5 µs frame budget.
#[derive(Debug, Clone, Copy)]
struct Cholesky6 {
    l: [[f64; 6]; 6],
}

impl Cholesky6 {
    fn new(a: &[[f64; 6]; 6]) -> Option<Self> {
        let mut l = [[0.0; 6]; 6];
        for i in 0..6 {
            for j in 0..=i {
                let dot: f64 = l[i][..j].iter().zip(&l[j][..j]).map(|(x, y)| x * y).sum();
                let sum = a[j][i] - dot;
                if i == j {
                    if !(sum > 0.0 && sum.is_finite()) {
                        return None;
                    }
                    l[i][i] = sum.sqrt();
                } else {
                    l[i][j] = sum / l[j][j];
                }
            }
        }
        Some(Cholesky6 { l })
    }

    fn solve(&self, b: &[f64; 6]) -> [f64; 6] {
        let l = &self.l;
        let mut y = [0.0; 6];
        for i in 0..6 {
            let dot: f64 = l[i][..i].iter().zip(&y[..i]).map(|(a, b)| a * b).sum();
            y[i] = (b[i] - dot) / l[i][i];
        }
        let mut x = [0.0; 6];
        for i in (0..6).rev() {
            let dot: f64 = (i + 1..6).map(|k| l[k][i] * x[k]).sum();
            x[i] = (y[i] - dot) / l[i][i];
        }
        x
    }

    /// Diagonal entry `i` of the inverse. A⁻¹ = L⁻ᵀL⁻¹, so it is |L⁻¹eᵢ|²: one forward
    /// substitution, starting at row `i` (the rows above are zero).
    fn inverse_diagonal(&self, i: usize) -> f64 {
        let l = &self.l;
        let mut y = [0.0; 6];
        y[i] = 1.0 / l[i][i];
        for k in i + 1..6 {
            let dot: f64 = (i..k).map(|j| l[k][j] * y[j]).sum();
            y[k] = -dot / l[k][k];
        }
        y[i..].iter().map(|v| v * v).sum()
    }
}

/// χ² of a pose, or infinity when a point is behind the camera.
pub fn cost(p: &Problem, pose: &PoseCandidate) -> f64 {
    linearize(p, pose, false).map_or(f64::INFINITY, |l| l.chi2)
}

/// Normal equations (JᵀJ, Jᵀr) and χ² at one pose (upper triangle of JᵀJ filled).
struct Linearization {
    h: [[f64; 6]; 6],
    g: [f64; 6],
    chi2: f64,
}

/// Adds one whitened residual `r` with Jacobian row `j` to the normal equations.
fn accumulate(h: &mut [[f64; 6]; 6], g: &mut [f64; 6], j: &[f64; 6], r: f64) {
    for a in 0..6 {
        g[a] += j[a] * r;
        for b in a..6 {
            h[a][b] += j[a] * j[b];
        }
    }
}

/// One pass over the residuals. Jacobian rows, for a projection row `a` (d(x or y)/d p_cam):
/// w.r.t. C it is −Rᵀa, w.r.t. the rotation increment δ it is p_cam × a.
fn linearize(p: &Problem, pose: &PoseCandidate, with_jacobian: bool) -> Option<Linearization> {
    let mut h = [[0.0; 6]; 6];
    let mut g = [0.0; 6];
    let mut chi2 = 0.0;
    let inv_s = 1.0 / p.sigma_norm;
    let rt = pose.rotation.transpose();
    for (w, m) in p.world.iter().zip(p.image) {
        let pc = pose.rotation * (w - pose.centre);
        if pc.z <= 1e-6 {
            return None;
        }
        let iz = 1.0 / pc.z;
        let (x, y) = (pc.x * iz, pc.y * iz);
        let (rx, ry) = ((x - m.x) * inv_s, (y - m.y) * inv_s);
        chi2 += rx * rx + ry * ry;
        if with_jacobian {
            for (a, r) in [(Vector3::new(iz, 0.0, -x * iz), rx), (Vector3::new(0.0, iz, -y * iz), ry)] {
                let jc = -(rt * a) * inv_s;
                let jd = pc.cross(&a) * inv_s;
                accumulate(&mut h, &mut g, &[jc.x, jc.y, jc.z, jd.x, jd.y, jd.z], r);
            }
        }
    }
    if let Some((down, sigma)) = p.down_prior {
        let rz = pose.rotation * Vector3::new(0.0, 0.0, -1.0);
        let r = (rz - down) / sigma;
        chi2 += r.norm_squared();
        if with_jacobian {
            // d(exp([δ]×) R e)/dδ = −[Re]×: row k is −(e_k × … ), written out per axis.
            let rows = [Vector3::new(0.0, rz.z, -rz.y), Vector3::new(-rz.z, 0.0, rz.x), Vector3::new(rz.y, -rz.x, 0.0)];
            for (k, row) in rows.iter().enumerate() {
                let jd = row / sigma;
                accumulate(&mut h, &mut g, &[0.0, 0.0, 0.0, jd.x, jd.y, jd.z], r[k]);
            }
        }
    }
    Some(Linearization { h, g, chi2 })
}

fn apply(pose: &PoseCandidate, step: &[f64; 6]) -> PoseCandidate {
    let dc = Vector3::new(step[0], step[1], step[2]);
    let dr = Vector3::new(step[3], step[4], step[5]);
    PoseCandidate { rotation: Rotation3::from_scaled_axis(dr).into_inner() * pose.rotation, centre: pose.centre + dc }
}

/// χ² decrease below which the refinement stops: a thousandth of one residual's
/// variance, far below what the noise can resolve.
const CONVERGED_CHI2: f64 = 1e-3;
/// A Gauss–Newton step predicted to gain less than this is the last one: the error it
/// leaves is second order in a step that is already within a few σ.
const FINAL_STEP_CHI2: f64 = 4.0;

/// Refines `start` with damped Gauss–Newton (Levenberg–Marquardt); `None` if the problem
/// is degenerate.
pub fn refine(p: &Problem, start: PoseCandidate, max_iterations: usize) -> Option<Refined> {
    let mut pose = start;
    let mut lin = linearize(p, &pose, true)?;
    let mut chol = Cholesky6::new(&lin.h)?;
    let mut damping = 0.0;
    for _ in 0..max_iterations {
        let delta = chol.solve(&lin.g).map(|v| -v);
        // Predicted χ² decrease of the Gauss–Newton step: −gᵀδ. Once it is far below
        // what the noise resolves, the pose is the optimum.
        let predicted: f64 = -lin.g.iter().zip(&delta).map(|(g, d)| g * d).sum::<f64>();
        if damping == 0.0 && predicted < CONVERGED_CHI2 {
            break;
        }
        let candidate = apply(&pose, &delta);
        if damping == 0.0 && predicted < FINAL_STEP_CHI2 {
            // Started within the noise of the optimum (as from a P3P solution): after this
            // step the remaining error is second order, so only the χ² is needed.
            let chi2 = cost(p, &candidate);
            if chi2 <= lin.chi2 {
                pose = candidate;
                lin.chi2 = chi2;
                break;
            }
        }
        match linearize(p, &candidate, true) {
            Some(l) if l.chi2 <= lin.chi2 => {
                pose = candidate;
                lin = l;
                damping = 0.0;
                chol = Cholesky6::new(&lin.h)?;
            }
            _ => {
                // The step overshot: Levenberg–Marquardt damping on the same linearisation.
                damping = if damping == 0.0 { 1e-4 } else { damping * 10.0 };
                let mut hd = lin.h;
                for (i, row) in hd.iter_mut().enumerate() {
                    row[i] *= 1.0 + damping;
                }
                chol = Cholesky6::new(&hd)?;
            }
        }
    }
    if damping != 0.0 {
        chol = Cholesky6::new(&lin.h)?;
    }
    let position_variance_m2 =
        Vector3::new(chol.inverse_diagonal(0), chol.inverse_diagonal(1), chol.inverse_diagonal(2));
    Some(Refined { pose, chi2: lin.chi2, position_variance_m2 })
}

/// Fisher information of the problem at the true pose (for the Cramér–Rao bound): JᵀJ
/// with the whitened residuals, in the refinement's parameterisation.
pub fn fisher_information(p: &Problem, truth: &PoseCandidate) -> Option<Matrix6<f64>> {
    linearize(p, truth, true).map(|l| Matrix6::from_fn(|a, b| if a <= b { l.h[a][b] } else { l.h[b][a] }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::geometry::Led;

    #[test]
    fn the_inverse_diagonal_matches_a_full_inverse() {
        // A random symmetric positive-definite matrix: BᵀB + I.
        let b = Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0);
        let a = b.transpose() * b + Matrix6::identity();
        let rows: [[f64; 6]; 6] = std::array::from_fn(|i| std::array::from_fn(|j| a[(i, j)]));
        let chol = Cholesky6::new(&rows).unwrap();
        let inverse = a.try_inverse().unwrap();
        for i in 0..6 {
            let (got, want) = (chol.inverse_diagonal(i), inverse[(i, i)]);
            assert!((got - want).abs() < 1e-12 * want.abs(), "{i}: {got} vs {want}");
        }
    }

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
