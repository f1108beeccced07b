//! The vehicle's side of the MAVLink protocol, sans-IO: frames in, messages and control
//! requests out, time passed in. The async task in `mod.rs` only moves bytes.
//!
//! Monitoring is open to any peer; `COMMAND_LONG` and `PARAM_SET` — what can start motors
//! or change gains — need a valid signature once a key is configured.

use mavlink::dialects::common::*;

use super::framing::RawFrame;
use super::params::{GcsLossAction, SetError, Tunables, PARAMS};
use super::signing::{Verdict, Verifier};
use super::telemetry::{self, LinkCounters, Snapshot};
use crate::mission::{Command, Refusal};
use crate::stack::StackConfig;

/// ArduPilot's magic number in `COMMAND_LONG.param2` that forces a disarm in flight.
pub const FORCE_DISARM: f32 = 21196.0;
/// A command the control loop has not answered in this time is reported as rejected.
const COMMAND_TIMEOUT_S: f64 = 1.0;
/// The GCS-loss action is re-issued this often while the link stays down.
const LOSS_ACTION_PERIOD_S: f64 = 1.0;
/// At most one signature-refusal `STATUSTEXT` in this time.
const REFUSAL_TEXT_PERIOD_S: f64 = 5.0;

/// How the link behaves; from `[groundstation]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkSettings {
    pub system_id: u8,
    pub component_id: u8,
    pub heartbeat_hz: f64,
    pub status_hz: f64,
    pub telemetry_hz: f64,
    /// Inbound frames per second accepted on average (bursts up to one second's worth).
    pub inbound_max_hz: f64,
}

/// A request to the control loop, applied between two steps.
#[derive(Debug, Clone, PartialEq)]
pub enum ToControl {
    Command { id: u64, command: Command },
    /// New tunables; `note` goes into the flight log.
    Tunables { stack: Box<StackConfig>, note: String },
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
}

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
    cfg: LinkSettings,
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
}

fn name_of(id: &mavlink::types::CharArray<16>) -> String {
    id.iter().take_while(|&&b| b != 0).map(|&b| b as char).collect()
}

impl VehicleLink {
    pub fn new(cfg: LinkSettings, tunables: Tunables, verifier: Option<Verifier>) -> Self {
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
        }
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    pub fn tunables(&self) -> &Tunables {
        &self.tunables
    }

