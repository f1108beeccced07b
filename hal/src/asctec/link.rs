//! The host side of the autopilot link: a task that sends a stick command as soon as a
//! fresh camera frame has produced it (at most `max_command_rate_hz`), re-sends the latest
//! as a keep-alive on a fixed tick when none went out, polls telemetry on that tick, runs
//! the motor gesture, and reconnects after I/O errors.
//!
//! Link budget at 57600 baud 8N1 (5760 B/s each way): a 17-byte CTRL_INPUT takes 3.0 ms.
//! Out: commands at the 250 Hz cap use 4250 B/s, polls (6 B) at 30 Hz 180 B/s — 77 % at
//! most; at the sensor's ~200 Hz of fresh frames 62 %. Back: LL_STATUS (27 B) +
//! IMU_CALCDATA (103 B) at 25 Hz return 3250 B/s, RC_DATA (44 B) at 5 Hz another
//! 220 B/s: 60 % of the return direction.

use futures::{SinkExt, StreamExt};
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::sync::watch;
use tokio::time::{Duration, Instant};
use tokio_util::codec::Framed;

use super::codec::{
    ctrl, poll, CtrlInput, DecodeStats, HostCodec, HostMessage, ImuCalcData, LlStatus, RcData, VehicleMessage,
};
use super::{Autopilot, AutopilotRequest, AutopilotTelemetry};

/// Yaw commands are clamped to this outside the motor gesture, so that no ordinary
/// command can look like the start/stop gesture.
pub const YAW_CLAMP: i16 = 1700;

#[derive(Debug, Clone, Copy, PartialEq)]
/// Settings of the link task.
pub struct LinkConfig {
    /// Keep-alive and poll tick: the latest command is re-sent at this rate when no fresh
    /// one went out in between.
    pub command_rate_hz: f64,
    /// Commands made from fresh camera frames go out at once, at most this often.
    pub max_command_rate_hz: f64,
    /// Line speed, for the wire-time model of the latency figure.
    pub baud: u32,
    /// Poll LL_STATUS + IMU_CALCDATA every n-th command tick.
    pub status_poll_every: u32,
    /// Poll RC_DATA every n-th command tick.
    pub rc_poll_every: u32,
    /// Which yaw deflection the autopilot's firmware takes to start and stop the motors.
    pub motor_gesture: MotorGesture,
    /// Each gesture attempt holds the sticks this long at most (until LL_STATUS shows the
    /// wanted motor state)…
    pub gesture_hold_s: f64,
    /// …then centres them this long, so that the firmware sees a release and the status
    /// catches up before the next attempt.
    pub gesture_pause_s: f64,
    /// Attempts with the configured yaw sign; as many again follow with the other sign
    /// before the gesture is given up.
    pub gesture_attempts: u32,
    /// A stick request older than this is stale: control is handed back to the RC.
    pub stale_request_s: f64,
    /// No telemetry for this long counts as a lost link.
    pub telemetry_timeout_s: f64,
    /// Pause before reopening a failed transport.
    pub reconnect_backoff_s: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            command_rate_hz: 50.0,
            max_command_rate_hz: 250.0,
            baud: 57600,
            status_poll_every: 2,
            rc_poll_every: 10,
            motor_gesture: MotorGesture::Directional,
            gesture_hold_s: 1.0,
            gesture_pause_s: 0.5,
            gesture_attempts: 2,
            stale_request_s: 0.1,
            telemetry_timeout_s: 0.5,
            reconnect_backoff_s: 0.5,
        }
    }
}

impl LinkConfig {
    /// Telemetry to poll on command tick `tick`.
    pub fn poll_mask(&self, tick: u32) -> u16 {
        let mut mask = 0;
        if tick.is_multiple_of(self.status_poll_every.max(1)) {
            mask |= poll::LL_STATUS | poll::IMU_CALCDATA;
        }
        if tick.is_multiple_of(self.rc_poll_every.max(1)) {
            mask |= poll::RC_DATA;
        }
        mask
    }
}

