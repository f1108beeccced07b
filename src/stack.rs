//! The flight stack, run once per camera frame: estimator → motion filter → mission →
//! controllers → safety clamp, plus the pan/tilt loop. Pure: the daemon, the simulator
//! and the tests feed it the same inputs.

use irland_hal::asctec::codec::CtrlInput;
use irland_hal::asctec::AutopilotRequest;
use irland_hal::camera::Blob;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::control::pan_tilt::{aim_at_pattern, PanTiltConfig, PanTiltController};
use crate::control::safety::{CommandClamp, SafetyConfig};
use crate::control::{ControlConfig, ControlInput, FlightController};
use crate::estimate::geometry::wrap_angle;
use crate::estimate::height_rate::HeightRateCheck;
use crate::estimate::motion::{
    frame_acceleration, DeadReckoning, MotionFilter, MotionFilterConfig, MotionState, TurnRateFilter,
};
use crate::estimate::noise::NoiseScale;
use crate::estimate::{Estimate, EstimateError, Estimator, EstimatorConfig, Observation};
use crate::invalid::InvalidValue;
use crate::mission::{
    tell_too, AutopilotStatus, Command, Flight, Mission, MissionConfig, MissionInput, Refusal, State, Transition,
};

/// Everything the stack is tuned by.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StackConfig {
    pub estimator: EstimatorConfig,
    pub motion: MotionFilterConfig,
    pub mission: MissionConfig,
    pub control: ControlConfig,
    pub pan_tilt: PanTiltConfig,
    pub safety: SafetyConfig,
}

impl StackConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        self.mission.validate()?;
        self.motion.validate()?;
        self.control.validate()?;
        self.safety.validate()?;
        let e = &self.estimator;
        if !(e.camera.focal_px > 100.0 && e.camera.focal_px.is_finite()) {
            return Err(InvalidValue::new(
                "estimator.camera.focal_px",
                format!("{} is not a plausible focal length", e.camera.focal_px),
            ));
        }
        if e.pixel_sigma_px.is_nan() || e.pixel_sigma_px <= 0.0 {
            return Err(InvalidValue::new("estimator.pixel_sigma_px", "must be positive"));
        }
        if e.max_chi2.is_nan() || e.max_chi2 <= 0.0 {
            return Err(InvalidValue::new("estimator.max_chi2", "must be positive"));
        }
        Ok(())
    }
}

/// One camera frame with what was known when it was taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInput {
    pub t_sample_s: f64,
    pub slots: [Option<Blob>; 4],
    /// Same data as the previous frame (the sensor had not updated).
    pub repeated: bool,
    /// Measured servo angles at the sample time.
    pub pan_rad: f64,
    pub tilt_rad: f64,
    /// IMU roll and pitch, if fresh.
    pub attitude_rad: Option<(f64, f64)>,
    /// IMU heading (inertial, counter-clockwise), if fresh.
    pub imu_heading_rad: Option<f64>,
    /// The autopilot's height rate (up, m/s), if fresh.
    pub climb_mps: Option<f64>,
}

/// The autopilot's state as telemetry reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleInput {
    pub flying: bool,
    pub serial_switch_on: bool,
    pub autopilot: AutopilotStatus,
    /// The link gave up a motor gesture since the last step.
    pub gesture_given_up: bool,
    pub battery_v: Option<f64>,
}

impl VehicleInput {
    /// A vehicle whose autopilot takes serial commands, motors `flying`, battery unknown.
    pub fn ready(flying: bool) -> Self {
        VehicleInput {
            flying,
            serial_switch_on: true,
            autopilot: AutopilotStatus::READY,
            gesture_given_up: false,
            battery_v: None,
        }
    }
}

/// What one step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct StackOutput {
    pub request: AutopilotRequest,
    /// Commanded servo angles (pan, tilt).
    pub pan_tilt_rad: (f64, f64),
    pub state: State,
    pub transition: Option<Transition>,
    pub refused: Option<Refusal>,
    /// The mission's word to the operator that changes no state (a paused descent).
    pub notice: Option<String>,
    pub estimate: Result<Estimate, EstimateError>,
    pub motion: Option<MotionState>,
    pub setpoint: Option<Vector3<f64>>,
    pub yaw_rad: Option<f64>,
}

/// Frames older than this leave the mission without a position.
const STALE_ESTIMATE_S: f64 = 0.08;

