//! Setpoint ramp: the desired position moves towards a goal at a bounded speed (the
//! paper's "simple speed controller" for departure and approach), speeding up and slowing
//! down at a bounded acceleration so that the UAV is not asked to stop dead at the goal —
//! a constant-speed ramp that halts at once leaves a tilted UAV overshooting by ~10 cm.

use nalgebra::Vector3;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointRamp {
    current: Vector3<f64>,
    goal: Vector3<f64>,
    speed_mps: f64,
    accel_mps2: f64,
    /// Speed along the path now, and its rate of change over the last step.
    v_mps: f64,
    a_mps2: f64,
    last_s: Option<f64>,
}

impl SetpointRamp {
    pub fn new(start: Vector3<f64>, goal: Vector3<f64>, speed_mps: f64, accel_mps2: f64) -> Self {
        SetpointRamp { current: start, goal, speed_mps, accel_mps2, v_mps: 0.0, a_mps2: 0.0, last_s: None }
    }

    /// Advances to `now_s` and returns the setpoint.
    pub fn step(&mut self, now_s: f64) -> Vector3<f64> {
        let dt = self.last_s.map_or(0.0, |t| (now_s - t).clamp(0.0, 0.1));
        self.last_s = Some(now_s);
        let to_goal = self.goal - self.current;
        let left_m = to_goal.norm();
        // The fastest speed from which the goal can still be reached at rest.
        let braking = (2.0 * self.accel_mps2 * left_m).sqrt();
        let wanted = self.speed_mps.min(braking);
        let v0 = self.v_mps;
        self.v_mps = if wanted > v0 { (v0 + self.accel_mps2 * dt).min(wanted) } else { wanted };
        self.a_mps2 = if dt > 0.0 { ((self.v_mps - v0) / dt).clamp(-self.accel_mps2, self.accel_mps2) } else { 0.0 };
        let step_m = self.v_mps * dt;
        if left_m <= step_m.max(1e-6) {
            self.current = self.goal;
            self.v_mps = 0.0;
            self.a_mps2 = 0.0;
        } else {
            self.current += to_goal / left_m * step_m;
        }
        self.current
    }

    /// `magnitude` along the path towards the goal (zero once the goal is reached).
    fn along_path(&self, magnitude: f64) -> Vector3<f64> {
        let to_goal = self.goal - self.current;
        let left_m = to_goal.norm();
        if left_m < 1e-9 {
            Vector3::zeros()
        } else {
            to_goal / left_m * magnitude
        }
    }

    /// Velocity of the setpoint now (zero once the goal is reached).
    pub fn velocity(&self) -> Vector3<f64> {
        self.along_path(self.v_mps)
    }

    /// Acceleration of the setpoint over the last step (zero when cruising or at rest).
    pub fn acceleration(&self) -> Vector3<f64> {
        self.along_path(self.a_mps2)
    }

    pub fn reached(&self) -> bool {
        self.current == self.goal
    }

    pub fn current(&self) -> Vector3<f64> {
        self.current
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cruises_at_the_set_speed_and_arrives_at_rest() {
        let goal = Vector3::new(1.0, 0.0, 0.0);
        let mut r = SetpointRamp::new(Vector3::zeros(), goal, 0.5, 0.5);
        r.step(0.0);
        let dt = 0.004;
        let (mut max_v, mut max_dv, mut last_v, mut t) = (0.0f64, 0.0f64, 0.0, 0.0);
        while !r.reached() {
            t += dt;
            r.step(t);
            let v = r.velocity().norm();
            max_v = max_v.max(v);
            max_dv = max_dv.max((v - last_v).abs());
            last_v = v;
            assert!(r.current().x <= 1.0, "never past the goal");
            assert!(t < 10.0, "arrives");
        }
        assert!((max_v - 0.5).abs() < 1e-9, "cruise speed {max_v}");
        assert!(max_dv <= 0.5 * dt + 0.01, "bounded acceleration: a speed step of {max_dv}");
        // 1 m at 0.5 m/s with 1 s to speed up and 1 s to slow down: 3 s.
        assert!((t - 3.0).abs() < 0.05, "took {t} s");
        assert_eq!(r.current(), goal);
        assert_eq!(r.velocity(), Vector3::zeros());
    }

    #[test]
    fn a_short_hop_never_reaches_cruise_speed() {
        let mut r = SetpointRamp::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 0.05), 0.5, 0.5);
        let mut max_v = 0.0f64;
        for i in 0..1000 {
            r.step(i as f64 * 0.004);
            max_v = max_v.max(r.velocity().norm());
        }
        assert!(r.reached());
        // Half the hop speeding up: v = √(a·d) = √(0.5·0.05) ≈ 0.158 m/s.
        assert!(max_v < 0.17, "{max_v}");
    }
}