/// When commands go out: at once for a request made from a fresh camera frame, as long as
/// commands average at most `max_command_rate_hz` (a token bucket of two, so that frames
/// arriving a little early are not held back), otherwise as a keep-alive on the command
/// tick. Sans-IO, shared by the link task and the simulator's link model.
#[derive(Debug, Clone, Copy, Default)]
pub struct CommandPacer {
    last_sent_s: Option<f64>,
    /// Commands that may go out at once, at `last_sent_s`.
    tokens: f64,
    /// Sample time of the frame behind the request waiting to go out.
    pending: Option<f64>,
    last_sample_s: Option<f64>,
}

/// Commands the pacer lets out back to back.
const COMMAND_BURST: f64 = 2.0;

impl CommandPacer {
    /// A new request; `sample_s` is the sample time of the camera frame it was made from
    /// (`None`: not from a fresh frame, it waits for the tick).
    pub fn requested(&mut self, sample_s: Option<f64>) {
        if sample_s.is_some() && sample_s != self.last_sample_s {
            self.pending = sample_s;
            self.last_sample_s = sample_s;
        }
    }

    /// When the waiting request may go out, if one waits.
    pub fn due_s(&self, cfg: &LinkConfig) -> Option<f64> {
        self.pending?;
        Some(self.last_sent_s.map_or(f64::NEG_INFINITY, |t| t + (1.0 - self.tokens).max(0.0) / cfg.max_command_rate_hz))
    }

    fn tokens_at(&self, now_s: f64, cfg: &LinkConfig) -> f64 {
        self.last_sent_s.map_or(COMMAND_BURST, |t| {
            (self.tokens + (now_s - t).max(0.0) * cfg.max_command_rate_hz).min(COMMAND_BURST)
        })
    }

    /// On the command tick: true unless a command went out within the last ¾ period.
    pub fn keepalive_due(&self, now_s: f64, cfg: &LinkConfig) -> bool {
        self.last_sent_s.is_none_or(|t| now_s - t >= 0.75 / cfg.command_rate_hz)
    }

    /// A command went out at `now_s`; returns the sample time it answered, if any.
    pub fn sent(&mut self, now_s: f64, cfg: &LinkConfig) -> Option<f64> {
        self.tokens = (self.tokens_at(now_s, cfg) - 1.0).max(0.0);
        self.last_sent_s = Some(now_s);
        self.pending.take()
    }
}

/// When the last byte of what is written to the UART leaves it: bytes queue behind each
/// other at the line's byte time.
#[derive(Debug, Clone, Copy, Default)]
pub struct WireClock {
    free_at_s: f64,
}

impl WireClock {
    /// `bytes` written at `now_s`; returns when their last byte is on the wire.
    pub fn write(&mut self, now_s: f64, bytes: usize, baud: u32) -> f64 {
        let byte_s = 10.0 / baud.max(1) as f64; // 8N1: ten bits a byte
        self.free_at_s = self.free_at_s.max(now_s) + bytes as f64 * byte_s;
        self.free_at_s
    }
}

/// The command handed to the autopilot once control is given back to the RC pilot.
pub const RELEASE_TO_RC: CtrlInput = CtrlInput { pitch: 0, roll: 0, yaw: 0, thrust: 0, ctrl: 0 };

/// Clamps an ordinary stick command to the autopilot's ranges and the yaw limit.
pub fn clamp_sticks(c: CtrlInput) -> CtrlInput {
    CtrlInput {
        pitch: c.pitch.clamp(-2047, 2047),
        roll: c.roll.clamp(-2047, 2047),
        yaw: c.yaw.clamp(-YAW_CLAMP, YAW_CLAMP),
        thrust: c.thrust.clamp(0, 4095),
        ctrl: c.ctrl & ctrl::ALL_AXES,
    }
}

/// Which full yaw deflection (with thrust at minimum) switches the motors. The sources
/// disagree (docs: `ref/asctec-hl-protocol.md` §6.2), so the link tries the configured
/// sign first and the other one before giving up, checking LL_STATUS after each attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotorGesture {
    /// Yaw −2047 starts, +2047 stops (the HL SDK 2.0 example).
    #[default]
    Directional,
    /// Yaw −2047 toggles (the ccny and Clearpath drivers).
    ToggleLeft,
    /// Yaw +2047 toggles (the ETH HLP firmware).
    ToggleRight,
}

