//! Relative-motion filter: the UAV's position, velocity and the carrier-induced
//! acceleration in the pattern frame.
//!
//! Per axis a Kalman filter on [p, v, d]: ṗ = v, v̇ = a_uav + d, where a_uav is the
//! UAV's own acceleration from its attitude (rotated into the pattern frame) and d is
//! what the moving, turning carrier adds (random walk). d is the feed-forward that lets
//! the UAV keep up with the carrier instead of lagging it. Measurements are fused at
//! their sample time; [`MotionFilter::predict_to`] extrapolates to the command time.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionFilterConfig {
    /// 1σ error of the attitude-derived acceleration, m/s².
    pub accel_noise_mps2: f64,
    /// Random-walk density of the carrier acceleration, m/s² per √s.
    pub carrier_accel_walk: f64,
    /// Smallest measurement σ used, metres.
    pub min_position_std_m: f64,
    /// Innovations beyond this many σ are rejected as outliers.
    pub gate_sigma: f64,
}

impl Default for MotionFilterConfig {
    fn default() -> Self {
        MotionFilterConfig {
            accel_noise_mps2: 0.4,
            carrier_accel_walk: 0.5,
            min_position_std_m: 0.004,
            gate_sigma: 5.0,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Axis {
    x: Vector3<f64>,
    p: Matrix3<f64>,
}

impl Axis {
    fn new(pos: f64, std: f64) -> Self {
        Axis { x: Vector3::new(pos, 0.0, 0.0), p: Matrix3::from_diagonal(&Vector3::new(std * std, 0.25, 0.25)) }
    }

    fn transition(dt: f64) -> Matrix3<f64> {
        Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0)
    }

    fn predicted(&self, dt: f64, accel: f64) -> Vector3<f64> {
        Self::transition(dt) * self.x + Vector3::new(0.5 * dt * dt, dt, 0.0) * accel
    }

    fn predict(&mut self, dt: f64, accel: f64, cfg: &MotionFilterConfig) {
        let f = Self::transition(dt);
        self.x = self.predicted(dt, accel);
        let qa = cfg.accel_noise_mps2.powi(2);
        let qd = cfg.carrier_accel_walk.powi(2) * dt;
        let g = Vector3::new(0.5 * dt * dt, dt, 0.0);
        self.p =
            f * self.p * f.transpose() + g * g.transpose() * qa + Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, qd));
    }

    /// Returns false when the measurement fails the gate.
    fn update(&mut self, z: f64, r: f64, gate: f64) -> bool {
        let s = self.p[(0, 0)] + r;
        let innovation = z - self.x[0];
        if innovation * innovation > gate * gate * s {
            return false;
        }
        let k = self.p.column(0) / s;
        self.x += k * innovation;
        self.p -= k * self.p.row(0);
        true
    }
}

/// The filter's estimate at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    pub position_m: Vector3<f64>,
    pub velocity_mps: Vector3<f64>,
    /// Acceleration the carrier's motion imposes in the pattern frame.
    pub carrier_accel_mps2: Vector3<f64>,
    pub position_std_m: Vector3<f64>,
}

#[derive(Debug, Clone)]
pub struct MotionFilter {
    cfg: MotionFilterConfig,
    axes: Option<[Axis; 3]>,
    t_s: f64,
    /// Consecutive gated measurements (a run means the filter has diverged).
    rejected_in_row: u32,
}

impl MotionFilter {
    pub fn new(cfg: MotionFilterConfig) -> Self {
        MotionFilter { cfg, axes: None, t_s: 0.0, rejected_in_row: 0 }
    }

    pub fn reset(&mut self) {
        self.axes = None;
        self.rejected_in_row = 0;
    }

    /// New noise settings; the state is kept.
    pub fn set_config(&mut self, cfg: MotionFilterConfig) {
        self.cfg = cfg;
    }

    pub fn initialised(&self) -> bool {
        self.axes.is_some()
    }

    /// Time of the filter state.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Advances to `t_s` with the UAV's own acceleration (pattern frame).
    pub fn predict(&mut self, t_s: f64, uav_accel: Vector3<f64>) {
        let Some(axes) = self.axes.as_mut() else {
            return;
        };
        let dt = t_s - self.t_s;
        if dt.is_nan() || dt <= 0.0 || !uav_accel.iter().all(|a| a.is_finite()) {
            return;
        }
        let dt = dt.min(0.5);
        for (i, a) in axes.iter_mut().enumerate() {
            a.predict(dt, uav_accel[i], &self.cfg);
        }
        self.t_s = t_s;
    }

