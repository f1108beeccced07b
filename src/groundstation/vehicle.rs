//! The vehicle's side of the MAVLink protocol, sans-IO: frames in, messages and control
//! requests out, time passed in. The async task in `mod.rs` only moves bytes.
//!
//! Monitoring is open to any peer; `COMMAND_LONG` and `PARAM_SET` — what can start motors
//! or change gains — need a valid signature once a key is configured.

use mavlink::dialects::common::*;

use super::framing::{FrameDecoder, RawFrame};
use super::params::{GcsLossAction, SetError, Tunables, PARAMS};
use super::signing::{Verdict, Verifier};
use super::telemetry::{self, LinkCounters, Snapshot};
use super::GroundstationConfig;
use crate::mission::{Command, Refusal};
use crate::stack::StackConfig;

/// Message ids as `MAV_CMD_REQUEST_MESSAGE` names them.
const AUTOPILOT_VERSION_ID: u32 = 148;
const AVAILABLE_MODES_ID: u32 = 435;
const CURRENT_MODE_ID: u32 = 436;
/// A take-off altitude this close to `mission.takeoff_height_m` is the configured one.
const TAKEOFF_ALTITUDE_TOLERANCE_M: f64 = 0.02;
/// ArduPilot's magic number in `COMMAND_LONG.param2` that forces a disarm in flight.
pub const FORCE_DISARM: f32 = 21196.0;
/// A command the control loop has not answered in this time is reported as rejected.
const COMMAND_TIMEOUT_S: f64 = 1.0;
/// The GCS-loss action is re-issued this often while the link stays down.
const LOSS_ACTION_PERIOD_S: f64 = 1.0;
/// At most one full parameter list in this time: a flood of list requests must not turn
/// the vehicle into an amplifier.
const PARAM_LIST_PERIOD_S: f64 = 1.0;
/// At most one signature-refusal `STATUSTEXT` in this time.
const REFUSAL_TEXT_PERIOD_S: f64 = 5.0;

/// A request to the control loop, applied between two steps.
#[derive(Debug, Clone, PartialEq)]
pub enum ToControl {
    Command {
        id: u64,
        command: Command,
    },
    /// New tunables after parameter `param` was set to `value`; `note` goes into the
    /// flight log.
    Tunables {
        stack: Box<StackConfig>,
        param: &'static str,
        value: f64,
        note: String,
    },
}

/// What the control loop tells the link.
#[derive(Debug, Clone, PartialEq)]
pub enum FromControl {
    /// The outcome of `ToControl::Command { id, .. }`.
    CommandResult { id: u64, refusal: Option<Refusal> },
    /// A state change or failsafe for `STATUSTEXT`.
    Text { severity: MavSeverity, text: String },
}

/// What one call produced.
#[derive(Debug, Default)]
pub struct Outbox {
    pub messages: Vec<MavMessage>,
    pub to_control: Vec<ToControl>,
    /// The parameter table changed: persist it.
    pub params_changed: bool,
    /// The signing streams changed and are due to be saved (at once for a signed command
    /// or parameter change, else at most every few seconds).
    pub persist_streams: bool,
}

/// Signing streams that only heartbeats moved are saved at most this often.
const STREAMS_SAVE_PERIOD_S: f64 = 5.0;

/// Counters beyond [`LinkCounters`], for the log and `irland gcs status`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub link: LinkCounters,
    pub unsigned_rejected: u64,
    pub bad_signature: u64,
    pub replays: u64,
    pub commands_accepted: u64,
    pub commands_refused: u64,
    pub params_set: u64,
    pub params_refused: u64,
    /// `SETUP_SIGNING` received over the link (always refused: the key would travel in
    /// clear).
    pub setup_signing_refused: u64,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    id: u64,
    command: Command,
    mav_cmd: MavCmd,
    /// Who asked; `None` for the link's own GCS-loss action.
    requester: Option<(u8, u8)>,
    deadline_s: f64,
}

#[derive(Debug, Clone, Copy)]
struct TokenBucket {
    tokens: f64,
    last_s: Option<f64>,
}

pub struct VehicleLink {
    cfg: GroundstationConfig,
    tunables: Tunables,
    verifier: Option<Verifier>,
    pending: Vec<Pending>,
    next_id: u64,
    gcs_heard_s: Option<f64>,
    gcs_lost_since_s: Option<f64>,
    last_loss_action_s: f64,
    next_heartbeat_s: f64,
    next_status_s: f64,
    next_telemetry_s: f64,
    bucket: TokenBucket,
    counters: Counters,
    text_id: u16,
    health: Option<[bool; 3]>,
    last_refusal_text_s: f64,
    last_param_list_s: f64,
    /// When the signing streams were last handed out to be saved.
    last_streams_save_s: f64,
    /// Reused between receives.
    frames: Vec<RawFrame>,
}

impl VehicleLink {
    pub fn new(cfg: GroundstationConfig, tunables: Tunables, verifier: Option<Verifier>) -> Self {
        let burst = cfg.inbound_max_hz;
        VehicleLink {
            cfg,
            tunables,
            verifier,
            pending: Vec::new(),
            next_id: 1,
            gcs_heard_s: None,
            gcs_lost_since_s: None,
            last_loss_action_s: f64::NEG_INFINITY,
            next_heartbeat_s: 0.0,
            next_status_s: 0.0,
            next_telemetry_s: 0.0,
            bucket: TokenBucket { tokens: burst, last_s: None },
            counters: Counters::default(),
            text_id: 0,
            health: None,
            last_refusal_text_s: f64::NEG_INFINITY,
            last_param_list_s: f64::NEG_INFINITY,
            last_streams_save_s: f64::NEG_INFINITY,
            frames: Vec::new(),
        }
    }

