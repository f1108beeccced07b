//! The servo driver loop, in two drivers around one tick: a thread for real PWM and ADC
//! (sysfs file writes, rppal ioctls and I²C reads block) and a tokio task for the
//! simulated servos, which then run on tokio's clock like the rest of the simulated world.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use irland_hal::servo::feedback::ModelFeedback;
use irland_hal::servo::{AngleFeedback, PanTilt, ServoAngles};

/// What the control loop and the driver loop share.
struct Shared {
    command: Mutex<(f64, f64)>,
    measured: Mutex<ServoAngles>,
    /// The reading before `measured`, to interpolate between the two.
    previous: Mutex<ServoAngles>,
    stop: AtomicBool,
    errors: AtomicU64,
    /// Takes over from the last good reading when the feedback fails: a stale angle kept
    /// forever would tilt every estimate by the servos' travel since.
    model: Mutex<ModelFeedback>,
}

impl Default for Shared {
    fn default() -> Self {
        Shared {
            command: Mutex::default(),
            measured: Mutex::default(),
            previous: Mutex::default(),
            stop: AtomicBool::default(),
            errors: AtomicU64::default(),
            model: Mutex::new(ModelFeedback::new(0.015)),
        }
    }
}

impl Shared {
    /// Writes the latest command and reads the angles back; a failed read reports the
    /// servo model's angles instead (and counts, and warns).
    fn tick(&self, servos: &mut dyn PanTilt, now_s: f64) {
        let (pan, tilt) = *self.command.lock().unwrap_or_else(|p| p.into_inner());
        let mut model = self.model.lock().unwrap_or_else(|p| p.into_inner());
        let measured = match servos.command(pan, tilt, now_s).and_then(|_| servos.measured(now_s)) {
            Ok(a) => {
                model.follow((a.pan_rad, a.tilt_rad), a.t_sample_s);
                a
            }
            Err(err) => {
                if self.errors.fetch_add(1, Ordering::Relaxed).is_multiple_of(100) {
                    tracing::warn!(error = %err, "servo write/read failed: the servo model stands in for the feedback");
                }
                model.read((pan, tilt), now_s).unwrap_or(ServoAngles {
                    t_sample_s: now_s,
                    pan_rad: pan,
                    tilt_rad: tilt,
                })
            }
        };
        let mut latest = self.measured.lock().unwrap_or_else(|p| p.into_inner());
        *self.previous.lock().unwrap_or_else(|p| p.into_inner()) = *latest;
        *latest = measured;
    }
}

/// The angles at `t_s` from two readings: interpolated between them, extrapolated at most
/// one reading interval beyond the newer (the servo tick is 20 ms, a camera frame 4 ms:
/// without this the mount angle used for a frame could be up to a tick old).
fn angles_at(previous: ServoAngles, latest: ServoAngles, t_s: f64) -> ServoAngles {
    let dt = latest.t_sample_s - previous.t_sample_s;
    if dt.is_nan() || dt <= 1e-6 {
        return latest;
    }
    let f = ((t_s - previous.t_sample_s) / dt).clamp(0.0, 2.0);
    let lerp = |a: f64, b: f64| a + (b - a) * f;
    ServoAngles {
        t_sample_s: t_s,
        pan_rad: lerp(previous.pan_rad, latest.pan_rad),
        tilt_rad: lerp(previous.tilt_rad, latest.tilt_rad),
    }
}

fn safe_pose(servos: &mut dyn PanTilt, now_s: f64, when: &str) {
    if let Err(err) = servos.safe_pose(now_s) {
        tracing::error!(error = %err, "servos: cannot reach the safe pose {when}");
    }
}

