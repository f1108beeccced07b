//! The control loop every world drives: the daemon's control task, `irland sim`, the
//! hardware-in-the-loop bench, `irland replay` and the tests. Sans-IO: one call per camera
//! event (or camera time-out) takes what the devices and the ground station reported and
//! returns what to send where. Time is passed in; nothing here reads a clock or does I/O.
//!
//! Everything the loop consumes is in [`LoopInput`], so a recorded run re-flies exactly
//! (`irland replay`): the same inputs through the same loop give the same commands.

use std::collections::VecDeque;

use irland_hal::asctec::{AutopilotRequest, AutopilotTelemetry};
use irland_hal::camera::IrFrame;
use mavlink::dialects::common::MavSeverity;

use crate::groundstation::{FromControl, Snapshot, ToControl};
use crate::mission::{AutopilotStatus, Command, State, Transition};
use crate::record::frames::RawFrame;
use crate::record::FlightRecord;
use crate::stack::{FlightStack, FrameInput, StackConfig, StackOutput, VehicleInput};
use irland_hal::asctec::codec::flight_mode;

/// Telemetry attitude older than this is not used: the IMU frame is polled every 40 ms,
/// so two missed polls make it stale.
pub const ATTITUDE_FRESH_S: f64 = 0.08;
/// A servo error keeps the servos reported unhealthy this long.
const SERVO_ERROR_MEMORY_S: f64 = 1.0;

/// What the camera gave this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraInput {
    Frame(IrFrame),
    /// The read failed (the driver re-initialises on its own).
    Error,
    /// Nothing arrived within the camera time-out.
    Missing,
}

/// The part of the autopilot's telemetry the loop uses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TelemetryInput {
    /// Sample time of the IMU values.
    pub imu_t_s: f64,
    pub attitude_rad: Option<(f64, f64)>,
    /// Inertial heading, counter-clockwise.
    pub heading_rad: Option<f64>,
    /// The autopilot's height rate (up), m/s.
    pub climb_mps: Option<f64>,
    /// Motors running (LL_STATUS `flying` or `motors_on`).
    pub flying: bool,
    /// The RC's serial-control switch as RC_DATA's channel reads it; `None` before the
    /// first RC frame.
    pub serial_switch_on: Option<bool>,
    /// LL_STATUS's flightMode word; `None` before the first status.
    pub flight_mode: Option<u16>,
    /// LL_STATUS's `chksum_error` byte.
    pub chksum_error: Option<u8>,
    pub battery_v: Option<f64>,
    /// Telemetry arrived within the link's time-out.
    pub link_ok: bool,
    /// Motor gesture attempts that failed, and gestures given up (counters: a change is
    /// news).
    pub gesture_attempts_failed: u64,
    pub gestures_failed: u64,
}

impl From<&AutopilotTelemetry> for TelemetryInput {
    fn from(t: &AutopilotTelemetry) -> Self {
        TelemetryInput {
            imu_t_s: t.imu_t_s,
            attitude_rad: t.attitude_rad(),
            heading_rad: t.heading_rad(),
            climb_mps: t.climb_mps(),
            flying: t.flying(),
            serial_switch_on: t.serial_switch_on(),
            flight_mode: t.flight_mode(),
            chksum_error: t.ll_status.map(|s| s.chksum_error),
            battery_v: t.battery_v(),
            link_ok: t.link_ok,
            gesture_attempts_failed: t.gesture_attempts_failed,
            gestures_failed: t.gestures_failed,
        }
    }
}

/// Everything one step consumes.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopInput {
    pub now_s: f64,
    pub camera: CameraInput,
    pub telemetry: TelemetryInput,
    /// Measured servo angles (pan, tilt), the latest the servo driver read.
    pub servo_rad: (f64, f64),
    /// Servo write/read errors so far (a counter: a change means a new error).
    pub servo_errors: u64,
    /// Ground-station requests, applied before the step.
    pub requests: Vec<ToControl>,
}

/// The loop's settings beyond the flight stack (config section `[daemon]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig {
    pub exit_after_landing: bool,
    /// 0: never.
    pub max_run_s: f64,
    /// No frame for this long: the camera counts as unhealthy.
    pub camera_stale_s: f64,
    /// Read LL_STATUS's flightMode word (attitude mode, serial active, emergency, the
    /// switch bit); off for a firmware whose word does not follow the SDK's bits.
    pub use_flight_mode: bool,
    /// Flip the sign of the IMU's roll, pitch, heading (the firmware's convention).
    pub imu_signs: ImuSigns,
}