    /// The signing streams to save, when [`Outbox::persist_streams`] asked for it.
    pub fn signing_streams(&mut self) -> Option<super::signing::StreamTimes> {
        self.verifier.as_mut().and_then(|v| v.take_changed())
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    pub fn tunables(&self) -> &Tunables {
        &self.tunables
    }

    /// Bytes from the transport: reassembled by `decoder` (a datagram ends with the call),
    /// each frame handled; what the decoder threw away counts as malformed.
    #[allow(clippy::too_many_arguments)]
    pub fn receive(
        &mut self,
        decoder: &mut FrameDecoder,
        bytes: &[u8],
        datagram: bool,
        now_s: f64,
        signing_now: u64,
        snap: &Snapshot,
        out: &mut Outbox,
    ) {
        let bad_before = decoder.stats().bad_frames;
        let mut frames = std::mem::take(&mut self.frames);
        decoder.push(bytes, &mut frames);
        if datagram {
            decoder.end_of_datagram(&mut frames);
        }
        self.counters.link.malformed += decoder.stats().bad_frames - bad_before;
        for f in frames.drain(..) {
            self.on_frame(&f, now_s, signing_now, snap, out);
        }
        self.frames = frames;
    }

    pub fn text(&mut self, severity: MavSeverity, text: &str, out: &mut Outbox) {
        self.text_id = self.text_id.wrapping_add(1).max(1);
        out.messages.extend(telemetry::status_texts(severity, text, self.text_id));
    }

    fn param_value(&self, index: usize) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.tunables.get(index) as f32,
            param_count: PARAMS.len() as u16,
            param_index: index as u16,
            param_id: PARAMS[index].name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    fn for_us(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.cfg.system_id) && (component == 0 || component == self.cfg.component_id)
    }

    fn admit(&mut self, now_s: f64) -> bool {
        let b = &mut self.bucket;
        let dt = b.last_s.map_or(0.0, |t| (now_s - t).max(0.0));
        b.last_s = Some(now_s);
        b.tokens = (b.tokens + dt * self.cfg.inbound_max_hz).min(self.cfg.inbound_max_hz);
        if b.tokens >= 1.0 {
            b.tokens -= 1.0;
            true
        } else {
            false
        }
    }

