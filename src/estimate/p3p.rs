//! Exact three-point pose (P3P) in the style of Lambda Twist (Persson & Nordberg 2018).
//!
//! The three law-of-cosines equations |λᵢyᵢ − λⱼyⱼ|² = aᵢⱼ are combined into two
//! homogeneous quadrics D₁, D₂ in Λ = (λ₁, λ₂, λ₃). A member D₀ = D₁ + γD₂ of their pencil
//! with det D₀ = 0 factors into two planes through the origin; intersecting each plane with
//! D₂ and fixing the scale with one original equation gives every solution without a
//! quartic. All work is on the stack.

use nalgebra::{Matrix3, Vector3};

/// One candidate pose: `p_cam = rotation * (p_pattern − centre)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseCandidate {
    pub rotation: Matrix3<f64>,
    pub centre: Vector3<f64>,
}

/// Up to this many distinct candidates are kept (a P3P has at most four real solutions;
/// the extra room holds near-duplicates from different pencil roots).
pub const MAX_CANDIDATES: usize = 8;

/// Fixed-capacity list of candidates.
#[derive(Debug, Clone, Copy)]
pub struct Candidates {
    items: [PoseCandidate; MAX_CANDIDATES],
    len: usize,
}

impl Candidates {
    fn new() -> Self {
        Candidates {
            items: [PoseCandidate { rotation: Matrix3::identity(), centre: Vector3::zeros() }; MAX_CANDIDATES],
            len: 0,
        }
    }

    fn push(&mut self, c: PoseCandidate) {
        let duplicate = self.as_slice().iter().any(|o| (o.centre - c.centre).norm() < 1e-9);
        if !duplicate && self.len < MAX_CANDIDATES {
            self.items[self.len] = c;
            self.len += 1;
        }
    }

    pub fn as_slice(&self) -> &[PoseCandidate] {
        &self.items[..self.len]
    }
}

/// Real roots of c3·x³ + c2·x² + c1·x + c0, Newton-polished.
fn real_cubic_roots(c3: f64, c2: f64, c1: f64, c0: f64) -> ([f64; 3], usize) {
    let mut roots = [0.0; 3];
    let scale = c3.abs().max(c2.abs()).max(c1.abs()).max(c0.abs());
    if scale == 0.0 || !scale.is_finite() {
        return (roots, 0);
    }
    let n;
    if c3.abs() < 1e-12 * scale {
        // Degenerates to a quadratic.
        let (qa, qb, qc) = (c2, c1, c0);
        if qa.abs() < 1e-12 * scale {
            if qb == 0.0 {
                return (roots, 0);
            }
            roots[0] = -qc / qb;
            return (roots, 1);
        }
        let disc = qb * qb - 4.0 * qa * qc;
        if disc < 0.0 {
            return (roots, 0);
        }
        let q = -0.5 * (qb + qb.signum() * disc.sqrt());
        roots[0] = q / qa;
        roots[1] = if q != 0.0 { qc / q } else { roots[0] };
        return (roots, 2);
    }
    let (a, b, c) = (c2 / c3, c1 / c3, c0 / c3);
    let q = (a * a - 3.0 * b) / 9.0;
    let r = (2.0 * a * a * a - 9.0 * a * b + 27.0 * c) / 54.0;
    let q3 = q * q * q;
    if r * r < q3 {
        let theta = (r / q3.sqrt()).clamp(-1.0, 1.0).acos();
        let m = -2.0 * q.sqrt();
        roots[0] = m * (theta / 3.0).cos() - a / 3.0;
        roots[1] = m * ((theta + std::f64::consts::TAU) / 3.0).cos() - a / 3.0;
        roots[2] = m * ((theta - std::f64::consts::TAU) / 3.0).cos() - a / 3.0;
        n = 3;
    } else {
        let big_a = -r.signum() * (r.abs() + (r * r - q3).sqrt()).cbrt();
        let big_b = if big_a != 0.0 { q / big_a } else { 0.0 };
        roots[0] = big_a + big_b - a / 3.0;
        n = 1;
    }
    for x in roots.iter_mut().take(n) {
        for _ in 0..2 {
            let f = ((*x + a) * *x + b) * *x + c;
            let df = (3.0 * *x + 2.0 * a) * *x + b;
            if df != 0.0 {
                *x -= f / df;
            }
        }
    }
    (roots, n)
}

