//! The servos on their own thread: PWM writes (sysfs file writes, rppal ioctls) and ADC
//! reads are blocking, so they stay off the async runtime.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use irland_hal::servo::{PanTilt, ServoAngles};

pub struct ServoThread {
    command: Arc<Mutex<(f64, f64)>>,
    measured: Arc<Mutex<ServoAngles>>,
    stop: Arc<AtomicBool>,
    pub errors: Arc<AtomicU64>,
    join: Option<JoinHandle<()>>,
}

impl ServoThread {
    /// Drives `servos` at `rate_hz` from the latest command; on stop moves them to the
    /// safe pose before the outputs are dropped.
    pub fn spawn(mut servos: Box<dyn PanTilt>, rate_hz: f64, origin: Instant) -> std::io::Result<Self> {
        let command = Arc::new(Mutex::new((0.0, 0.0)));
        let measured = Arc::new(Mutex::new(ServoAngles::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let errors = Arc::new(AtomicU64::new(0));
        let (c, m, s, e) = (command.clone(), measured.clone(), stop.clone(), errors.clone());
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let join = std::thread::Builder::new().name("irland-servos".into()).spawn(move || {
            let now = || origin.elapsed().as_secs_f64();
            if let Err(err) = servos.safe_pose(now()) {
                tracing::error!(error = %err, "servos: cannot reach the safe pose");
            }
            let mut pacer = irland_hal::time::Pacer::new(period);
            while !s.load(Ordering::Relaxed) {
                let (pan, tilt) = *c.lock().unwrap_or_else(|p| p.into_inner());
                let t = now();
                let result = servos.command(pan, tilt, t).and_then(|_| servos.measured(t));
                match result {
                    Ok(a) => *m.lock().unwrap_or_else(|p| p.into_inner()) = a,
                    Err(err) => {
                        if e.fetch_add(1, Ordering::Relaxed) % 100 == 0 {
                            tracing::warn!(error = %err, "servo write/read failed");
                        }
                    }
                }
                pacer.wait();
            }
            if let Err(err) = servos.safe_pose(now()) {
                tracing::error!(error = %err, "servos: cannot reach the safe pose on shutdown");
            }
        })?;
        Ok(ServoThread { command, measured, stop, errors, join: Some(join) })
    }

    pub fn command(&self, pan_tilt_rad: (f64, f64)) {
        *self.command.lock().unwrap_or_else(|p| p.into_inner()) = pan_tilt_rad;
    }

    pub fn measured(&self) -> ServoAngles {
        *self.measured.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Safe pose, then stop.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}
