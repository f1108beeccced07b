//! The daemon: device threads, the autopilot link task and the control step per camera
//! frame, wired as in DESIGN §3; latest values travel on `watch`, frames on `mpsc`.

pub mod cameras;
pub mod devices;
pub mod metrics;
pub mod servo_thread;
pub mod status;

use std::future::Future;
use std::time::{Duration, Instant};

use irland_hal::asctec::{Autopilot, AutopilotRequest};
use irland_hal::camera::thread::CameraEvent;

use crate::config::Config;
use crate::groundstation::{self, FromControl, Snapshot, ToControl};
use crate::mission::{Command, State};
use crate::record::frames::RawFrame;
use crate::record::writer::RecorderThread;
use crate::record::{FlightRecord, Recorder};
use crate::stack::{FlightStack, FrameInput, VehicleInput};
use status::Status;

/// Telemetry attitude older than this is not used.
const ATTITUDE_FRESH_S: f64 = 0.08;

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exit {
    /// SIGTERM/SIGINT: the safe sequence ran.
    Signal,
    /// Landed with motors off (`daemon.exit_after_landing`).
    Landed,
    /// `daemon.max_run_s` passed.
    Timeout,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    pub exit: Exit,
    pub final_state: State,
    /// Simulation: touchdown point relative to the pad (x, y), metres.
    pub touchdown_m: Option<(f64, f64)>,
    pub transitions: Vec<String>,
    pub performance: metrics::Performance,
}

/// `STATUSTEXT` severity of entering a state.
fn severity_of(state: State) -> mavlink::dialects::common::MavSeverity {
    use mavlink::dialects::common::MavSeverity;
    match state {
        State::Lost | State::Manual => MavSeverity::MAV_SEVERITY_WARNING,
        _ => MavSeverity::MAV_SEVERITY_INFO,
    }
}

/// A servo error keeps the servos reported unhealthy this long.
const SERVO_ERROR_MEMORY_S: f64 = 1.0;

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
    fn update(&mut self, now_s: f64, frame: bool, servo_errors: u64, stale: Duration) {
        if frame {
            self.last_frame_s = Some(now_s);
        }
        if servo_errors != self.servo_errors {
            self.servo_errors = servo_errors;
            self.last_servo_error_s = Some(now_s);
        }
        self.camera_ok = self.last_frame_s.is_some_and(|t| now_s - t <= stale.as_secs_f64());
        self.servos_ok = !self.last_servo_error_s.is_some_and(|t| now_s - t <= SERVO_ERROR_MEMORY_S);
    }
}

fn notify(state: sd_notify::NotifyState) {
    // Outside systemd there is no socket; that is fine.
    let _ = sd_notify::notify(&[state]);
}