/// Directions `w` (up to scale) with wᵀ Q w = 0 inside span{e1, e2}, for symmetric Q.
fn null_directions_in_plane(q: &Matrix3<f64>, e1: &Vector3<f64>, e2: &Vector3<f64>) -> ([Vector3<f64>; 2], usize) {
    let q11 = e1.dot(&(q * e1));
    let q12 = e1.dot(&(q * e2));
    let q22 = e2.dot(&(q * e2));
    let disc = q12 * q12 - q11 * q22;
    let mut out = [Vector3::zeros(); 2];
    if disc < 0.0 {
        return (out, 0);
    }
    let s = disc.sqrt();
    if q11.abs() >= q22.abs() {
        if q11 == 0.0 {
            return (out, 0);
        }
        // q11 t² + 2 q12 t + q22 = 0 with w = t e1 + e2.
        out[0] = e1 * ((-q12 + s) / q11) + e2;
        out[1] = e1 * ((-q12 - s) / q11) + e2;
    } else {
        out[0] = e1 + e2 * ((-q12 + s) / q22);
        out[1] = e1 + e2 * ((-q12 - s) / q22);
    }
    (out, 2)
}

/// Unit vector spanning the null space of a (near-)singular symmetric 3×3 matrix.
fn null_vector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let r0 = m.row(0).transpose();
    let r1 = m.row(1).transpose();
    let r2 = m.row(2).transpose();
    let c = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = c.iter().max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    let n = best.norm();
    (n > 0.0 && n.is_finite()).then(|| best / n)
}

/// Any unit vector orthogonal to `n`.
fn orthogonal_unit(n: &Vector3<f64>) -> Vector3<f64> {
    let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    n.cross(&helper).normalize()
}

/// Rotation and centre from three camera-frame points and their pattern positions.
fn align_three(cam: &[Vector3<f64>; 3], world: &[Vector3<f64>; 3]) -> Option<PoseCandidate> {
    let frame = |p: &[Vector3<f64>; 3]| -> Option<Matrix3<f64>> {
        let e1 = (p[1] - p[0]).try_normalize(1e-12)?;
        let e3 = e1.cross(&(p[2] - p[0])).try_normalize(1e-12)?;
        let e2 = e3.cross(&e1);
        Some(Matrix3::from_columns(&[e1, e2, e3]))
    };
    let bc = frame(cam)?;
    let bw = frame(world)?;
    let rotation = bc * bw.transpose();
    let centre = world[0] - rotation.transpose() * cam[0];
    Some(PoseCandidate { rotation, centre })
}

/// A singular member D₀ of the pencil with its null vector and an orthonormal basis of
/// the plane orthogonal to it.
type Degenerate = (Matrix3<f64>, Vector3<f64>, Vector3<f64>, Vector3<f64>);

