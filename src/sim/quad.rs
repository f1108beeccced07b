//! The quadcopter: a point mass with the autopilot's attitude loop as first-order
//! responses, rotor lag, thrust that depends on the battery, rotor drag, ground effect
//! over deck and floor, and a 3S LiPo with sag.

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::control::GRAVITY_MPS2;
use crate::estimate::geometry::body_from_pattern;

/// Vehicle parameters (AscTec Hummingbird; sources in docs/simulation.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadParams {
    /// RotorS Hummingbird: 0.68 kg.
    pub mass_kg: f64,
    /// 4·k_f·ω_max² with RotorS k_f = 8.54858e-6, ω_max = 838 rad/s: 24.0 N.
    pub max_thrust_n: f64,
    /// Closed-loop roll/pitch: first order, τ = 0.20/0.23 s, DC gain 0.85/0.86
    /// (mav_control_rw identification).
    pub roll_tau_s: f64,
    pub pitch_tau_s: f64,
    pub roll_gain: f64,
    pub pitch_gain: f64,
    /// Yaw-rate response (not published; chosen like the attitude loop's inner rate).
    pub yaw_rate_tau_s: f64,
    /// Rotor speed time constants up/down (RotorS).
    pub rotor_tau_up_s: f64,
    pub rotor_tau_down_s: f64,
    /// Linear drag from rotor drag at hover: 4·c_d·ω_hover/m ≈ 0.21 s⁻¹ (RotorS).
    pub drag_per_s: f64,
    pub arm_m: f64,
    pub rotor_radius_m: f64,
    /// Rotor plane above the skids.
    pub rotor_height_above_skids_m: f64,
    /// Stick → angle: 25 millidegrees per unit; yaw: 120 millidegrees/s per unit.
    pub mdeg_per_stick: f64,
    pub yaw_mdps_per_stick: f64,
    /// Where the attitude loop settles for a zero command (an airframe out of balance, an
    /// IMU mounted askew): added to every roll and pitch setpoint.
    pub roll_trim_rad: f64,
    pub pitch_trim_rad: f64,
    /// Stiffness of the attitude loop against a torque disturbance (ground effect under
    /// one side): tilt = torque / stiffness.
    pub attitude_stiffness_nm_per_rad: f64,
}

impl QuadParams {
    /// The take-off mass that hovers at `stick` (0…4095) on a full battery: thrust grows
    /// with the square of the command, `max_thrust_n` at full stick.
    pub fn mass_for_hover_stick(stick: f64, max_thrust_n: f64) -> f64 {
        (stick / 4095.0).powi(2) * max_thrust_n / GRAVITY_MPS2
    }
}

impl Default for QuadParams {
    fn default() -> Self {
        QuadParams {
            mass_kg: 0.68,
            max_thrust_n: 24.0,
            roll_tau_s: 0.20,
            pitch_tau_s: 0.23,
            roll_gain: 0.85,
            pitch_gain: 0.86,
            yaw_rate_tau_s: 0.10,
            rotor_tau_up_s: 0.0125,
            rotor_tau_down_s: 0.025,
            drag_per_s: 0.21,
            arm_m: 0.17,
            rotor_radius_m: 0.10,
            rotor_height_above_skids_m: 0.10,
            mdeg_per_stick: 25.0,
            yaw_mdps_per_stick: 120.0,
            roll_trim_rad: 0.0,
            pitch_trim_rad: 0.0,
            // I_xx·ω² with RotorS I_xx = 0.007 kg·m² and a 2.5 Hz disturbance bandwidth.
            attitude_stiffness_nm_per_rad: 1.7,
        }
    }
}

/// 3S LiPo (2.1 Ah as in the paper).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryParams {
    pub capacity_ah: f64,
    /// Pack resistance including wiring (3 × ~15 mΩ).
    pub resistance_ohm: f64,
    /// Electrical power at hover (momentum theory with FM 0.55, 75 % drive efficiency).
    pub hover_power_w: f64,
    /// Full pack voltage; thrust per command scales with (V/V_full)².
    pub full_v: f64,
}

