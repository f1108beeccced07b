//! What the world really is on one flight. The world draws it from its own nominal
//! description (`Nominal`, the vehicle and carrier as built) and the spread a builder's
//! tolerances give (`Spread`); the flight stack never reads it. The stack flies with the
//! nominal config a user writes and learns of the truth only through the devices' bytes.
//!
//! Sources and assumptions for every number are in `docs/simulation.md`.

use nalgebra::{Vector2, Vector3};
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::quad::QuadParams;
use super::scenario::Scenario;
use crate::estimate::geometry::{CameraModel, PAPER_RHO_RAD_PER_PX};

/// `world.model`: which world a flight happens in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WorldModel {
    /// Every flight draws its own truth; correlated and systematic disturbances on.
    #[default]
    Realistic,
    /// The nominal world with white noise only: no calibration error, no variation. For
    /// debugging the stack, never for judging it.
    Ideal,
}

/// The vehicle, camera and carrier as built, before tolerances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nominal {
    /// The paper's calibration: ρ = 7.61e-4 rad per report unit, centred image.
    pub camera: CameraModel,
    /// LED positions in the pattern frame (paper: L, R, T 47 mm from the centre, F 47 mm
    /// towards the UAV).
    pub leds_m: [Vector3<f64>; 4],
    /// Landing pad centre from the pattern (paper: 60 cm).
    pub pad_x_m: f64,
    /// Camera (pan/tilt axes) above the bottom of the skids (our airframe).
    pub camera_height_above_skids_m: f64,
    /// Optical centre ahead of the pan/tilt axes (our mount).
    pub camera_ahead_of_axes_m: f64,
    /// Skids: half the distance between them and half their length.
    pub skid_half_spacing_m: f64,
    pub skid_half_length_m: f64,
}

impl Default for Nominal {
    fn default() -> Self {
        let b = 0.047;
        Nominal {
            camera: CameraModel {
                focal_px: 1.0 / PAPER_RHO_RAD_PER_PX,
                principal_u_px: 511.5,
                principal_v_px: 383.5,
                k1: 0.0,
                k2: 0.0,
            },
            leds_m: [
                Vector3::new(0.0, -b, 0.0),
                Vector3::new(0.0, b, 0.0),
                Vector3::new(0.0, 0.0, b),
                Vector3::new(b, 0.0, 0.0),
            ],
            pad_x_m: 0.60,
            camera_height_above_skids_m: 0.08,
            camera_ahead_of_axes_m: 0.025,
            skid_half_spacing_m: 0.09,
            skid_half_length_m: 0.10,
        }
    }
}

/// Tolerances and flight-to-flight variation (`[world.spread]`, each key defaulting to
/// the realistic world's). Half-widths and `(low, high)` ranges are uniform unless named
/// σ; relative ones are fractions of the nominal value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Spread {
    pub start_offset_m: f64,
    pub start_yaw_deg: f64,
    /// Carrier speed and turn rate: a per-flight factor and a slow wander (σ, τ 3 s).
    pub carrier_speed_factor: f64,
    pub carrier_wander: f64,
    pub battery_soc: (f64, f64),
    pub mass_kg: (f64, f64),
    /// Attitude loop: time constant and DC gain, relative.
    pub attitude_tau: f64,
    pub attitude_gain: f64,
    pub trim_deg: f64,
    /// IMU roll/pitch bias σ and heading drift magnitude range.
    pub imu_bias_deg: f64,
    pub heading_drift_dps: (f64, f64),
    pub focal: f64,
    pub principal_px: f64,
    /// World-side radial distortion k1: mean and half-width.
    pub k1: (f64, f64),
    pub led_mm: f64,
    /// Optical centre ahead of the pan/tilt axes, and its sideways scatter.
    pub camera_offset_m: (f64, f64),
    pub camera_offset_side_m: f64,
    pub servo_offset_deg: f64,
    pub servo_dead_band_deg: (f64, f64),
    /// Pixel noise relative to the scenario's `camera.pixel_noise_px`.
    pub pixel_noise_factor: (f64, f64),
    /// Sub-pixel bias amplitude on the native 8-unit grid, report units.
    pub pixel_lock_px: (f64, f64),
    /// Autopilot command latency (mean range) and its jitter per command.
    pub command_latency_ms: (f64, f64),
    pub command_jitter_ms: f64,
}

