//! One simulated flight in simulated time: the world, the HAL's emulated devices with
//! their real drivers and codecs (set up from the same config sections as the daemon's),
//! and the control loop, stepped deterministically without a runtime.

use bytes::BytesMut;
use irland_hal::asctec::codec::{encode_ctrl_input, encode_poll, VehicleDecoder};
use irland_hal::asctec::link::{apply, CommandPacer, CommandScheduler, LinkConfig};
use irland_hal::asctec::{AutopilotRequest, AutopilotTelemetry};
use irland_hal::camera::IrCamera;
use nalgebra::Vector3;
use serde::Serialize;

use super::metrics::{PhaseAccs, PhaseTilts};
use super::scenario::{within, Scenario};
use super::world::{Contact, World, WorldParams, PHYSICS_DT_S};
use crate::config::Config;
use crate::control::safety::STICK_PER_DEG;
use crate::control_loop::{CameraInput, ControlLoop, LoopConfig, LoopInput, TelemetryInput};
use crate::daemon::devices;
use crate::estimate::geometry::wrap_angle;
use crate::groundstation::ToControl;
use crate::mission::{State, Transition};

/// The IMU_CALCDATA frame needs ~18 ms on the wire at 57600 baud.
const TELEMETRY_DELAY_S: f64 = 0.02;
/// Motors still running this long after the skids came to the deck count as left running
/// (a landing stops them within about a second).
const LEFT_RUNNING_AFTER_S: f64 = 5.0;

#[derive(Debug, Clone, PartialEq)]
pub struct FlightOptions {
    pub max_time_s: f64,
    /// Keep a log row per control step.
    pub record: bool,
    /// Ground-station requests handed to the loop at the first step at or after their
    /// time, as the daemon's link would hand them over.
    pub requests: Vec<(f64, ToControl)>,
    /// The take-off waits for a command (in `requests`) instead of starting by itself.
    pub commanded_takeoff: bool,
    /// The world's physical description (its nominal build and sensor models); the
    /// flight's truth is drawn from it and the scenario.
    pub world: WorldParams,
}

impl Default for FlightOptions {
    fn default() -> Self {
        FlightOptions {
            max_time_s: 120.0,
            record: false,
            requests: Vec::new(),
            commanded_takeoff: false,
            world: WorldParams::default(),
        }
    }
}

/// One control step as logged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LogRow {
    pub t_s: f64,
    pub state: &'static str,
    pub true_x_m: f64,
    pub true_y_m: f64,
    pub true_z_m: f64,
    pub true_yaw_rad: f64,
    pub est_x_m: f64,
    pub est_y_m: f64,
    pub est_z_m: f64,
    pub est_yaw_rad: f64,
    /// Spots the pose was made from (0 without one), and its 1σ in y.
    pub est_spots: usize,
    pub est_std_y_m: f64,
    /// The motion filter's state that the controller flew on (NaN without one).
    pub filt_x_m: f64,
    pub filt_y_m: f64,
    pub filt_z_m: f64,
    pub filt_vx_mps: f64,
    pub filt_vy_mps: f64,
    pub filt_vz_mps: f64,
    pub set_x_m: f64,
    pub set_y_m: f64,
    pub set_z_m: f64,
    pub pitch: i16,
    pub roll: i16,
    pub yaw: i16,
    pub thrust: i16,
    pub pan_rad: f64,
    pub tilt_rad: f64,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlightResult {
    pub seed: u64,
    pub success: bool,
    /// Phase and reason of a failure.
    pub failure: Option<(String, String)>,
    pub control: PhaseAccs,
    /// Estimate − desired, as the paper's tables measure the control error.
    pub control_as_estimated: PhaseAccs,
    /// The stack's commanded pitch and roll.
    pub commanded_tilt: PhaseTilts,
    pub estimation: PhaseAccs,
    pub touchdown: Option<Contact>,
    /// Every time the skids met a surface.
    pub contacts: Vec<Contact>,
    pub sim_time_s: f64,
    pub transitions: Vec<Transition>,
    pub log: Vec<LogRow>,
    /// The last stick command the autopilot received.
    pub final_command: Option<irland_hal::asctec::codec::CtrlInput>,
    /// What the judge of the no-drop rule saw.
    pub safety: SafetyAudit,
    /// Times the daemon was started again in flight (`faults.restart_at_s`).
    pub restarts: u32,
    /// Ground-station commands the loop refused: when, and why.
    pub refusals: Vec<(f64, &'static str)>,
    /// The mission's notices (a paused descent): when, and what.
    pub notices: Vec<(f64, String)>,
}

/// The no-drop rule judged from the world's side (`docs/safety.md`): the motors stop and
/// the thrust is cut only with the skids on a surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct SafetyAudit {
    /// The motors stopped while the skids were clear of every surface (not by the world's
    /// crash model after a crash).
    pub motor_stops_in_air: u32,
    /// Physics steps in the air with a serial thrust below half of what hovers.
    pub thrust_cut_steps_in_air: u32,
    /// The flight ended with the motors running on the deck for more than 5 s and no one
    /// told (the state is not manual).
    pub motors_left_running_on_deck: bool,
}