/// Which IMU angles arrive with the opposite sign to irland's convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImuSigns {
    pub invert_roll: bool,
    pub invert_pitch: bool,
    pub invert_yaw: bool,
}

impl ImuSigns {
    /// The telemetry's angles in irland's convention.
    fn apply(&self, t: &mut TelemetryInput) {
        let flip = |inv: bool, v: f64| if inv { -v } else { v };
        t.attitude_rad = t.attitude_rad.map(|(r, p)| (flip(self.invert_roll, r), flip(self.invert_pitch, p)));
        t.heading_rad = t.heading_rad.map(|h| flip(self.invert_yaw, h));
    }
}

impl LoopConfig {
    /// The loop settings of a whole config.
    pub fn of(cfg: &crate::config::Config) -> Self {
        let d = &cfg.daemon;
        LoopConfig {
            exit_after_landing: d.exit_after_landing,
            max_run_s: d.max_run_s,
            camera_stale_s: d.camera_stale_ms as f64 / 1000.0,
            use_flight_mode: cfg.autopilot.use_flight_mode,
            imu_signs: ImuSigns {
                invert_roll: cfg.autopilot.invert_imu_roll,
                invert_pitch: cfg.autopilot.invert_imu_pitch,
                invert_yaw: cfg.autopilot.invert_imu_yaw,
            },
        }
    }
}

/// Why the loop ends the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopExit {
    /// Landed with motors off (`daemon.exit_after_landing`).
    Landed,
    /// `daemon.max_run_s` passed.
    Timeout,
}

/// What one step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopOutput {
    /// For the autopilot link.
    pub request: AutopilotRequest,
    /// Commanded servo angles (pan, tilt).
    pub pan_tilt_rad: (f64, f64),
    /// What the flight stack was given (mount angles and attitude as used).
    pub frame: FrameInput,
    pub stack: StackOutput,
    /// The latest state for the ground station's telemetry.
    pub snapshot: Snapshot,
    /// Command results and texts for the ground station.
    pub to_gcs: Vec<FromControl>,
    /// The step as the flight recorder writes it.
    pub record: FlightRecord,
    /// The new camera frame of this step, for `frames.csv` (repeats are not written).
    pub raw_frame: Option<RawFrame>,
    pub exit: Option<LoopExit>,
}

/// Device health for the ground station: camera frames arriving, servo writes and reads
/// succeeding within the stale window.
#[derive(Debug, Default)]
struct Health {
    camera_ok: bool,
    servos_ok: bool,
    last_frame_s: Option<f64>,
    servo_errors: u64,
    last_servo_error_s: Option<f64>,
}

impl Health {
    fn update(&mut self, now_s: f64, frame: bool, servo_errors: u64, stale_s: f64) {
        if frame {
            self.last_frame_s = Some(now_s);
        }
        if servo_errors != self.servo_errors {
            self.servo_errors = servo_errors;
            self.last_servo_error_s = Some(now_s);
        }
        self.camera_ok = self.last_frame_s.is_some_and(|t| now_s - t <= stale_s);
        self.servos_ok = !self.last_servo_error_s.is_some_and(|t| now_s - t <= SERVO_ERROR_MEMORY_S);
    }
}

/// `STATUSTEXT` severity of a state change.
fn severity_of(t: &Transition) -> MavSeverity {
    if t.alarm {
        return MavSeverity::MAV_SEVERITY_CRITICAL;
    }
    match t.to {
        State::Lost | State::Manual => MavSeverity::MAV_SEVERITY_WARNING,
        _ => MavSeverity::MAV_SEVERITY_INFO,
    }
}

/// The control loop: the flight stack plus what surrounds a step in every world — the
/// attitude-freshness rule, the command queue, device health, the ground-station
/// messages, the record row and the exit decision.
#[derive(Debug)]
pub struct ControlLoop {
    stack: FlightStack,
    cfg: LoopConfig,
    /// Ground-station commands, one taken per step.
    commands: VecDeque<(u64, Command)>,
    health: Health,
    transitions: Vec<Transition>,
    landing_started_s: Option<f64>,
    camera_errors: u64,
    autopilot: AutopilotWatch,
    /// Texts for the ground station at the next step.
    announcements: Vec<String>,
}