impl Default for Spread {
    fn default() -> Self {
        Spread::REALISTIC
    }
}

impl Spread {
    /// The realistic world's spread.
    pub const REALISTIC: Spread = Spread {
        start_offset_m: 0.02,
        start_yaw_deg: 5.0,
        carrier_speed_factor: 0.05,
        carrier_wander: 0.03,
        battery_soc: (0.6, 1.0),
        mass_kg: (0.55, 0.70),
        attitude_tau: 0.2,
        attitude_gain: 0.2,
        trim_deg: 1.5,
        imu_bias_deg: 0.5,
        heading_drift_dps: (0.1, 1.0),
        focal: 0.02,
        principal_px: 10.0,
        k1: (-0.05, 0.05),
        led_mm: 1.0,
        camera_offset_m: (0.02, 0.03),
        camera_offset_side_m: 0.003,
        servo_offset_deg: 2.0,
        servo_dead_band_deg: (1.0, 2.0),
        pixel_noise_factor: (0.6, 1.6),
        pixel_lock_px: (0.3, 1.0),
        command_latency_ms: (5.0, 10.0),
        command_jitter_ms: 2.0,
    };

    /// Each half-width within its bound and each `(low, high)` range ordered and within
    /// its bounds, so every draw has a distribution to come from.
    pub fn validate(&self) -> Result<(), String> {
        let halves = [
            ("start_offset_m", self.start_offset_m, 1.0),
            ("start_yaw_deg", self.start_yaw_deg, 180.0),
            ("carrier_speed_factor", self.carrier_speed_factor, 0.9),
            ("carrier_wander", self.carrier_wander, 0.5),
            ("attitude_tau", self.attitude_tau, 0.9),
            ("attitude_gain", self.attitude_gain, 0.9),
            ("trim_deg", self.trim_deg, 20.0),
            ("imu_bias_deg", self.imu_bias_deg, 10.0),
            ("focal", self.focal, 0.5),
            ("principal_px", self.principal_px, 200.0),
            ("led_mm", self.led_mm, 20.0),
            ("camera_offset_side_m", self.camera_offset_side_m, 0.1),
            ("servo_offset_deg", self.servo_offset_deg, 30.0),
            ("command_jitter_ms", self.command_jitter_ms, 50.0),
        ];
        for (key, v, hi) in halves {
            if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                return Err(format!("world.spread.{key} = {v} is outside 0..{hi}"));
            }
        }
        let ranges = [
            ("battery_soc", self.battery_soc, 0.05, 1.0),
            ("mass_kg", self.mass_kg, 0.1, 3.0),
            ("heading_drift_dps", self.heading_drift_dps, 0.0, 20.0),
            ("k1", (self.k1.0 - self.k1.1, self.k1.0 + self.k1.1), -0.5, 0.5),
            ("camera_offset_m", self.camera_offset_m, 0.0, 0.2),
            ("servo_dead_band_deg", self.servo_dead_band_deg, 0.0, 20.0),
            ("pixel_noise_factor", self.pixel_noise_factor, 0.0, 20.0),
            ("pixel_lock_px", self.pixel_lock_px, 0.0, 8.0),
            ("command_latency_ms", self.command_latency_ms, 0.0, 200.0),
        ];
        for (key, (a, b), lo, hi) in ranges {
            if !(a.is_finite() && b.is_finite() && lo <= a && a <= b && b <= hi) {
                return Err(format!("world.spread.{key} = [{a}, {b}] is not an ordered range within {lo}..{hi}"));
            }
        }
        Ok(())
    }
}

/// `[world.nominal]`: parts of the realistic world held at their nominal values (each
/// `true` switches one source of error off), for finding what limits a result.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeldNominal {
    /// Start offset and yaw on the pad.
    pub start: bool,
    /// Carrier speed factor and wander.
    pub carrier: bool,
    /// Take-off mass and battery charge.
    pub mass: bool,
    /// Attitude-loop time constants and gains.
    pub attitude: bool,
    pub trim: bool,
    /// IMU roll/pitch bias and heading drift.
    pub imu: bool,
    /// Lens (focal, principal point, distortion) and LED positions.
    pub camera: bool,
    /// Camera offset from the axes, servo mounting error and dead band.
    pub mount: bool,
    /// Pixel-noise factor and sub-pixel bias.
    pub pixel: bool,
    pub latency: bool,
    /// Pattern sway and carrier vibration.
    pub sway: bool,
    /// Deck reflections near the LEDs.
    pub reflections: bool,
    /// An LED hidden now and then.
    pub occlusion: bool,
    /// Correlated downwash near the surface.
    pub downwash: bool,
    /// Roll/pitch torque from partial ground effect.
    pub ground_torque: bool,
}