impl Default for BatteryParams {
    fn default() -> Self {
        BatteryParams { capacity_ah: 2.1, resistance_ohm: 0.045, hover_power_w: 75.0, full_v: 12.6 }
    }
}

/// Resting voltage per cell over state of charge 100 %, 95 %, … 0 %.
const OCV_PER_CELL: [f64; 21] = [
    4.20, 4.15, 4.11, 4.08, 4.02, 3.98, 3.95, 3.91, 3.87, 3.85, 3.84, 3.82, 3.80, 3.79, 3.77, 3.75, 3.73, 3.71, 3.69,
    3.61, 3.27,
];

pub fn open_circuit_volts(soc: f64) -> f64 {
    let x = (1.0 - soc.clamp(0.0, 1.0)) * 20.0;
    let i = (x.floor() as usize).min(19);
    let f = x - i as f64;
    3.0 * (OCV_PER_CELL[i] * (1.0 - f) + OCV_PER_CELL[i + 1] * f)
}

/// Multirotor ground-effect thrust ratio (Sanchez-Cuevas et al. 2017) for a rotor at
/// height `z` above a surface; neighbour spacing 0.24 m, opposite 0.34 m, K_b = 2; capped
/// at +60 % and off beyond 10 R.
pub fn ground_effect_ratio(z_m: f64, r: f64) -> f64 {
    if z_m > 10.0 * r {
        return 1.0;
    }
    let z = z_m.max(0.25 * r);
    let (d, b, kb) = (0.24, 0.34, 2.0);
    let cube = |x: f64| x * x * x;
    let denom = 1.0
        - (r / (4.0 * z)).powi(2)
        - r * r * z / cube((d * d + 4.0 * z * z).sqrt())
        - 0.5 * r * r * z / cube((2.0 * d * d + 4.0 * z * z).sqrt())
        - 2.0 * r * r * z * kb / cube((b * b + 4.0 * z * z).sqrt());
    (1.0 / denom.max(1.0 / 1.6)).min(1.6)
}

/// Stick inputs in effect (after the autopilot's serial/RC selection).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sticks {
    pub pitch: i16,
    pub roll: i16,
    pub yaw: i16,
    pub thrust: i16,
    pub motors_on: bool,
}

/// Vehicle state in the world frame (z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quad {
    pub params: QuadParams,
    pub battery: BatteryParams,
    pub position_w: Vector3<f64>,
    pub velocity_w: Vector3<f64>,
    /// Roll (right side down +) and pitch (nose up +), radians.
    pub roll_rad: f64,
    pub pitch_rad: f64,
    /// Heading of the body's forward axis, counter-clockwise from world x.
    pub heading_rad: f64,
    pub yaw_rate_rps: f64,
    /// Rotor output as a fraction of full command (after lag).
    pub rotor_frac: f64,
    pub soc: f64,
    pub battery_v: f64,
    pub thrust_n: f64,
    /// Roll and pitch torque from outside the vehicle (partial ground effect), N·m.
    pub disturbance_torque_nm: (f64, f64),
}

impl Quad {
    pub fn new(params: QuadParams, battery: BatteryParams, soc: f64) -> Self {
        Quad {
            params,
            battery,
            position_w: Vector3::zeros(),
            velocity_w: Vector3::zeros(),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            heading_rad: 0.0,
            yaw_rate_rps: 0.0,
            rotor_frac: 0.0,
            soc,
            battery_v: open_circuit_volts(soc),
            thrust_n: 0.0,
            disturbance_torque_nm: (0.0, 0.0),
        }
    }

    pub fn weight_n(&self) -> f64 {
        self.params.mass_kg * GRAVITY_MPS2
    }

    /// The thrust stick (0…4095) that hovers this vehicle on its battery now: thrust grows
    /// with the square of the command and of the voltage.
    pub fn hover_stick(&self) -> f64 {
        (self.weight_n() / self.params.max_thrust_n).sqrt() * self.battery.full_v / self.battery_v.max(1.0) * 4095.0
    }