impl MotorGesture {
    /// The yaw stick of the first attempts to start (`start`) or stop the motors.
    pub fn yaw(self, start: bool) -> i16 {
        match (self, start) {
            (MotorGesture::Directional, true) | (MotorGesture::ToggleLeft, _) => -2047,
            (MotorGesture::Directional, false) | (MotorGesture::ToggleRight, _) => 2047,
        }
    }
}

/// A motor gesture in progress: which motor state it wants, which attempt it is on and
/// since when the current hold or pause runs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GestureRun {
    start: bool,
    attempt: u32,
    since_s: f64,
    holding: bool,
    /// All attempts failed: centred sticks until the request changes.
    given_up: bool,
}

/// Decides the bytes of one command tick: stick requests pass the clamp; gestures are
/// held until LL_STATUS reports the wanted motor state, retried, tried with the other
/// yaw sign, and given up (counted and logged) when none worked.
#[derive(Debug, Default)]
pub struct CommandScheduler {
    gesture: Option<GestureRun>,
    /// Gesture attempts that ended without the wanted motor state.
    pub gesture_attempts_failed: u64,
    /// Gestures given up after every attempt.
    pub gestures_failed: u64,
}

impl CommandScheduler {
    /// The CTRL_INPUT to write at `now_s` for `request` made `request_age_s` ago;
    /// `motors_running` is LL_STATUS's `flying` or `motors_on` (`None` before the first
    /// status).
    pub fn next(
        &mut self,
        request: AutopilotRequest,
        request_age_s: f64,
        motors_running: Option<bool>,
        cfg: &LinkConfig,
        now_s: f64,
    ) -> CtrlInput {
        let centred = CtrlInput { ctrl: ctrl::YAW | ctrl::THRUST, ..CtrlInput::default() };
        let start = match request {
            AutopilotRequest::Sticks(c) => {
                self.gesture = None;
                return if request_age_s > cfg.stale_request_s { RELEASE_TO_RC } else { clamp_sticks(c) };
            }
            AutopilotRequest::Release => {
                self.gesture = None;
                return RELEASE_TO_RC;
            }
            AutopilotRequest::StartMotors => true,
            AutopilotRequest::StopMotors => false,
        };
        if motors_running == Some(start) {
            self.gesture = None;
            return centred;
        }
        let run = match self.gesture {
            Some(g) if g.start == start => self.gesture.insert(g),
            _ => self.gesture.insert(GestureRun { start, attempt: 0, since_s: now_s, holding: true, given_up: false }),
        };
        if run.given_up {
            return centred;
        }
        if run.holding && now_s - run.since_s >= cfg.gesture_hold_s {
            run.holding = false;
            run.since_s = now_s;
        } else if !run.holding && now_s - run.since_s >= cfg.gesture_pause_s {
            let run = *run;
            self.attempt_failed(run, cfg);
            let g = self.gesture.as_mut().expect("set above");
            g.attempt += 1;
            g.since_s = now_s;
            g.holding = true;
            if g.attempt >= 2 * cfg.gesture_attempts.max(1) {
                g.given_up = true;
                self.gestures_failed += 1;
                tracing::error!(
                    "motor {} gesture given up after {} attempts with both yaw signs: LL_STATUS unchanged",
                    if start { "start" } else { "stop" },
                    g.attempt
                );
                return centred;
            }
        }
        let g = self.gesture.expect("set above");
        if !g.holding {
            return centred;
        }
        let first = cfg.motor_gesture.yaw(start);
        let yaw = if g.attempt < cfg.gesture_attempts.max(1) { first } else { -first };
        CtrlInput { yaw, ctrl: ctrl::YAW | ctrl::THRUST, ..CtrlInput::default() }
    }

    fn attempt_failed(&mut self, run: GestureRun, cfg: &LinkConfig) {
        self.gesture_attempts_failed += 1;
        let first = cfg.motor_gesture.yaw(run.start);
        let yaw = if run.attempt < cfg.gesture_attempts.max(1) { first } else { -first };
        tracing::warn!(
            "motor {} gesture (yaw {yaw:+}) attempt {} of {}: LL_STATUS unchanged",
            if run.start { "start" } else { "stop" },
            run.attempt + 1,
            2 * cfg.gesture_attempts.max(1)
        );
    }
}