impl HeldNominal {
    /// Switches off the world's disturbances that are held nominal.
    pub fn hold_disturbances(&self, params: &mut super::world::WorldParams) {
        if self.sway {
            (params.pattern_sway_deg, params.carrier_vibration_deg) = (0.0, 0.0);
        }
        if self.reflections {
            params.near_reflection_rate = 0.0;
        }
        if self.occlusion {
            params.occlusion_rate_per_s = 0.0;
        }
        if self.downwash {
            (params.downwash_lateral, params.downwash_thrust_noise) = (0.0, 0.0);
        }
        if self.ground_torque {
            params.quad.attitude_stiffness_nm_per_rad = f64::INFINITY;
        }
    }
}

/// One flight's truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightTruth {
    pub model: WorldModel,
    pub camera: CameraModel,
    pub leds_m: [Vector3<f64>; 4],
    pub pad_x_m: f64,
    pub camera_height_above_skids_m: f64,
    pub skid_half_spacing_m: f64,
    pub skid_half_length_m: f64,
    /// Optical centre relative to the pan/tilt axes, camera frame (z along the view).
    pub camera_offset_m: Vector3<f64>,
    /// The camera's mounting error on the pan and tilt horns.
    pub pan_offset_rad: f64,
    pub tilt_offset_rad: f64,
    pub servo_dead_band_deg: f64,
    pub quad: QuadParams,
    pub battery_soc: f64,
    pub imu_bias_rad: (f64, f64),
    pub heading_drift_rps: f64,
    pub pixel_noise_px: f64,
    pub pixel_lock_px: f64,
    pub pixel_lock_phase: (f64, f64),
    pub start_offset_m: Vector2<f64>,
    pub start_yaw_rad: f64,
    pub carrier_heading_rad: f64,
    pub carrier_speed_factor: f64,
    pub carrier_wander: f64,
    pub command_latency_s: f64,
    pub command_jitter_s: f64,
}

impl FlightTruth {
    /// The world as built, exactly (the `ideal` model).
    pub fn nominal(scenario: &Scenario, nominal: &Nominal, quad: QuadParams) -> Self {
        let mut quad = quad;
        if scenario.world.mass_kg > 0.0 {
            quad.mass_kg = scenario.world.mass_kg;
        }
        FlightTruth {
            model: WorldModel::Ideal,
            camera: nominal.camera,
            leds_m: nominal.leds_m,
            pad_x_m: nominal.pad_x_m,
            camera_height_above_skids_m: nominal.camera_height_above_skids_m,
            skid_half_spacing_m: nominal.skid_half_spacing_m,
            skid_half_length_m: nominal.skid_half_length_m,
            camera_offset_m: Vector3::new(0.0, 0.0, nominal.camera_ahead_of_axes_m),
            pan_offset_rad: 0.0,
            tilt_offset_rad: 0.0,
            servo_dead_band_deg: 0.0,
            quad,
            battery_soc: scenario.world.battery_start,
            imu_bias_rad: (0.0, 0.0),
            heading_drift_rps: 0.0,
            pixel_noise_px: scenario.camera.pixel_noise_px,
            pixel_lock_px: 0.0,
            pixel_lock_phase: (0.0, 0.0),
            start_offset_m: Vector2::zeros(),
            start_yaw_rad: 0.0,
            carrier_heading_rad: 0.0,
            carrier_speed_factor: 1.0,
            carrier_wander: 0.0,
            command_latency_s: 0.0,
            command_jitter_s: 0.0,
        }
    }