    /// One inbound frame at `now_s`; `signing_now` is the signing clock
    /// ([`super::signing::signing_timestamp`]).
    pub fn on_frame(&mut self, frame: &RawFrame, now_s: f64, signing_now: u64, snap: &Snapshot, out: &mut Outbox) {
        if !self.admit(now_s) {
            self.counters.link.rate_limited += 1;
            return;
        }
        let Some(msg) = frame.message() else {
            self.counters.link.malformed += 1;
            return;
        };
        if let MavMessage::SETUP_SIGNING(_) = msg {
            self.counters.setup_signing_refused += 1;
            self.counters.link.signature_rejected += 1;
            let text = "SETUP_SIGNING refused: the key is set in the key file, never over the link";
            self.text(MavSeverity::MAV_SEVERITY_WARNING, text, out);
            return;
        }
        let protected = changes_something(&msg);
        let verdict = match self.verifier.as_mut() {
            Some(v) => v.check(frame, signing_now),
            None => Verdict::Valid,
        };
        let refusal = match verdict {
            Verdict::Valid => None,
            Verdict::Unsigned if !protected => None,
            Verdict::Unsigned => {
                self.counters.unsigned_rejected += 1;
                Some("unsigned")
            }
            Verdict::BadSignature => {
                self.counters.bad_signature += 1;
                Some("wrongly signed")
            }
            Verdict::Replay => {
                self.counters.replays += 1;
                Some("replayed")
            }
        };
        if let Some(why) = refusal {
            if protected {
                self.counters.link.signature_rejected += 1;
                self.refuse_unauthenticated(&msg, frame.sender(), why, now_s, out);
            }
            return;
        }
        let signed = verdict == Verdict::Valid && self.verifier.is_some() && frame.signed();
        if signed && (protected || now_s - self.last_streams_save_s >= STREAMS_SAVE_PERIOD_S) {
            self.last_streams_save_s = now_s;
            out.persist_streams = true;
        }
        let sender = frame.sender();
        match msg {
            MavMessage::HEARTBEAT(hb) if hb.mavtype == MavType::MAV_TYPE_GCS && sender.0 != self.cfg.system_id => {
                self.heard_gcs(now_s, out);
            }
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.for_us(r.target_system, r.target_component)
                    && now_s - self.last_param_list_s >= PARAM_LIST_PERIOD_S =>
            {
                self.last_param_list_s = now_s;
                out.messages.extend((0..PARAMS.len()).map(|i| self.param_value(i)));
            }
            MavMessage::PARAM_REQUEST_READ(r) if self.for_us(r.target_system, r.target_component) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < PARAMS.len())
                } else {
                    super::params::index_of(r.param_id.to_str().unwrap_or_default())
                };
                if let Some(i) = index {
                    out.messages.push(self.param_value(i));
                }
            }
            MavMessage::PARAM_SET(p) if self.for_us(p.target_system, p.target_component) => {
                self.param_set(p.param_id.to_str().unwrap_or_default(), p.param_value as f64, out);
            }
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system, c.target_component) => {
                let params = [c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7];
                self.command(c.command, params, sender, now_s, snap, out);
            }
            MavMessage::COMMAND_INT(c) if self.for_us(c.target_system, c.target_component) => {
                // The same command in its other shape: x and y are integers there.
                let params = [c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z];
                self.command(c.command, params, sender, now_s, snap, out);
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f)
                if f.target_network == 0 && (f.target_system == 0 || f.target_system == self.cfg.system_id) =>
            {
                out.messages.push(ftp_nak(&f, sender));
            }
            _ => {}
        }
    }

    /// A mode request: the command it means, or a refusal with the reason.
    fn select_mode(&mut self, wanted: Result<Command, String>, sender: (u8, u8), now_s: f64, out: &mut Outbox) {
        match wanted {
            Ok(command) => self.request(command, MavCmd::MAV_CMD_DO_SET_MODE, Some(sender), now_s, out),
            Err(why) => {
                self.counters.commands_refused += 1;
                out.messages.push(ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED, sender));
                self.text(MavSeverity::MAV_SEVERITY_WARNING, &format!("mode refused: {why}"), out);
            }
        }
    }

    fn refuse_unauthenticated(&mut self, msg: &MavMessage, sender: (u8, u8), why: &str, now_s: f64, out: &mut Outbox) {
        match msg {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA { command, target_system, target_component, .. })
            | MavMessage::COMMAND_INT(COMMAND_INT_DATA { command, target_system, target_component, .. })
                if self.for_us(*target_system, *target_component) =>
            {
                out.messages.push(ack(*command, MavResult::MAV_RESULT_DENIED, sender));
            }
            MavMessage::PARAM_SET(p) if self.for_us(p.target_system, p.target_component) => {
                if let Some(i) = super::params::index_of(p.param_id.to_str().unwrap_or_default()) {
                    out.messages.push(self.param_value(i));
                }
            }
            _ => return,
        }
        if now_s - self.last_refusal_text_s >= REFUSAL_TEXT_PERIOD_S {
            self.last_refusal_text_s = now_s;
            let text = format!("refused {why} {} from system {}", msg_name(msg), sender.0);
            self.text(MavSeverity::MAV_SEVERITY_WARNING, &text, out);
        }
    }

    fn heard_gcs(&mut self, now_s: f64, out: &mut Outbox) {
        if self.gcs_heard_s.is_none() {
            // A new ground station learns irland's modes without asking.
            out.messages.extend((1..=super::modes::MODES.len()).filter_map(super::modes::available_mode));
        }
        if let Some(since) = self.gcs_lost_since_s.take() {
            let text = format!("ground station back after {:.1} s", now_s - since);
            self.text(MavSeverity::MAV_SEVERITY_NOTICE, &text, out);
        }
        self.gcs_heard_s = Some(now_s);
    }

    fn param_set(&mut self, name: &str, value: f64, out: &mut Outbox) {
        let before = self.tunables;
        match self.tunables.set(name, value) {
            Ok(i) => {
                self.counters.params_set += 1;
                out.messages.push(self.param_value(i));
                let note = format!("param {name} = {} (was {})", self.tunables.get(i), before.get(i));
                if self.tunables.stack != before.stack {
                    out.to_control.push(ToControl::Tunables {
                        stack: Box::new(self.tunables.stack),
                        param: super::params::PARAMS[i].name,
                        value: self.tunables.get(i),
                        note,
                    });
                }
                out.params_changed = true;
            }
            Err(e) => {
                self.counters.params_refused += 1;
                if let SetError::OutOfRange { .. } | SetError::NotInteger { .. } | SetError::Inconsistent { .. } = e {
                    if let Some(i) = super::params::index_of(name) {
                        out.messages.push(self.param_value(i));
                    }
                }
                self.text(MavSeverity::MAV_SEVERITY_WARNING, &format!("param refused: {e}"), out);
            }
        }
    }

    /// A `COMMAND_LONG` or `COMMAND_INT` (its parameters in `COMMAND_LONG` order).
    fn command(&mut self, cmd: MavCmd, p: [f32; 7], sender: (u8, u8), now_s: f64, snap: &Snapshot, out: &mut Outbox) {
        let deny = |result, text: &str, link: &mut Self, out: &mut Outbox| {
            link.counters.commands_refused += 1;
            out.messages.push(ack(cmd, result, sender));
            link.text(MavSeverity::MAV_SEVERITY_WARNING, text, out);
        };
        let command = match cmd {
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                // param7: the altitude. irland climbs to its configured take-off height.
                let want = self.tunables.stack.mission.takeoff_height_m;
                if p[6].is_finite() && p[6] != 0.0 && (p[6] as f64 - want).abs() > TAKEOFF_ALTITUDE_TOLERANCE_M {
                    let text = format!("take-off climbs {want:.2} m (MIS_TKOFF_ALT); {:.2} m refused", p[6]);
                    return deny(MavResult::MAV_RESULT_DENIED, &text, self, out);
                }
                Command::Takeoff
            }
            MavCmd::MAV_CMD_NAV_LAND => Command::Approach,
            MavCmd::MAV_CMD_DO_GO_AROUND => Command::Abort,
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE if p[0] == 0.0 => Command::Hold,
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE => {
                return deny(MavResult::MAV_RESULT_UNSUPPORTED, "continue: send MAV_CMD_NAV_LAND to land", self, out)
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p[0] == 0.0 => {
                if snap.state.airborne() && p[1] != FORCE_DISARM {
                    return deny(
                        MavResult::MAV_RESULT_DENIED,
                        "disarm in flight needs force (param2 = 21196)",
                        self,
                        out,
                    );
                }
                Command::Disarm
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                return deny(MavResult::MAV_RESULT_DENIED, "arming is part of take-off: MAV_CMD_NAV_TAKEOFF", self, out)
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                return self.select_mode(super::modes::command_for_custom_mode(p[1] as u32), sender, now_s, out)
            }
            MavCmd::MAV_CMD_DO_SET_STANDARD_MODE => {
                return self.select_mode(super::modes::command_for_standard_mode(p[0] as u32), sender, now_s, out)
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => return self.request_message(p, snap, sender, out),
            // Everything else, read-only polls included (GET_HOME_POSITION: there is no
            // home here): unsupported, quietly.
            _ => {
                out.messages.push(ack(cmd, MavResult::MAV_RESULT_UNSUPPORTED, sender));
                return;
            }
        };
        self.request(command, cmd, Some(sender), now_s, out);
    }

    /// `MAV_CMD_REQUEST_MESSAGE`: what the vehicle speaks, its modes and the current one.
    fn request_message(&mut self, p: [f32; 7], snap: &Snapshot, sender: (u8, u8), out: &mut Outbox) {
        let reply = ack(MavCmd::MAV_CMD_REQUEST_MESSAGE, MavResult::MAV_RESULT_ACCEPTED, sender);
        match p[0] as u32 {
            AUTOPILOT_VERSION_ID => out.messages.extend([reply, telemetry::autopilot_version()]),
            AVAILABLE_MODES_ID => {
                // param2: the mode index, 0 for all of them.
                let index = p[1] as usize;
                let modes: Vec<_> = if index == 0 {
                    (1..=super::modes::MODES.len()).filter_map(super::modes::available_mode).collect()
                } else {
                    super::modes::available_mode(index).into_iter().collect()
                };
                if modes.is_empty() {
                    out.messages.push(ack(MavCmd::MAV_CMD_REQUEST_MESSAGE, MavResult::MAV_RESULT_DENIED, sender));
                } else {
                    out.messages.push(reply);
                    out.messages.extend(modes);
                }
            }
            CURRENT_MODE_ID => out.messages.extend([reply, super::modes::current_mode(snap.state)]),
            _ => out.messages.push(ack(MavCmd::MAV_CMD_REQUEST_MESSAGE, MavResult::MAV_RESULT_UNSUPPORTED, sender)),
        }
    }

    fn request(
        &mut self,
        command: Command,
        mav_cmd: MavCmd,
        requester: Option<(u8, u8)>,
        now_s: f64,
        out: &mut Outbox,
    ) {
        let id = self.next_id;
        self.next_id += 1;
        self.pending.push(Pending { id, command, mav_cmd, requester, deadline_s: now_s + COMMAND_TIMEOUT_S });
        out.to_control.push(ToControl::Command { id, command });
    }

    pub fn on_control(&mut self, msg: FromControl, out: &mut Outbox) {
        match msg {
            FromControl::Text { severity, text } => self.text(severity, &text, out),
            FromControl::CommandResult { id, refusal } => {
                let Some(pos) = self.pending.iter().position(|p| p.id == id) else { return };
                let p = self.pending.swap_remove(pos);
                let Some(requester) = p.requester else { return };
                let result = match refusal {
                    None => {
                        self.counters.commands_accepted += 1;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    Some(r) => {
                        self.counters.commands_refused += 1;
                        self.text(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &format!("{} refused: {}", r.command.name(), r.reason),
                            out,
                        );
                        if r.retry_later {
                            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                        } else {
                            MavResult::MAV_RESULT_DENIED
                        }
                    }
                };
                out.messages.push(ack(p.mav_cmd, result, requester));
            }
        }
    }

    /// Periodic work at `now_s`: telemetry on its schedule, health and GCS-loss watch,
    /// command timeouts. `snap` is `None` until the control loop has published its first
    /// state: the vehicle reports itself booting, with no healthy sensor.
    pub fn tick(&mut self, now_s: f64, published: Option<&Snapshot>, out: &mut Outbox) {
        let booting = Snapshot::default();
        let snap = published.unwrap_or(&booting);
        if now_s >= self.next_heartbeat_s {
            self.next_heartbeat_s = next_due(self.next_heartbeat_s, now_s, 1.0 / self.cfg.heartbeat_hz);
            out.messages.push(telemetry::heartbeat(snap, published.is_none()));
            out.messages.push(super::modes::current_mode(snap.state));
            out.messages.push(super::modes::modes_monitor());
        }
        if now_s >= self.next_status_s {
            self.next_status_s = next_due(self.next_status_s, now_s, 1.0 / self.cfg.status_hz);
            out.messages.push(telemetry::sys_status(snap, &self.counters.link));
        }
        if now_s >= self.next_telemetry_s {
            self.next_telemetry_s = next_due(self.next_telemetry_s, now_s, 1.0 / self.cfg.telemetry_hz);
            out.messages.extend(telemetry::attitude(snap));
            out.messages.extend(telemetry::local_position(snap));
            out.messages.push(telemetry::landing_target(snap));
            out.messages.extend(telemetry::named_values(snap));
        }
        if let Some(s) = published {
            self.watch_health(s, out);
        }
        self.watch_gcs(now_s, snap, out);
        while let Some(p) = self.pending.iter().find(|p| now_s > p.deadline_s).copied() {
            let refusal = Refusal { command: p.command, reason: "control loop did not answer", retry_later: true };
            self.on_control(FromControl::CommandResult { id: p.id, refusal: Some(refusal) }, out);
        }
    }

    /// Failsafe texts when a device's health changes.
    fn watch_health(&mut self, snap: &Snapshot, out: &mut Outbox) {
        let now = [snap.camera_ok, snap.servos_ok, snap.autopilot_ok];
        let Some(before) = self.health.replace(now) else { return };
        let names = ["camera frames", "pan/tilt servos", "autopilot link"];
        for i in 0..3 {
            if before[i] && !now[i] {
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, &format!("failsafe: {} lost", names[i]), out);
            } else if !before[i] && now[i] {
                self.text(MavSeverity::MAV_SEVERITY_NOTICE, &format!("{} restored", names[i]), out);
            }
        }
    }

    fn watch_gcs(&mut self, now_s: f64, snap: &Snapshot, out: &mut Outbox) {
        let Some(heard) = self.gcs_heard_s else { return };
        let action = self.tunables.gcs_loss_action;
        if self.gcs_lost_since_s.is_none() && now_s - heard > self.tunables.gcs_loss_timeout_s {
            self.gcs_lost_since_s = Some(now_s);
            let what = match action {
                GcsLossAction::Continue => "continue",
                GcsLossAction::Hold => "hold at tracking",
                GcsLossAction::Land => "approach and land",
            };
            self.text(MavSeverity::MAV_SEVERITY_CRITICAL, &format!("failsafe: ground station lost: {what}"), out);
        }
        let (Some(_), true) = (self.gcs_lost_since_s, snap.state.airborne()) else { return };
        if now_s - self.last_loss_action_s < LOSS_ACTION_PERIOD_S {
            return;
        }
        let command = match action {
            GcsLossAction::Continue => return,
            GcsLossAction::Hold => Command::Hold,
            GcsLossAction::Land => Command::Approach,
        };
        self.last_loss_action_s = now_s;
        let mav_cmd =
            if command == Command::Hold { MavCmd::MAV_CMD_DO_PAUSE_CONTINUE } else { MavCmd::MAV_CMD_NAV_LAND };
        self.request(command, mav_cmd, None, now_s, out);
    }
}