/// A running link task and its channels.
pub struct LinkHandle {
    requests: watch::Sender<Requested>,
    telemetry: watch::Receiver<AutopilotTelemetry>,
    shutdown: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

/// The latest request as the link task sees it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Requested {
    /// What is asked.
    pub request: AutopilotRequest,
    /// When it was asked.
    pub made_s: f64,
    /// Sample time of the fresh frame it was made from.
    pub sample_s: Option<f64>,
}

impl Autopilot for LinkHandle {
    fn request(&self, request: AutopilotRequest, now_s: f64, sample_s: Option<f64>) {
        let _ = self.requests.send(Requested { request, made_s: now_s, sample_s });
    }

    fn telemetry(&self) -> AutopilotTelemetry {
        *self.telemetry.borrow()
    }
}

impl LinkHandle {
    /// Hands control back to the RC and waits (at most 2 s) for the task to end.
    pub async fn stop(self) {
        let _ = self.shutdown.send(true);
        let _ = tokio::time::timeout(Duration::from_secs(2), self.task).await;
    }
}

/// Spawns [`run`] on the current tokio runtime.
pub fn spawn<S, C, Fut>(connect: C, cfg: LinkConfig, origin: Instant) -> LinkHandle
where
    S: AsyncRead + AsyncWrite + Unpin + Send + 'static,
    C: FnMut() -> Fut + Send + 'static,
    Fut: std::future::Future<Output = std::io::Result<S>> + Send + 'static,
{
    let (req_tx, req_rx) =
        watch::channel(Requested { request: AutopilotRequest::Release, made_s: 0.0, sample_s: None });
    let (tel_tx, tel_rx) = watch::channel(AutopilotTelemetry::default());
    let (sd_tx, sd_rx) = watch::channel(false);
    let task = tokio::spawn(run(connect, cfg, req_rx, tel_tx, sd_rx, origin));
    LinkHandle { requests: req_tx, telemetry: tel_rx, shutdown: sd_tx, task }
}