#[derive(Debug, Clone)]
pub struct FlightStack {
    cfg: StackConfig,
    estimator: Estimator,
    /// How much noisier than configured the frames are (model error included).
    noise: NoiseScale,
    motion: MotionFilter,
    mission: Mission,
    controller: FlightController,
    pan_tilt: PanTiltController,
    clamp: CommandClamp,
    last_valid: Option<(f64, Estimate)>,
    /// The last fresh frame's result, which a repeated frame reports again.
    last_result: Option<Result<Estimate, EstimateError>>,
    last_command: CtrlInput,
    /// The motion carried on since the last spot was seen, to aim the camera by.
    blind_track: Option<DeadReckoning>,
    turn_rate: TurnRateFilter,
    /// The autopilot's height rate is used for blind holds only once it agrees with the
    /// camera's.
    height_rate: HeightRateCheck,
}

impl FlightStack {
    pub fn new(cfg: StackConfig) -> Self {
        FlightStack {
            estimator: Estimator::new(cfg.estimator),
            noise: NoiseScale::default(),
            motion: MotionFilter::new(cfg.motion),
            mission: Mission::new(cfg.mission),
            controller: FlightController::new(cfg.control),
            pan_tilt: PanTiltController::new(cfg.pan_tilt),
            clamp: CommandClamp::new(cfg.safety),
            last_valid: None,
            last_result: None,
            last_command: CtrlInput::default(),
            blind_track: None,
            turn_rate: TurnRateFilter::default(),
            height_rate: HeightRateCheck::default(),
            cfg,
        }
    }

    pub fn config(&self) -> &StackConfig {
        &self.cfg
    }

    pub fn state(&self) -> State {
        self.mission.state()
    }

    pub fn hover_thrust(&self) -> f64 {
        self.controller.hover_thrust()
    }

    /// Applies new tunables at this safe point (between two steps), to every stage; the
    /// states (integrators, filters, the mission) carry on. Destructured, so that a new
    /// section cannot be forgotten here.
    pub fn set_config(&mut self, cfg: StackConfig) {
        let StackConfig { estimator, motion, mission, control, pan_tilt, safety } = cfg;
        self.estimator = Estimator::new(estimator);
        self.motion.set_config(motion);
        self.mission.set_config(mission);
        self.controller.set_config(control);
        self.pan_tilt.set_config(pan_tilt);
        self.clamp.set_config(safety);
        self.cfg = cfg;
    }

    /// The UAV's own acceleration in the pattern frame: horizontal from the IMU attitude,
    /// vertical from the last thrust command against the hover-thrust estimate (thrust
    /// grows with the square of the command). While the lift-off thrust is searched, the
    /// deck carries what the thrust does not: predicting the vehicle falling through it
    /// dragged the filtered height down and, as the thrust rose, back up, a rise of
    /// centimetres that was taken for the lift-off.
    fn own_accel(&self, attitude: Option<(f64, f64)>) -> Vector3<f64> {
        let (Some((roll, pitch)), Some((_, e))) = (attitude, self.last_valid) else { return Vector3::zeros() };
        let mut a = FlightController::own_acceleration(roll, pitch, e.yaw_rad);
        if self.mission.state().airborne() && self.last_command.thrust > 0 {
            let ratio = self.last_command.thrust as f64 / self.controller.hover_thrust();
            a.z = crate::control::GRAVITY_MPS2 * ((ratio * ratio) * roll.cos() * pitch.cos() - 1.0);
            if self.mission.searching_liftoff_thrust() {
                a.z = a.z.max(0.0);
            }
        }
        a
    }