    /// Body (FRD) → world rotation.
    pub fn world_from_body(&self) -> Matrix3<f64> {
        body_from_pattern(self.heading_rad - std::f64::consts::PI, self.roll_rad, self.pitch_rad).transpose()
    }

    /// Rotor positions in the world (a "+" layout).
    pub fn rotor_positions_w(&self, r: &Matrix3<f64>, skid_to_rotor: f64) -> [Vector3<f64>; 4] {
        let a = self.params.arm_m;
        [Vector3::new(a, 0.0, 0.0), Vector3::new(-a, 0.0, 0.0), Vector3::new(0.0, a, 0.0), Vector3::new(0.0, -a, 0.0)]
            .map(|b| self.position_w + r * b + Vector3::new(0.0, 0.0, skid_to_rotor))
    }

    /// Advances the attitude loop, rotors and battery; returns the thrust vector (N) in
    /// the world before ground effect.
    pub fn step_actuators(&mut self, s: &Sticks, dt: f64) {
        let p = self.params;
        let roll_sp = (s.roll as f64 * p.mdeg_per_stick / 1000.0).to_radians();
        let pitch_sp = (s.pitch as f64 * p.mdeg_per_stick / 1000.0).to_radians();
        let yaw_rate_sp = (s.yaw as f64 * p.yaw_mdps_per_stick / 1000.0).to_radians();
        let k = p.attitude_stiffness_nm_per_rad;
        let roll_target = p.roll_gain * roll_sp + p.roll_trim_rad + self.disturbance_torque_nm.0 / k;
        let pitch_target = p.pitch_gain * pitch_sp + p.pitch_trim_rad + self.disturbance_torque_nm.1 / k;
        self.roll_rad += (roll_target - self.roll_rad) * (dt / p.roll_tau_s).min(1.0);
        self.pitch_rad += (pitch_target - self.pitch_rad) * (dt / p.pitch_tau_s).min(1.0);
        self.yaw_rate_rps += (yaw_rate_sp - self.yaw_rate_rps) * (dt / p.yaw_rate_tau_s).min(1.0);
        self.heading_rad += self.yaw_rate_rps * dt;
        let cmd = if s.motors_on { (s.thrust as f64 / 4095.0).clamp(0.0, 1.0) } else { 0.0 };
        let tau = if cmd > self.rotor_frac { p.rotor_tau_up_s } else { p.rotor_tau_down_s };
        self.rotor_frac += (cmd - self.rotor_frac) * (dt / tau).min(1.0);
        let volts_ratio = self.battery_v / self.battery.full_v;
        self.thrust_n = p.max_thrust_n * self.rotor_frac * self.rotor_frac * volts_ratio * volts_ratio;
        // Battery: current from power ∝ thrust^1.5, ohmic sag.
        let hover = self.weight_n();
        let power = if s.motors_on {
            {
                let x = (self.thrust_n / hover).max(0.0);
                self.battery.hover_power_w * x * x.sqrt() + 2.0
            }
        } else {
            2.0
        };
        let ocv = open_circuit_volts(self.soc);
        let current = power / ocv.max(1.0);
        self.battery_v = ocv - current * self.battery.resistance_ohm;
        self.soc = (self.soc - current * dt / (3600.0 * self.battery.capacity_ah)).max(0.0);
    }

    /// Integrates the translational motion with the given ground-effect ratio, extra
    /// force and wind.
    pub fn step_motion(
        &mut self,
        r: &Matrix3<f64>,
        ge_ratio: f64,
        wind_w: Vector3<f64>,
        extra_force_w: Vector3<f64>,
        dt: f64,
    ) {
        let up = r * Vector3::new(0.0, 0.0, -1.0);
        let thrust = up * (self.thrust_n * ge_ratio);
        let drag = -(self.velocity_w - wind_w) * (self.params.drag_per_s * self.params.mass_kg);
        let gravity = Vector3::new(0.0, 0.0, -self.weight_n());
        let accel = (thrust + drag + gravity + extra_force_w) / self.params.mass_kg;
        self.velocity_w += accel * dt;
        self.position_w += self.velocity_w * dt;
    }