impl SafetyAudit {
    /// Nothing dropped the vehicle and nothing was left running unannounced.
    pub fn clean(&self) -> bool {
        self.motor_stops_in_air == 0 && self.thrust_cut_steps_in_air == 0 && !self.motors_left_running_on_deck
    }
}

/// Skids this far clear of every surface count as airborne for the audit.
const AIRBORNE_MARGIN_M: f64 = 0.05;

/// One physics step of the audit.
fn audit(world: &World, devices: &super::world::Devices, motors_were_on: &mut bool, audit: &mut SafetyAudit) {
    let mut core = devices.autopilot.lock().unwrap_or_else(|e| e.into_inner());
    let sticks = core.effective_sticks(world.now_s);
    let airborne = world.airborne(AIRBORNE_MARGIN_M);
    // A stop after a crash is the world's (its crash model), not the stack's.
    if airborne && *motors_were_on && !sticks.motors_on && !world.crashed() {
        audit.motor_stops_in_air += 1;
    }
    if airborne && sticks.motors_on && sticks.serial_thrust && (sticks.thrust as f64) < 0.5 * world.quad.hover_stick() {
        audit.thrust_cut_steps_in_air += 1;
    }
    *motors_were_on = sticks.motors_on;
}

fn phase_index(s: State) -> Option<usize> {
    match s {
        State::Departure => Some(0),
        State::Tracking => Some(1),
        State::Approach => Some(2),
        State::Landing => Some(3),
        _ => None,
    }
}

/// The autopilot link as the link task runs it (commands from fresh frames at once,
/// keep-alives and polls on the tick), with the emulator's replies delayed by their time
/// on the wire.
#[derive(Default)]
struct LinkModel {
    scheduler: CommandScheduler,
    pacer: CommandPacer,
    request: (AutopilotRequest, f64),
    cmd_tick: u32,
    rx_queue: std::collections::VecDeque<(f64, BytesMut)>,
}

impl LinkModel {
    fn request(&mut self, request: AutopilotRequest, now_s: f64, sample_s: Option<f64>) {
        self.request = (request, now_s);
        self.pacer.requested(sample_s);
    }

    /// Sends what is due at `now_s`; `tick` is a keep-alive and poll tick.
    fn service(
        &mut self,
        now_s: f64,
        tick: bool,
        telemetry: &mut AutopilotTelemetry,
        devices: &super::world::Devices,
        link: &LinkConfig,
    ) {
        let fresh_due = self.pacer.due_s(link).is_some_and(|t| t <= now_s);
        let send = fresh_due || (tick && self.pacer.keepalive_due(now_s, link));
        let mask = if tick { link.poll_mask(self.cmd_tick) } else { 0 };
        if tick {
            self.cmd_tick += 1;
        }
        telemetry.link_ok = now_s - telemetry.last_rx_s <= link.telemetry_timeout_s;
        if !send && mask == 0 {
            return;
        }
        let mut core = devices.autopilot.lock().unwrap_or_else(|e| e.into_inner());
        let mut out = BytesMut::new();
        if send {
            let (req, t) = self.request;
            let cmd = self.scheduler.next(req, now_s - t, telemetry.motors_running(), link, now_s);
            out.extend_from_slice(&core.receive(&encode_ctrl_input(&cmd), now_s));
            self.pacer.sent(now_s, link);
            telemetry.gesture_attempts_failed = self.scheduler.gesture_attempts_failed;
            telemetry.gestures_failed = self.scheduler.gestures_failed;
        }
        if mask != 0 {
            out.extend_from_slice(&core.receive(&encode_poll(mask), now_s));
        }
        if !out.is_empty() {
            self.rx_queue.push_back((now_s + TELEMETRY_DELAY_S, out));
        }
    }
}