    /// Where the pattern should appear in the image (as `centroid_offset` gives it) while
    /// no spot is seen in flight. A pattern lost in a turn or a camera stall has moved by
    /// the time frames come again; the servos holding their last angles then look where
    /// it was, and a UAV drifting on level never finds it. So the motion is carried on
    /// from the last filtered state (`DeadReckoning`), the UAV's yaw relative to the
    /// carrier from the IMU heading against the carrier's heading carried on at its turn
    /// rate, and the camera turned towards the pattern's origin.
    fn blind_aim_offset(&mut self, frame: &FrameInput, state: State, now_s: f64) -> Option<(f64, f64)> {
        if !state.airborne() || state == State::Start {
            self.blind_track = None;
            return None;
        }
        let (roll, pitch) = frame.attitude_rad.unwrap_or((0.0, 0.0));
        let yaw = match (frame.imu_heading_rad, self.turn_rate.heading_at(now_s)) {
            (Some(uav), Some(carrier)) => wrap_angle(uav - carrier),
            _ => self.last_valid?.1.yaw_rad,
        };
        // Horizontally only: the height is what a blind hold keeps (on the autopilot's
        // height rate), and a thrust-based vertical guess would walk the tilt away.
        let accel = FlightController::own_acceleration(roll, pitch, yaw);
        let track = match self.blind_track.as_mut() {
            Some(track) => {
                let w = self.turn_rate.rate_rps();
                track.advance(now_s, accel + frame_acceleration(w, 0.0, &track.position_m, &track.velocity_mps));
                track
            }
            None => {
                let mut state = self.motion.predict_to(now_s, accel)?;
                state.velocity_mps.z = 0.0;
                self.blind_track.insert(DeadReckoning::start(now_s, &state))
            }
        };
        let (pan, tilt) = aim_at_pattern(&track.position_m, yaw, roll, pitch);
        Some((frame.pan_rad - pan, tilt - frame.tilt_rad))
    }