/// The next due time on a fixed grid, so that late ticks do not slow the rate; after a
/// long gap the grid restarts at `now_s`.
fn next_due(due_s: f64, now_s: f64, period_s: f64) -> f64 {
    if now_s - due_s > period_s {
        now_s + period_s
    } else {
        due_s + period_s
    }
}

/// Messages that need a signature once a key is set: everything that can move the UAV or
/// change it. Requests for information and commands irland does not implement (answered
/// `UNSUPPORTED`, nothing executes) stay open like the telemetry.
fn changes_something(msg: &MavMessage) -> bool {
    match msg {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA { command, .. })
        | MavMessage::COMMAND_INT(COMMAND_INT_DATA { command, .. }) => acts(*command),
        MavMessage::PARAM_SET(_) => true,
        _ => false,
    }
}

/// The commands that do something here.
fn acts(command: MavCmd) -> bool {
    use MavCmd::*;
    matches!(
        command,
        MAV_CMD_NAV_TAKEOFF
            | MAV_CMD_NAV_LAND
            | MAV_CMD_DO_GO_AROUND
            | MAV_CMD_DO_PAUSE_CONTINUE
            | MAV_CMD_COMPONENT_ARM_DISARM
            | MAV_CMD_DO_SET_MODE
            | MAV_CMD_DO_SET_STANDARD_MODE
    )
}