    /// Fuses a position measurement taken at `t_s` (after predicting to it). Returns
    /// false if it was gated out.
    pub fn update(&mut self, t_s: f64, position: Vector3<f64>, std: Vector3<f64>, uav_accel: Vector3<f64>) -> bool {
        if !position.iter().chain(std.iter()).all(|v| v.is_finite()) {
            return false;
        }
        let min = self.cfg.min_position_std_m;
        if self.axes.is_none() {
            self.axes = Some([0, 1, 2].map(|i| Axis::new(position[i], std[i].max(min))));
            self.t_s = t_s;
            return true;
        }
        self.predict(t_s, uav_accel);
        let gate = self.cfg.gate_sigma;
        let axes = self.axes.as_mut().expect("initialised above");
        let mut ok = true;
        for i in 0..3 {
            ok &= axes[i].update(position[i], std[i].max(min).powi(2), gate);
        }
        if ok {
            self.rejected_in_row = 0;
        } else {
            self.rejected_in_row += 1;
            if self.rejected_in_row > 25 {
                // Persistently inconsistent: restart from the measurement.
                self.axes = Some([0, 1, 2].map(|i| Axis::new(position[i], std[i].max(min))));
                self.rejected_in_row = 0;
            }
        }
        ok
    }

    /// The state extrapolated to `t_s` without changing the filter.
    pub fn predict_to(&self, t_s: f64, uav_accel: Vector3<f64>) -> Option<MotionState> {
        let axes = self.axes.as_ref()?;
        let dt = (t_s - self.t_s).clamp(0.0, 1.0);
        let x = [0, 1, 2].map(|i| axes[i].predicted(dt, uav_accel[i]));
        Some(MotionState {
            position_m: Vector3::new(x[0][0], x[1][0], x[2][0]),
            velocity_mps: Vector3::new(x[0][1], x[1][1], x[2][1]),
            carrier_accel_mps2: Vector3::new(x[0][2], x[1][2], x[2][2]),
            position_std_m: Vector3::new(axes[0].p[(0, 0)].sqrt(), axes[1].p[(0, 0)].sqrt(), axes[2].p[(0, 0)].sqrt()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learns_a_constant_carrier_acceleration() {
        // The UAV holds still (a_uav = 0) while the frame accelerates at 0.3 m/s² in x.
        let mut f = MotionFilter::new(MotionFilterConfig::default());
        let std = Vector3::repeat(0.01);
        for i in 0..2000 {
            let t = i as f64 * 0.004;
            let p = Vector3::new(1.0 + 0.15 * t * t, 0.0, 0.2);
            f.update(t, p, std, Vector3::zeros());
        }
        let s = f.predict_to(8.0, Vector3::zeros()).unwrap();
        assert!((s.carrier_accel_mps2.x - 0.3).abs() < 0.05, "{:?}", s.carrier_accel_mps2);
        assert!((s.velocity_mps.x - 0.3 * 8.0).abs() < 0.05);
    }

    #[test]
    fn gates_a_wild_measurement_and_ignores_nan() {
        let mut f = MotionFilter::new(MotionFilterConfig::default());
        for i in 0..500 {
            f.update(i as f64 * 0.004, Vector3::new(1.0, 0.0, 0.2), Vector3::repeat(0.005), Vector3::zeros());
        }
        assert!(!f.update(2.0, Vector3::new(3.0, 0.0, 0.2), Vector3::repeat(0.005), Vector3::zeros()));
        assert!(!f.update(2.004, Vector3::new(f64::NAN, 0.0, 0.2), Vector3::repeat(0.005), Vector3::zeros()));
        let s = f.predict_to(2.004, Vector3::zeros()).unwrap();
        assert!((s.position_m.x - 1.0).abs() < 0.01);
    }
}

/// Turn rate of the carrier from the UAV's inertial heading (IMU) minus its yaw relative
/// to the pattern: an α–β filter on the carrier's heading, fused at sample times.
#[derive(Debug, Clone, Default)]
pub struct TurnRateFilter {
    state: Option<(f64, f64, f64)>, // (t, heading, rate)
}

impl TurnRateFilter {
    /// Gains of the α–β filter per update (at ~250 Hz): ≈ 11 rad/s bandwidth, damping
    /// 0.67 — a carrier's turn rate changes within tenths of a second, the yaw estimate's
    /// noise (≈ 2° per frame) must not reach the feed-forward.
    const ALPHA: f64 = 0.06;
    const BETA: f64 = 0.002;
    /// No carrier turns faster (a Pioneer 2-DX with a deck: well under 115 °/s); beyond
    /// it the estimate is a fault (the yaw estimate and the IMU disagreeing), not a turn.
    const MAX_RATE_RPS: f64 = 2.0;
    /// Samples closer than this to the last one are the same sensor update seen twice:
    /// the rate gain β/dt would turn their noise into a huge rate.
    const MIN_DT_S: f64 = 0.002;

    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Fuses one carrier-heading sample (radians, any wrap) taken at `t_s`.
    pub fn update(&mut self, t_s: f64, heading_rad: f64) {
        if !heading_rad.is_finite() {
            return;
        }
        self.state = Some(match self.state {
            None => (t_s, heading_rad, 0.0),
            Some((t0, h0, r0)) => {
                let dt = t_s - t0;
                if (0.0..Self::MIN_DT_S).contains(&dt) {
                    return;
                }
                if dt.is_nan() || dt <= 0.0 || dt > 0.5 {
                    (t_s, heading_rad, if dt > 0.5 { 0.0 } else { r0 })
                } else {
                    let predicted = h0 + r0 * dt;
                    let innovation = crate::estimate::geometry::wrap_angle(heading_rad - predicted);
                    let rate = (r0 + Self::BETA / dt * innovation).clamp(-Self::MAX_RATE_RPS, Self::MAX_RATE_RPS);
                    (t_s, predicted + Self::ALPHA * innovation, rate)
                }
            }
        });
    }

    /// Estimated turn rate, rad/s (counter-clockwise positive).
    pub fn rate_rps(&self) -> f64 {
        self.state.map_or(0.0, |s| s.2)
    }
}

#[cfg(test)]
mod turn_rate_tests {
    use super::*;

    #[test]
    fn follows_a_steady_turn_across_the_wrap() {
        let mut f = TurnRateFilter::default();
        let rate = 50f64.to_radians();
        for i in 0..2000 {
            let t = i as f64 * 0.005;
            f.update(t, crate::estimate::geometry::wrap_angle(rate * t));
        }
        assert!((f.rate_rps() - rate).abs() < 0.01, "{}", f.rate_rps());
    }

    #[test]
    fn a_sample_right_after_another_does_not_kick_the_rate() {
        let mut f = TurnRateFilter::default();
        for i in 0..200 {
            f.update(i as f64 * 0.005, 0.0);
        }
        // A noisy heading 0.1 ms after the last sample (the same sensor update twice).
        f.update(199.0 * 0.005 + 1e-4, 0.05);
        assert!(f.rate_rps().abs() < 0.01, "{}", f.rate_rps());
    }
}

/// Apparent acceleration in the pattern frame of a body at `p` moving at `v` while the
/// frame turns at `turn_rate_rps` about z: centrifugal w²·p plus Coriolis −2ω×v.
/// What remains for the filter's carrier term is the pattern origin's own acceleration,
/// which is constant in a steady turn.
pub fn frame_acceleration(turn_rate_rps: f64, p: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    let w = turn_rate_rps;
    Vector3::new(w * w * p.x + 2.0 * w * v.y, w * w * p.y - 2.0 * w * v.x, 0.0)
}

#[cfg(test)]
mod frame_tests {
    use super::*;

    #[test]
    fn a_body_at_rest_in_the_world_circles_in_a_turning_frame() {
        // In a frame turning at w, a world-fixed point at radius r moves at v = −ω×p and
        // accelerates centripetally: w²p (centrifugal) − 2ω×v = w²p − 2w²p = −w²p.
        let w = 0.5;
        let p = Vector3::new(1.0, 0.0, 0.0);
        let v = Vector3::new(0.0, -w * 1.0, 0.0);
        let a = frame_acceleration(w, &p, &v);
        assert!((a - Vector3::new(-w * w, 0.0, 0.0)).norm() < 1e-12, "{a:?}");
    }
}
