//! The host side of the autopilot link: a task that sends stick commands at a fixed rate,
//! polls telemetry on a schedule, runs the motor gesture, and reconnects after I/O errors.
//!
//! Link budget at 57600 baud 8N1 (5760 B/s): a 17-byte CTRL_INPUT takes 3.0 ms, so 50 Hz
//! commands use 850 B/s; polling LL_STATUS (27 B) + IMU_CALCDATA (103 B) at 25 Hz returns
//! 3250 B/s, RC_DATA (44 B) at 5 Hz another 220 B/s: 75 % of the return direction.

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
pub struct LinkConfig {
    pub command_rate_hz: f64,
    /// Poll LL_STATUS + IMU_CALCDATA every n-th command tick.
    pub status_poll_every: u32,
    /// Poll RC_DATA every n-th command tick.
    pub rc_poll_every: u32,
    /// Give up a motor gesture after this long.
    pub gesture_timeout_s: f64,
    /// A stick request older than this is stale: control is handed back to the RC.
    pub stale_request_s: f64,
    /// No telemetry for this long counts as a lost link.
    pub telemetry_timeout_s: f64,
    pub reconnect_backoff_s: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            command_rate_hz: 50.0,
            status_poll_every: 2,
            rc_poll_every: 10,
            gesture_timeout_s: 2.0,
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

/// Decides the bytes of one command tick: stick requests pass the clamp; gestures run
/// until LL_STATUS reports the wanted motor state or time out.
#[derive(Debug, Default)]
pub struct CommandScheduler {
    gesture_started_s: Option<f64>,
    pub gestures_failed: u64,
}

impl CommandScheduler {
    pub fn next(
        &mut self,
        request: AutopilotRequest,
        request_age_s: f64,
        flying: Option<bool>,
        cfg: &LinkConfig,
        now_s: f64,
    ) -> CtrlInput {
        let gesture = |yaw: i16| CtrlInput { yaw, ctrl: ctrl::YAW | ctrl::THRUST, ..CtrlInput::default() };
        let idle = CtrlInput { ctrl: ctrl::YAW | ctrl::THRUST, ..CtrlInput::default() };
        match request {
            AutopilotRequest::Sticks(c) => {
                self.gesture_started_s = None;
                if request_age_s > cfg.stale_request_s {
                    RELEASE_TO_RC
                } else {
                    clamp_sticks(c)
                }
            }
            AutopilotRequest::Release => {
                self.gesture_started_s = None;
                RELEASE_TO_RC
            }
            AutopilotRequest::StartMotors | AutopilotRequest::StopMotors => {
                let want_on = request == AutopilotRequest::StartMotors;
                if flying == Some(want_on) {
                    self.gesture_started_s = None;
                    return idle;
                }
                let t0 = *self.gesture_started_s.get_or_insert(now_s);
                if now_s - t0 > cfg.gesture_timeout_s {
                    if now_s - t0 - cfg.gesture_timeout_s < 1.0 / cfg.command_rate_hz {
                        self.gesture_failed();
                    }
                    idle
                } else {
                    gesture(if want_on { -2047 } else { 2047 })
                }
            }
        }
    }

    fn gesture_failed(&mut self) {
        self.gestures_failed += 1;
        tracing::warn!("motor gesture timed out: LL_STATUS.flying did not change");
    }
}

/// A running link task and its channels.
pub struct LinkHandle {
    requests: watch::Sender<(AutopilotRequest, f64)>,
    telemetry: watch::Receiver<AutopilotTelemetry>,
    shutdown: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Autopilot for LinkHandle {
    fn request(&self, request: AutopilotRequest, now_s: f64) {
        let _ = self.requests.send((request, now_s));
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
    let (req_tx, req_rx) = watch::channel((AutopilotRequest::Release, 0.0));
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
    mut requests: watch::Receiver<(AutopilotRequest, f64)>,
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
        let failed: std::io::Result<()> = loop {
            tokio::select! {
                _ = ticker.tick() => {
                    let t = now_s();
                    let (req, req_t) = *requests.borrow_and_update();
                    let flying = telemetry.borrow().ll_status.map(|s| s.flying != 0);
                    let cmd = scheduler.next(req, t - req_t, flying, &cfg, t);
                    if let Err(e) = framed.send(HostMessage::Ctrl(cmd)).await { break Err(e); }
                    let mask = cfg.poll_mask(tick);
                    if mask != 0 {
                        if let Err(e) = framed.send(HostMessage::Poll(mask)).await { break Err(e); }
                    }
                    tick = tick.wrapping_add(1);
                    let stats = framed.codec().decoder.stats;
                    let lost = t - last_rx_s > cfg.telemetry_timeout_s;
                    telemetry.send_modify(|tm| {
                        tm.last_command = Some(cmd);
                        tm.commands_sent += 1;
                        tm.decode = add(totals, stats);
                        tm.gestures_failed = scheduler.gestures_failed;
                        tm.link_ok = !lost;
                    });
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

    pub fn battery_v(&self) -> Option<f64> {
        self.ll_status.map(|s: LlStatus| s.battery_voltage_1_mv as f64 / 1000.0)
    }

    pub fn flying(&self) -> bool {
        self.ll_status.is_some_and(|s| s.flying != 0)
    }

    /// The RC's serial switch, from RC_DATA or LL_STATUS's flightMode.
    pub fn serial_switch_on(&self) -> Option<bool> {
        self.rc
            .map(|r: RcData| r.serial_switch_on())
            .or(self.ll_status.map(|s| s.flight_mode & super::codec::flight_mode::SERIAL_ENABLED != 0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn gesture_runs_until_flying_changes_or_times_out() {
        let mut s = CommandScheduler::default();
        let cfg = LinkConfig::default();
        let c = s.next(AutopilotRequest::StartMotors, 0.0, Some(false), &cfg, 0.0);
        assert_eq!(c.yaw, -2047);
        let c = s.next(AutopilotRequest::StartMotors, 0.0, Some(true), &cfg, 0.5);
        assert_eq!(c.yaw, 0);
        let c = s.next(AutopilotRequest::StopMotors, 0.0, Some(true), &cfg, 1.0);
        assert_eq!(c.yaw, 2047);
        let c = s.next(AutopilotRequest::StopMotors, 0.0, Some(true), &cfg, 3.01);
        assert_eq!(c.yaw, 0);
        assert_eq!(s.gestures_failed, 1);
    }
}
