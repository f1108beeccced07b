//! The carrier vehicle (a Pioneer 2-DX class differential-drive robot) and where its
//! deck and LED pattern are.
//!
//! The carrier is tracked by its rotation axis (pattern coordinates (axis_offset, 0)),
//! heading θ (its forward direction in the world) and speed and turn rate that follow
//! their targets through acceleration limits, as its wheel-velocity PID ramps do.

use nalgebra::{Vector2, Vector3};

use super::scenario::{CarrierScenario, Direction, Motion};

/// Carrier geometry and limits (documented in docs/simulation.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierParams {
    /// Deck size, metres (paper: 43 × 82 cm), and its height above the ground (23 cm).
    pub deck_length_m: f64,
    pub deck_width_m: f64,
    pub deck_height_m: f64,
    /// The LED plane above the deck.
    pub pattern_height_above_deck_m: f64,
    /// Linear and angular acceleration limits (not published for the Pioneer; chosen
    /// gentle, as a loaded robot with a UAV on board would be driven).
    pub accel_mps2: f64,
    pub yaw_accel_dps2: f64,
}

impl Default for CarrierParams {
    fn default() -> Self {
        CarrierParams {
            deck_length_m: 0.82,
            deck_width_m: 0.43,
            deck_height_m: 0.23,
            pattern_height_above_deck_m: 0.10,
            accel_mps2: 0.3,
            yaw_accel_dps2: 60.0,
        }
    }
}

/// Carrier state in the world frame (z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Carrier {
    pub params: CarrierParams,
    pub scenario: CarrierScenario,
    /// Rotation axis position in the world.
    pub axis_w: Vector2<f64>,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub turn_rate_rps: f64,
    /// The drive runs this much faster or slower than commanded (wheel wear, load, PID).
    pub speed_factor: f64,
    elapsed_s: f64,
    /// sin and cos of the heading, updated with it (the frame transforms run many times
    /// per physics step).
    heading_sc: (f64, f64),
}

impl Carrier {
    pub fn new(params: CarrierParams, scenario: CarrierScenario) -> Self {
        Carrier {
            params,
            scenario,
            axis_w: Vector2::zeros(),
            heading_rad: 0.0,
            speed_mps: 0.0,
            turn_rate_rps: 0.0,
            speed_factor: 1.0,
            elapsed_s: 0.0,
            heading_sc: (0.0, 1.0),
        }
    }

    fn axis_offset(&self) -> f64 {
        match self.scenario.motion {
            Motion::Rotate => self.scenario.axis_offset_m,
            // The Pioneer's axle: the deck overhangs it; 0.3 m behind the pattern too.
            _ => 0.3,
        }
    }

    /// Turns the carrier to `heading_rad` (where it stands at the start).
    pub fn set_heading(&mut self, heading_rad: f64) {
        self.heading_rad = heading_rad;
        self.heading_sc = heading_rad.sin_cos();
    }

    /// Targets (speed, turn rate) for the motion; `fast` selects the rotate scenario's
    /// tracking rate.
    fn targets(&self, fast: bool) -> (f64, f64) {
        let s = &self.scenario;
        let sign = if s.direction == Direction::Cw { -1.0 } else { 1.0 };
        match s.motion {
            Motion::Static => (0.0, 0.0),
            Motion::Straight => (s.speed_mps, 0.0),
            Motion::Circle => (s.speed_mps, sign * s.speed_mps / (0.5 * s.diameter_m)),
            Motion::Rotate => (0.0, sign * if fast { s.rate_dps } else { s.rate_slow_dps }.to_radians()),
            Motion::FigureEight => {
                let period = std::f64::consts::PI * s.diameter_m / s.speed_mps.max(1e-6);
                let lobe = if ((self.elapsed_s / period) as u64).is_multiple_of(2) { 1.0 } else { -1.0 };
                (s.speed_mps, sign * lobe * s.speed_mps / (0.5 * s.diameter_m))
            }
        }
    }

    pub fn step(&mut self, dt: f64, fast: bool) {
        self.elapsed_s += dt;
        let (v_t, w_t) = self.targets(fast);
        let (v_t, w_t) = (v_t * self.speed_factor, w_t * self.speed_factor);
        let dv = self.params.accel_mps2 * dt;
        let dw = self.params.yaw_accel_dps2.to_radians() * dt;
        self.speed_mps += (v_t - self.speed_mps).clamp(-dv, dv);
        self.turn_rate_rps += (w_t - self.turn_rate_rps).clamp(-dw, dw);
        self.heading_rad += self.turn_rate_rps * dt;
        self.heading_sc = self.heading_rad.sin_cos();
        let (s, c) = self.heading_sc;
        self.axis_w += Vector2::new(c, s) * (self.speed_mps * dt);
    }

