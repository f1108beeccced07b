//! The simulated world: carrier, quadcopter, air, and the devices the flight stack talks
//! to — the PixArt emulator (register level), the AscTec emulator (byte level) and the
//! mock servos. Advanced in fixed physics steps; time is passed in.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use irland_hal::asctec::emulator::{EmulatorConfig, EmulatorCore, ModeSwitch};
use irland_hal::camera::mock::{MockPixArt, MockPixArtHandle};
use irland_hal::camera::Blob;
use irland_hal::servo::mock::MockServos;
use irland_hal::servo::ServoCalibration;
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::camera::{IrSensor, IrSensorParams};
use super::carrier::{Carrier, CarrierParams};
use super::quad::{ground_effect_ratio, BatteryParams, Quad, QuadParams, Sticks};
use super::scenario::Scenario;
use super::scenario::{since, within};
use crate::estimate::geometry::{camera_from_body, wrap_angle, CameraModel};
use crate::mission::MissionConfig;

/// Physics step.
pub const PHYSICS_DT_S: f64 = 0.001;
/// The sensor's internal update period (~200 Hz; 209 Hz measured on one unit).
pub const SENSOR_UPDATE_S: f64 = 0.005;

/// Sensor models that are not part of the scenario file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldParams {
    pub quad: QuadParams,
    pub battery: BatteryParams,
    pub carrier: CarrierParams,
    /// IMU attitude noise, 1σ degrees (ETH's figure for the AscTec IMU is 0.013 rad/s
    /// on rates; attitude after fusion: a few tenths of a degree).
    pub imu_noise_deg: f64,
    /// Servo potentiometer noise, 1σ degrees, and physical slew (SG90: 0.1 s/60°).
    pub servo_pot_noise_deg: f64,
    pub servo_slew_dps: f64,
    /// Thrust noise near the deck from the UAV's own reflected downwash, relative 1σ
    /// at the surface, fading out at 3 rotor radii.
    pub downwash_thrust_noise: f64,
    /// Ornstein–Uhlenbeck time constant of gusts.
    pub gust_tau_s: f64,
}

impl Default for WorldParams {
    fn default() -> Self {
        WorldParams {
            quad: QuadParams::default(),
            battery: BatteryParams::default(),
            carrier: CarrierParams::default(),
            imu_noise_deg: 0.3,
            servo_pot_noise_deg: 0.3,
            servo_slew_dps: 600.0,
            downwash_thrust_noise: 0.04,
            gust_tau_s: 2.0,
        }
    }
}

/// Ground truth of the camera relative to the pattern.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    pub t_s: f64,
    pub position_m: Vector3<f64>,
    /// Body yaw in the pattern frame (0 = facing −x).
    pub yaw_rad: f64,
}

/// What happened when the skids met a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub t_s: f64,
    pub on_deck: bool,
    /// Touchdown point relative to the pad centre, metres (pattern x, y).
    pub offset_m: Vector2<f64>,
    pub yaw_rad: f64,
    pub vertical_speed_mps: f64,
    pub horizontal_speed_mps: f64,
    pub tilt_rad: f64,
}

/// Devices the world drives; `pixart` is the I²C device a driver takes.
#[derive(Clone)]
pub struct Devices {
    pub pixart: MockPixArt,
    pub camera: MockPixArtHandle,
    pub autopilot: Arc<Mutex<EmulatorCore>>,
    pub servos: MockServos,
}

pub struct World {
    pub params: WorldParams,
    pub scenario: Scenario,
    pub carrier: Carrier,
    pub quad: Quad,
    sensor: IrSensor,
    mission: MissionConfig,
    rng: ChaCha8Rng,
    wind_mean_w: Vector3<f64>,
    gust_w: Vector3<f64>,
    /// Where the UAV sits on the deck (pattern frame) and its yaw there, while it sits.
    attached: Option<(Vector3<f64>, f64)>,
    /// Blob frames waiting for their latency, with the truth they show.
    pending: VecDeque<(f64, [Option<Blob>; 4], Truth)>,
    next_render_s: f64,
    /// The truth behind the blobs the camera currently shows.
    pub shown_truth: Truth,
    pub contacts: Vec<Contact>,
    /// Carrier at its fast (tracking) turn rate in the rotate scenario.
    pub carrier_fast: bool,
    pub now_s: f64,
    lifted_at_s: f64,
}