/// Runs the link until `shutdown` turns true. `connect` opens the transport (a serial
/// port, a duplex stream); it is called again after every I/O error.
pub async fn run<S, C, Fut>(
    mut connect: C,
    cfg: LinkConfig,
    mut requests: watch::Receiver<Requested>,
    telemetry: watch::Sender<AutopilotTelemetry>,
    mut shutdown: watch::Receiver<bool>,
    origin: Instant,
) where
    S: AsyncRead + AsyncWrite + Unpin,
    C: FnMut() -> Fut,
    Fut: std::future::Future<Output = std::io::Result<S>>,
{
    let now_s = || origin.elapsed().as_secs_f64();
    let mut scheduler = CommandScheduler::default();
    let mut totals = DecodeStats::default();
    let mut reconnects = 0u64;
    loop {
        if *shutdown.borrow() {
            return;
        }
        let stream = match connect().await {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(error = %e, "autopilot link: cannot open, retrying");
                telemetry.send_modify(|t| t.connected = false);
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs_f64(cfg.reconnect_backoff_s)) => continue,
                    _ = shutdown.changed() => return,
                }
            }
        };
        let mut framed = Framed::new(stream, HostCodec::default());
        let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / cfg.command_rate_hz));
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut tick: u32 = 0;
        let mut last_rx_s = now_s();
        telemetry.send_modify(|t| {
            t.connected = true;
            t.reconnects = reconnects;
        });
        let mut pacer = CommandPacer::default();
        let mut wire = WireClock::default();
        let failed: std::io::Result<()> = loop {
            let due = pacer.due_s(&cfg).map(|t| origin + Duration::from_secs_f64(t.max(0.0)));
            tokio::select! {
                _ = ticker.tick() => {
                    let t = now_s();
                    if pacer.keepalive_due(t, &cfg) {
                        if let Err(e) = send_command(&mut framed, &mut scheduler, &mut pacer, &mut wire, &requests, &telemetry, &cfg, t).await {
                            break Err(e);
                        }
                    }
                    let mask = cfg.poll_mask(tick);
                    if mask != 0 {
                        if let Err(e) = framed.send(HostMessage::Poll(mask)).await { break Err(e); }
                        wire.write(t, super::codec::encode_poll(mask).len(), cfg.baud);
                    }
                    tick = tick.wrapping_add(1);
                    let stats = framed.codec().decoder.stats;
                    let lost = t - last_rx_s > cfg.telemetry_timeout_s;
                    telemetry.send_modify(|tm| {
                        tm.decode = add(totals, stats);
                        tm.gestures_failed = scheduler.gestures_failed;
                        tm.gesture_attempts_failed = scheduler.gesture_attempts_failed;
                        tm.link_ok = !lost;
                    });
                }
                changed = requests.changed() => {
                    if changed.is_err() {
                        // The control side is gone: the stale-request rule releases to the RC.
                        std::future::pending::<()>().await;
                    }
                    pacer.requested(requests.borrow_and_update().sample_s);
                }
                _ = tokio::time::sleep_until(due.unwrap_or_else(Instant::now)), if due.is_some() => {
                    let t = now_s();
                    if let Err(e) = send_command(&mut framed, &mut scheduler, &mut pacer, &mut wire, &requests, &telemetry, &cfg, t).await {
                        break Err(e);
                    }
                }
                msg = framed.next() => match msg {
                    Some(Ok(m)) => {
                        last_rx_s = now_s();
                        let t = last_rx_s;
                        telemetry.send_modify(|tm| apply(tm, m, t));
                    }
                    Some(Err(e)) => break Err(e),
                    None => break Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "autopilot port closed")),
                },
                _ = shutdown.changed() => {
                    // Hand control back to the RC pilot before leaving: three times, one
                    // command period apart, so that a corrupted byte cannot lose it.
                    for _ in 0..3 {
                        if framed.send(HostMessage::Ctrl(RELEASE_TO_RC)).await.is_err() {
                            break;
                        }
                        tokio::time::sleep(Duration::from_secs_f64(1.0 / cfg.command_rate_hz)).await;
                    }
                    return;
                }
            }
        };
        if let Err(e) = failed {
            tracing::warn!(error = %e, "autopilot link lost, reconnecting");
        }
        totals = add(totals, framed.codec().decoder.stats);
        reconnects += 1;
        telemetry.send_modify(|t| {
            t.connected = false;
            t.link_ok = false;
            t.reconnects = reconnects;
        });
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_secs_f64(cfg.reconnect_backoff_s)) => {}
            _ = shutdown.changed() => return,
        }
    }
}

/// Sends the command for the latest request and books it in the telemetry.
#[allow(clippy::too_many_arguments)]
async fn send_command<S: AsyncRead + AsyncWrite + Unpin>(
    framed: &mut Framed<S, HostCodec>,
    scheduler: &mut CommandScheduler,
    pacer: &mut CommandPacer,
    wire: &mut WireClock,
    requests: &watch::Receiver<Requested>,
    telemetry: &watch::Sender<AutopilotTelemetry>,
    cfg: &LinkConfig,
    t: f64,
) -> std::io::Result<()> {
    let req = *requests.borrow();
    let running = telemetry.borrow().motors_running();
    let cmd = scheduler.next(req.request, t - req.made_s, running, cfg, t);
    framed.send(HostMessage::Ctrl(cmd)).await?;
    let on_wire_s = wire.write(t, super::codec::CTRL_INPUT_LEN, cfg.baud);
    let sample = pacer.sent(t, cfg);
    telemetry.send_modify(|tm| {
        tm.last_command = Some(cmd);
        tm.commands_sent += 1;
        if let Some(s) = sample {
            tm.fresh_commands += 1;
            tm.sample_to_wire_s = Some(on_wire_s - s);
        }
    });
    Ok(())
}

fn add(a: DecodeStats, b: DecodeStats) -> DecodeStats {
    DecodeStats {
        frames: a.frames + b.frames,
        crc_errors: a.crc_errors + b.crc_errors,
        resyncs: a.resyncs + b.resyncs,
        dropped_bytes: a.dropped_bytes + b.dropped_bytes,
        checksum_errors: a.checksum_errors + b.checksum_errors,
    }
}