    /// One flight of the scenario's world model. Scenario values that the user set (a
    /// mass, a battery level below full) are kept as they are: they describe this flight.
    pub fn draw<R: rand::Rng>(scenario: &Scenario, nominal: &Nominal, quad: QuadParams, rng: &mut R) -> Self {
        let mut t = FlightTruth::nominal(scenario, nominal, quad);
        if scenario.world.model == WorldModel::Ideal {
            return t;
        }
        // Every value is drawn, held or not, so that holding one part nominal leaves the
        // others' draws (and so the rest of the flight's world) as they were.
        let s = scenario.world.spread;
        let mut sym = |half: f64| rng.random_range(-half..=half);
        let offset = Vector2::new(sym(s.start_offset_m), sym(s.start_offset_m));
        let yaw = sym(s.start_yaw_deg).to_radians();
        let speed = 1.0 + sym(s.carrier_speed_factor);
        let tau = (1.0 + sym(s.attitude_tau), 1.0 + sym(s.attitude_tau));
        let gain = (1.0 + sym(s.attitude_gain), 1.0 + sym(s.attitude_gain));
        let trim = (sym(s.trim_deg).to_radians(), sym(s.trim_deg).to_radians());
        let focal = 1.0 + sym(s.focal);
        let pp = (sym(s.principal_px), sym(s.principal_px));
        let k1 = s.k1.0 + sym(s.k1.1);
        let leds = nominal.leds_m.map(|p| p + Vector3::new(sym(1e-3), sym(1e-3), sym(1e-3)) * s.led_mm);
        let side = (sym(s.camera_offset_side_m), sym(s.camera_offset_side_m));
        let servo = (sym(s.servo_offset_deg).to_radians(), sym(s.servo_offset_deg).to_radians());
        let heading = rng.random_range(0.0..std::f64::consts::TAU);
        let soc = (scenario.world.battery_start >= 1.0).then(|| rng.random_range(s.battery_soc.0..=s.battery_soc.1));
        let mass = (scenario.world.mass_kg <= 0.0).then(|| rng.random_range(s.mass_kg.0..=s.mass_kg.1));
        let bias = Normal::new(0.0, s.imu_bias_deg.to_radians()).expect("σ > 0");
        // Clipped at 2.3 σ (1.15° at the realistic σ of 0.5°).
        let clip = 0.02 * s.imu_bias_deg / Spread::REALISTIC.imu_bias_deg;
        let imu_bias = (bias.sample(rng).clamp(-clip, clip), bias.sample(rng).clamp(-clip, clip));
        let drift = rng.random_range(s.heading_drift_dps.0..=s.heading_drift_dps.1).to_radians();
        let drift = if rng.random_bool(0.5) { drift } else { -drift };
        let ahead = rng.random_range(s.camera_offset_m.0..=s.camera_offset_m.1);
        let dead_band = rng.random_range(s.servo_dead_band_deg.0..=s.servo_dead_band_deg.1);
        let noise = rng.random_range(s.pixel_noise_factor.0..=s.pixel_noise_factor.1);
        let lock = rng.random_range(s.pixel_lock_px.0..=s.pixel_lock_px.1);
        let phase = (rng.random_range(0.0..std::f64::consts::TAU), rng.random_range(0.0..std::f64::consts::TAU));
        let latency = rng.random_range(s.command_latency_ms.0..=s.command_latency_ms.1) / 1000.0;

        let h = scenario.world.nominal;
        t.model = WorldModel::Realistic;
        t.carrier_heading_rad = heading;
        if !h.start {
            (t.start_offset_m, t.start_yaw_rad) = (offset, yaw);
        }
        if !h.carrier {
            (t.carrier_speed_factor, t.carrier_wander) = (speed, s.carrier_wander);
        }
        if !h.mass {
            t.battery_soc = soc.unwrap_or(t.battery_soc);
            t.quad.mass_kg = mass.unwrap_or(t.quad.mass_kg);
        }
        if !h.attitude {
            (t.quad.roll_tau_s, t.quad.pitch_tau_s) = (t.quad.roll_tau_s * tau.0, t.quad.pitch_tau_s * tau.1);
            (t.quad.roll_gain, t.quad.pitch_gain) = (t.quad.roll_gain * gain.0, t.quad.pitch_gain * gain.1);
        }
        if !h.trim {
            (t.quad.roll_trim_rad, t.quad.pitch_trim_rad) = trim;
        }
        if !h.imu {
            (t.imu_bias_rad, t.heading_drift_rps) = (imu_bias, drift);
        }
        if !h.camera {
            t.camera.focal_px *= focal;
            t.camera.principal_u_px += pp.0;
            t.camera.principal_v_px += pp.1;
            t.camera.k1 = k1;
            t.leds_m = leds;
        }
        if !h.mount {
            t.camera_offset_m = Vector3::new(side.0, side.1, ahead);
            (t.pan_offset_rad, t.tilt_offset_rad) = servo;
            t.servo_dead_band_deg = dead_band;
        }
        if !h.pixel {
            t.pixel_noise_px *= noise;
            (t.pixel_lock_px, t.pixel_lock_phase) = (lock, phase);
        }
        if !h.latency {
            (t.command_latency_s, t.command_jitter_s) = (latency, s.command_jitter_ms / 1000.0);
        }
        t
    }