    /// Height of the LED plane above the ground.
    pub fn pattern_height_m(&self) -> f64 {
        self.params.deck_height_m + self.params.pattern_height_above_deck_m
    }

    /// Heading of the pattern's x axis in the world (it faces back over the deck).
    pub fn pattern_heading_rad(&self) -> f64 {
        self.heading_rad + std::f64::consts::PI
    }

    /// Pattern-frame point → world.
    pub fn pattern_to_world(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let (s, c) = (-self.heading_sc.0, -self.heading_sc.1); // heading + π
        let rel = Vector2::new(p.x - self.axis_offset(), p.y);
        let w = self.axis_w + Vector2::new(c * rel.x - s * rel.y, s * rel.x + c * rel.y);
        Vector3::new(w.x, w.y, p.z + self.pattern_height_m())
    }

    /// World point → pattern frame.
    pub fn world_to_pattern(&self, w: &Vector3<f64>) -> Vector3<f64> {
        let (s, c) = (-self.heading_sc.0, -self.heading_sc.1); // heading + π
        let d = Vector2::new(w.x, w.y) - self.axis_w;
        Vector3::new(c * d.x + s * d.y + self.axis_offset(), -s * d.x + c * d.y, w.z - self.pattern_height_m())
    }

    /// World velocity of a pattern-frame point fixed to the carrier.
    pub fn velocity_of(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let w = self.pattern_to_world(p);
        let r = Vector2::new(w.x, w.y) - self.axis_w;
        let (s, c) = self.heading_sc;
        let v = Vector2::new(c, s) * self.speed_mps + Vector2::new(-r.y, r.x) * self.turn_rate_rps;
        Vector3::new(v.x, v.y, 0.0)
    }

    /// Surface height (pattern z) under a pattern-frame xy point: deck or ground.
    pub fn surface_z(&self, p_xy: Vector2<f64>) -> f64 {
        self.surface(p_xy).0
    }

    /// Surface height (pattern z) under a pattern-frame xy point, and whether it is the
    /// deck (else the ground).
    pub fn surface(&self, p_xy: Vector2<f64>) -> (f64, bool) {
        let on_deck =
            (0.0..=self.params.deck_length_m).contains(&p_xy.x) && p_xy.y.abs() <= 0.5 * self.params.deck_width_m;
        if on_deck {
            (-self.params.pattern_height_above_deck_m, true)
        } else {
            (-self.pattern_height_m(), false)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_the_pattern_faces_backwards() {
        let mut c = Carrier::new(CarrierParams::default(), CarrierScenario::default());
        for _ in 0..3000 {
            c.step(0.001, true);
        }
        let p = Vector3::new(1.2, -0.3, 0.2);
        let back = c.world_to_pattern(&c.pattern_to_world(&p));
        assert!((back - p).norm() < 1e-12);
        // Pattern +x points against the carrier's forward direction.
        let a = c.pattern_to_world(&Vector3::zeros());
        let b = c.pattern_to_world(&Vector3::new(1.0, 0.0, 0.0));
        let fwd = Vector3::new(c.heading_rad.cos(), c.heading_rad.sin(), 0.0);
        assert!(((b - a).dot(&fwd) + 1.0).abs() < 1e-12);
    }

    #[test]
    fn circle_reaches_its_speed_and_radius() {
        let mut c = Carrier::new(CarrierParams::default(), CarrierScenario::default());
        for _ in 0..10_000 {
            c.step(0.001, true);
        }
        assert!((c.speed_mps - 0.4).abs() < 1e-9);
        assert!((c.turn_rate_rps + 0.4 / 1.25).abs() < 1e-9, "cw turns right");
        let v = c.velocity_of(&Vector3::new(0.3, 0.0, 0.0));
        assert!((v.norm() - 0.4).abs() < 1e-9, "the axis moves at the driving speed");
    }

    #[test]
    fn deck_and_ground_surfaces() {
        let c = Carrier::new(CarrierParams::default(), CarrierScenario::default());
        assert_eq!(c.surface_z(Vector2::new(0.6, 0.0)), -0.10);
        assert!((c.surface_z(Vector2::new(1.2, 0.0)) + 0.33).abs() < 1e-12);
    }
}