/// Folds one decoded message into the telemetry.
pub fn apply(t: &mut AutopilotTelemetry, m: VehicleMessage, now_s: f64) {
    match m {
        VehicleMessage::LlStatus(s) => t.ll_status = Some(s),
        VehicleMessage::ImuCalc(i) => {
            t.imu = Some(i);
            t.imu_t_s = now_s;
        }
        VehicleMessage::Rc(r) => t.rc = Some(r),
        VehicleMessage::Ack(_) => t.acks += 1,
        VehicleMessage::Other { .. } => {}
    }
    t.last_rx_s = now_s;
}

impl AutopilotTelemetry {
    /// Roll and pitch from IMU_CALCDATA, radians.
    pub fn attitude_rad(&self) -> Option<(f64, f64)> {
        self.imu.map(|i: ImuCalcData| {
            ((i.angle_roll_mdeg as f64 / 1000.0).to_radians(), (i.angle_nick_mdeg as f64 / 1000.0).to_radians())
        })
    }

    /// Heading from IMU_CALCDATA (0…360° counter-clockwise as the emulator reports it),
    /// radians.
    pub fn heading_rad(&self) -> Option<f64> {
        self.imu.map(|i| (i.angle_yaw_mdeg as f64 / 1000.0).to_radians())
    }

    /// Height rate (up) from IMU_CALCDATA's `dheight`, the autopilot's fusion of its
    /// pressure sensor and accelerometers, m/s.
    pub fn climb_mps(&self) -> Option<f64> {
        self.imu.map(|i| i.dheight_mmps as f64 / 1000.0)
    }

    /// Main battery voltage from LL_STATUS.
    pub fn battery_v(&self) -> Option<f64> {
        self.ll_status.map(|s: LlStatus| s.battery_voltage_1_mv as f64 / 1000.0)
    }

    /// Motors running: LL_STATUS's `flying` or `motors_on` (drivers read either);
    /// `None` before the first status.
    pub fn motors_running(&self) -> Option<bool> {
        self.ll_status.map(|s| s.flying != 0 || s.motors_on != 0)
    }

    /// Motors running, as far as known.
    pub fn flying(&self) -> bool {
        self.motors_running().unwrap_or(false)
    }

    /// The RC's serial switch as RC_DATA's channel reads it.
    pub fn serial_switch_on(&self) -> Option<bool> {
        self.rc.map(|r: RcData| r.serial_switch_on())
    }