    /// Horizontal speed relative to a surface moving at `surface_v`.
    pub fn horizontal_speed_rel(&self, surface_v: Vector3<f64>) -> f64 {
        let d = self.velocity_w - surface_v;
        Vector2::new(d.x, d.y).norm()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover_stick(q: &Quad) -> i16 {
        q.hover_stick().round() as i16
    }

    #[test]
    fn the_mass_for_a_hover_stick_hovers_at_that_stick() {
        let p = QuadParams { mass_kg: QuadParams::mass_for_hover_stick(2500.0, 24.0), ..QuadParams::default() };
        let q = Quad::new(p, BatteryParams::default(), 1.0);
        assert!((hover_stick(&q) as f64 - 2500.0 * q.battery.full_v / q.battery_v).abs() <= 1.0);
    }

    #[test]
    fn hover_thrust_holds_height_and_free_fall_accelerates() {
        let mut q = Quad::new(QuadParams::default(), BatteryParams::default(), 1.0);
        q.position_w.z = 2.0;
        let mut s = Sticks { motors_on: true, ..Sticks::default() };
        q.rotor_frac = hover_stick(&q) as f64 / 4095.0; // rotors already spun up
        for _ in 0..2000 {
            s.thrust = hover_stick(&q);
            q.step_actuators(&s, 0.001);
            q.step_motion(&q.world_from_body(), 1.0, Vector3::zeros(), Vector3::zeros(), 0.001);
        }
        assert!(q.velocity_w.z.abs() < 0.05, "{}", q.velocity_w.z);
        assert!((1800..2400).contains(&hover_stick(&q)), "hover stick {}", hover_stick(&q));
        let mut f = Quad::new(QuadParams::default(), BatteryParams::default(), 1.0);
        for _ in 0..1000 {
            f.step_actuators(&Sticks::default(), 0.001);
            f.step_motion(&f.world_from_body(), 1.0, Vector3::zeros(), Vector3::zeros(), 0.001);
        }
        // One second of free fall with rotor drag: slower than g·t, faster than 0.9 g·t.
        assert!(f.velocity_w.z < -0.88 * GRAVITY_MPS2 && f.velocity_w.z > -GRAVITY_MPS2, "{}", f.velocity_w.z);
    }

    #[test]
    fn ground_effect_adds_thrust_near_a_surface_and_fades() {
        let r = 0.1;
        assert!(ground_effect_ratio(0.05, r) > 1.3);
        assert!(ground_effect_ratio(0.1, r) > ground_effect_ratio(0.3, r));
        assert!(ground_effect_ratio(0.3, r) > 1.0);
        assert_eq!(ground_effect_ratio(2.0, r), 1.0);
        assert!(ground_effect_ratio(0.0, r) <= 1.6);
    }

    #[test]
    fn battery_voltage_falls_with_charge_and_load() {
        assert!((open_circuit_volts(1.0) - 12.6).abs() < 1e-9);
        assert!((open_circuit_volts(0.5) - 11.52).abs() < 1e-9);
        let mut q = Quad::new(QuadParams::default(), BatteryParams::default(), 1.0);
        let s = Sticks { thrust: 2300, motors_on: true, ..Sticks::default() };
        q.step_actuators(&s, 0.001);
        for _ in 0..100 {
            q.step_actuators(&s, 0.001);
        }
        assert!(q.battery_v < 12.6 && q.battery_v > 12.0, "{}", q.battery_v);
    }

    #[test]
    fn tilting_accelerates_sideways() {
        let mut q = Quad::new(QuadParams::default(), BatteryParams::default(), 1.0);
        q.roll_rad = 5f64.to_radians();
        q.heading_rad = 0.0;
        q.thrust_n = q.weight_n();
        q.step_motion(&q.world_from_body(), 1.0, Vector3::zeros(), Vector3::zeros(), 0.01);
        // Heading +x, right side down: accelerates to its right, world −y.
        assert!(q.velocity_w.y < 0.0);
    }
}