    /// One step at `now_s` for a new camera frame.
    pub fn step(
        &mut self,
        frame: &FrameInput,
        vehicle: &VehicleInput,
        command: Option<Command>,
        now_s: f64,
    ) -> StackOutput {
        let predicted = self.motion.predict_to(frame.t_sample_s, Vector3::zeros());
        let tracked = self.last_valid.is_some_and(|(t, _)| frame.t_sample_s - t <= STALE_ESTIMATE_S);
        let obs = Observation {
            pan_rad: frame.pan_rad,
            tilt_rad: frame.tilt_rad,
            attitude_rad: frame.attitude_rad,
            predicted_position_m: predicted.filter(|_| tracked).map(|m| m.position_m),
            ..Observation::from_slots(frame.slots)
        };
        // The deck is under the UAV while it leaves it and while it comes back to it; the
        // tracking position lies beyond the deck's end, over the floor.
        let deck_below =
            matches!(self.mission.state(), State::Start | State::Departure | State::Approach | State::Landing);
        let skid_height_m = predicted.filter(|_| deck_below).map(|m| self.cfg.mission.skid_height_m(m.position_m.z));
        self.motion.set_skid_height(skid_height_m);
        // A repeated frame is the same image again: it has no new pose, and its stale spots
        // with the servo angles of now would give a wrong one.
        let estimate = match self.last_result.filter(|_| frame.repeated) {
            Some(last) => last,
            None => {
                let fresh = self.estimator.estimate_with_noise(&obs, self.noise.factor());
                self.noise.observe_result(&fresh);
                self.last_result = Some(fresh);
                fresh
            }
        };
        let mut accel = self.own_accel(frame.attitude_rad);
        if self.cfg.control.feed_forward {
            if let Some(m) = self.motion.predict_to(frame.t_sample_s, accel) {
                let (w, e) = (self.turn_rate.rate_rps(), self.turn_rate.accel_rps2(now_s));
                accel += frame_acceleration(w, e, &m.position_m, &m.velocity_mps);
            }
        }
        if let Ok(e) = &estimate {
            if !frame.repeated {
                if self.motion.update(frame.t_sample_s, e.position_m, e.position_std_m, accel) {
                    self.last_valid = Some((frame.t_sample_s, *e));
                    // Carrier heading = UAV inertial heading − UAV yaw in the pattern frame,
                    // from four-spot poses only: a three-spot pose's yaw leans on the IMU
                    // prior, and fed to the heading filter it threw the turn rate off by up
                    // to 1 rad/s while an LED was hidden.
                    if let Some(h) = frame.imu_heading_rad.filter(|_| e.spots_used == 4) {
                        self.turn_rate.update(frame.t_sample_s, h - e.yaw_rad, self.noise.factor());
                    }
                    if let (Some(m), Some(climb)) = (self.motion.predict_to(frame.t_sample_s, accel), frame.climb_mps) {
                        self.height_rate.observe(frame.t_sample_s, m.velocity_mps.z, climb);
                    }
                }
            } else if self.last_valid.is_none() || !vehicle.flying {
                // A repeat of a good frame: with the motors off (a parked carrier, a static
                // scene for seconds) it confirms the pattern is still there. In flight a
                // sensor that keeps repeating is suspect, so repeats do not refresh it.
                self.last_valid = Some((frame.t_sample_s, *e));
            }
        }
        let fresh = self.last_valid.filter(|(t, _)| now_s - t <= STALE_ESTIMATE_S);
        let t_cmd = now_s + self.cfg.control.latency_s;
        let motion = if self.cfg.control.feed_forward {
            self.motion.predict_to(t_cmd, accel)
        } else {
            // Paper mode: the raw estimate, differentiated by the PIDs themselves.
            fresh.map(|(_, e)| MotionState {
                position_m: e.position_m,
                velocity_mps: Vector3::zeros(),
                carrier_accel_mps2: Vector3::zeros(),
                position_std_m: e.position_std_m,
            })
        };
        if fresh.is_none() && !self.motion.initialised() {
            self.motion.reset();
        }
        // The filtered position, or the fresh estimate itself while the filter starts.
        let position = fresh.map(|(_, e)| motion.map_or(e.position_m, |m| m.position_m));
        let out = self.mission.step(&MissionInput {
            now_s,
            position_m: position,
            velocity_mps: fresh.and(motion).map(|m| m.velocity_mps),
            flying: vehicle.flying,
            serial_switch_on: vehicle.serial_switch_on,
            autopilot: vehicle.autopilot,
            gesture_given_up: vehicle.gesture_given_up,
            battery_v: vehicle.battery_v,
            command,
        });
        if matches!(out.flight, Flight::Off) {
            self.motion.reset();
            self.turn_rate.reset();
            self.last_valid = fresh;
        }
        let yaw = self.last_valid.map(|(_, e)| e.yaw_rad);
        let skid = position.map(|p| self.cfg.mission.skid_height_m(p.z));
        // In the take-off, once the lift-off was seen (position control): a climb that the
        // deck's ground effect holds a few centimetres up needs the hover estimate to grow.
        let climbing = out.state == State::Start && matches!(out.flight, Flight::Position { .. });
        let adapt = matches!(out.state, State::Departure | State::Tracking | State::Approach)
            || (climbing && skid.is_some_and(|h| h > 0.01));
        let (turn_rate, turn_accel) = if self.cfg.control.feed_forward {
            (self.turn_rate.rate_rps(), self.turn_rate.accel_rps2(now_s))
        } else {
            (0.0, 0.0)
        };
        // Approaching and landing, the UAV is over the deck, in its downwash and ground effect.
        let over_deck = matches!(out.state, State::Approach | State::Landing);
        // Blind in the landing's last centimetres the controller flies the motion filter's
        // prediction, and the deck's cushion under it is the one at the predicted height:
        // left out, the thrust rose by the cushion (3 % at 5 cm) and held the descent back.
        let cushion_skid = skid.or_else(|| motion.map(|m| self.cfg.mission.skid_height_m(m.position_m.z)));
        let raw = self.controller.step(&ControlInput {
            now_s,
            motion,
            yaw_rad: yaw,
            carrier_turn_rate_rps: turn_rate,
            carrier_turn_accel_rps2: turn_accel,
            climb_mps: frame.climb_mps.filter(|_| self.height_rate.trusted()),
            adapt_hover: adapt,
            xy_gain: if over_deck { self.cfg.control.landing_xy_gain } else { 1.0 },
            skid_height_over_deck_m: cushion_skid.filter(|_| over_deck),
            flight: out.flight,
        });
        let request = match out.flight {
            Flight::Off | Flight::Release => {
                self.clamp.reset();
                AutopilotRequest::Release
            }
            Flight::StartMotors => AutopilotRequest::StartMotors,
            Flight::StopMotors => {
                self.clamp.reset();
                AutopilotRequest::StopMotors
            }
            Flight::Position { .. } | Flight::BlindDescent { .. } | Flight::Level { .. } | Flight::Liftoff { .. } => {
                AutopilotRequest::Sticks(self.clamp.apply(raw, now_s))
            }
        };
        if let AutopilotRequest::Sticks(c) = request {
            self.last_command = c;
        }
        // Pan/tilt: centre the spots' centroid, or look where the pattern should be.
        // The track runs from the last fresh pose until the next: spots seen without a
        // pose (one LED, a pose the filter does not take yet) do not restart it from a
        // stale filter state.
        let aim = if fresh.is_some() {
            self.blind_track = None;
            None
        } else {
            self.blind_aim_offset(frame, out.state, now_s)
        };
        let offset = centroid_offset(&frame.slots, &self.cfg.estimator.camera).or(aim);
        let pan_tilt_rad = self.pan_tilt.step(offset, (frame.pan_rad, frame.tilt_rad), now_s);
        let setpoint = match out.flight {
            Flight::Position { setpoint, .. } | Flight::BlindDescent { setpoint, .. } => Some(setpoint),
            _ => None,
        };
        let mut notice = out.notice;
        if let Some(said) = self.controller.take_notice() {
            tell_too(&mut notice, said);
        }
        StackOutput {
            request,
            pan_tilt_rad,
            state: out.state,
            transition: out.transition,
            refused: out.refused,
            notice,
            estimate,
            motion,
            setpoint,
            yaw_rad: yaw,
        }
    }
}