/// Solves P3P for unit bearing vectors `bearings` of the pattern points `world`.
pub fn solve(bearings: &[Vector3<f64>; 3], world: &[Vector3<f64>; 3]) -> Candidates {
    let mut out = Candidates::new();
    let [y1, y2, y3] = bearings;
    let a12 = (world[0] - world[1]).norm_squared();
    let a13 = (world[0] - world[2]).norm_squared();
    let a23 = (world[1] - world[2]).norm_squared();
    let b12 = -2.0 * y1.dot(y2);
    let b13 = -2.0 * y1.dot(y3);
    let b23 = -2.0 * y2.dot(y3);
    let m12 = Matrix3::new(1.0, 0.5 * b12, 0.0, 0.5 * b12, 1.0, 0.0, 0.0, 0.0, 0.0);
    let m13 = Matrix3::new(1.0, 0.0, 0.5 * b13, 0.0, 0.0, 0.0, 0.5 * b13, 0.0, 1.0);
    let m23 = Matrix3::new(0.0, 0.0, 0.0, 0.0, 1.0, 0.5 * b23, 0.0, 0.5 * b23, 1.0);
    let d1 = m12 * a23 - m23 * a12;
    let d2 = m13 * a23 - m23 * a13;

    // det(D1 + γ D2) as a cubic in γ, from four evaluations.
    let f0 = d1.determinant();
    let f3 = d2.determinant();
    let fp = (d1 + d2).determinant();
    let fm = (d1 - d2).determinant();
    let c2 = 0.5 * (fp + fm) - f0;
    let c1 = 0.5 * (fp - fm) - f3;
    let (gammas, ng) = real_cubic_roots(f3, c2, c1, f0);

    // Every solution lies on the two planes of *any* degenerate member of the pencil, so
    // one root suffices: the one whose factorisation is best conditioned.
    let mut chosen: Option<Degenerate> = None;
    let mut best_disc = f64::NEG_INFINITY;
    for &gamma in &gammas[..ng] {
        let d0 = d1 + d2 * gamma;
        let Some(n) = null_vector(&d0) else { continue };
        let u = orthogonal_unit(&n);
        let v = n.cross(&u);
        let (q11, q12, q22) = (u.dot(&(d0 * u)), u.dot(&(d0 * v)), v.dot(&(d0 * v)));
        let scale = q11.abs().max(q22.abs()).max(q12.abs());
        if scale == 0.0 {
            continue;
        }
        let disc = (q12 * q12 - q11 * q22) / (scale * scale);
        if disc > best_disc {
            best_disc = disc;
            chosen = Some((d0, n, u, v));
        }
    }
    if let Some((d0, n, u, v)) = chosen {
        let (planes, np) = null_directions_in_plane(&d0, &u, &v);
        for d in &planes[..np] {
            let (dirs, nd) = null_directions_in_plane(&d2, &n, d);
            for w in &dirs[..nd] {
                let q = w.dot(&(m23 * w));
                if q <= 0.0 {
                    continue;
                }
                let mut lambda = w * (a23 / q).sqrt();
                if lambda.x < 0.0 && lambda.y < 0.0 && lambda.z < 0.0 {
                    lambda = -lambda;
                }
                if lambda.x <= 0.0 || lambda.y <= 0.0 || lambda.z <= 0.0 {
                    continue;
                }
                let cam = [y1 * lambda.x, y2 * lambda.y, y3 * lambda.z];
                // Reject spurious roots: every original distance must hold.
                let tol = 1e-6 * a23.max(a12).max(a13);
                let e12 = ((cam[0] - cam[1]).norm_squared() - a12).abs();
                let e13 = ((cam[0] - cam[2]).norm_squared() - a13).abs();
                if e12 > tol || e13 > tol {
                    continue;
                }
                if let Some(c) = align_three(&cam, world) {
                    out.push(c);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::geometry::Led;

    fn bearings_from(rotation: &Matrix3<f64>, centre: &Vector3<f64>, world: &[Vector3<f64>; 3]) -> [Vector3<f64>; 3] {
        world.map(|p| (rotation * (p - centre)).normalize())
    }

    #[test]
    fn cubic_roots_are_found() {
        // (x−1)(x−2)(x+3) = x³ − 7x + 6
        let (r, n) = real_cubic_roots(1.0, 0.0, -7.0, 6.0);
        assert_eq!(n, 3);
        let mut r = r;
        r.sort_by(f64::total_cmp);
        assert!((r[0] + 3.0).abs() < 1e-12 && (r[1] - 1.0).abs() < 1e-12 && (r[2] - 2.0).abs() < 1e-12);
        let (r, n) = real_cubic_roots(1.0, 0.0, 0.0, -8.0);
        assert_eq!(n, 1);
        assert!((r[0] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn recovers_a_known_pose_among_the_candidates() {
        let world = [Led::L.position_m(), Led::R.position_m(), Led::F.position_m()];
        let rotation = nalgebra::Rotation3::from_euler_angles(1.9, 0.1, -1.4).into_inner();
        let centre = Vector3::new(1.1, 0.3, 0.4);
        let b = bearings_from(&rotation, &centre, &world);
        let c = solve(&b, &world);
        assert!(!c.as_slice().is_empty());
        let best = c
            .as_slice()
            .iter()
            .map(|p| (p.centre - centre).norm() + (p.rotation - rotation).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-7, "best error {best}");
    }
}