/// What the loop remembers of the autopilot's reports, to tell news from repeats.
#[derive(Debug, Default)]
struct AutopilotWatch {
    gesture_attempts_failed: u64,
    gestures_failed: u64,
    chksum_error: Option<u8>,
    /// `LL_STATUS.chksum_error` increments seen.
    chksum_errors: u64,
    last_chksum_report_s: Option<f64>,
    switch_disagreement: bool,
    status: AutopilotStatus,
}

/// Reports about the autopilot are repeated at most this often.
const AUTOPILOT_REPORT_EVERY_S: f64 = 5.0;

impl AutopilotWatch {
    /// Reads this step's telemetry: the serial switch (both sources must say on), the
    /// status word, and the news for the ground station.
    fn update(
        &mut self,
        tel: &TelemetryInput,
        use_flight_mode: bool,
        now_s: f64,
        to_gcs: &mut Vec<FromControl>,
    ) -> Option<bool> {
        let mut say = |severity, text: String| {
            tracing::warn!("{text}");
            to_gcs.push(FromControl::Text { severity, text });
        };
        let mode = tel.flight_mode.filter(|_| use_flight_mode);
        let status = mode.map_or(
            if use_flight_mode { AutopilotStatus::default() } else { AutopilotStatus::READY },
            AutopilotStatus::from_flight_mode,
        );
        if status.emergency && !self.status.emergency {
            say(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "autopilot: emergency mode (RC link lost), serial interface off".into(),
            );
        }
        if status.known && !status.attitude_mode && (self.status.attitude_mode || !self.status.known) {
            say(MavSeverity::MAV_SEVERITY_WARNING, "autopilot: not in attitude mode (flight-mode switch)".into());
        }
        self.status = status;
        let bit = mode.map(|m| m & flight_mode::SERIAL_ENABLED != 0);
        let switch = match (tel.serial_switch_on, bit) {
            (Some(rc), Some(bit)) => {
                let disagree = rc != bit;
                if disagree && !self.switch_disagreement {
                    let on = |b: bool| if b { "on" } else { "off" };
                    say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        format!(
                            "serial switch: RC channel 5 reads {}, LL_STATUS reads {}: taken as off",
                            on(rc),
                            on(bit)
                        ),
                    );
                }
                self.switch_disagreement = disagree;
                Some(rc && bit)
            }
            (rc, bit) => rc.or(bit),
        };
        if tel.gesture_attempts_failed > self.gesture_attempts_failed {
            say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "motor gesture attempt failed: LL_STATUS unchanged, retrying".into(),
            );
        }
        self.gesture_attempts_failed = tel.gesture_attempts_failed;
        if let Some(c) = tel.chksum_error {
            if let Some(old) = self.chksum_error.filter(|&old| old != c) {
                self.chksum_errors += u64::from(c.wrapping_sub(old));
                if self.last_chksum_report_s.is_none_or(|t| now_s - t >= AUTOPILOT_REPORT_EVERY_S) {
                    self.last_chksum_report_s = Some(now_s);
                    let n = self.chksum_errors;
                    say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        format!("autopilot: {n} commands with a bad checksum so far"),
                    );
                }
            }
            self.chksum_error = Some(c);
        }
        switch
    }

    /// A gesture was given up since the last step.
    fn gesture_given_up(&mut self, tel: &TelemetryInput) -> bool {
        let news = tel.gestures_failed > self.gestures_failed;
        self.gestures_failed = tel.gestures_failed;
        news
    }
}

impl ControlLoop {
    pub fn new(stack: StackConfig, cfg: LoopConfig) -> Self {
        ControlLoop {
            stack: FlightStack::new(stack),
            cfg,
            commands: VecDeque::new(),
            health: Health::default(),
            transitions: Vec::new(),
            landing_started_s: None,
            camera_errors: 0,
            autopilot: AutopilotWatch::default(),
            announcements: Vec::new(),
        }
    }

    pub fn stack(&self) -> &FlightStack {
        &self.stack
    }

    pub fn state(&self) -> State {
        self.stack.state()
    }

    /// Every state change so far.
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// Tells the ground station (and the log) `text` at the next step, as a warning.
    pub fn announce(&mut self, text: impl Into<String>) {
        self.announcements.push(text.into());
    }

    /// When the last landing started.
    pub fn landing_started_s(&self) -> Option<f64> {
        self.landing_started_s
    }

