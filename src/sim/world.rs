//! The simulated world: carrier, quadcopter, air, and the devices the flight stack talks
//! to — the PixArt emulator (register level), the AscTec emulator (byte level) and the
//! mock servos. Advanced in fixed physics steps; time is passed in.
//!
//! The world owns its truth (`truth::FlightTruth`, drawn per flight): nothing here reads
//! the flight stack's configuration, and the stack sees the world only through the
//! devices.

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
use rand_distr::{Distribution, Exp, Normal, StandardNormal};

use super::camera::{IrSensor, IrSensorParams};
use super::carrier::{Carrier, CarrierParams};
use super::quad::{ground_effect_ratio, BatteryParams, Quad, QuadParams, Sticks};
use super::scenario::Scenario;
use super::scenario::{since, within};
use super::truth::{FlightTruth, Nominal, WorldModel};
use crate::estimate::geometry::{camera_from_body, wrap_angle};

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
    /// Realistic world: the autopilot's fused height rate (IMU_CALCDATA `dheight`),
    /// white noise 1σ per report and a per-flight bias within ±`climb_bias_mps`
    /// (held nominal with the IMU).
    pub climb_noise_mps: f64,
    pub climb_bias_mps: f64,
    /// Servo potentiometer noise, 1σ degrees, and physical slew (SG90: 0.1 s/60°).
    pub servo_pot_noise_deg: f64,
    pub servo_slew_dps: f64,
    /// Thrust noise near the deck from the UAV's own reflected downwash, relative 1σ
    /// at the surface, fading out at 3 rotor radii.
    pub downwash_thrust_noise: f64,
    /// Ornstein–Uhlenbeck time constant of gusts.
    pub gust_tau_s: f64,
    /// The vehicle and carrier as built.
    pub nominal: Nominal,
    /// Realistic world: the downwash reflected from the deck as correlated force (OU,
    /// τ), vertical relative to thrust and lateral relative to weight, 1σ at the surface.
    pub downwash_tau_s: f64,
    pub downwash_lateral: f64,
    /// Realistic world: the pattern sways on its mast (OU, 1σ per axis, τ) and the
    /// carrier vibrates (white, 1σ per frame).
    pub pattern_sway_deg: f64,
    pub pattern_sway_tau_s: f64,
    pub carrier_vibration_deg: f64,
    /// Realistic world: per frame, a deck reflection close to one LED.
    pub near_reflection_rate: f64,
    /// Realistic world: something (a skid leg, a cable, the carrier's fittings) stands
    /// between the camera and one LED, at this many onsets a second, for a time drawn
    /// within `occlusion_s`.
    pub occlusion_rate_per_s: f64,
    pub occlusion_s: (f64, f64),
    /// Contact: skid-on-foam friction, the touchdown speed the skids take, the largest
    /// tilt that still stands, restitution above `bounce_above_mps`.
    pub skid_friction: f64,
    pub skid_speed_limit_mps: f64,
    pub stand_tilt_deg: f64,
    pub bounce_above_mps: f64,
    pub restitution: f64,
}

