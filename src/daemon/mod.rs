//! The daemon: device pollers, the autopilot link task, the ground-station task and the
//! control task, wired as in DESIGN §3. The control task owns the [`ControlLoop`]: it
//! waits for the next camera event (or the camera time-out), gathers the latest
//! telemetry, servo angles and ground-station requests, steps the loop and hands its
//! outputs on. Everything reads tokio's clock, so under a paused runtime the whole daemon
//! runs in simulated time (docs/architecture.md says why the loop is one task).

pub mod cameras;
pub mod devices;
pub mod marker;
pub mod metrics;
pub mod servos;
pub mod status;

use std::future::Future;
use std::time::Duration;

use irland_hal::asctec::{Autopilot, AutopilotRequest};
use irland_hal::camera::thread::CameraEvent;
use tokio::sync::watch;
use tokio::time::Instant;

use crate::config::Config;
use crate::control_loop::{CameraInput, ControlLoop, LoopConfig, LoopExit, LoopInput, TelemetryInput};
use crate::groundstation::{self, LinkHandle as GcsLink};
use crate::mission::State;
use crate::record::inputs::InputRecord;
use crate::record::writer::RecorderThread;
use crate::record::{Recorder, StepRecord};
use devices::Opened;
use status::Status;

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
    pub transitions: Vec<crate::mission::Transition>,
    /// The run folder, when recording.
    pub record_dir: Option<std::path::PathBuf>,
    pub performance: metrics::Performance,
}

fn notify(state: sd_notify::NotifyState) {
    // Outside systemd there is no socket; that is fine.
    let _ = sd_notify::notify(&[state]);
}

/// What the control task owns while it runs, and hands back when it ends.
struct ControlTask {
    control: ControlLoop,
    dev: Opened,
    gcs: Option<GcsLink>,
    recorder: Option<RecorderThread>,
    marker: Option<marker::AirborneMarker>,
    camera_stale: Duration,
    origin: Instant,
    latency: metrics::Histogram,
    sample_to_wire: metrics::Histogram,
    poll_interval: metrics::Histogram,
}

impl ControlTask {
    /// Steps the loop per camera event until it decides to exit or `stop` turns true.
    async fn run(mut self, mut stop: watch::Receiver<bool>) -> (Self, Exit) {
        let watchdog = sd_notify::watchdog_enabled();
        let mut last_watchdog = self.origin;
        let mut status = Status::default();
        let mut last_poll_s: Option<f64> = None;
        let mut step: u64 = 0;
        let mut fresh_commands_seen = 0;
        let exit = loop {
            let event = tokio::select! {
                biased;
                _ = stop.wait_for(|s| *s) => break Exit::Signal,
                ev = self.dev.frames.recv() => ev,
                _ = tokio::time::sleep(self.camera_stale) => None,
            };
            let now = self.origin.elapsed().as_secs_f64();
            let camera = match event {
                Some(CameraEvent::Frame(f)) => CameraInput::Frame(f),
                Some(CameraEvent::Error(e)) => {
                    tracing::debug!(error = %e, "camera read failed");
                    CameraInput::Error
                }
                None => CameraInput::Missing,
            };
            let tel = self.dev.autopilot.telemetry();
            // The mount angles at the frame's sample time, not at the last servo tick.
            let servo = match camera {
                CameraInput::Frame(f) => self.dev.servos.measured_at(f.t_sample_s),
                _ => self.dev.servos.measured(),
            };
            let mut requests = Vec::new();
            if let Some(link) = self.gcs.as_mut() {
                while let Ok(req) = link.to_control.try_recv() {
                    requests.push(req);
                }
            }
            let input = LoopInput {
                now_s: now,
                camera,
                telemetry: TelemetryInput::from(&tel),
                servo_rad: (servo.pan_rad, servo.tilt_rad),
                servo_errors: self.dev.servos.errors(),
                requests,
            };
            let input_record = self.recorder.as_ref().map(|_| InputRecord::new(step, &input));
            step += 1;
            let out = self.control.step(input);
            let fresh_sample = match camera {
                CameraInput::Frame(f) if !f.repeated => Some(f.t_sample_s),
                _ => None,
            };
            self.dev.autopilot.request(out.request, now, fresh_sample);
            if tel.fresh_commands != fresh_commands_seen {
                fresh_commands_seen = tel.fresh_commands;
                if let Some(s) = tel.sample_to_wire_s {
                    self.sample_to_wire.add(s);
                }
            }
            if let CameraInput::Frame(f) = camera {
                self.latency.add(self.origin.elapsed().as_secs_f64() - f.t_sample_s);
                if let Some(t) = last_poll_s {
                    self.poll_interval.add(f.t_sample_s - t);
                }
                last_poll_s = Some(f.t_sample_s);
            }
            self.dev.servos.command(out.pan_tilt_rad);
            if let Some(m) = self.marker.as_mut() {
                m.update(out.stack.state.airborne(), now);
            }
            if let Some(sim) = &self.dev.sim {
                sim.set_carrier_fast(out.stack.state == State::Tracking);
            }
            status.update(now, &out.stack, tel.battery_v(), tel.link_ok);
            if let Some(link) = &self.gcs {
                for msg in out.to_gcs {
                    link.tell(msg);
                }
                link.publish(out.snapshot);
            }
            if let (Some(r), Some(input)) = (self.recorder.as_mut(), input_record) {
                r.record(StepRecord { input, frame: out.raw_frame, flight: out.record });
            }
            // The service watchdog is fed by the control loop's liveness alone: device
            // health is the mission's business, not a reason for systemd to restart us.
            if let Some(period) = watchdog {
                if last_watchdog.elapsed() >= period / 3 {
                    notify(sd_notify::NotifyState::Watchdog);
                    last_watchdog = Instant::now();
                }
            }
            match out.exit {
                Some(LoopExit::Landed) => break Exit::Landed,
                Some(LoopExit::Timeout) => break Exit::Timeout,
                None => {}
            }
        };
        status.finish();
        (self, exit)
    }
}