/// Flies one mission and judges it. The stack and the devices are set up from `cfg`
/// as the daemon would set them up; the take-off starts automatically unless
/// `opts.commanded_takeoff`.
pub fn run_flight(scenario: &Scenario, cfg: &Config, seed: u64, opts: FlightOptions) -> FlightResult {
    let mut cfg = cfg.clone();
    cfg.mission.auto_takeoff = !opts.commanded_takeoff;
    // The simulated servos are read through the world's potentiometers, never a real ADC.
    if cfg.servos.feedback == crate::config::FeedbackBackend::Ads1115 {
        cfg.servos.feedback = crate::config::FeedbackBackend::Sim;
    }
    let stack_cfg = cfg.stack();
    let (mut world, devices) = World::new(scenario, opts.world, seed);
    let mut camera = devices::sim_camera(&cfg, &devices);
    let mut servos = devices::sim_servos(&cfg, &devices).expect("the sim feedback backend opens nothing");
    let _ = servos.safe_pose(0.0);
    let loop_cfg = LoopConfig { exit_after_landing: false, max_run_s: 0.0, ..LoopConfig::of(&cfg) };
    let mut control = ControlLoop::new(stack_cfg, loop_cfg);
    let link = devices::link_config(&cfg);
    let mut wire = LinkModel::default();
    let mut decoder = VehicleDecoder::default();
    let mut rx = BytesMut::new();
    let mut telemetry = AutopilotTelemetry::default();
    let mut measured = (0.0, 0.0);
    let mut pending: std::collections::VecDeque<(f64, ToControl)> = opts.requests.iter().cloned().collect();
    pending.make_contiguous().sort_by(|a, b| a.0.total_cmp(&b.0));

    let mut result = FlightResult { seed, ..FlightResult::default() };
    let poll_every = (1.0 / cfg.camera.rate_hz / PHYSICS_DT_S).round().max(1.0) as u64;
    let cmd_every = (1.0 / link.command_rate_hz / PHYSICS_DT_S).round() as u64;
    let mut tick: u64 = 0;
    let mut contacts_seen = 0;
    let mut was_airborne = false;
    let fail = |r: &mut FlightResult, state: State, why: String| {
        if r.failure.is_none() {
            r.failure = Some((state.name().to_string(), why));
        }
    };

    let faults = scenario.faults;
    let mut daemon_was_down = false;
    let mut motors_were_on = false;
    loop {
        world.step(&devices);
        tick += 1;
        let now = world.now_s;
        audit(&world, &devices, &mut motors_were_on, &mut result.safety);

        if faults.daemon_down(now) {
            // Killed: nothing goes out; the autopilot's command time-out hands over to the RC.
            daemon_was_down = true;
            continue;
        }
        if daemon_was_down {
            // Started again, knowing nothing of the flight (the state directory is not
            // modelled here: the daemon test covers the airborne marker).
            daemon_was_down = false;
            control = ControlLoop::new(stack_cfg, loop_cfg);
            wire = LinkModel::default();
            telemetry = AutopilotTelemetry::default();
            rx.clear();
            result.restarts += 1;
        }
        if within(faults.serial_unplug_at_s, faults.serial_unplug_s, now) {
            wire.rx_queue.clear();
            telemetry.link_ok = now - telemetry.last_rx_s <= link.telemetry_timeout_s;
        } else {
            wire.service(now, tick.is_multiple_of(cmd_every), &mut telemetry, &devices, &link);
        }
        while wire.rx_queue.front().is_some_and(|(t, _)| *t <= now) {
            let (_, bytes) = wire.rx_queue.pop_front().expect("checked");
            rx.extend_from_slice(&bytes);
            while let Some(m) = decoder.decode(&mut rx) {
                apply(&mut telemetry, m, now);
            }
        }

        if tick.is_multiple_of(poll_every) {
            if let Ok(m) = servos.measured(now) {
                measured = (m.pan_rad, m.tilt_rad);
            }
            let stalled = scenario.faults.camera_stalled(now);
            let camera = match camera.read_frame(now) {
                Ok(_) if stalled => CameraInput::Missing,
                Ok(f) => CameraInput::Frame(f),
                Err(_) => CameraInput::Error,
            };
            let mut requests = Vec::new();
            while pending.front().is_some_and(|(t, _)| *t <= now) {
                requests.extend(pending.pop_front().map(|(_, r)| r));
            }
            let out = control.step(LoopInput {
                now_s: now,
                camera,
                telemetry: TelemetryInput::from(&telemetry),
                servo_rad: measured,
                servo_errors: 0,
                requests,
            });
            for m in &out.to_gcs {
                if let crate::groundstation::FromControl::CommandResult { refusal: Some(r), .. } = m {
                    result.refusals.push((now, r.reason));
                }
            }
            let frame = out.frame;
            let out = out.stack;
            let frame_sample = match camera {
                CameraInput::Frame(f) if !f.repeated => Some(f.t_sample_s),
                _ => None,
            };
            wire.request(out.request, now, frame_sample);
            if !within(faults.serial_unplug_at_s, faults.serial_unplug_s, now) {
                wire.service(now, false, &mut telemetry, &devices, &link);
            }
            let _ = servos.command(out.pan_tilt_rad.0, out.pan_tilt_rad.1, now);
            world.carrier_fast = out.state == State::Tracking;
            if let Some(t) = &out.transition {
                result.transitions.push(t.clone());
            }
            if let Some(n) = &out.notice {
                result.notices.push((now, n.clone()));
            }
            let truth = world.truth();
            was_airborne |= out.state.airborne() && !world.on_deck();
            if let Some(i) = phase_index(out.state) {
                if let Some(sp) = out.setpoint {
                    let want_yaw = truth.position_m.y.atan2(truth.position_m.x);
                    let e = truth.position_m - sp;
                    result.control.0[i].add(e.x, e.y, e.z, wrap_angle(truth.yaw_rad - want_yaw));
                }
                if let (Ok(est), Some(sp)) = (&out.estimate, out.setpoint) {
                    let want_yaw = est.position_m.y.atan2(est.position_m.x);
                    let e = est.position_m - sp;
                    result.control_as_estimated.0[i].add(e.x, e.y, e.z, wrap_angle(est.yaw_rad - want_yaw));
                }
                if let AutopilotRequest::Sticks(c) = out.request {
                    result.commanded_tilt.0[i].add(c.pitch as f64 / STICK_PER_DEG, c.roll as f64 / STICK_PER_DEG);
                }
                if let Ok(est) = &out.estimate {
                    let shown = world.shown_truth;
                    let e = est.position_m - shown.position_m;
                    result.estimation.0[i].add(e.x, e.y, e.z, wrap_angle(est.yaw_rad - shown.yaw_rad));
                }
            }
            if opts.record {
                let est = out.estimate.as_ref().ok().map(|e| e.position_m);
                let est_yaw_rad = out.estimate.as_ref().map_or(f64::NAN, |e| e.yaw_rad);
                let nan3 = Vector3::repeat(f64::NAN);
                let (filt, vel) = out.motion.map_or((nan3, nan3), |m| (m.position_m, m.velocity_mps));
                let sp = out.setpoint;
                let sticks = match out.request {
                    AutopilotRequest::Sticks(c) => c,
                    _ => Default::default(),
                };
                result.log.push(LogRow {
                    t_s: now,
                    state: out.state.name(),
                    true_x_m: truth.position_m.x,
                    true_y_m: truth.position_m.y,
                    true_z_m: truth.position_m.z,
                    true_yaw_rad: truth.yaw_rad,
                    est_x_m: est.map_or(f64::NAN, |p| p.x),
                    est_y_m: est.map_or(f64::NAN, |p| p.y),
                    est_z_m: est.map_or(f64::NAN, |p| p.z),
                    est_yaw_rad,
                    est_spots: out.estimate.as_ref().map_or(0, |e| e.spots_used),
                    est_std_y_m: out.estimate.as_ref().map_or(f64::NAN, |e| e.position_std_m.y),
                    filt_x_m: filt.x,
                    filt_y_m: filt.y,
                    filt_z_m: filt.z,
                    filt_vx_mps: vel.x,
                    filt_vy_mps: vel.y,
                    filt_vz_mps: vel.z,
                    set_x_m: sp.map_or(f64::NAN, |p| p.x),
                    set_y_m: sp.map_or(f64::NAN, |p| p.y),
                    set_z_m: sp.map_or(f64::NAN, |p| p.z),
                    pitch: sticks.pitch,
                    roll: sticks.roll,
                    yaw: sticks.yaw,
                    thrust: sticks.thrust,
                    pan_rad: frame.pan_rad,
                    tilt_rad: frame.tilt_rad,
                });
            }
            // Judge contacts as they happen.
            while contacts_seen < world.contacts.len() {
                let c = world.contacts[contacts_seen];
                contacts_seen += 1;
                if !c.on_deck {
                    fail(&mut result, out.state, "touched the ground beside the carrier".into());
                } else if out.state == State::Start
                    && !c.tipped_over
                    && c.vertical_speed_mps < world.params.skid_speed_limit_mps
                {
                    // Settling back on the skids during the take-off's thrust search.
                } else if out.state != State::Landing && out.state != State::Landed {
                    fail(&mut result, out.state, format!("deck contact during {}", out.state));
                } else if result.touchdown.is_none() {
                    result.touchdown = Some(c);
                    if c.vertical_speed_mps >= world.params.skid_speed_limit_mps {
                        fail(&mut result, out.state, format!("hard touchdown at {:.2} m/s", c.vertical_speed_mps));
                    }
                    if c.tipped_over {
                        fail(&mut result, out.state, "tipped over at touchdown".into());
                    }
                    if !c.skids_on_deck {
                        fail(&mut result, out.state, "a skid hangs over the deck edge".into());
                    }
                    if c.offset_m.x.abs() > 0.10 || c.offset_m.y.abs() > 0.10 {
                        fail(
                            &mut result,
                            out.state,
                            format!(
                                "touched down outside the landing area ({:+.1}, {:+.1}) cm",
                                c.offset_m.x * 100.0,
                                c.offset_m.y * 100.0
                            ),
                        );
                    }
                }
            }
            let motors_on = devices.autopilot.lock().unwrap_or_else(|e| e.into_inner()).motors_on();
            if out.state == State::Landed && !motors_on {
                if !world.on_deck() {
                    fail(&mut result, out.state, "motors off away from the deck".into());
                }
                if !result.transitions.iter().any(|t| t.to == State::Tracking) {
                    fail(&mut result, out.state, "landed back from the take-off".into());
                }
                result.success = result.failure.is_none() && result.touchdown.is_some();
                break;
            }
            if out.state == State::Manual {
                fail(&mut result, out.state, "pilot took over (serial switch off)".into());
                break;
            }
            if was_airborne && out.state == State::Idle && !motors_on {
                fail(&mut result, out.state, "mission ended without landing".into());
                break;
            }
            if result.failure.is_some() && !motors_on {
                break;
            }
            if now >= opts.max_time_s {
                fail(&mut result, out.state, format!("timeout in {}", out.state));
                break;
            }
        }
    }
    result.sim_time_s = world.now_s;
    result.contacts = world.contacts.clone();
    // Let the last request reach the autopilot (one command period), then read it back.
    for _ in 0..cmd_every {
        world.step(&devices);
    }
    wire.pacer = Default::default();
    wire.service(world.now_s, true, &mut telemetry, &devices, &link);
    let core = devices.autopilot.lock().unwrap_or_else(|e| e.into_inner());
    result.final_command = core.last_command();
    let last_state = result.transitions.last().map(|t| t.to);
    // Running on for a while after the skids came to the deck: a landing still stopping its
    // motors when the flight's time ran out is not left running.
    let on_deck_for_s = world.contacts.last().map_or(0.0, |c| world.now_s - c.t_s);
    result.safety.motors_left_running_on_deck = core.motors_on()
        && world.on_deck()
        && on_deck_for_s > LEFT_RUNNING_AFTER_S
        && last_state != Some(State::Manual);
    result
}

/// Writes a flight's log rows as CSV (the columns are [`LogRow`]'s fields).
pub fn write_log(path: &std::path::Path, rows: &[LogRow]) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    for r in rows {
        w.serialize(r).map_err(std::io::Error::other)?;
    }
    w.flush()
}
