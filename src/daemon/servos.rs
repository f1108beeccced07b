//! The servo driver loop, in two drivers around one tick: a thread for real PWM and ADC
//! (sysfs file writes, rppal ioctls and I²C reads block) and a tokio task for the
//! simulated servos, which then run on tokio's clock like the rest of the simulated world.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use irland_hal::servo::{PanTilt, ServoAngles};

/// What the control loop and the driver loop share.
#[derive(Default)]
struct Shared {
    command: Mutex<(f64, f64)>,
    measured: Mutex<ServoAngles>,
    stop: AtomicBool,
    errors: AtomicU64,
}

impl Shared {
    /// Writes the latest command and reads the angles back.
    fn tick(&self, servos: &mut dyn PanTilt, now_s: f64) {
        let (pan, tilt) = *self.command.lock().unwrap_or_else(|p| p.into_inner());
        match servos.command(pan, tilt, now_s).and_then(|_| servos.measured(now_s)) {
            Ok(a) => *self.measured.lock().unwrap_or_else(|p| p.into_inner()) = a,
            Err(err) => {
                if self.errors.fetch_add(1, Ordering::Relaxed).is_multiple_of(100) {
                    tracing::warn!(error = %err, "servo write/read failed");
                }
            }
        }
    }
}

fn safe_pose(servos: &mut dyn PanTilt, now_s: f64, when: &str) {
    if let Err(err) = servos.safe_pose(now_s) {
        tracing::error!(error = %err, "servos: cannot reach the safe pose {when}");
    }
}

enum Runner {
    Thread(std::thread::JoinHandle<()>),
    Task(tokio::task::JoinHandle<()>),
}

/// The running servo loop: moves to the safe pose at once, then drives the servos from
/// the latest command; on stop moves them to the safe pose before the outputs are dropped.
pub struct ServoDriver {
    shared: Arc<Shared>,
    runner: Runner,
}

impl ServoDriver {
    /// Drives `servos` at `rate_hz` on a thread; times are seconds since `origin`.
    pub fn spawn_thread(
        mut servos: Box<dyn PanTilt>,
        rate_hz: f64,
        origin: std::time::Instant,
    ) -> std::io::Result<Self> {
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let join = std::thread::Builder::new().name("irland-servos".into()).spawn(move || {
            let now = || origin.elapsed().as_secs_f64();
            safe_pose(servos.as_mut(), now(), "at start");
            let mut pacer = irland_hal::time::Pacer::new(period);
            while !s.stop.load(Ordering::Relaxed) {
                s.tick(servos.as_mut(), now());
                pacer.wait();
            }
            safe_pose(servos.as_mut(), now(), "on shutdown");
        })?;
        Ok(ServoDriver { shared, runner: Runner::Thread(join) })
    }

    /// Drives `servos` at `rate_hz` from a task on the current runtime (servos whose
    /// calls never block); times are seconds since `origin` on tokio's clock.
    pub fn spawn_task(mut servos: Box<dyn PanTilt>, rate_hz: f64, origin: tokio::time::Instant) -> Self {
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let task = tokio::spawn(async move {
            let now = || origin.elapsed().as_secs_f64();
            safe_pose(servos.as_mut(), now(), "at start");
            let mut ticker = tokio::time::interval(period);
            ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            while !s.stop.load(Ordering::Relaxed) {
                ticker.tick().await;
                s.tick(servos.as_mut(), now());
            }
            safe_pose(servos.as_mut(), now(), "on shutdown");
        });
        ServoDriver { shared, runner: Runner::Task(task) }
    }

    pub fn command(&self, pan_tilt_rad: (f64, f64)) {
        *self.shared.command.lock().unwrap_or_else(|p| p.into_inner()) = pan_tilt_rad;
    }

    pub fn measured(&self) -> ServoAngles {
        *self.shared.measured.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Write or read errors so far.
    pub fn errors(&self) -> u64 {
        self.shared.errors.load(Ordering::Relaxed)
    }

    /// Safe pose, then stop.
    pub async fn stop(self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        match self.runner {
            Runner::Thread(j) => {
                let _ = tokio::task::spawn_blocking(move || j.join()).await;
            }
            Runner::Task(t) => {
                let _ = t.await;
            }
        }
    }
}