    /// Frames the decoder threw away count as malformed too.
    pub fn add_malformed(&mut self, n: u64) {
        self.counters.link.malformed += n;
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
        let protected = matches!(msg, MavMessage::COMMAND_LONG(_) | MavMessage::PARAM_SET(_) | MavMessage::COMMAND_INT(_));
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
                self.refuse_unauthenticated(&msg, frame, why, now_s, out);
            }
            return;
        }
        let sender = (frame.system_id().min(255) as u8, frame.component_id());
        match msg {
            MavMessage::HEARTBEAT(hb) if hb.mavtype == MavType::MAV_TYPE_GCS && sender.0 != self.cfg.system_id => {
                self.heard_gcs(now_s, out);
            }
            MavMessage::PARAM_REQUEST_LIST(r) if self.for_us(r.target_system, r.target_component) => {
                out.messages.extend((0..PARAMS.len()).map(|i| self.param_value(i)));
            }
            MavMessage::PARAM_REQUEST_READ(r) if self.for_us(r.target_system, r.target_component) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < PARAMS.len())
                } else {
                    super::params::index_of(&name_of(&r.param_id))
                };
                if let Some(i) = index {
                    out.messages.push(self.param_value(i));
                }
            }
            MavMessage::PARAM_SET(p) if self.for_us(p.target_system, p.target_component) => {
                self.param_set(&name_of(&p.param_id), p.param_value as f64, out);
            }
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system, c.target_component) => {
                self.command(&c, sender, now_s, snap, out);
            }
            MavMessage::COMMAND_INT(c) if self.for_us(c.target_system, c.target_component) => {
                out.messages.push(ack(c.command, MavResult::MAV_RESULT_COMMAND_LONG_ONLY, sender));
            }
            _ => {}
        }
    }

    fn refuse_unauthenticated(&mut self, msg: &MavMessage, frame: &RawFrame, why: &str, now_s: f64, out: &mut Outbox) {
        let sender = (frame.system_id().min(255) as u8, frame.component_id());
        match msg {
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system, c.target_component) => {
                out.messages.push(ack(c.command, MavResult::MAV_RESULT_DENIED, sender));
            }
            MavMessage::PARAM_SET(p) if self.for_us(p.target_system, p.target_component) => {
                if let Some(i) = super::params::index_of(&name_of(&p.param_id)) {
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
                    out.to_control.push(ToControl::Tunables { stack: Box::new(self.tunables.stack), note });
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

    fn command(&mut self, c: &COMMAND_LONG_DATA, sender: (u8, u8), now_s: f64, snap: &Snapshot, out: &mut Outbox) {
        let deny = |result, text: &str, link: &mut Self, out: &mut Outbox| {
            link.counters.commands_refused += 1;
            out.messages.push(ack(c.command, result, sender));
            link.text(MavSeverity::MAV_SEVERITY_WARNING, text, out);
        };
        let command = match c.command {
            MavCmd::MAV_CMD_NAV_TAKEOFF => Command::Takeoff,
            MavCmd::MAV_CMD_NAV_LAND => Command::Approach,
            MavCmd::MAV_CMD_DO_GO_AROUND => Command::Abort,
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE if c.param1 == 0.0 => Command::Hold,
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE => {
                return deny(MavResult::MAV_RESULT_UNSUPPORTED, "continue: send MAV_CMD_NAV_LAND to land", self, out)
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1 == 0.0 => {
                if snap.state.airborne() && c.param2 != FORCE_DISARM {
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
            _ => {
                out.messages.push(ack(c.command, MavResult::MAV_RESULT_UNSUPPORTED, sender));
                return;
            }
        };
        self.request(command, c.command, Some(sender), now_s, out);
    }

    fn request(&mut self, command: Command, mav_cmd: MavCmd, requester: Option<(u8, u8)>, now_s: f64, out: &mut Outbox) {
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
                        self.text(MavSeverity::MAV_SEVERITY_WARNING, &format!("{} refused: {}", r.command.name(), r.reason), out);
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
    /// command timeouts.
    pub fn tick(&mut self, now_s: f64, snap: &Snapshot, out: &mut Outbox) {
        if now_s >= self.next_heartbeat_s {
            self.next_heartbeat_s = now_s + 1.0 / self.cfg.heartbeat_hz;
            out.messages.push(telemetry::heartbeat(snap));
        }
        if now_s >= self.next_status_s {
            self.next_status_s = now_s + 1.0 / self.cfg.status_hz;
            out.messages.push(telemetry::sys_status(snap, &self.counters.link));
        }
        if now_s >= self.next_telemetry_s {
            self.next_telemetry_s = now_s + 1.0 / self.cfg.telemetry_hz;
            out.messages.extend(telemetry::attitude(snap));
            out.messages.extend(telemetry::local_position(snap));
            out.messages.push(telemetry::landing_target(snap));
            out.messages.extend(telemetry::named_values(snap));
        }
        self.watch_health(snap, out);
        self.watch_gcs(now_s, snap, out);
        while let Some(p) = self.pending.iter().find(|p| now_s > p.deadline_s).copied() {
            let refusal = Refusal { command: p.command, reason: "control loop did not answer", retry_later: true };
            self.on_control(FromControl::CommandResult { id: p.id, refusal: Some(refusal) }, out);
        }
    }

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
        let mav_cmd = if command == Command::Hold { MavCmd::MAV_CMD_DO_PAUSE_CONTINUE } else { MavCmd::MAV_CMD_NAV_LAND };
        self.request(command, mav_cmd, None, now_s, out);
    }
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