/// Slower contacts right after lift-off are the skids still resting on the deck.
const RESTING_SPEED_MPS: f64 = 0.02;

impl World {
    /// Builds the world and its devices. The UAV sits on the pad facing the pattern.
    pub fn new(
        scenario: &Scenario,
        params: WorldParams,
        camera: CameraModel,
        mission: MissionConfig,
        seed: u64,
    ) -> (World, Devices) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let carrier = Carrier::new(params.carrier, scenario.carrier);
        let mut quad_params = params.quad;
        if scenario.world.mass_kg > 0.0 {
            quad_params.mass_kg = scenario.world.mass_kg;
        }
        let mut quad = Quad::new(quad_params, params.battery, scenario.world.battery_start);
        let pad = mission.landing_position();
        quad.position_w = carrier.pattern_to_world(&pad);
        quad.heading_rad = carrier.heading_rad;
        let wind_dir = rng.random_range(0.0..std::f64::consts::TAU);
        let wind_mean_w = Vector3::new(wind_dir.cos(), wind_dir.sin(), 0.0) * scenario.world.wind_mps;
        let sensor = IrSensor::new(IrSensorParams {
            camera,
            pixel_noise_px: scenario.camera.pixel_noise_px,
            spurious_blob_rate: scenario.camera.spurious_blob_rate,
            blob_dropout_rate: scenario.camera.blob_dropout_rate,
            ..IrSensorParams::default()
        });
        // The pilot's stick: what hovers this vehicle on its battery at take-off.
        let rc_thrust = if scenario.world.rc_pilot_holds_hover { quad.hover_stick().round() as i16 } else { 0 };
        let emulator = EmulatorConfig {
            rc_thrust,
            gesture_firmware: scenario.world.gesture_firmware.into(),
            ..Default::default()
        };
        let mut core = EmulatorCore::new(emulator, rng.random());
        core.faults.byte_error_rate = scenario.faults.serial_byte_error_rate;
        let servo_cal = ServoCalibration::default();
        let servos =
            MockServos::new(servo_cal, servo_cal, params.servo_slew_dps, params.servo_pot_noise_deg, rng.random());
        let pixart = MockPixArt::new();
        let devices = Devices { camera: pixart.handle(), pixart, autopilot: Arc::new(Mutex::new(core)), servos };
        let world = World {
            params,
            scenario: scenario.clone(),
            carrier,
            quad,
            sensor,
            mission,
            rng,
            wind_mean_w,
            gust_w: Vector3::zeros(),
            attached: Some((pad, 0.0)),
            pending: VecDeque::new(),
            next_render_s: 0.0,
            shown_truth: Truth::default(),
            contacts: Vec::new(),
            carrier_fast: false,
            now_s: 0.0,
            lifted_at_s: 0.0,
        };
        (world, devices)
    }

    /// The camera's truth relative to the pattern now.
    pub fn truth(&self) -> Truth {
        let p = self.carrier.world_to_pattern(&self.quad.position_w);
        let yaw = wrap_angle(self.quad.heading_rad - self.carrier.pattern_heading_rad() - std::f64::consts::PI);
        Truth { t_s: self.now_s, position_m: p, yaw_rad: yaw }
    }

    pub fn on_deck(&self) -> bool {
        self.attached.is_some()
    }

    /// The skids are clear of every surface by more than `margin_m` (airborne: a motor
    /// stop or thrust cut here drops the vehicle).
    pub fn airborne(&self, margin_m: f64) -> bool {
        self.attached.is_none() && self.skid_height().0 > margin_m
    }

    fn camera_from_pattern(&self, pan: f64, tilt: f64) -> Matrix3<f64> {
        let t = self.truth();
        let body = crate::estimate::geometry::body_from_pattern(t.yaw_rad, self.quad.roll_rad, self.quad.pitch_rad);
        camera_from_body(pan, tilt) * body
    }

    /// Advances the world by one physics step.
    pub fn step(&mut self, devices: &Devices) {
        let dt = PHYSICS_DT_S;
        let now = self.now_s + dt;
        let eff = devices.autopilot.lock().unwrap_or_else(|e| e.into_inner()).effective_sticks(now);
        let sticks =
            Sticks { pitch: eff.pitch, roll: eff.roll, yaw: eff.yaw, thrust: eff.thrust, motors_on: eff.motors_on };
        self.carrier.step(dt, self.carrier_fast);
        self.quad.step_actuators(&sticks, dt);
        self.step_air(dt);
        let attitude = self.quad.world_from_body();
        let ge = self.ground_effect(&attitude);
        let noise = self.downwash_noise();
        if let Some((pad_pos, yaw)) = self.attached {
            // Sitting on the deck: carried along (skids hold it level and against yaw)
            // until the thrust lifts the UAV.
            let lift = self.quad.thrust_n * ge * (1.0 + noise);
            self.quad.position_w = self.carrier.pattern_to_world(&pad_pos);
            self.quad.velocity_w = self.carrier.velocity_of(&pad_pos);
            self.quad.heading_rad = self.carrier.pattern_heading_rad() + std::f64::consts::PI + yaw;
            self.quad.yaw_rate_rps = self.carrier.turn_rate_rps;
            self.quad.roll_rad = 0.0;
            self.quad.pitch_rad = 0.0;
            if lift > self.quad.weight_n() * 1.01 {
                self.attached = None;
                self.lifted_at_s = now;
            }
        } else {
            let wind = self.wind_mean_w + self.gust_w;
            let extra = Vector3::new(0.0, 0.0, self.quad.thrust_n * ge * noise);
            self.quad.step_motion(&attitude, ge, wind, extra, dt);
            self.check_contact(now);
        }
        self.now_s = now;
        self.update_autopilot(devices, now);
        self.update_camera(devices, now);
    }

    fn step_air(&mut self, dt: f64) {
        let sigma = self.scenario.world.gust_mps;
        if sigma <= 0.0 {
            return;
        }
        let tau = self.params.gust_tau_s;
        let n = Normal::new(0.0, 1.0).expect("unit normal");
        let k = (2.0 * dt / tau).sqrt() * sigma;
        for i in 0..2 {
            self.gust_w[i] += -self.gust_w[i] * dt / tau + k * n.sample(&mut self.rng);
        }
    }

    /// Mean ground-effect ratio over the four rotors, each over the deck or the floor.
    fn ground_effect(&self, attitude: &Matrix3<f64>) -> f64 {
        // From the camera (the body's reference point) down to the skids, up to the rotors.
        let skid_to_rotor = self.params.quad.rotor_height_above_skids_m - self.mission.camera_height_above_skids_m;
        let r = self.params.quad.rotor_radius_m;
        let rotors = self.quad.rotor_positions_w(attitude, skid_to_rotor);
        rotors
            .iter()
            .map(|w| {
                let p = self.carrier.world_to_pattern(w);
                ground_effect_ratio(p.z - self.carrier.surface_z(Vector2::new(p.x, p.y)), r)
            })
            .sum::<f64>()
            / 4.0
    }

    fn skid_height(&self) -> (f64, bool) {
        let p = self.carrier.world_to_pattern(&self.quad.position_w);
        let surface = self.carrier.surface_z(Vector2::new(p.x, p.y));
        let on_deck = surface > -self.carrier.pattern_height_m() + 1e-9;
        (p.z - self.mission.camera_height_above_skids_m - surface, on_deck)
    }

    fn downwash_noise(&mut self) -> f64 {
        let (h, _) = self.skid_height();
        let fade = (1.0 - (h + self.params.quad.rotor_height_above_skids_m) / (3.0 * self.params.quad.rotor_radius_m))
            .clamp(0.0, 1.0);
        if fade <= 0.0 {
            return 0.0;
        }
        self.params.downwash_thrust_noise * fade * Normal::new(0.0, 1.0).expect("unit normal").sample(&mut self.rng)
    }

    fn check_contact(&mut self, now: f64) {
        let (h, on_deck) = self.skid_height();
        if h > 0.0 {
            return;
        }
        let p = self.carrier.world_to_pattern(&self.quad.position_w);
        let surface_v = self.carrier.velocity_of(&p);
        let vz = -(self.quad.velocity_w.z - surface_v.z);
        if vz <= 0.0 {
            // Moving away from the surface (the moment of lift-off): no contact.
            return;
        }
        if vz < RESTING_SPEED_MPS && self.contacts.is_empty() && self.now_s < 1e-9 + self.lifted_at_s + 0.1 {
            // Settling back onto the skids within a hair of lifting off: still resting.
            let p = self.carrier.world_to_pattern(&self.quad.position_w);
            self.attached = Some((Vector3::new(p.x, p.y, p.z - h), self.truth().yaw_rad));
            return;
        }
        let pad = self.mission.landing_position();
        self.contacts.push(Contact {
            t_s: now,
            on_deck,
            offset_m: Vector2::new(p.x - pad.x, p.y - pad.y),
            yaw_rad: self.truth().yaw_rad,
            vertical_speed_mps: vz.max(0.0),
            horizontal_speed_mps: self.quad.horizontal_speed_rel(surface_v),
            tilt_rad: self.quad.roll_rad.abs().max(self.quad.pitch_rad.abs()),
        });
        // Rest on the surface where the skids touched.
        let rest = Vector3::new(p.x, p.y, p.z - h);
        if on_deck {
            self.attached = Some((rest, self.truth().yaw_rad));
        } else {
            self.quad.position_w = self.carrier.pattern_to_world(&rest);
            self.quad.velocity_w = Vector3::zeros();
        }
    }

    fn update_autopilot(&mut self, devices: &Devices, now: f64) {
        let n = Normal::new(0.0, self.params.imu_noise_deg.to_radians().max(1e-12)).expect("σ > 0");
        let mut core = devices.autopilot.lock().unwrap_or_else(|e| e.into_inner());
        let f = &self.scenario.faults;
        if since(f.rc_switch_off_at_s, now) {
            core.serial_switch_on = false;
        }
        core.rc_link_lost = since(f.rc_link_lost_at_s, now);
        if since(f.height_mode_at_s, now) {
            core.mode_switch = ModeSwitch::Height;
        }
        core.vehicle.roll_rad = self.quad.roll_rad + n.sample(&mut self.rng);
        core.vehicle.pitch_rad = self.quad.pitch_rad + n.sample(&mut self.rng);
        core.vehicle.yaw_rad = self.quad.heading_rad;
        core.vehicle.battery_v = self.quad.battery_v;
        core.vehicle.height_m = self.quad.position_w.z;
        core.vehicle.climb_mps = self.quad.velocity_w.z;
        if !core.motors_on() {
            return;
        }
        // A crash on the ground stops the motors (the UAV has tipped over).
        if self.contacts.last().is_some_and(|c| !c.on_deck || c.tilt_rad > 0.5)
            && now - self.contacts.last().map_or(now, |c| c.t_s) > 0.2
        {
            core.force_motors_off();
        }
    }

    fn update_camera(&mut self, devices: &Devices, now: f64) {
        if now + 1e-9 >= self.next_render_s {
            self.next_render_s += SENSOR_UPDATE_S;
            let (pan, tilt) = devices.servos.true_angles(now);
            let r = self.camera_from_pattern(pan, tilt);
            let truth = self.truth();
            let blobs = self.sensor.render(&r, &truth.position_m, &mut self.rng);
            let latency = self.scenario.camera.latency_ms / 1000.0;
            self.pending.push_back((now + latency, blobs, truth));
        }
        while self.pending.front().is_some_and(|(t, _, _)| *t <= now + 1e-9) {
            let (_, blobs, truth) = self.pending.pop_front().expect("checked");
            devices.camera.set_blobs(blobs);
            self.shown_truth = truth;
        }
        let f = self.scenario.faults;
        let step = |at: f64| at >= 0.0 && (at..at + PHYSICS_DT_S).contains(&now);
        if step(f.camera_brownout_at_s) {
            devices.camera.set_unconfigured_fill(f.camera_brownout_fill);
            devices.camera.power_cycle();
        }
        devices.camera.set_stuck(within(f.camera_stuck_at_s, f.camera_stuck_s, now));
        if within(f.i2c_nack_at_s, f.i2c_nack_s, now) {
            devices.camera.inject_nack(u32::MAX);
        } else if step(f.i2c_nack_at_s + f.i2c_nack_s) {
            devices.camera.inject_nack(0);
        }
        if step(f.servo_power_off_at_s) {
            devices.servos.set_powered(false);
        }
        if step(f.servo_feedback_stale_at_s) {
            devices.servos.freeze_feedback();
        }
        if self.scenario.faults.i2c_error_rate > 0.0
            && self.rng.random_bool(self.scenario.faults.i2c_error_rate * PHYSICS_DT_S / 0.004)
        {
            devices.camera.inject_bus_error(1);
        }
    }
}