/// The safe pose's pulses are held this long before the outputs are released: an SG90-class
/// servo sweeps 180° in ~0.3 s, and released at once it would go limp where it was.
const SAFE_POSE_SETTLE: Duration = Duration::from_millis(500);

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
            std::thread::sleep(SAFE_POSE_SETTLE);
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
            tokio::time::sleep(SAFE_POSE_SETTLE).await;
        });
        ServoDriver { shared, runner: Runner::Task(task) }
    }

    pub fn command(&self, pan_tilt_rad: (f64, f64)) {
        *self.shared.command.lock().unwrap_or_else(|p| p.into_inner()) = pan_tilt_rad;
    }

    pub fn measured(&self) -> ServoAngles {
        *self.shared.measured.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The angles at `t_s` (a camera frame's sample time), from the last two readings.
    pub fn measured_at(&self, t_s: f64) -> ServoAngles {
        let previous = *self.shared.previous.lock().unwrap_or_else(|p| p.into_inner());
        angles_at(previous, self.measured(), t_s)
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

#[cfg(test)]
mod tests {
    use super::*;
    use irland_hal::servo::ServoError;

    /// Servos whose feedback reads 0.1 rad once, then fails.
    struct FailingFeedback {
        reads: u32,
    }

    impl PanTilt for FailingFeedback {
        fn command(&mut self, _pan: f64, _tilt: f64, _now_s: f64) -> Result<(), ServoError> {
            Ok(())
        }
        fn measured(&mut self, now_s: f64) -> Result<ServoAngles, ServoError> {
            self.reads += 1;
            match self.reads {
                1 => Ok(ServoAngles { t_sample_s: now_s, pan_rad: 0.1, tilt_rad: 0.1 }),
                _ => Err(ServoError::Feedback("AIN0: no conversion after 40 polls".into())),
            }
        }
        fn safe_pose(&mut self, _now_s: f64) -> Result<(), ServoError> {
            Ok(())
        }
    }

    #[tokio::test(start_paused = true)]
    async fn on_stop_the_safe_pose_is_held_before_the_outputs_are_released() {
        use irland_hal::servo::mock::MockServos;
        use irland_hal::servo::{ServoCalibration, ServoPanTilt};
        let cal = ServoCalibration::default();
        let mock = MockServos::new(cal, cal, 600.0, 0.0, 1);
        let pair = ServoPanTilt::new((mock.output(0), cal), (mock.output(1), cal), mock.clone(), (0.0, 0.0));
        let origin = tokio::time::Instant::now();
        let driver = ServoDriver::spawn_task(Box::new(pair), 50.0, origin);
        driver.command((0.8, 0.5));
        tokio::time::sleep(Duration::from_millis(500)).await;
        let t = origin.elapsed().as_secs_f64();
        assert!(mock.true_angles(t).0 > 0.7, "following the command");
        let asked = tokio::time::Instant::now();
        driver.stop().await;
        assert!(asked.elapsed() >= SAFE_POSE_SETTLE, "released only after the settle time");
        let (pan, tilt) = mock.true_angles(origin.elapsed().as_secs_f64());
        assert!(pan.abs() < 1e-6 && tilt.abs() < 1e-6, "at the safe pose: {pan} {tilt}");
    }

    #[test]
    fn frame_times_get_interpolated_angles_and_extrapolation_is_bounded() {
        let a = ServoAngles { t_sample_s: 1.00, pan_rad: 0.10, tilt_rad: 0.0 };
        let b = ServoAngles { t_sample_s: 1.02, pan_rad: 0.20, tilt_rad: -0.2 };
        let at = |t| angles_at(a, b, t);
        assert!((at(1.01).pan_rad - 0.15).abs() < 1e-12 && (at(1.01).tilt_rad + 0.1).abs() < 1e-12);
        assert!((at(1.03).pan_rad - 0.25).abs() < 1e-12, "a frame after the last reading");
        assert!((at(1.50).pan_rad - 0.30).abs() < 1e-12, "at most one interval ahead");
        assert_eq!(at(0.90).pan_rad, 0.10, "never before the older reading");
        assert_eq!(angles_at(b, b, 1.1), b, "one reading: as it is");
    }

    #[test]
    fn failed_feedback_falls_back_to_the_model_from_the_last_good_reading() {
        let shared = Shared::default();
        let mut servos = FailingFeedback { reads: 0 };
        shared.tick(&mut servos, 0.0);
        *shared.command.lock().unwrap() = (0.5, -0.2);
        shared.tick(&mut servos, 0.01);
        let m = *shared.measured.lock().unwrap();
        assert!(m.pan_rad > 0.1 && m.pan_rad < 0.5, "moving from 0.1 towards 0.5: {m:?}");
        for i in 2..20 {
            shared.tick(&mut servos, i as f64 * 0.02);
        }
        let m = *shared.measured.lock().unwrap();
        assert!((m.pan_rad - 0.5).abs() < 1e-3 && (m.tilt_rad + 0.2).abs() < 1e-3, "settled: {m:?}");
        assert_eq!(shared.errors.load(Ordering::Relaxed), 19, "every failed read counted");
    }
}