/// MAVLink FTP: irland serves no files. Every request is answered with a NAK at once
/// (`FileNotFound` for an open, `UnknownCommand` otherwise), so that a client falls back to
/// the parameter protocol without waiting for a time-out.
fn ftp_nak(req: &FILE_TRANSFER_PROTOCOL_DATA, to: (u8, u8)) -> MavMessage {
    const OP_NAK: u8 = 129;
    const OP_OPEN_FILE_RO: u8 = 4;
    const OP_OPEN_FILE_WO: u8 = 11;
    const ERR_UNKNOWN_COMMAND: u8 = 7;
    const ERR_FILE_NOT_FOUND: u8 = 10;
    let r = &req.payload;
    let seq = u16::from_le_bytes([r[0], r[1]]).wrapping_add(1);
    let opcode = r[3];
    let mut payload = [0u8; 251];
    payload[..2].copy_from_slice(&seq.to_le_bytes());
    payload[2] = r[2]; // session
    payload[3] = OP_NAK;
    payload[4] = 1; // size of the data: the error code
    payload[5] = opcode;
    payload[12] =
        if matches!(opcode, OP_OPEN_FILE_RO | OP_OPEN_FILE_WO) { ERR_FILE_NOT_FOUND } else { ERR_UNKNOWN_COMMAND };
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: to.0,
        target_component: to.1,
        payload,
    })
}

fn msg_name(msg: &MavMessage) -> &'static str {
    use mavlink::Message;
    msg.message_name()
}

