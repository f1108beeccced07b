//! Stepwise setpoint ramp: the desired position moves towards a goal at a bounded speed
//! (the paper's "simple speed controller" for departure and approach).

use nalgebra::Vector3;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointRamp {
    current: Vector3<f64>,
    goal: Vector3<f64>,
    speed_mps: f64,
    last_s: Option<f64>,
}

impl SetpointRamp {
    pub fn new(start: Vector3<f64>, goal: Vector3<f64>, speed_mps: f64) -> Self {
        SetpointRamp { current: start, goal, speed_mps, last_s: None }
    }

    /// Advances to `now_s` and returns the setpoint.
    pub fn step(&mut self, now_s: f64) -> Vector3<f64> {
        let dt = self.last_s.map_or(0.0, |t| (now_s - t).clamp(0.0, 0.1));
        self.last_s = Some(now_s);
        let to_goal = self.goal - self.current;
        let max_step = self.speed_mps * dt;
        if to_goal.norm() <= max_step {
            self.current = self.goal;
        } else {
            self.current += to_goal.normalize() * max_step;
        }
        self.current
    }

    /// Velocity of the setpoint now (zero once the goal is reached).
    pub fn velocity(&self) -> Vector3<f64> {
        let to_goal = self.goal - self.current;
        if to_goal.norm() < 1e-9 {
            Vector3::zeros()
        } else {
            to_goal.normalize() * self.speed_mps
        }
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
    fn moves_at_the_set_speed_and_stops_at_the_goal() {
        let mut r = SetpointRamp::new(Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0), 0.5);
        r.step(0.0);
        let p = r.step(1.0 / 10.0);
        assert!((p.x - 0.05).abs() < 1e-12);
        for i in 2..100 {
            r.step(i as f64 / 10.0);
        }
        assert!(r.reached());
        assert_eq!(r.current(), Vector3::new(1.0, 0.0, 0.0));
    }
}