/// Runs the daemon until `shutdown` resolves, the mission ends (when configured) or the
/// run times out.
pub async fn run(cfg: Config, shutdown: impl Future<Output = ()>) -> anyhow::Result<RunReport> {
    let origin = Instant::now();
    let mut tunables = cfg.tunables().map_err(anyhow::Error::msg)?;
    let (marker, was_flying) = match &cfg.daemon.state_dir {
        Some(dir) => {
            let (m, found) = marker::AirborneMarker::open(dir)
                .map_err(|e| anyhow::anyhow!("daemon.state_dir {}: {e}", dir.display()))?;
            (Some(m), found)
        }
        None => (None, false),
    };
    if was_flying {
        // The last run ended in the air: no automatic take-off; motors found running are
        // taken over with the pattern in view, else left to the pilot (never stopped).
        tracing::warn!("started again in flight (airborne marker): no automatic take-off");
        tunables.stack.mission.auto_takeoff = false;
        tunables.stack.mission.takeoff_on_switch = false;
    }
    // The link opens before the devices: a bad address or key leaves them untouched.
    let gcs = match cfg.groundstation.enabled() {
        true => Some(groundstation::start(&cfg.groundstation, tunables, origin).await?),
        false => None,
    };
    let dev = devices::open(&cfg, origin)?;
    notify(sd_notify::NotifyState::Ready);

    let recorder = match &cfg.record.dir {
        Some(d) => {
            let r = Recorder::create(d, cfg.record.max_total_mb * 1024 * 1024)?;
            r.write_config(&cfg.with_tunables(&tunables))?;
            tracing::info!(dir = %r.dir().display(), "recording");
            Some((
                r.dir().to_path_buf(),
                RecorderThread::spawn(r, Duration::from_millis(cfg.record.flush_interval_ms))?,
            ))
        }
        None => None,
    };
    let (record_dir, recorder) = recorder.unzip();
    let cpu_start = metrics::cpu_seconds();
    let mut control = ControlLoop::new(tunables.stack, LoopConfig::of(&cfg));
    if was_flying {
        control.announce("restarted in flight: taking over if the pattern is in view, else the RC pilot keeps it");
    }
    let task = ControlTask {
        control,
        dev,
        gcs,
        recorder,
        marker,
        camera_stale: Duration::from_millis(cfg.daemon.camera_stale_ms),
        origin,
        latency: metrics::Histogram::default(),
        sample_to_wire: metrics::Histogram::default(),
        poll_interval: metrics::Histogram::default(),
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut running = tokio::spawn(task.run(stop_rx));
    tokio::pin!(shutdown);
    let ended = tokio::select! {
        biased;
        r = &mut running => r,
        _ = &mut shutdown => {
            let _ = stop_tx.send(true);
            running.await
        }
    };
    let (task, exit) = ended.map_err(|e| anyhow::anyhow!("control task failed: {e}"))?;
    let ControlTask { control, mut dev, gcs, recorder, latency, sample_to_wire, poll_interval, .. } = task;
    let final_state = control.state();
    if let Some(link) = gcs {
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
    let commands_per_s = dev.autopilot.telemetry().commands_sent as f64 / origin.elapsed().as_secs_f64().max(1e-9);
    dev.autopilot.request(AutopilotRequest::Release, origin.elapsed().as_secs_f64(), None);
    tokio::time::sleep(Duration::from_millis(60)).await;
    dev.autopilot.stop().await;
    dev.servos.stop().await;
    dev.camera.stop();
    if let Some(r) = recorder {
        r.finish();
    }
    let touchdown_m = dev.sim.as_ref().and_then(|s| {
        let w = s.world.lock().unwrap_or_else(|p| p.into_inner());
        let t0 = control.landing_started_s()?;
        w.contacts.iter().find(|c| c.on_deck && c.t_s >= t0).map(|c| (c.offset_m.x, c.offset_m.y))
    });
    if let Some(s) = dev.sim.take() {
        s.stop();
    }
    let wall = origin.elapsed().as_secs_f64();
    let both = |h: &metrics::Histogram| h.quantile_ms(0.5).zip(h.quantile_ms(0.99));
    let performance = metrics::Performance {
        latency_ms: both(&latency),
        sample_to_wire_ms: both(&sample_to_wire),
        poll_interval_ms: both(&poll_interval),
        resident_mb: metrics::resident_mb(),
        cpu_percent: metrics::cpu_seconds().zip(cpu_start).map(|(b, a)| 100.0 * (b - a) / wall.max(1e-9)),
        frames: latency.count(),
        commands_per_s,
    };
    tracing::info!("{performance}");
    Ok(RunReport {
        exit,
        final_state,
        touchdown_m,
        transitions: control.transitions().to_vec(),
        record_dir,
        performance,
    })
}