fn ack(command: MavCmd, result: MavResult, to: (u8, u8)) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        target_system: to.0,
        target_component: to.1,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::groundstation::signing::SigningKey;
    use crate::groundstation::Encoder;
    use crate::mission::State;

    const VEHICLE: (u8, u8) = (1, 191);

    fn link(key: Option<&SigningKey>) -> VehicleLink {
        let settings = GroundstationConfig { inbound_max_hz: 50.0, ..Default::default() };
        let tunables =
            Tunables { stack: StackConfig::default(), gcs_loss_timeout_s: 2.0, gcs_loss_action: GcsLossAction::Land };
        VehicleLink::new(settings, tunables, key.cloned().map(Verifier::new))
    }

    /// A frame from the ground station (255/190), signed with `key` if given.
    fn frame(msg: &MavMessage, key: Option<&SigningKey>) -> RawFrame {
        let raw = Encoder::new(255, 190, key.map(|k| k.signer(0))).encode(msg);
        let mut out = Vec::new();
        let mut d = crate::groundstation::framing::FrameDecoder::default();
        d.push(raw.raw_bytes(), &mut out);
        out.pop().expect("one frame")
    }

    fn command(cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: cmd,
            param1: p1,
            param2: p2,
            target_system: VEHICLE.0,
            target_component: VEHICLE.1,
            ..Default::default()
        })
    }

    fn acks(out: &Outbox) -> Vec<MavResult> {
        out.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_ACK(a) => Some(a.result),
                _ => None,
            })
            .collect()
    }

    fn texts(out: &Outbox) -> Vec<String> {
        out.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(t) => Some(crate::groundstation::client::status_text(t)),
                _ => None,
            })
            .collect()
    }

    fn sent_command(out: &Outbox) -> Option<(u64, Command)> {
        out.to_control.iter().find_map(|r| match r {
            ToControl::Command { id, command } => Some((*id, *command)),
            _ => None,
        })
    }

    fn airborne() -> Snapshot {
        Snapshot { state: State::Tracking, flying: true, ..Default::default() }
    }

    #[test]
    fn commands_go_to_the_control_loop_and_its_answer_becomes_the_ack() {
        let mut l = link(None);
        let snap = Snapshot::default();
        let cases = [
            (MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, Command::Takeoff),
            (MavCmd::MAV_CMD_NAV_LAND, 0.0, Command::Approach),
            (MavCmd::MAV_CMD_DO_GO_AROUND, 0.0, Command::Abort),
            (MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0, Command::Hold),
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, Command::Disarm),
        ];
        for (cmd, p1, expected) in cases {
            let mut out = Outbox::default();
            l.on_frame(&frame(&command(cmd, p1, 0.0), None), 0.0, 0, &snap, &mut out);
            let (id, sent) = sent_command(&out).expect("forwarded");
            assert_eq!(sent, expected);
            assert!(acks(&out).is_empty(), "no ack before the control loop answers");
            let mut out = Outbox::default();
            l.on_control(FromControl::CommandResult { id, refusal: None }, &mut out);
            assert_eq!(acks(&out), [MavResult::MAV_RESULT_ACCEPTED]);
        }
        let mut out = Outbox::default();
        l.on_frame(&frame(&command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0), None), 0.1, 0, &snap, &mut out);
        let (id, _) = sent_command(&out).unwrap();
        let refusal = Refusal { command: Command::Takeoff, reason: "pattern not in view", retry_later: true };
        let mut out = Outbox::default();
        l.on_control(FromControl::CommandResult { id, refusal: Some(refusal) }, &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_TEMPORARILY_REJECTED]);
        assert_eq!(texts(&out), ["take-off refused: pattern not in view"]);
        let mut out = Outbox::default();
        l.on_frame(&frame(&command(MavCmd::MAV_CMD_NAV_LAND, 0.0, 0.0), None), 0.2, 0, &snap, &mut out);
        let (id, _) = sent_command(&out).unwrap();
        let refusal =
            Refusal { command: Command::Approach, reason: "approach starts from tracking only", retry_later: false };
        let mut out = Outbox::default();
        l.on_control(FromControl::CommandResult { id, refusal: Some(refusal) }, &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_DENIED]);
        assert_eq!(l.counters().commands_refused, 2);
    }

    fn command_int(cmd: MavCmd, p1: f32) -> MavMessage {
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: cmd,
            param1: p1,
            target_system: VEHICLE.0,
            target_component: VEHICLE.1,
            ..Default::default()
        })
    }

    #[test]
    #[allow(deprecated)] // GET_HOME_POSITION: what MAVProxy still polls
    fn command_int_is_command_long_and_unimplemented_commands_are_unsupported_signed_or_not() {
        let key = SigningKey::from_passphrase("k");
        let mut l = link(Some(&key));
        let snap = Snapshot::default();
        let now = crate::groundstation::signing::signing_timestamp(std::time::SystemTime::now());
        // Unsigned on a keyed link: an acting COMMAND_INT is denied, as COMMAND_LONG is.
        let mut out = Outbox::default();
        l.on_frame(&frame(&command_int(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0), None), 0.0, now, &snap, &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_DENIED]);
        assert!(sent_command(&out).is_none());
        // Signed, it goes to the control loop.
        let mut out = Outbox::default();
        l.on_frame(&frame(&command_int(MavCmd::MAV_CMD_NAV_LAND, 0.0), Some(&key)), 0.1, now, &snap, &mut out);
        assert_eq!(sent_command(&out).map(|c| c.1), Some(Command::Approach));
        assert!(out.persist_streams, "a signed command saves its stream first");
        // A monitoring GCS's unsigned poll: unsupported, quietly, nothing counted.
        for (t, msg) in [
            (5.0, command(MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0, 0.0)),
            (5.1, command_int(MavCmd::MAV_CMD_DO_REPOSITION, 0.0)),
            (5.2, command(MavCmd::MAV_CMD_DO_SET_SERVO, 1.0, 1500.0)),
        ] {
            let mut out = Outbox::default();
            l.on_frame(&frame(&msg, None), t, now, &snap, &mut out);
            assert_eq!(acks(&out), [MavResult::MAV_RESULT_UNSUPPORTED]);
            assert!(texts(&out).is_empty() && out.to_control.is_empty());
        }
        assert_eq!(l.counters().link.signature_rejected, 1, "only the unsigned take-off");
    }

    #[test]
    fn setup_signing_ftp_modes_and_takeoff_altitude() {
        let mut l = link(None);
        let snap = Snapshot::default();
        let mut out = Outbox::default();
        let setup = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
            target_system: 1,
            target_component: 191,
            ..Default::default()
        });
        l.on_frame(&frame(&setup, None), 0.0, 0, &snap, &mut out);
        assert!(texts(&out)[0].contains("SETUP_SIGNING refused"), "{:?}", texts(&out));
        assert_eq!(l.counters().setup_signing_refused, 1);
        // FTP: an open is answered NAK FileNotFound at once, with the request's sequence + 1.
        let mut payload = [0u8; 251];
        payload[..2].copy_from_slice(&41u16.to_le_bytes());
        payload[3] = 4; // OpenFileRO
        let ftp = MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 1,
            target_component: 191,
            payload,
        });
        let mut out = Outbox::default();
        l.on_frame(&frame(&ftp, None), 0.1, 0, &snap, &mut out);
        let Some(MavMessage::FILE_TRANSFER_PROTOCOL(nak)) = out.messages.first() else { panic!("{:?}", out.messages) };
        assert_eq!(
            (u16::from_le_bytes([nak.payload[0], nak.payload[1]]), nak.payload[3], nak.payload[5], nak.payload[12]),
            (42, 129, 4, 10)
        );
        // Modes: all of them on request; DO_SET_MODE to approach lands, to lost is refused.
        let mut out = Outbox::default();
        l.on_frame(&frame(&command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 435.0, 0.0), None), 0.2, 0, &snap, &mut out);
        let names: Vec<String> = out
            .messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::AVAILABLE_MODES(a) => Some(a.mode_name.to_str().unwrap().to_string()),
                _ => None,
            })
            .collect();
        assert_eq!(
            names,
            ["idle", "start", "departure", "tracking", "approach", "landing", "landed", "lost", "manual"]
        );
        let approach = crate::groundstation::telemetry::custom_mode(State::Approach) as f32;
        let mut out = Outbox::default();
        l.on_frame(&frame(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, approach), None), 0.3, 0, &airborne(), &mut out);
        assert_eq!(sent_command(&out).map(|c| c.1), Some(Command::Approach));
        let lost = crate::groundstation::telemetry::custom_mode(State::Lost) as f32;
        let mut out = Outbox::default();
        l.on_frame(&frame(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, lost), None), 0.4, 0, &airborne(), &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_DENIED]);
        assert!(texts(&out)[0].contains("mode lost cannot be selected"), "{:?}", texts(&out));
        let land = MavStandardMode::MAV_STANDARD_MODE_LAND as u32 as f32;
        let mut out = Outbox::default();
        l.on_frame(
            &frame(&command(MavCmd::MAV_CMD_DO_SET_STANDARD_MODE, land, 0.0), None),
            0.5,
            0,
            &airborne(),
            &mut out,
        );
        assert_eq!(sent_command(&out).map(|c| c.1), Some(Command::Approach));
        // Take-off to 5 m: refused with the reason; to the configured height: taken.
        let mut to = |alt: f32, t: f64| {
            let mut c = command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0);
            if let MavMessage::COMMAND_LONG(d) = &mut c {
                d.param7 = alt;
            }
            let mut out = Outbox::default();
            l.on_frame(&frame(&c, None), t, 0, &snap, &mut out);
            out
        };
        let out = to(5.0, 0.6);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_DENIED]);
        assert!(texts(&out).concat().contains("5.00 m refused"), "{:?}", texts(&out));
        assert_eq!(sent_command(&to(0.25, 0.7)).map(|c| c.1), Some(Command::Takeoff));
    }

    #[test]
    #[allow(deprecated)] // GET_HOME_POSITION: what MAVProxy still polls
    fn disarm_in_flight_needs_force_arming_is_refused_and_unknown_commands_unsupported() {
        let mut l = link(None);
        let mut out = Outbox::default();
        let disarm = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0);
        l.on_frame(&frame(&disarm, None), 0.0, 0, &airborne(), &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_DENIED]);
        assert!(sent_command(&out).is_none());
        let mut out = Outbox::default();
        let forced = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM);
        l.on_frame(&frame(&forced, None), 0.1, 0, &airborne(), &mut out);
        assert_eq!(sent_command(&out).map(|c| c.1), Some(Command::Disarm));
        for (cmd, p1, result) in [
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, MavResult::MAV_RESULT_DENIED),
            (MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0, MavResult::MAV_RESULT_UNSUPPORTED),
            (MavCmd::MAV_CMD_DO_SET_MODE, 0.0, MavResult::MAV_RESULT_DENIED),
            (MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0, MavResult::MAV_RESULT_UNSUPPORTED),
        ] {
            let mut out = Outbox::default();
            l.on_frame(&frame(&command(cmd, p1, 0.0), None), 0.2, 0, &airborne(), &mut out);
            assert_eq!(acks(&out), [result], "{cmd:?}");
            assert!(sent_command(&out).is_none());
        }
        let mut out = Outbox::default();
        l.on_frame(&frame(&command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0, 0.0), None), 0.25, 0, &airborne(), &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_ACCEPTED]);
        assert!(out.messages.iter().any(|m| matches!(m, MavMessage::AUTOPILOT_VERSION(v)
            if v.capabilities.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2))));
        // Addressed to another vehicle: not ours to answer.
        let mut other = command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0);
        if let MavMessage::COMMAND_LONG(c) = &mut other {
            c.target_system = 7;
        }
        let mut out = Outbox::default();
        l.on_frame(&frame(&other, None), 0.3, 0, &airborne(), &mut out);
        assert!(out.messages.is_empty() && out.to_control.is_empty());
    }

    #[test]
    fn an_unanswered_command_is_rejected_for_now_after_a_second() {
        let mut l = link(None);
        let mut out = Outbox::default();
        l.on_frame(
            &frame(&command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0), None),
            0.0,
            0,
            &Snapshot::default(),
            &mut out,
        );
        let mut out = Outbox::default();
        l.tick(0.5, Some(&Snapshot::default()), &mut out);
        assert!(acks(&out).is_empty());
        let mut out = Outbox::default();
        l.tick(1.1, Some(&Snapshot::default()), &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_TEMPORARILY_REJECTED]);
        assert!(texts(&out).iter().any(|t| t.contains("did not answer")));
    }

    #[test]
    fn with_a_key_only_correctly_signed_commands_and_sets_pass() {
        let key = SigningKey::from_passphrase("vehicle");
        let stranger = SigningKey::from_passphrase("stranger");
        let mut l = link(Some(&key));
        let snap = Snapshot::default();
        let now = crate::groundstation::signing::signing_timestamp(std::time::SystemTime::now());
        let takeoff = command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0);
        for (signer, forwarded) in [(None, false), (Some(&stranger), false), (Some(&key), true)] {
            let mut out = Outbox::default();
            l.on_frame(&frame(&takeoff, signer), 10.0, now, &snap, &mut out);
            assert_eq!(sent_command(&out).is_some(), forwarded);
            if !forwarded {
                assert_eq!(acks(&out), [MavResult::MAV_RESULT_DENIED]);
            }
        }
        let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 3.0,
            target_system: VEHICLE.0,
            target_component: VEHICLE.1,
            param_id: "PID_XY_P".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        let mut out = Outbox::default();
        l.on_frame(&frame(&set, None), 10.1, now, &snap, &mut out);
        assert!(out.to_control.is_empty() && !out.params_changed);
        assert!(matches!(&out.messages[0], MavMessage::PARAM_VALUE(p) if p.param_value == 9.0), "echoes the old value");
        let mut out = Outbox::default();
        l.on_frame(&frame(&command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0, 0.0), None), 10.15, now, &snap, &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_ACCEPTED], "asking what the vehicle is stays open");
        // Reading stays open.
        let read = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 0 });
        let mut out = Outbox::default();
        l.on_frame(&frame(&read, None), 10.2, now, &snap, &mut out);
        assert_eq!(out.messages.len(), PARAMS.len());
        let c = l.counters();
        assert_eq!((c.unsigned_rejected, c.bad_signature, c.link.signature_rejected), (2, 1, 3));
    }

    #[test]
    fn parameter_sets_change_the_stack_or_echo_the_unchanged_value() {
        let mut l = link(None);
        let set = |v: f32| {
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: v,
                target_system: VEHICLE.0,
                target_component: VEHICLE.1,
                param_id: "PID_XY_P".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            })
        };
        let mut out = Outbox::default();
        l.on_frame(&frame(&set(6.0), None), 0.0, 0, &Snapshot::default(), &mut out);
        assert!(out.params_changed);
        let Some(ToControl::Tunables { stack, note, .. }) = out.to_control.first() else { panic!("no tunables") };
        assert_eq!((stack.control.xy.kp, note.as_str()), (6.0, "param PID_XY_P = 6 (was 9)"));
        let mut out = Outbox::default();
        l.on_frame(&frame(&set(60.0), None), 0.1, 0, &Snapshot::default(), &mut out);
        assert!(!out.params_changed && out.to_control.is_empty());
        assert!(matches!(&out.messages[0], MavMessage::PARAM_VALUE(p) if p.param_value == 6.0));
        assert!(texts(&out)[0].contains("outside"), "{:?}", texts(&out));
    }

    #[test]
    fn losing_the_ground_station_runs_the_action_and_its_return_is_reported() {
        let mut l = link(None);
        let gcs_heartbeat =
            MavMessage::HEARTBEAT(HEARTBEAT_DATA { mavtype: MavType::MAV_TYPE_GCS, ..Default::default() });
        let mut out = Outbox::default();
        l.tick(0.0, Some(&airborne()), &mut out);
        l.tick(10.0, Some(&airborne()), &mut out);
        assert!(sent_command(&out).is_none(), "no ground station yet: nothing to lose");
        l.on_frame(&frame(&gcs_heartbeat, None), 10.0, 0, &airborne(), &mut out);
        let mut out = Outbox::default();
        l.tick(11.5, Some(&airborne()), &mut out);
        assert!(texts(&out).iter().all(|t| !t.contains("lost")));
        l.tick(12.5, Some(&airborne()), &mut out);
        assert!(texts(&out).iter().any(|t| t == "failsafe: ground station lost: approach and land"));
        assert_eq!(sent_command(&out).map(|c| c.1), Some(Command::Approach));
        let mut out = Outbox::default();
        l.tick(12.9, Some(&airborne()), &mut out);
        assert!(sent_command(&out).is_none(), "re-issued once a second, not every tick");
        l.tick(13.6, Some(&airborne()), &mut out);
        assert!(sent_command(&out).is_some());
        let mut out = Outbox::default();
        l.on_frame(&frame(&gcs_heartbeat, None), 14.0, 0, &airborne(), &mut out);
        assert_eq!(texts(&out), ["ground station back after 1.5 s"]);
    }

    #[test]
    fn inbound_floods_are_cut_to_the_rate_limit() {
        let mut l = link(None);
        let hb = frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), None);
        let mut out = Outbox::default();
        for i in 0..1000 {
            l.on_frame(&hb, 1.0 + i as f64 * 1e-4, 0, &Snapshot::default(), &mut out);
        }
        let limited = l.counters().link.rate_limited;
        // 50 in the burst plus 50/s over the 0.1 s the flood lasted.
        assert!((940..=960).contains(&limited), "{limited}");
        let list = frame(
            &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 191 }),
            None,
        );
        let mut out = Outbox::default();
        for i in 0..10 {
            l.on_frame(&list, 5.0 + i as f64 * 0.05, 0, &Snapshot::default(), &mut out);
        }
        assert_eq!(out.messages.len(), PARAMS.len(), "one list per second, however often asked");
    }

    #[test]
    fn until_the_control_loop_runs_the_vehicle_reports_itself_booting() {
        let mut l = link(None);
        let mut out = Outbox::default();
        l.tick(0.0, None, &mut out);
        l.tick(1.0, Some(&Snapshot::default()), &mut out);
        let status: Vec<MavState> = out
            .messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::HEARTBEAT(h) => Some(h.system_status),
                _ => None,
            })
            .collect();
        assert_eq!(status, [MavState::MAV_STATE_BOOT, MavState::MAV_STATE_STANDBY]);
        assert!(texts(&out).is_empty(), "no failsafe text for devices that were never up");
    }

    #[test]
    fn telemetry_follows_its_schedule() {
        let mut l = link(None);
        let snap = Snapshot {
            attitude_rad: Some((0.0, 0.0)),
            position_m: Some(nalgebra::Vector3::new(1.2, 0.0, 0.3)),
            ..airborne()
        };
        let mut count = std::collections::HashMap::new();
        for i in 0..500 {
            let mut out = Outbox::default();
            l.tick(i as f64 * 0.02, Some(&snap), &mut out);
            for m in &out.messages {
                *count.entry(mavlink::Message::message_name(m)).or_insert(0) += 1;
            }
        }
        assert_eq!(count["HEARTBEAT"], 10);
        assert_eq!(count["SYS_STATUS"], 20);
        assert_eq!(count["LOCAL_POSITION_NED"], 100);
        assert_eq!(count["ATTITUDE"], 100);
        assert_eq!(count["LANDING_TARGET"], 100);
    }

    mod inbound {
        use super::*;
        use proptest::prelude::*;

        fn takeoff_bytes(key: &SigningKey) -> Vec<u8> {
            let msg = command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0);
            Encoder::new(255, 190, Some(key.signer(0))).encode(&msg).raw_bytes().to_vec()
        }

        proptest! {
            /// Arbitrary chunks of bytes, as datagrams or a stream: no panic, a bounded
            /// buffer, and nothing forwarded that was not signed.
            #[test]
            fn random_bytes_neither_panic_nor_command(
                chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..400), 0..20),
                datagrams in any::<bool>(),
            ) {
                let key = SigningKey::from_passphrase("k");
                let mut l = link(Some(&key));
                let mut d = FrameDecoder::default();
                let mut out = Outbox::default();
                for (i, c) in chunks.iter().enumerate() {
                    l.receive(&mut d, c, datagrams, i as f64 * 0.01, 1 << 40, &airborne(), &mut out);
                    l.tick(i as f64 * 0.01, Some(&airborne()), &mut out);
                }
                prop_assert!(out.to_control.is_empty());
                let input: usize = chunks.iter().map(Vec::len).sum();
                prop_assert!(d.stats().dropped_bytes as usize <= input);
            }

            /// A signed command inside noise (without start markers) is always found, in
            /// any split of the stream.
            #[test]
            fn a_command_in_noise_is_recovered(
                before in proptest::collection::vec(any::<u8>().prop_filter("no STX", |b| *b != 0xFD && *b != 0xFE), 0..100),
                after in proptest::collection::vec(any::<u8>(), 0..100),
                cut in any::<prop::sample::Index>(),
            ) {
                let key = SigningKey::from_passphrase("k");
                let mut l = link(Some(&key));
                let mut d = FrameDecoder::default();
                let mut out = Outbox::default();
                let mut stream = before.clone();
                stream.extend(takeoff_bytes(&key));
                stream.extend(&after);
                let at = cut.index(stream.len() + 1);
                let now = crate::groundstation::signing::signing_timestamp(std::time::SystemTime::now());
                l.receive(&mut d, &stream[..at], false, 0.0, now, &Snapshot::default(), &mut out);
                l.receive(&mut d, &stream[at..], false, 0.0, now, &Snapshot::default(), &mut out);
                prop_assert_eq!(sent_command(&out).map(|c| c.1), Some(Command::Takeoff));
            }
        }
    }
}