    /// One step at `input.now_s`.
    pub fn step(&mut self, input: LoopInput) -> LoopOutput {
        let now = input.now_s;
        let frame = match input.camera {
            CameraInput::Frame(f) => Some(f),
            CameraInput::Error => {
                self.camera_errors += 1;
                if self.camera_errors % 250 == 1 {
                    tracing::warn!(count = self.camera_errors, "camera read failed");
                }
                None
            }
            CameraInput::Missing => None,
        };
        let mut tel = input.telemetry;
        self.cfg.imu_signs.apply(&mut tel);
        let fresh = now - tel.imu_t_s <= ATTITUDE_FRESH_S;
        let (servo_pan, servo_tilt) = input.servo_rad;
        let mount = frame.and_then(|f| f.mount_rad);
        let frame_input = FrameInput {
            t_sample_s: frame.map_or(now, |f| f.t_sample_s),
            slots: frame.map_or([None; 4], |f| f.slots),
            repeated: frame.is_some_and(|f| f.repeated),
            pan_rad: mount.map_or(servo_pan, |m| m.0),
            tilt_rad: mount.map_or(servo_tilt, |m| m.1),
            attitude_rad: tel.attitude_rad.filter(|_| fresh),
            imu_heading_rad: tel.heading_rad.filter(|_| fresh),
            climb_mps: tel.climb_mps.filter(|_| fresh),
        };
        let mut to_gcs: Vec<FromControl> = self
            .announcements
            .drain(..)
            .map(|text| FromControl::Text { severity: MavSeverity::MAV_SEVERITY_WARNING, text })
            .collect();
        let switch = self.autopilot.update(&tel, self.cfg.use_flight_mode, now, &mut to_gcs);
        let vehicle = VehicleInput {
            flying: tel.flying,
            serial_switch_on: switch.unwrap_or(false),
            autopilot: self.autopilot.status,
            gesture_given_up: self.autopilot.gesture_given_up(&tel),
            battery_v: tel.battery_v,
        };

        // Safe point: between two steps, requests from the ground station take effect.
        let mut notes = Vec::new();
        for req in input.requests {
            match req {
                ToControl::Command { id, command } => self.commands.push_back((id, command)),
                ToControl::Tunables { stack, note, .. } => {
                    self.stack.set_config(*stack);
                    tracing::info!("{note}");
                    notes.push(note);
                }
            }
        }
        let command = self.commands.pop_front();
        let out = self.stack.step(&frame_input, &vehicle, command.map(|c| c.1), now);
        self.health.update(now, frame.is_some(), input.servo_errors, self.cfg.camera_stale_s);

        if let Some((id, cmd)) = command {
            to_gcs.push(FromControl::CommandResult { id, refusal: out.refused.filter(|r| r.command == cmd) });
        }
        if let Some(t) = &out.transition {
            to_gcs.push(FromControl::Text { severity: severity_of(t), text: format!("state: {}: {}", t.to, t.reason) });
            tracing::info!(from = %t.from, to = %t.to, reason = %t.reason, "state: {}", t.to);
            if t.to == State::Landing {
                self.landing_started_s = Some(now);
            }
            self.transitions.push(t.clone());
        }
        if let Some(text) = &out.notice {
            to_gcs.push(FromControl::Text { severity: MavSeverity::MAV_SEVERITY_NOTICE, text: text.clone() });
            tracing::info!("{text}");
        }
        // The record's event column: the state change first, then the notice, then notes.
        let state_change = out.transition.as_ref().map(|t| format!("state: {} ({})", t.to, t.reason));
        let event = state_change.into_iter().chain(out.notice.clone()).chain(notes).collect::<Vec<_>>().join("; ");
        let snapshot = Snapshot {
            t_s: now,
            state: out.state,
            flying: tel.flying,
            attitude_rad: frame_input.attitude_rad,
            heading_rad: frame_input.imu_heading_rad,
            position_m: out.motion.map(|m| m.position_m).or(out.estimate.as_ref().ok().map(|e| e.position_m)),
            velocity_mps: out.motion.map(|m| m.velocity_mps),
            yaw_rad: out.yaw_rad,
            confidence: out.estimate.as_ref().ok().map(|e| e.confidence),
            setpoint_m: out.setpoint,
            pad_m: self.stack.config().mission.landing_position(),
            battery_v: tel.battery_v,
            camera_ok: self.health.camera_ok,
            servos_ok: self.health.servos_ok,
            autopilot_ok: tel.link_ok,
        };
        let raw_frame = frame.is_some_and(|f| !f.repeated).then_some(RawFrame {
            t_s: frame_input.t_sample_s,
            slots: frame_input.slots,
            pan_rad: frame_input.pan_rad,
            tilt_rad: frame_input.tilt_rad,
            attitude_rad: frame_input.attitude_rad,
        });
        let est = out.estimate.as_ref().ok();
        let mut record = FlightRecord {
            state: out.state,
            frame_t_s: frame_input.t_sample_s,
            spots: frame_input.slots.iter().flatten().count(),
            est_valid: est.is_some() as u8,
            x_m: est.map(|e| e.position_m.x),
            y_m: est.map(|e| e.position_m.y),
            z_m: est.map(|e| e.position_m.z),
            yaw_rad: est.map(|e| e.yaw_rad),
            confidence: est.map(|e| e.confidence),
            set_x_m: out.setpoint.map(|s| s.x),
            set_y_m: out.setpoint.map(|s| s.y),
            set_z_m: out.setpoint.map(|s| s.z),
            // The mount angles the stack used (the bench's, in udp mode).
            pan_rad: frame_input.pan_rad,
            tilt_rad: frame_input.tilt_rad,
            roll_rad: frame_input.attitude_rad.map(|a| a.0),
            pitch_rad: frame_input.attitude_rad.map(|a| a.1),
            battery_v: tel.battery_v,
            flying: tel.flying as u8,
            event,
            ..FlightRecord::blank(now)
        };
        record.set_request(out.request);
        let exit = if self.cfg.exit_after_landing && out.state == State::Landed && !tel.flying {
            Some(LoopExit::Landed)
        } else if self.cfg.max_run_s > 0.0 && now > self.cfg.max_run_s {
            Some(LoopExit::Timeout)
        } else {
            None
        };
        LoopOutput {
            request: out.request,
            pan_tilt_rad: out.pan_tilt_rad,
            frame: frame_input,
            stack: out,
            snapshot,
            to_gcs,
            record,
            raw_frame,
            exit,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use irland_hal::camera::Blob;

    fn input(now_s: f64) -> LoopInput {
        LoopInput {
            now_s,
            camera: CameraInput::Missing,
            telemetry: TelemetryInput {
                imu_t_s: now_s - 0.01,
                attitude_rad: Some((0.01, -0.02)),
                heading_rad: Some(0.3),
                link_ok: true,
                serial_switch_on: Some(true),
                ..TelemetryInput::default()
            },
            servo_rad: (0.1, 0.2),
            servo_errors: 0,
            requests: Vec::new(),
        }
    }

    #[test]
    fn a_loop_started_with_the_motors_running_never_stops_them_and_says_who_has_the_vehicle() {
        let mut l = ControlLoop::new(StackConfig::default(), LoopConfig::of(&crate::config::Config::default()));
        l.announce("restarted in flight");
        let mut texts = Vec::new();
        for i in 0..1250 {
            let mut inp = input(i as f64 * 0.004);
            inp.telemetry.flying = true;
            inp.telemetry.flight_mode = Some(0x61);
            let out = l.step(inp);
            assert_ne!(out.request, AutopilotRequest::StopMotors, "step {i}");
            texts.extend(out.to_gcs.into_iter().filter_map(|m| match m {
                FromControl::Text { severity, text } => Some((severity, text)),
                _ => None,
            }));
        }
        assert_eq!(l.state(), State::Manual);
        assert_eq!(texts[0].1, "restarted in flight");
        let released = texts.iter().find(|(_, t)| t.contains("released to the RC pilot")).expect("announced");
        assert_eq!(released.0, MavSeverity::MAV_SEVERITY_CRITICAL);
    }

    #[test]
    fn switch_sources_that_disagree_read_as_off_and_are_reported_once() {
        let mut l = ControlLoop::new(StackConfig::default(), LoopConfig::of(&crate::config::Config::default()));
        let mut reports = 0;
        for i in 0..10 {
            let mut inp = input(i as f64 * 0.004);
            inp.telemetry.flight_mode = Some(0x41); // the switch bit clear, RC channel on
            let out = l.step(inp);
            reports += out
                .to_gcs
                .iter()
                .filter(|m| matches!(m, FromControl::Text { text, .. } if text.contains("taken as off")))
                .count();
            let mut take_off = input(i as f64 * 0.004 + 0.002);
            take_off.telemetry.flight_mode = Some(0x41);
            take_off.requests.push(ToControl::Command { id: i, command: Command::Takeoff });
            let out = l.step(take_off);
            assert!(
                matches!(out.to_gcs.last(), Some(FromControl::CommandResult { refusal: Some(r), .. }) if r.reason == "serial switch on the RC is off")
            );
        }
        assert_eq!(reports, 1);
    }

    #[test]
    fn autopilot_checksum_errors_are_counted_and_reported_at_most_every_five_seconds() {
        let mut l = ControlLoop::new(StackConfig::default(), LoopConfig::of(&crate::config::Config::default()));
        let mut texts = Vec::new();
        for i in 0..2500u32 {
            let mut inp = input(i as f64 * 0.004);
            inp.telemetry.flight_mode = Some(0x61);
            inp.telemetry.chksum_error = Some((i / 100) as u8); // one more every 0.4 s
            texts.extend(l.step(inp).to_gcs.into_iter().filter_map(|m| match m {
                FromControl::Text { text, .. } if text.contains("bad checksum") => Some(text),
                _ => None,
            }));
        }
        assert_eq!(
            texts,
            ["autopilot: 1 commands with a bad checksum so far", "autopilot: 14 commands with a bad checksum so far"]
        );
    }

    #[test]
    fn imu_sign_flags_flip_the_angles_the_stack_sees() {
        let mut cfg = crate::config::Config::default();
        cfg.autopilot.invert_imu_pitch = true;
        cfg.autopilot.invert_imu_yaw = true;
        let mut l = ControlLoop::new(StackConfig::default(), LoopConfig::of(&cfg));
        let out = l.step(input(1.0));
        assert_eq!((out.frame.attitude_rad, out.frame.imu_heading_rad), (Some((0.01, 0.02)), Some(-0.3)));
        assert_eq!(out.record.pitch_rad, Some(0.02), "the record shows what the stack used");
    }

    #[test]
    fn stale_attitude_is_not_used() {
        let mut l = ControlLoop::new(StackConfig::default(), LoopConfig::of(&crate::config::Config::default()));
        let out = l.step(input(1.0));
        assert_eq!(out.frame.attitude_rad, Some((0.01, -0.02)));
        let mut old = input(2.0);
        old.telemetry.imu_t_s = 2.0 - ATTITUDE_FRESH_S - 0.001;
        let out = l.step(old);
        assert_eq!((out.frame.attitude_rad, out.frame.imu_heading_rad), (None, None));
    }

    #[test]
    fn mount_angles_of_the_frame_win_over_the_servo_feedback_and_are_recorded() {
        let mut l = ControlLoop::new(StackConfig::default(), LoopConfig::of(&crate::config::Config::default()));
        let blob = Some(Blob { u_px: 500, v_px: 400, size: 3 });
        let mut inp = input(1.0);
        inp.camera = CameraInput::Frame(IrFrame {
            t_sample_s: 0.999,
            slots: [blob, None, None, None],
            repeated: false,
            mount_rad: Some((0.5, 0.6)),
        });
        let out = l.step(inp);
        assert_eq!((out.frame.pan_rad, out.frame.tilt_rad), (0.5, 0.6));
        assert_eq!((out.record.pan_rad, out.record.tilt_rad), (0.5, 0.6));
        assert_eq!(out.raw_frame.map(|f| f.t_s), Some(0.999));
        let out = l.step(input(1.004));
        assert_eq!((out.frame.pan_rad, out.frame.tilt_rad), (0.1, 0.2));
    }

    #[test]
    fn commands_are_answered_and_the_exit_follows_the_config() {
        let cfg = LoopConfig {
            exit_after_landing: false,
            max_run_s: 5.0,
            camera_stale_s: 0.04,
            use_flight_mode: true,
            imu_signs: ImuSigns::default(),
        };
        let mut l = ControlLoop::new(StackConfig::default(), cfg);
        let mut inp = input(1.0);
        inp.requests.push(ToControl::Command { id: 7, command: Command::Takeoff });
        let out = l.step(inp);
        // No pattern in view: the take-off is refused for now, and the refusal goes back.
        assert!(matches!(
            out.to_gcs.as_slice(),
            [FromControl::CommandResult { id: 7, refusal: Some(r) }] if r.retry_later
        ));
        assert!(!out.snapshot.camera_ok);
        assert_eq!(out.exit, None);
        assert_eq!(l.step(input(5.1)).exit, Some(LoopExit::Timeout));
    }
}