/// Runs the daemon until `shutdown` resolves, the mission ends (when configured) or the
/// run times out.
pub async fn run(cfg: Config, shutdown: impl Future<Output = ()>) -> anyhow::Result<RunReport> {
    let origin = Instant::now();
    let tunables = cfg.tunables().map_err(anyhow::Error::msg)?;
    // The link opens before the devices: a bad address or key leaves them untouched.
    let mut gcs = match cfg.groundstation.enabled() {
        true => Some(groundstation::start(&cfg.groundstation, tunables, origin).await?),
        false => None,
    };
    let mut dev = devices::open(&cfg, origin)?;
    notify(sd_notify::NotifyState::Ready);
    let watchdog = sd_notify::watchdog_enabled();
    let mut last_watchdog = Instant::now();

    let mut recorder = match &cfg.record.dir {
        Some(d) => {
            let r = Recorder::create(d, cfg.record.max_total_mb * 1024 * 1024)?;
            tracing::info!(dir = %r.dir().display(), "recording");
            Some(RecorderThread::spawn(r, Duration::from_millis(cfg.record.flush_interval_ms))?)
        }
        None => None,
    };
    let mut stack = FlightStack::new(tunables.stack);
    let mut commands: std::collections::VecDeque<(u64, Command)> = Default::default();
    let mut health = Health::default();
    let mut status = Status::default();
    let mut transitions = Vec::new();
    let mut landing_started_s = None;
    let stale = Duration::from_millis(cfg.daemon.camera_stale_ms);
    let mut camera_errors = 0u64;
    let mut latency = metrics::Histogram::default();
    let mut poll_interval = metrics::Histogram::default();
    let mut last_poll_s: Option<f64> = None;
    let cpu_start = metrics::cpu_seconds();
    tokio::pin!(shutdown);

    let exit = loop {
        let event = tokio::select! {
            biased;
            _ = &mut shutdown => break Exit::Signal,
            ev = dev.frames.recv() => ev,
            _ = tokio::time::sleep(stale) => None,
        };
        let now = origin.elapsed().as_secs_f64();
        let frame = match event {
            Some(CameraEvent::Frame(f)) => Some(f),
            Some(CameraEvent::Error(e)) => {
                camera_errors += 1;
                if camera_errors % 250 == 1 {
                    tracing::warn!(error = %e, count = camera_errors, "camera read failed");
                }
                None
            }
            None => None,
        };
        let tel = dev.autopilot.telemetry();
        let servo = dev.servos.measured();
        let fresh = now - tel.imu_t_s <= ATTITUDE_FRESH_S;
        let input = FrameInput {
            t_sample_s: frame.map_or(now, |f| f.t_sample_s),
            slots: frame.map_or([None; 4], |f| f.slots),
            repeated: frame.is_some_and(|f| f.repeated),
            pan_rad: frame.and_then(|f| f.mount_rad).map_or(servo.pan_rad, |m| m.0),
            tilt_rad: frame.and_then(|f| f.mount_rad).map_or(servo.tilt_rad, |m| m.1),
            attitude_rad: tel.attitude_rad().filter(|_| fresh),
            imu_heading_rad: tel.heading_rad().filter(|_| fresh),
        };
        let vehicle = VehicleInput { flying: tel.flying(), serial_switch_on: tel.serial_switch_on().unwrap_or(false) };
        // Safe point: between two steps, requests from the ground station take effect.
        let mut param_note = None;
        if let Some(link) = gcs.as_mut() {
            while let Ok(req) = link.to_control.try_recv() {
                match req {
                    ToControl::Command { id, command } => commands.push_back((id, command)),
                    ToControl::Tunables { stack: new, note } => {
                        stack.set_config(*new);
                        tracing::info!("{note}");
                        param_note = Some(note);
                    }
                }
            }
        }
        let command = commands.pop_front();
        let out = stack.step(&input, &vehicle, command.map(|c| c.1), now);
        dev.autopilot.request(out.request, now);
        if let Some(f) = frame {
            latency.add(origin.elapsed().as_secs_f64() - f.t_sample_s);
            if let Some(t) = last_poll_s {
                poll_interval.add(f.t_sample_s - t);
            }
            last_poll_s = Some(f.t_sample_s);
        }
        dev.servos.command(out.pan_tilt_rad);
        if let Some(sim) = &dev.sim {
            sim.set_carrier_fast(out.state == State::Tracking);
        }
        status.update(now, &out, tel.battery_v(), tel.link_ok);
        health.update(now, frame.is_some(), dev.servos.errors.load(std::sync::atomic::Ordering::Relaxed), stale);
        if let Some(link) = &gcs {
            if let Some((id, cmd)) = command {
                link.tell(FromControl::CommandResult { id, refusal: out.refused.filter(|r| r.command == cmd) });
            }
            if let Some(t) = &out.transition {
                link.tell(FromControl::Text {
                    severity: severity_of(t.to),
                    text: format!("state: {}: {}", t.to, t.reason),
                });
            }
            link.publish(Snapshot {
                t_s: now,
                state: out.state,
                flying: tel.flying(),
                attitude_rad: input.attitude_rad,
                heading_rad: input.imu_heading_rad,
                position_m: out.motion.map(|m| m.position_m).or(out.estimate.as_ref().ok().map(|e| e.position_m)),
                velocity_mps: out.motion.map(|m| m.velocity_mps),
                yaw_rad: out.yaw_rad,
                confidence: out.estimate.as_ref().ok().map(|e| e.confidence),
                setpoint_m: out.setpoint,
                pad_m: stack.config().mission.landing_position(),
                battery_v: tel.battery_v(),
                camera_ok: health.camera_ok,
                servos_ok: health.servos_ok,
                autopilot_ok: tel.link_ok,
            });
        }
        if let Some(t) = &out.transition {
            tracing::info!(from = %t.from, to = %t.to, reason = %t.reason, "state: {}", t.to);
            transitions.push(format!("{:.2} {} -> {}: {}", t.at_s, t.from, t.to, t.reason));
            if t.to == State::Landing {
                landing_started_s = Some(now);
            }
        }
        if let Some(r) = recorder.as_mut() {
            let raw = RawFrame {
                t_s: input.t_sample_s,
                slots: input.slots,
                pan_rad: input.pan_rad,
                tilt_rad: input.tilt_rad,
                attitude_rad: input.attitude_rad,
            };
            let rec = FlightRecord {
                t_s: now,
                state: out.state.name(),
                frame: frame.is_some_and(|f| !f.repeated).then_some(raw),
                frame_t_s: input.t_sample_s,
                spots: input.slots.iter().flatten().count(),
                estimate: out.estimate.as_ref().ok().map(|e| (e.position_m, e.yaw_rad, e.confidence)),
                setpoint: out.setpoint,
                command: match out.request {
                    AutopilotRequest::Sticks(c) => Some(c),
                    _ => None,
                },
                pan_tilt_rad: (servo.pan_rad, servo.tilt_rad),
                attitude_rad: input.attitude_rad,
                battery_v: tel.battery_v(),
                flying: tel.flying(),
                event: out
                    .transition
                    .as_ref()
                    .map(|t| format!("state: {} ({})", t.to, t.reason))
                    .or(param_note)
                    .unwrap_or_default(),
            };
            r.record(rec);
        }
        // The service watchdog is fed only by a healthy loop: frames arriving, link up.
        if let Some(period) = watchdog {
            if frame.is_some() && tel.link_ok && last_watchdog.elapsed() >= period / 3 {
                notify(sd_notify::NotifyState::Watchdog);
                last_watchdog = Instant::now();
            }
        }
        if cfg.daemon.exit_after_landing && out.state == State::Landed && !tel.flying() {
            break Exit::Landed;
        }
        if cfg.daemon.max_run_s > 0.0 && now > cfg.daemon.max_run_s {
            break Exit::Timeout;
        }
    };
    status.finish();
    let final_state = stack.state();
    if let Some(link) = gcs.take() {
        let c = link.stop().await;
        tracing::info!(
            malformed = c.link.malformed,
            signature_rejected = c.link.signature_rejected,
            rate_limited = c.link.rate_limited,
            "ground-station link counters"
        );
    }

    // Safe sequence. In flight the daemon hands control back to the RC pilot (the
    // autopilot's manual insists a pilot stands by); on the deck nothing moves.
    notify(sd_notify::NotifyState::Stopping);
    if final_state.airborne() {
        tracing::warn!("stopping in flight: serial control released to the RC pilot");
    }
    dev.autopilot.request(AutopilotRequest::Release, origin.elapsed().as_secs_f64());
    tokio::time::sleep(Duration::from_millis(60)).await;
    dev.autopilot.stop().await;
    dev.servos.stop();
    dev.camera.stop();
    if let Some(r) = recorder.take() {
        r.finish();
    }
    let touchdown_m = dev.sim.as_ref().and_then(|s| {
        let w = s.world.lock().unwrap_or_else(|p| p.into_inner());
        let t0 = landing_started_s?;
        w.contacts.iter().find(|c| c.on_deck && c.t_s >= t0).map(|c| (c.offset_m.x, c.offset_m.y))
    });
    if let Some(s) = dev.sim.take() {
        s.stop();
    }
    let wall = origin.elapsed().as_secs_f64();
    let both = |h: &metrics::Histogram| h.quantile_ms(0.5).zip(h.quantile_ms(0.99));
    let performance = metrics::Performance {
        latency_ms: both(&latency),
        poll_interval_ms: both(&poll_interval),
        resident_mb: metrics::resident_mb(),
        cpu_percent: metrics::cpu_seconds().zip(cpu_start).map(|(b, a)| 100.0 * (b - a) / wall.max(1e-9)),
        frames: latency.count(),
    };
    tracing::info!("{performance}");
    Ok(RunReport { exit, final_state, touchdown_m, transitions, performance })
}