/// Angular offset (right, down) of the visible spots' centroid from the principal point.
/// One spot is enough to turn towards: a pattern half out of view (after a restart, at
/// the edge of the view) is brought back in.
fn centroid_offset(slots: &[Option<Blob>; 4], cam: &crate::estimate::geometry::CameraModel) -> Option<(f64, f64)> {
    let (mut su, mut sv, mut n) = (0.0, 0.0, 0.0);
    for b in slots.iter().flatten() {
        su += b.u_px as f64;
        sv += b.v_px as f64;
        n += 1.0;
    }
    (n >= 1.0).then(|| {
        let m = cam.normalize(su / n, sv / n);
        (m.x.atan(), m.y.atan())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::geometry::{body_from_pattern, camera_from_body, CameraModel, Led};
    use irland_hal::camera::Blob;

    /// The pattern as the camera sees it from `centre` (pattern frame), level, facing it,
    /// tilted to look at the LEDs' middle.
    fn frame_from(centre: Vector3<f64>, t_s: f64, repeated: bool) -> FrameInput {
        let cam = CameraModel::default();
        let tilt = (centre.z - 0.02).atan2(centre.x);
        let r = camera_from_body(0.0, tilt) * body_from_pattern(0.0, 0.0, 0.0);
        let mut slots = [None; 4];
        for (k, led) in Led::ALL.iter().enumerate() {
            let p = cam.project(&(r * (led.position_m() - centre))).unwrap();
            slots[k] = Some(Blob { u_px: p.x.round() as u16, v_px: p.y.round() as u16, size: 3 });
        }
        FrameInput {
            t_sample_s: t_s,
            slots,
            repeated,
            pan_rad: 0.0,
            tilt_rad: tilt,
            attitude_rad: Some((0.0, 0.0)),
            imu_heading_rad: Some(0.0),
            climb_mps: Some(0.0),
        }
    }

    /// A stack that stays in tracking (no automatic approach), the UAV flying at T.
    fn in_the_air_at_the_tracking_position() -> (FlightStack, Vector3<f64>, VehicleInput) {
        let mut cfg = StackConfig::default();
        cfg.mission.auto_approach_s = -1.0;
        (FlightStack::new(cfg), cfg.mission.tracking_position(), VehicleInput::ready(true))
    }

    #[test]
    fn a_static_scene_on_the_deck_keeps_the_pattern_in_view() {
        let cfg = StackConfig::default();
        let mut stack = FlightStack::new(cfg);
        let on_pad = cfg.mission.landing_position();
        let parked = VehicleInput::ready(false);
        let first = stack.step(&frame_from(on_pad, 0.0, false), &parked, None, 0.0);
        assert!(first.estimate.is_ok(), "{:?}", first.estimate);
        // Two seconds of identical bytes: the sensor of a parked carrier.
        for i in 1..500 {
            let t = i as f64 * 0.004;
            stack.step(&frame_from(on_pad, t, true), &parked, None, t);
        }
        let t = 2.0;
        let out = stack.step(&frame_from(on_pad, t, true), &parked, Some(Command::Takeoff), t);
        assert_eq!(out.refused, None, "take-off accepted");
        assert_eq!(out.state, State::Start);
    }

    #[test]
    fn the_carrier_heading_is_taken_from_four_spot_poses_only() {
        let (mut stack, at, flying) = in_the_air_at_the_tracking_position();
        // The carrier turns at 0.5 rad/s; the UAV turns with it, facing the pattern.
        let rate = 0.5;
        let mut t = 0.0;
        for _ in 0..500 {
            let frame = FrameInput { imu_heading_rad: Some(rate * t), ..frame_from(at, t, false) };
            stack.step(&frame, &flying, None, t);
            t += 0.004;
        }
        let steady = stack.turn_rate.rate_rps();
        assert!((steady - rate).abs() < 0.02, "{steady}");
        // An LED hidden for 0.2 s, and the IMU heading 10° off meanwhile: the three-spot
        // poses keep the track, but their headings do not reach the turn rate.
        for _ in 0..50 {
            let mut frame =
                FrameInput { imu_heading_rad: Some(rate * t + 10f64.to_radians()), ..frame_from(at, t, false) };
            frame.slots[2] = None;
            let out = stack.step(&frame, &flying, None, t);
            assert_eq!(out.estimate.map(|e| e.spots_used), Ok(3));
            t += 0.004;
        }
        assert_eq!(stack.turn_rate.rate_rps(), steady);
    }

    /// A stack that takes off by itself, seen once parked on the pad; the vehicle ready
    /// with its motors running.
    fn parked_on_the_pad_to_take_off() -> (FlightStack, Vector3<f64>, VehicleInput) {
        let mut cfg = StackConfig::default();
        cfg.mission.auto_takeoff = true;
        let mut stack = FlightStack::new(cfg);
        let pad = cfg.mission.landing_position();
        stack.step(&frame_from(pad, 0.0, false), &VehicleInput::ready(false), None, 0.0);
        (stack, pad, VehicleInput::ready(true))
    }

    #[test]
    fn a_climb_held_just_off_the_deck_raises_the_hover_thrust() {
        let (mut stack, pad, flying) = parked_on_the_pad_to_take_off();
        let mut t = 0.0;
        while t < 1.0 {
            t += 0.004;
            stack.step(&frame_from(pad, t, false), &flying, None, t);
        }
        // Seen 3 cm up: a lift-off, then the climb; the UAV stays there (ground effect).
        let up = pad + Vector3::new(0.0, 0.0, 0.03);
        let mut at_liftoff = None;
        while t < 3.5 {
            t += 0.004;
            let out = stack.step(&frame_from(up, t, false), &flying, None, t);
            if out.setpoint.is_some() {
                at_liftoff.get_or_insert(stack.hover_thrust());
            }
        }
        assert_eq!(stack.state(), State::Start, "still climbing");
        let (before, after) = (at_liftoff.expect("lift-off seen"), stack.hover_thrust());
        assert!(after > before + 20.0, "hover thrust {before:.0} → {after:.0}");
    }

    #[test]
    fn the_thrust_search_on_the_deck_does_not_move_the_filtered_height() {
        let (mut stack, pad, flying) = parked_on_the_pad_to_take_off();
        // The vehicle sits on the deck while the thrust rises from 65 % of the hover: a
        // filter that believed the thrust would have it sink, then rise as the thrust grew.
        let (mut t, mut worst_m, mut searched) = (0.0, 0.0f64, 0);
        while t < 1.5 {
            t += 0.004;
            let out = stack.step(&frame_from(pad, t, false), &flying, None, t);
            searched += usize::from(matches!(out.request, AutopilotRequest::Sticks(c) if c.thrust > 0));
            if let Some(m) = out.motion {
                worst_m = worst_m.max((m.position_m.z - pad.z).abs());
            }
            assert!(out.setpoint.is_none(), "at {t:.2} s: a lift-off seen on the deck");
        }
        assert!(searched > 100, "the thrust search ran ({searched} steps)");
        assert!(worst_m < 0.005, "filtered height {:.1} cm off the deck", worst_m * 100.0);
    }

    #[test]
    fn a_pattern_lost_in_flight_is_looked_for_where_the_motion_took_it() {
        let (mut stack, at, flying) = in_the_air_at_the_tracking_position();
        // Tracking, the UAV drifting sideways at 0.5 m/s relative to the pattern.
        let v = Vector3::new(0.0, 0.5, 0.0);
        let start = at - v * 0.5;
        let mut t = 0.0;
        for i in 0..125 {
            t = i as f64 * 0.004;
            stack.step(&frame_from(start + v * t, t, false), &flying, None, t);
        }
        assert!(stack.state().airborne());
        let lost_at = start + v * t;
        // Then nothing for a second, level: the drift goes on, and so does the camera.
        let mut pan_rad = 0.0;
        for i in 1..=250 {
            let t = t + i as f64 * 0.004;
            let blind = FrameInput { slots: [None; 4], pan_rad, ..frame_from(start + v * t, t, false) };
            pan_rad = stack.step(&blind, &flying, None, t).pan_tilt_rad.0;
        }
        let (want, _) = aim_at_pattern(&(lost_at + v), 0.0, 0.0, 0.0);
        let (held, _) = aim_at_pattern(&lost_at, 0.0, 0.0, 0.0);
        assert!((want - held).abs() > 0.3, "the drift moves the pattern off the view");
        assert!(
            (pan_rad - want).abs() < 0.1,
            "pan {:.1}° where the pattern is at {:.1}°",
            pan_rad.to_degrees(),
            want.to_degrees()
        );
    }

    #[test]
    fn blind_in_the_landing_the_thrust_still_allows_for_the_decks_cushion() {
        let (mut stack, mut at, flying) = in_the_air_at_the_tracking_position();
        let cfg = StackConfig::default();
        let mut t = 0.0;
        let mut asked = false;
        // The UAV is wherever the mission's setpoint puts it: down to 5 cm over the deck.
        let mut thrust_seen = 0.0;
        while stack.state() != State::Landing || cfg.mission.skid_height_m(at.z) > 0.05 {
            t += 0.004;
            let tracking = stack.state() == State::Tracking;
            let command = (tracking && !asked).then_some(Command::Approach);
            asked |= tracking;
            let out = stack.step(&frame_from(at, t, false), &flying, command, t);
            assert_eq!(out.refused, None);
            at = out.setpoint.unwrap_or(at);
            if let AutopilotRequest::Sticks(c) = out.request {
                thrust_seen = f64::from(c.thrust);
            }
            assert!(t < 30.0, "no landing ({:?})", stack.state());
        }
        // Blind for 0.2 s (below the blind-landing height the descent goes on); the
        // estimate goes stale after 80 ms and the controller flies the prediction. The
        // cushion under it is the predicted height's: without it the thrust would climb
        // by the cushion's 3 % once the last pose goes stale (1.2 % in the first step).
        let cushion = cfg.control.ground_effect.thrust_ratio(0.05);
        assert!(cushion > 1.02, "{cushion}");
        let mut thrust = thrust_seen;
        for _ in 0..50 {
            t += 0.004;
            let blind = FrameInput { slots: [None; 4], ..frame_from(at, t, false) };
            let out = stack.step(&blind, &flying, None, t);
            assert_eq!(out.state, State::Landing);
            let AutopilotRequest::Sticks(c) = out.request else { panic!("{:?}", out.request) };
            let step = f64::from(c.thrust) / thrust - 1.0;
            assert!(step.abs() < 0.3 * (cushion - 1.0), "at {t:.3} s the thrust {thrust} → {}", c.thrust);
            thrust = f64::from(c.thrust);
        }
    }

    #[test]
    fn a_repeated_frame_reports_the_pose_of_its_image() {
        let (mut stack, at, flying) = in_the_air_at_the_tracking_position();
        let fresh = frame_from(at, 0.0, false);
        let first = stack.step(&fresh, &flying, None, 0.0).estimate;
        assert!(first.is_ok(), "{first:?}");
        // The same bytes again while the camera has panned 3° on: the old spots with the
        // new angle would turn the UAV's yaw by as much.
        let moved = FrameInput { t_sample_s: 0.004, pan_rad: fresh.pan_rad + 3f64.to_radians(), ..fresh };
        let repeat = stack.step(&FrameInput { repeated: true, ..moved }, &flying, None, 0.004).estimate;
        assert_eq!(repeat, first);
        let misread = stack.step(&FrameInput { t_sample_s: 0.008, ..moved }, &flying, None, 0.008).estimate;
        let turn_deg = (misread.unwrap().yaw_rad - first.unwrap().yaw_rad).to_degrees().abs();
        assert!(turn_deg > 2.0, "{turn_deg}");
    }

    #[test]
    fn in_flight_a_repeating_sensor_goes_stale() {
        let (mut stack, at, flying) = in_the_air_at_the_tracking_position();
        // Motors running in the air with the pattern in view: the mission takes over.
        let out = stack.step(&frame_from(at, 0.0, false), &flying, None, 0.0);
        assert_eq!(out.state, State::Tracking);
        let mut last = None;
        for i in 1..250 {
            let t = i as f64 * 0.004;
            last = Some(stack.step(&frame_from(at, t, true), &flying, None, t));
        }
        assert_eq!(last.unwrap().state, State::Lost, "one second of repeats is a lost pattern");
    }
}
