//! Spot identification: which sensor slot shows which LED.
//!
//! The sensor reports up to four blobs in arbitrary slots. Following the paper, the
//! leftmost and rightmost are L and R; of the other two, the upper (smaller v) is T and
//! the lower is F. That rule assumes the UAV is upright and in front of the pattern; the
//! checks here flag readings that contradict it.

use nalgebra::Vector2;

/// One detected spot in pixels (u right, v down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spot {
    pub u_px: f64,
    pub v_px: f64,
}

impl From<irland_hal::camera::Blob> for Spot {
    fn from(b: irland_hal::camera::Blob) -> Self {
        Spot { u_px: b.u_px as f64, v_px: b.v_px as f64 }
    }
}

/// Spots assigned to LEDs, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Identified {
    pub l: Vector2<f64>,
    pub r: Vector2<f64>,
    pub t: Vector2<f64>,
    pub f: Vector2<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum IdentifyError {
    #[error("{0} spots visible, four needed")]
    WrongCount(usize),
    #[error("spot coordinates are not finite")]
    NonFinite,
    #[error("two spots coincide")]
    Coincident,
    #[error("spots are collinear")]
    Collinear,
    #[error("T is not above the L–R line")]
    TNotAbove,
}

/// Smallest pixel separation treated as two distinct spots.
const MIN_SEPARATION_PX: f64 = 0.5;

/// Gathers the present spots into a fixed array; returns the count.
pub fn collect(slots: &[Option<Spot>; 4]) -> ([Vector2<f64>; 4], usize) {
    let mut out = [Vector2::zeros(); 4];
    let mut n = 0;
    for s in slots.iter().flatten() {
        out[n] = Vector2::new(s.u_px, s.v_px);
        n += 1;
    }
    (out, n)
}

/// Signed distance of `p` from the line through `a` and `b`, positive below it (larger v)
/// when `a` is left of `b`.
pub fn signed_offset_from_line(a: Vector2<f64>, b: Vector2<f64>, p: Vector2<f64>) -> f64 {
    let d = b - a;
    let n = d.norm();
    if n == 0.0 {
        return 0.0;
    }
    (d.x * (p.y - a.y) - d.y * (p.x - a.x)) / n
}

/// The paper's identification rule on exactly four spots.
pub fn identify(spots: &[Vector2<f64>; 4]) -> Result<Identified, IdentifyError> {
    if spots.iter().any(|s| !s.x.is_finite() || !s.y.is_finite()) {
        return Err(IdentifyError::NonFinite);
    }
    for i in 0..4 {
        for j in i + 1..4 {
            if (spots[i] - spots[j]).norm() < MIN_SEPARATION_PX {
                return Err(IdentifyError::Coincident);
            }
        }
    }
    let mut idx = [0usize, 1, 2, 3];
    idx.sort_unstable_by(|&a, &b| spots[a].x.total_cmp(&spots[b].x));
    let l = spots[idx[0]];
    let r = spots[idx[3]];
    let (m1, m2) = (spots[idx[1]], spots[idx[2]]);
    let (t, f) = if m1.y <= m2.y { (m1, m2) } else { (m2, m1) };
    let span = (r - l).norm();
    let max_off = [t, f].iter().map(|&p| signed_offset_from_line(l, r, p).abs()).fold(0.0, f64::max);
    if max_off < 1e-3 * span.max(1.0) {
        return Err(IdentifyError::Collinear);
    }
    if signed_offset_from_line(l, r, t) >= 0.0 {
        return Err(IdentifyError::TNotAbove);
    }
    Ok(Identified { l, r, t, f })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(u: f64, w: f64) -> Vector2<f64> {
        Vector2::new(u, w)
    }

    #[test]
    fn assigns_by_the_paper_rule_in_any_slot_order() {
        let base = [v(400.0, 380.0), v(620.0, 382.0), v(510.0, 300.0), v(512.0, 420.0)];
        let perms = [[0, 1, 2, 3], [3, 2, 1, 0], [2, 0, 3, 1], [1, 3, 0, 2]];
        for p in perms {
            let s = [base[p[0]], base[p[1]], base[p[2]], base[p[3]]];
            let id = identify(&s).unwrap();
            assert_eq!(id.l, base[0]);
            assert_eq!(id.r, base[1]);
            assert_eq!(id.t, base[2]);
            assert_eq!(id.f, base[3]);
        }
    }

    #[test]
    fn rejects_degenerate_readings() {
        let coincident = [v(1.0, 1.0), v(1.0, 1.0), v(5.0, 0.0), v(9.0, 3.0)];
        assert_eq!(identify(&coincident), Err(IdentifyError::Coincident));
        let collinear = [v(0.0, 0.0), v(1.0, 0.0), v(2.0, 0.0), v(3.0, 0.0)];
        assert_eq!(identify(&collinear), Err(IdentifyError::Collinear));
        let nan = [v(f64::NAN, 0.0), v(1.0, 0.0), v(2.0, 5.0), v(3.0, 0.0)];
        assert_eq!(identify(&nan), Err(IdentifyError::NonFinite));
        // Both middle spots below the L–R line: no T.
        let no_t = [v(0.0, 0.0), v(100.0, 0.0), v(40.0, 10.0), v(60.0, 20.0)];
        assert_eq!(identify(&no_t), Err(IdentifyError::TNotAbove));
    }

    #[test]
    fn collect_skips_empty_slots() {
        let slots = [None, Some(Spot { u_px: 1.0, v_px: 2.0 }), None, Some(Spot { u_px: 3.0, v_px: 4.0 })];
        let (pts, n) = collect(&slots);
        assert_eq!(n, 2);
        assert_eq!(pts[0], v(1.0, 2.0));
        assert_eq!(pts[1], v(3.0, 4.0));
    }
}