impl Default for WorldParams {
    fn default() -> Self {
        WorldParams {
            quad: QuadParams::default(),
            battery: BatteryParams::default(),
            carrier: CarrierParams::default(),
            imu_noise_deg: 0.3,
            climb_noise_mps: 0.1,
            climb_bias_mps: 0.05,
            servo_pot_noise_deg: 0.3,
            servo_slew_dps: 600.0,
            downwash_thrust_noise: 0.04,
            gust_tau_s: 2.0,
            nominal: Nominal::default(),
            downwash_tau_s: 0.1,
            downwash_lateral: 0.08,
            pattern_sway_deg: 0.5,
            pattern_sway_tau_s: 0.5,
            carrier_vibration_deg: 0.05,
            near_reflection_rate: 0.02,
            occlusion_rate_per_s: 0.05,
            occlusion_s: (0.05, 0.4),
            skid_friction: 0.5,
            skid_speed_limit_mps: 0.5,
            stand_tilt_deg: 20.0,
            bounce_above_mps: 0.3,
            restitution: 0.2,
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
    /// Both skids, end to end, rest on the deck (none hangs over its edge).
    pub skids_on_deck: bool,
    /// The vehicle fell over: tilted past standing, or too fast sideways for its skids.
    pub tipped_over: bool,
    /// Where the vehicle came to rest (after sliding) relative to the pad centre, metres
    /// (pattern x, y).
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

/// A three-axis Ornstein–Uhlenbeck process of unit variance, advanced exactly over
/// whatever time has passed when it is read: a disturbance that acts only now and then
/// (the mast's sway at the camera's frames, the downwash near a surface) draws its noise
/// only then.
#[derive(Debug, Clone, Copy, Default)]
struct UnitOu {
    state: Vector3<f64>,
    t_s: f64,
}

impl UnitOu {
    fn at(&mut self, now_s: f64, tau_s: f64, rng: &mut impl rand::Rng) -> Vector3<f64> {
        let dt = now_s - self.t_s;
        if dt > 0.0 {
            let keep = (-dt / tau_s).exp();
            let fresh = (1.0 - keep * keep).sqrt();
            let mut draw = || -> f64 { rng.sample(StandardNormal) };
            self.state = self.state * keep + Vector3::new(draw(), draw(), draw()) * fresh;
            self.t_s = now_s;
        }
        self.state
    }
}

pub struct World {
    pub params: WorldParams,
    pub scenario: Scenario,
    /// This flight's truth.
    pub flight_truth: FlightTruth,
    pub carrier: Carrier,
    pub quad: Quad,
    sensor: IrSensor,
    climb: ClimbSensor,
    occlusions: Occlusions,
    rng: ChaCha8Rng,
    wind_mean_w: Vector3<f64>,
    gust_w: Vector3<f64>,
    /// Correlated disturbances: downwash and pattern sway (unit σ, drawn when they act),
    /// carrier speed wander (relative).
    downwash: UnitOu,
    sway: UnitOu,
    wander: f64,

    /// Where the UAV sits on the deck (pattern frame) and its yaw there, while it sits.
    attached: Option<(Vector3<f64>, f64)>,
    /// Blob frames waiting for their latency, with the truth they show.
    pending: VecDeque<(f64, [Option<Blob>; 4], Truth)>,
    next_render_s: f64,
    /// The truth behind the blobs the camera currently shows.
    pub shown_truth: Truth,
    /// Whether the camera-stuck fault holds the sensor's output now (set on change only).
    camera_stuck: bool,
    pilot: Option<SafetyPilot>,
    pub contacts: Vec<Contact>,
    /// Carrier at its fast (tracking) turn rate in the rotate scenario.
    pub carrier_fast: bool,
    pub now_s: f64,
    lifted_at_s: f64,
}

/// The autopilot's height rate as it reports it: the truth, a bias and noise. Its own
/// random stream, so that the rest of a flight's draws do not depend on it.
#[derive(Debug, Clone)]
struct ClimbSensor {
    bias_mps: f64,
    /// None in the ideal world: the truth itself.
    noise: Option<Normal<f64>>,
    /// The noise of the current fusion output, and when the next one is due.
    noise_mps: f64,
    next_s: f64,
    rng: ChaCha8Rng,
}

/// Now and then one LED is hidden from the camera for a moment. Its own random stream,
/// like the climb sensor's.
#[derive(Debug, Clone)]
struct Occlusions {
    /// None in the ideal world, or held nominal.
    onsets: Option<Exp<f64>>,
    duration_s: (f64, f64),
    /// The LED hidden, and until when.
    current: Option<(usize, f64)>,
    next_onset_s: f64,
    rng: ChaCha8Rng,
}

impl Occlusions {
    fn new(seed: u64, params: &WorldParams, realistic: bool) -> Self {
        // "occlude" in ASCII.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6f_63_63_6c_75_64_65);
        let onsets =
            Exp::new(params.occlusion_rate_per_s).ok().filter(|_| realistic && params.occlusion_rate_per_s > 0.0);
        let next_onset_s = onsets.map_or(f64::INFINITY, |e| e.sample(&mut rng));
        Occlusions { onsets, duration_s: params.occlusion_s, current: None, next_onset_s, rng }
    }

    /// The LED hidden at `now_s`, if any.
    fn hidden(&mut self, now_s: f64) -> Option<usize> {
        if self.current.is_some_and(|(_, until)| now_s >= until) {
            self.current = None;
        }
        if let (None, Some(onsets)) = (self.current, self.onsets) {
            if now_s >= self.next_onset_s {
                let (lo, hi) = self.duration_s;
                let until = now_s + self.rng.random_range(lo..=hi.max(lo));
                self.current = Some((self.rng.random_range(0..4), until));
                self.next_onset_s = until + onsets.sample(&mut self.rng);
            }
        }
        self.current.map(|(led, _)| led)
    }
}

/// A new height-rate noise sample this often (the fusion's output rate; one per physics
/// step would be drawn 1000 times a second for the stack's 250 reads).
const CLIMB_UPDATE_S: f64 = 0.005;

impl ClimbSensor {
    fn new(seed: u64, params: &WorldParams, truth: &FlightTruth, hold_bias: bool) -> Self {
        // "climb" in ASCII: a stream apart from the world's.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x63_6c_69_6d_62);
        let realistic = truth.model == WorldModel::Realistic;
        let bias = rng.random_range(-1.0..=1.0) * params.climb_bias_mps;
        ClimbSensor {
            bias_mps: if realistic && !hold_bias { bias } else { 0.0 },
            noise: realistic.then(|| Normal::new(0.0, params.climb_noise_mps).ok()).flatten(),
            noise_mps: 0.0,
            next_s: 0.0,
            rng,
        }
    }

    fn read(&mut self, true_mps: f64, now_s: f64) -> f64 {
        if let Some(n) = self.noise.filter(|_| now_s >= self.next_s) {
            self.noise_mps = n.sample(&mut self.rng);
            self.next_s = now_s + CLIMB_UPDATE_S;
        }
        true_mps + self.bias_mps + self.noise_mps
    }
}

/// The RC safety pilot of `rc_pilot_holds_hover`, holding the height by eye while serial
/// control is off (an assumption: a pilot's reaction of 0.3 s, a sink or climb stopped
/// within a second). The stick follows what hovers the vehicle on its battery now.
#[derive(Debug, Clone, Copy)]
struct SafetyPilot {
    stick: f64,
}

impl SafetyPilot {
    const REACTION_S: f64 = 0.3;
    const SINK_STOP_S: f64 = 1.0;

    fn thrust_stick(&mut self, quad: &Quad, dt: f64) -> i16 {
        let lift = (1.0 - quad.velocity_w.z / (crate::control::GRAVITY_MPS2 * Self::SINK_STOP_S)).clamp(0.7, 1.3);
        let target = quad.hover_stick() * lift.sqrt();
        self.stick += (target - self.stick) * (dt / Self::REACTION_S);
        self.stick.round() as i16
    }
}

/// Slower contacts right after lift-off are the skids still resting on the deck.
const RESTING_SPEED_MPS: f64 = 0.02;

impl World {
    /// Builds the world and its devices: this flight's truth is drawn from `seed`, the
    /// UAV sits on the pad facing the pattern.
    pub fn new(scenario: &Scenario, params: WorldParams, seed: u64) -> (World, Devices) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = params;
        scenario.world.nominal.hold_disturbances(&mut params);
        let truth = FlightTruth::draw(scenario, &params.nominal, params.quad, &mut rng);
        let mut carrier = Carrier::new(params.carrier, scenario.carrier);
        carrier.set_heading(truth.carrier_heading_rad);
        let mut quad = Quad::new(truth.quad, params.battery, truth.battery_soc);
        let pad = truth.pad_camera_m(params.carrier.pattern_height_above_deck_m);
        quad.position_w = carrier.pattern_to_world(&pad);
        quad.heading_rad = carrier.heading_rad + truth.start_yaw_rad;
        let wind_dir = rng.random_range(0.0..std::f64::consts::TAU);
        let wind_mean_w = Vector3::new(wind_dir.cos(), wind_dir.sin(), 0.0) * scenario.world.wind_mps;
        let realistic = truth.model == WorldModel::Realistic;
        let sensor = IrSensor::new(IrSensorParams {
            camera: truth.camera,
            pixel_noise_px: truth.pixel_noise_px,
            noise_reference_m: if realistic { 1.2 } else { 0.0 },
            pixel_lock_px: truth.pixel_lock_px,
            pixel_lock_phase: truth.pixel_lock_phase,
            near_reflection_rate: if realistic { params.near_reflection_rate } else { 0.0 },
            spurious_blob_rate: scenario.camera.spurious_blob_rate,
            blob_dropout_rate: scenario.camera.blob_dropout_rate,
            ..IrSensorParams::default()
        });
        let pilot = scenario.world.rc_pilot_holds_hover.then(|| SafetyPilot { stick: quad.hover_stick() });
        let rc_thrust = pilot.map_or(0, |p| p.stick.round() as i16);
        let emulator = EmulatorConfig {
            rc_thrust,
            gesture_firmware: scenario.world.gesture_firmware.into(),
            command_latency_s: truth.command_latency_s,
            command_jitter_s: truth.command_jitter_s,
            height_counts_down: scenario.world.height_counts_down,
            ..Default::default()
        };
        let mut core = EmulatorCore::new(emulator, rng.random());
        core.faults.byte_error_rate = scenario.faults.serial_byte_error_rate;
        let servo_cal = ServoCalibration::default();
        let servos =
            MockServos::new(servo_cal, servo_cal, params.servo_slew_dps, params.servo_pot_noise_deg, rng.random());
        servos.set_dead_band_deg(truth.servo_dead_band_deg);
        let pixart = MockPixArt::new();
        let devices = Devices { camera: pixart.handle(), pixart, autopilot: Arc::new(Mutex::new(core)), servos };
        let world = World {
            params,
            scenario: scenario.clone(),
            flight_truth: truth,
            carrier,
            quad,
            sensor,
            climb: ClimbSensor::new(seed, &params, &truth, scenario.world.nominal.imu),
            occlusions: Occlusions::new(seed, &params, realistic),
            rng,
            wind_mean_w,
            gust_w: Vector3::zeros(),
            downwash: UnitOu::default(),
            sway: UnitOu::default(),
            wander: 0.0,
            attached: Some((pad, truth.start_yaw_rad)),
            pending: VecDeque::new(),
            next_render_s: 0.0,
            shown_truth: Truth::default(),
            camera_stuck: false,
            pilot,
            contacts: Vec::new(),
            carrier_fast: false,
            now_s: 0.0,
            lifted_at_s: 0.0,
        };
        (world, devices)
    }

    fn realistic(&self) -> bool {
        self.flight_truth.model == WorldModel::Realistic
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

    /// Camera rotation for the servo angles as the feedback reads them: the camera sits on
    /// its horns with the mounting error of this flight.
    fn camera_from_pattern(&self, pan: f64, tilt: f64) -> Matrix3<f64> {
        let t = self.truth();
        let body = crate::estimate::geometry::body_from_pattern(t.yaw_rad, self.quad.roll_rad, self.quad.pitch_rad);
        camera_from_body(pan + self.flight_truth.pan_offset_rad, tilt + self.flight_truth.tilt_offset_rad) * body
    }

    /// Advances the world by one physics step.
    pub fn step(&mut self, devices: &Devices) {
        let dt = PHYSICS_DT_S;
        let now = self.now_s + dt;
        // One lock for the step: the sticks in effect now, the vehicle state after it.
        let mut autopilot = devices.autopilot.lock().unwrap_or_else(|e| e.into_inner());
        let eff = autopilot.effective_sticks(now);
        let sticks =
            Sticks { pitch: eff.pitch, roll: eff.roll, yaw: eff.yaw, thrust: eff.thrust, motors_on: eff.motors_on };
        self.carrier.speed_factor = self.flight_truth.carrier_speed_factor * (1.0 + self.wander);
        self.carrier.step(dt, self.carrier_fast);
        let attitude = self.quad.world_from_body();
        let rotors = self.rotor_ground_effect(&attitude);
        let ge = rotors.iter().sum::<f64>() / 4.0;
        self.quad.disturbance_torque_nm =
            if self.realistic() { self.ground_effect_torque(&rotors) } else { (0.0, 0.0) };
        self.quad.step_actuators(&sticks, dt);
        self.step_air(dt);
        let downwash = self.downwash_force(now);
        if let Some((pad_pos, yaw)) = self.attached {
            // Sitting on the deck: carried along (skids hold it level and against yaw)
            // until the thrust lifts the UAV.
            let lift = self.quad.thrust_n * ge + downwash.z;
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
            self.quad.step_motion(&attitude, ge, wind, downwash, dt);
            self.check_contact(now);
        }
        self.now_s = now;
        self.update_autopilot(&mut autopilot, now);
        drop(autopilot);
        self.update_camera(devices, now);
    }

    fn step_air(&mut self, dt: f64) {
        let n = Normal::new(0.0, 1.0).expect("unit normal");
        if self.realistic() {
            let tau = 3.0;
            self.wander += -self.wander * dt / tau
                + (2.0 * dt / tau).sqrt() * self.flight_truth.carrier_wander * n.sample(&mut self.rng);
        }
        let sigma = self.scenario.world.gust_mps;
        if sigma <= 0.0 {
            return;
        }
        let tau = self.params.gust_tau_s;
        let k = (2.0 * dt / tau).sqrt() * sigma;
        // Horizontal gusts at σ, vertical at half of it (Dryden's low-altitude ratio).
        let share = if self.realistic() { [1.0, 1.0, 0.5] } else { [1.0, 1.0, 0.0] };
        for (i, s) in share.iter().enumerate() {
            self.gust_w[i] += -self.gust_w[i] * dt / tau + s * k * n.sample(&mut self.rng);
        }
    }

    /// Ground-effect ratio of each rotor (front, back, right, left), over the deck or the
    /// floor.
    fn rotor_ground_effect(&self, attitude: &Matrix3<f64>) -> [f64; 4] {
        // From the camera (the body's reference point) down to the skids, up to the rotors.
        let skid_to_rotor = self.params.quad.rotor_height_above_skids_m - self.flight_truth.camera_height_above_skids_m;
        let r = self.params.quad.rotor_radius_m;
        self.quad.rotor_positions_w(attitude, skid_to_rotor).map(|w| {
            let p = self.carrier.world_to_pattern(&w);
            ground_effect_ratio(p.z - self.carrier.surface_z(Vector2::new(p.x, p.y)), r)
        })
    }

    /// Roll and pitch torque when the rotors see different ground effect (some over the
    /// deck, some over its edge): each rotor lifts a quarter of the thrust times its ratio.
    fn ground_effect_torque(&self, ratios: &[f64; 4]) -> (f64, f64) {
        let per_rotor = 0.25 * self.quad.thrust_n;
        let arm = self.params.quad.arm_m;
        // Right side lifting more rolls left (negative roll); front lifting more pitches up.
        let roll = -(ratios[2] - ratios[3]) * per_rotor * arm;
        let pitch = (ratios[0] - ratios[1]) * per_rotor * arm;
        (roll, pitch)
    }

    fn skid_height(&self) -> (f64, bool) {
        let p = self.carrier.world_to_pattern(&self.quad.position_w);
        let (surface, on_deck) = self.carrier.surface(Vector2::new(p.x, p.y));
        (p.z - self.flight_truth.camera_height_above_skids_m - surface, on_deck)
    }

    /// The UAV's own downwash thrown back by the surface, as a force (N), fading out 3
    /// rotor radii above it: white in the ideal world, correlated with lateral parts in
    /// the realistic one.
    fn downwash_force(&mut self, now_s: f64) -> Vector3<f64> {
        let (h, _) = self.skid_height();
        let fade = (1.0 - (h + self.params.quad.rotor_height_above_skids_m) / (3.0 * self.params.quad.rotor_radius_m))
            .clamp(0.0, 1.0);
        if fade <= 0.0 {
            return Vector3::zeros();
        }
        let thrust = self.quad.thrust_n;
        if !self.realistic() {
            let n: f64 = self.rng.sample(StandardNormal);
            return Vector3::new(0.0, 0.0, thrust * self.params.downwash_thrust_noise * fade * n);
        }
        let d = self.downwash.at(now_s, self.params.downwash_tau_s, &mut self.rng);
        let lateral = self.params.downwash_lateral * self.quad.weight_n() * fade;
        Vector3::new(lateral * d.x, lateral * d.y, thrust * self.params.downwash_thrust_noise * fade * d.z)
    }

    /// The skid ends (front/back of the right and left skid) in the pattern frame, with
    /// the height of each above the surface under it and whether that surface is the deck.
    fn skid_ends(&self) -> [(Vector3<f64>, f64, bool); 4] {
        let r = self.quad.world_from_body();
        let (l, w, h) = (
            self.flight_truth.skid_half_length_m,
            self.flight_truth.skid_half_spacing_m,
            self.flight_truth.camera_height_above_skids_m,
        );
        [Vector3::new(l, w, h), Vector3::new(-l, w, h), Vector3::new(l, -w, h), Vector3::new(-l, -w, h)].map(|b| {
            let p = self.carrier.world_to_pattern(&(self.quad.position_w + r * b));
            let (surface, deck) = self.carrier.surface(Vector2::new(p.x, p.y));
            (p, p.z - surface, deck)
        })
    }

    /// The last contact was a crash: on the floor beside the carrier, or tipped over. The
    /// world stops the motors 0.2 s after it.
    pub fn crashed(&self) -> bool {
        self.contacts.last().is_some_and(|c| !c.on_deck || c.tilt_rad > 0.5)
    }

    fn check_contact(&mut self, now: f64) {
        // No skid end reaches below the camera by more than the skid's diagonal: high
        // above the deck (the highest surface) there is nothing to check.
        let t = &self.flight_truth;
        let reach =
            (t.skid_half_length_m.powi(2) + t.skid_half_spacing_m.powi(2) + t.camera_height_above_skids_m.powi(2))
                .sqrt();
        if self.carrier.world_to_pattern(&self.quad.position_w).z - reach
            > -self.carrier.params.pattern_height_above_deck_m
        {
            return;
        }
        let ends = self.skid_ends();
        if ends.iter().all(|e| e.1 > 0.0) {
            return;
        }
        let (h, on_deck) = self.skid_height();
        let p = self.carrier.world_to_pattern(&self.quad.position_w);
        // The deck moves with the carrier; the floor stands still.
        let surface_v = if on_deck { self.carrier.velocity_of(&p) } else { Vector3::zeros() };
        let vz = -(self.quad.velocity_w.z - surface_v.z);
        if vz <= 0.0 {
            // Moving away from the surface (the moment of lift-off): no contact.
            return;
        }
        let lowest = ends.iter().map(|e| e.1).fold(f64::INFINITY, f64::min).min(0.0);
        if vz < RESTING_SPEED_MPS && self.contacts.is_empty() && self.now_s < 1e-9 + self.lifted_at_s + 0.1 {
            // Settling back onto the skids within a hair of lifting off: still resting.
            self.attached = Some((Vector3::new(p.x, p.y, p.z - h), self.truth().yaw_rad));
            return;
        }
        let tilt = self.quad.roll_rad.abs().max(self.quad.pitch_rad.abs());
        let v_h = self.quad.horizontal_speed_rel(surface_v);
        // Sliding on the foam until friction stops it.
        let rel = self.quad.velocity_w - surface_v;
        let rel_pattern = self.carrier.world_to_pattern(&(self.quad.position_w + rel)) - p;
        let slide = if v_h > 1e-9 {
            let d = v_h * v_h / (2.0 * self.params.skid_friction * crate::control::GRAVITY_MPS2);
            Vector2::new(rel_pattern.x, rel_pattern.y).normalize() * d
        } else {
            Vector2::zeros()
        };
        // Falls over when the sideways momentum lifts the centre of mass over a skid.
        let (w, hc) = (self.flight_truth.skid_half_spacing_m, self.flight_truth.camera_height_above_skids_m);
        let tip_speed = (2.0 * crate::control::GRAVITY_MPS2 * ((w * w + hc * hc).sqrt() - hc)).sqrt();
        let tipped_over = tilt > self.params.stand_tilt_deg.to_radians() || v_h > tip_speed;
        let pad = Vector2::new(self.flight_truth.pad_x_m, 0.0);
        let rest_xy = Vector2::new(p.x, p.y) + slide;
        self.contacts.push(Contact {
            t_s: now,
            on_deck,
            skids_on_deck: ends.iter().all(|e| e.2),
            tipped_over,
            offset_m: rest_xy - pad,
            yaw_rad: self.truth().yaw_rad,
            vertical_speed_mps: vz.max(0.0),
            horizontal_speed_mps: v_h,
            tilt_rad: tilt,
        });
        if self.realistic() && vz > self.params.bounce_above_mps && !tipped_over {
            // Bounces off the foam.
            self.quad.position_w.z -= lowest;
            self.quad.velocity_w.z = surface_v.z + vz * self.params.restitution;
            return;
        }
        // Rest on the surface where the skids came to a stop.
        let rest = Vector3::new(rest_xy.x, rest_xy.y, p.z - h);
        if on_deck {
            self.attached = Some((rest, self.truth().yaw_rad));
        } else {
            self.quad.position_w = self.carrier.pattern_to_world(&rest);
            self.quad.velocity_w = Vector3::zeros();
        }
    }

    fn update_autopilot(&mut self, core: &mut EmulatorCore, now: f64) {
        let n = Normal::new(0.0, self.params.imu_noise_deg.to_radians().max(1e-12)).expect("σ > 0");
        let f = &self.scenario.faults;
        if since(f.rc_switch_off_at_s, now) {
            core.serial_switch_on = false;
        }
        core.rc_link_lost = since(f.rc_link_lost_at_s, now);
        if since(f.height_mode_at_s, now) {
            core.mode_switch = ModeSwitch::Height;
        }
        let (roll_bias, pitch_bias) = self.flight_truth.imu_bias_rad;
        core.vehicle.roll_rad = self.quad.roll_rad + roll_bias + n.sample(&mut self.rng);
        core.vehicle.pitch_rad = self.quad.pitch_rad + pitch_bias + n.sample(&mut self.rng);
        core.vehicle.yaw_rad = wrap_angle(self.quad.heading_rad + self.flight_truth.heading_drift_rps * now);
        core.vehicle.battery_v = self.quad.battery_v;
        core.vehicle.height_m = self.quad.position_w.z;
        core.vehicle.climb_mps = self.climb.read(self.quad.velocity_w.z, now);
        if let Some(pilot) = &mut self.pilot {
            core.rc_thrust = pilot.thrust_stick(&self.quad, PHYSICS_DT_S);
        }
        if !core.motors_on() {
            return;
        }
        // A crash on the ground stops the motors (the UAV has tipped over).
        if self.crashed() && now - self.contacts.last().map_or(now, |c| c.t_s) > 0.2 {
            core.force_motors_off();
        }
    }

    /// The LEDs where they are now: this flight's build errors, the mast's sway and the
    /// carrier's vibration.
    fn pattern_leds(&mut self) -> [Vector3<f64>; 4] {
        if !self.realistic() {
            return self.flight_truth.leds_m;
        }
        let n = Normal::new(0.0, self.params.carrier_vibration_deg.to_radians().max(1e-12)).expect("σ > 0");
        let sway = self.sway.at(self.now_s, self.params.pattern_sway_tau_s, &mut self.rng);
        let a = sway * self.params.pattern_sway_deg.to_radians()
            + Vector3::new(n.sample(&mut self.rng), n.sample(&mut self.rng), n.sample(&mut self.rng));
        let r = nalgebra::Rotation3::from_euler_angles(a.x, a.y, a.z);
        self.flight_truth.leds_m.map(|p| r * p)
    }

    fn update_camera(&mut self, devices: &Devices, now: f64) {
        if now + 1e-9 >= self.next_render_s {
            self.next_render_s += SENSOR_UPDATE_S;
            let (pan, tilt) = devices.servos.true_angles(now);
            let r = self.camera_from_pattern(pan, tilt);
            let truth = self.truth();
            // The optical centre sits ahead of the pan/tilt axes.
            let optical_centre = truth.position_m + r.transpose() * self.flight_truth.camera_offset_m;
            let leds = self.pattern_leds();
            self.sensor.hidden_led = self.occlusions.hidden(now);
            let blobs = self.sensor.render(&r, &optical_centre, &leds, &mut self.rng);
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
        let stuck = within(f.camera_stuck_at_s, f.camera_stuck_s, now);
        if stuck != self.camera_stuck {
            self.camera_stuck = stuck;
            devices.camera.set_stuck(stuck);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_disturbance_read_now_and_then_keeps_its_variance_and_correlation() {
        let tau = 0.1;
        // Read every millisecond and every τ: unit variance, and e⁻¹ correlation after τ.
        for every_s in [0.001, tau] {
            let mut ou = UnitOu::default();
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let reads: Vec<f64> = (1..=40_000).map(|i| ou.at(i as f64 * every_s, tau, &mut rng).x).collect();
            let lag = (tau / every_s).round() as usize;
            let var = reads.iter().map(|x| x * x).sum::<f64>() / reads.len() as f64;
            let cov = reads.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (reads.len() - lag) as f64;
            assert!((0.85..1.15).contains(&var), "every {every_s} s: variance {var}");
            let corr = cov / var;
            assert!((corr - (-1f64).exp()).abs() < 0.06, "every {every_s} s: correlation {corr}");
        }
    }

    #[test]
    fn an_led_is_hidden_now_and_then_for_a_moment_only_in_the_realistic_world() {
        let params = WorldParams::default();
        let dt = SENSOR_UPDATE_S;
        let steps = (2000.0 / dt) as usize;
        let mut o = Occlusions::new(7, &params, true);
        let (mut hidden, mut onsets, mut longest, mut run, mut last) = (0, 0, 0usize, 0usize, None);
        for i in 0..steps {
            let h = o.hidden(i as f64 * dt);
            if h.is_some() && h != last {
                onsets += 1;
            }
            run = if h.is_some() { run + 1 } else { 0 };
            longest = longest.max(run);
            hidden += usize::from(h.is_some());
            last = h;
        }
        // 2000 s at 0.05 onsets a second, each 0.05–0.4 s long (mean 0.225 s).
        assert!((70..=130).contains(&onsets), "{onsets} onsets");
        let share = hidden as f64 / steps as f64;
        assert!((0.007..=0.016).contains(&share), "hidden {:.2} % of the time", 100.0 * share);
        assert!(longest as f64 * dt <= params.occlusion_s.1 + dt, "{longest} frames in a row");
        let mut ideal = Occlusions::new(7, &params, false);
        let held = WorldParams { occlusion_rate_per_s: 0.0, ..params };
        let mut nominal = Occlusions::new(7, &held, true);
        assert!((0..steps).all(|i| ideal.hidden(i as f64 * dt).is_none() && nominal.hidden(i as f64 * dt).is_none()));
    }

    #[test]
    fn the_height_rate_is_exact_in_the_ideal_world_and_biased_per_flight_in_the_realistic_one() {
        let params = WorldParams::default();
        let scenario = Scenario::default();
        let mut truth = FlightTruth::nominal(&scenario, &params.nominal, params.quad);
        let mut ideal = ClimbSensor::new(1, &params, &truth, false);
        assert_eq!(ideal.read(0.3, 0.0), 0.3);
        truth.model = WorldModel::Realistic;
        let biases: Vec<f64> = (0..20).map(|seed| ClimbSensor::new(seed, &params, &truth, false).bias_mps).collect();
        assert!(biases.iter().all(|b| b.abs() <= params.climb_bias_mps));
        assert!(biases.windows(2).any(|w| w[0] != w[1]), "drawn per flight");
        assert_eq!(ClimbSensor::new(3, &params, &truth, true).bias_mps, 0.0, "held nominal with the IMU");
        let mut s = ClimbSensor::new(4, &params, &truth, false);
        let n = 20_000;
        let reads: Vec<f64> = (0..n).map(|i| s.read(0.0, i as f64 * CLIMB_UPDATE_S) - s.bias_mps).collect();
        let sd = (reads.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
        assert!((sd - params.climb_noise_mps).abs() < 0.005, "{sd}");
    }
}