    /// LL_STATUS's flightMode word.
    pub fn flight_mode(&self) -> Option<u16> {
        self.ll_status.map(|s| s.flight_mode)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fresh requests at `rate_hz` for a second: commands sent, and the worst wait.
    fn pace(rate_hz: f64) -> (u32, f64) {
        let cfg = LinkConfig::default();
        let mut p = CommandPacer::default();
        let (mut sent, mut worst) = (0, 0.0f64);
        let mut t = 0.0;
        while t < 1.0 {
            p.requested(Some(t));
            // The link serves the request as soon as it is due (1 ms resolution here).
            let due = p.due_s(&cfg).unwrap();
            let at = (due.max(t) * 1000.0).ceil() / 1000.0;
            if at < t + 1.0 / rate_hz {
                worst = worst.max(at - t);
                p.sent(at, &cfg);
                sent += 1;
            }
            t += 1.0 / rate_hz;
        }
        (sent, worst)
    }

    #[test]
    fn fresh_commands_go_out_at_once_within_the_rate_cap() {
        let (sent, worst) = pace(200.0);
        assert_eq!(sent, 200, "every fresh frame at the sensor's rate gets its command");
        assert!(worst <= 0.001 + 1e-9, "none waits: {worst}");
        let (sent, _) = pace(1000.0);
        assert!((249..=252).contains(&sent), "capped at 250 Hz: {sent}");
    }

    #[test]
    fn repeats_wait_for_the_keepalive_which_a_fresh_command_makes_unnecessary() {
        let cfg = LinkConfig::default();
        let mut p = CommandPacer::default();
        assert!(p.keepalive_due(0.0, &cfg));
        p.requested(None);
        assert_eq!(p.due_s(&cfg), None, "a request from a repeated frame waits");
        p.requested(Some(0.010));
        assert!(p.due_s(&cfg).is_some());
        assert_eq!(p.sent(0.011, &cfg), Some(0.010));
        p.requested(Some(0.010));
        assert_eq!(p.due_s(&cfg), None, "the same frame is answered once");
        assert!(!p.keepalive_due(0.020, &cfg));
        assert!(p.keepalive_due(0.011 + 0.016, &cfg));
    }

    #[test]
    fn bytes_queue_on_the_wire() {
        let mut w = WireClock::default();
        let byte_s = 10.0 / 57600.0;
        assert!((w.write(1.0, 17, 57600) - (1.0 + 17.0 * byte_s)).abs() < 1e-12);
        // Written 1 ms later, behind the first command's remaining 2 ms.
        assert!((w.write(1.001, 6, 57600) - (1.0 + 23.0 * byte_s)).abs() < 1e-12);
        assert!((w.write(2.0, 1, 57600) - (2.0 + byte_s)).abs() < 1e-12);
    }

    #[test]
    fn ordinary_commands_never_reach_the_gesture_yaw() {
        let c = clamp_sticks(CtrlInput { pitch: 3000, roll: -3000, yaw: -2047, thrust: 5000, ctrl: 0x7F });
        assert_eq!(c, CtrlInput { pitch: 2047, roll: -2047, yaw: -1700, thrust: 4095, ctrl: 0x0F });
    }

    #[test]
    fn stale_requests_release_control_to_rc() {
        let mut s = CommandScheduler::default();
        let cfg = LinkConfig::default();
        let req = AutopilotRequest::Sticks(CtrlInput { thrust: 2000, ctrl: 0x0F, ..Default::default() });
        assert_eq!(s.next(req, 0.01, Some(true), &cfg, 1.0).thrust, 2000);
        assert_eq!(s.next(req, 0.5, Some(true), &cfg, 1.0), RELEASE_TO_RC);
    }

    #[test]
    fn gesture_is_held_until_the_status_changes_retried_and_tried_with_the_other_sign() {
        let mut s = CommandScheduler::default();
        let cfg = LinkConfig::default();
        let c = s.next(AutopilotRequest::StartMotors, 0.0, Some(false), &cfg, 0.0);
        assert_eq!((c.yaw, c.thrust, c.ctrl), (-2047, 0, 0x0C));
        assert_eq!(s.next(AutopilotRequest::StartMotors, 0.0, Some(true), &cfg, 0.5).yaw, 0, "done");
        // The stop gesture never takes: +2047 twice, −2047 twice, centred in between.
        let mut yaws = Vec::new();
        let mut t = 1.0;
        while t < 8.0 {
            yaws.push((t, s.next(AutopilotRequest::StopMotors, 0.0, Some(true), &cfg, t).yaw));
            t += 0.02;
        }
        let at = |t0: f64| yaws.iter().find(|(t, _)| *t >= t0).map(|p| p.1);
        assert_eq!(at(1.1), Some(2047));
        assert_eq!(at(2.2), Some(0), "pause");
        assert_eq!(at(2.6), Some(2047), "second attempt");
        assert_eq!(at(4.1), Some(-2047), "the other sign");
        assert_eq!(at(5.6), Some(-2047));
        assert_eq!(at(7.5), Some(0), "given up");
        assert_eq!((s.gesture_attempts_failed, s.gestures_failed), (4, 1));
        // A new request starts afresh.
        assert_eq!(s.next(AutopilotRequest::Release, 0.0, Some(true), &cfg, 8.0), RELEASE_TO_RC);
        assert_eq!(s.next(AutopilotRequest::StopMotors, 0.0, Some(true), &cfg, 8.1).yaw, 2047);
        let toggle = LinkConfig { motor_gesture: MotorGesture::ToggleLeft, ..cfg };
        let mut s = CommandScheduler::default();
        assert_eq!(s.next(AutopilotRequest::StopMotors, 0.0, Some(true), &toggle, 0.0).yaw, -2047);
    }
}