    /// Where the camera rests on the pad (pattern frame).
    pub fn pad_camera_m(&self, pattern_height_above_deck_m: f64) -> Vector3<f64> {
        Vector3::new(
            self.pad_x_m + self.start_offset_m.x,
            self.start_offset_m.y,
            self.camera_height_above_skids_m - pattern_height_above_deck_m,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn realistic_flights_differ_and_stay_in_their_ranges() {
        let s = Scenario::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let a = FlightTruth::draw(&s, &Nominal::default(), QuadParams::default(), &mut rng);
        let b = FlightTruth::draw(&s, &Nominal::default(), QuadParams::default(), &mut rng);
        assert_ne!(a.camera, b.camera);
        assert_ne!(a.quad.mass_kg, b.quad.mass_kg);
        for t in [a, b] {
            let f = t.camera.focal_px * PAPER_RHO_RAD_PER_PX;
            assert!((0.98..=1.02).contains(&f), "{f}");
            assert!((0.55..=0.70).contains(&t.quad.mass_kg));
            assert!((0.6..=1.0).contains(&t.battery_soc));
            assert!((-0.1..=0.0).contains(&t.camera.k1));
            assert!(t.heading_drift_rps.abs() >= 0.1f64.to_radians());
        }
    }

    #[test]
    fn the_lens_is_drawn_from_the_scenario_spread() {
        let focal_factors = |spread: Spread| {
            let mut s = Scenario::default();
            s.world.spread = spread;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            (0..200)
                .map(|_| FlightTruth::draw(&s, &Nominal::default(), QuadParams::default(), &mut rng))
                .map(|t| (t.camera.focal_px * PAPER_RHO_RAD_PER_PX, t.camera.k1))
                .collect::<Vec<_>>()
        };
        let wide = focal_factors(Spread { focal: 0.10, k1: (-0.2, 0.1), ..Spread::REALISTIC });
        assert!(wide.iter().all(|(f, k1)| (0.9..=1.1).contains(f) && (-0.3..=-0.1).contains(k1)));
        assert!(wide.iter().filter(|(f, _)| (f - 1.0).abs() > 0.05).count() > 50);
        let exact = focal_factors(Spread { focal: 0.0, k1: (0.0, 0.0), ..Spread::REALISTIC });
        assert!(exact.iter().all(|&(f, k1)| (f - 1.0).abs() < 1e-12 && k1 == 0.0));
    }

    #[test]
    fn the_ideal_world_is_the_nominal_one() {
        let s = Scenario {
            world: super::super::scenario::WorldScenario { model: WorldModel::Ideal, ..Default::default() },
            ..Default::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let t = FlightTruth::draw(&s, &Nominal::default(), QuadParams::default(), &mut rng);
        assert_eq!(t, FlightTruth::nominal(&s, &Nominal::default(), QuadParams::default()));
        assert_eq!(t.camera, Nominal::default().camera);
        assert_eq!(t.quad.mass_kg, QuadParams::default().mass_kg);
    }

    #[test]
    fn a_scenario_mass_and_battery_are_kept() {
        let mut s = Scenario::default();
        s.world.mass_kg = 0.9;
        s.world.battery_start = 0.5;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let t = FlightTruth::draw(&s, &Nominal::default(), QuadParams::default(), &mut rng);
        assert_eq!(t.quad.mass_kg, 0.9);
        assert_eq!(t.battery_soc, 0.5);
    }
}
