//! The camera's polling thread: blocking I²C stays off the async runtime.
//!
//! The thread polls at a fixed rate on absolute deadlines (no drift), stamps each frame
//! with the middle of its read, and hands it over with `try_send`, so a slow consumer
//! costs dropped frames (counted) but never a late poll.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use super::{IrCamera, IrFrame};

/// What the camera thread reports.
#[derive(Debug, Clone)]
pub enum CameraEvent {
    Frame(IrFrame),
    /// A failed poll; the driver re-initialises on its own after a burst of these.
    Error(String),
}

/// Counters of the camera thread.
#[derive(Debug, Default)]
pub struct CameraStats {
    pub polls: AtomicU64,
    pub errors: AtomicU64,
    pub dropped: AtomicU64,
}

/// A running camera thread; dropping it does not stop it, [`CameraThread::stop`] does.
pub struct CameraThread {
    stop: Arc<AtomicBool>,
    pub stats: Arc<CameraStats>,
    join: Option<JoinHandle<()>>,
}

impl CameraThread {
    /// Starts polling `camera` at `rate_hz`; times are seconds since `origin`.
    pub fn spawn<C>(
        mut camera: C,
        rate_hz: f64,
        origin: Instant,
        tx: mpsc::Sender<CameraEvent>,
    ) -> std::io::Result<Self>
    where
        C: IrCamera + Send + 'static,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(CameraStats::default());
        let (stop_t, stats_t) = (stop.clone(), stats.clone());
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let join = std::thread::Builder::new().name("irland-camera".into()).spawn(move || {
            let mut pacer = crate::time::Pacer::new(period);
            while !stop_t.load(Ordering::Relaxed) {
                let before = Instant::now();
                let result = camera.read_frame(before.duration_since(origin).as_secs_f64());
                let after = Instant::now();
                stats_t.polls.fetch_add(1, Ordering::Relaxed);
                let event = match result {
                    Ok(mut frame) => {
                        let mid = before + (after - before) / 2;
                        frame.t_sample_s = mid.duration_since(origin).as_secs_f64();
                        CameraEvent::Frame(frame)
                    }
                    Err(e) => {
                        stats_t.errors.fetch_add(1, Ordering::Relaxed);
                        CameraEvent::Error(e.to_string())
                    }
                };
                match tx.try_send(event) {
                    Ok(()) => {}
                    Err(mpsc::error::TrySendError::Full(_)) => {
                        stats_t.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(mpsc::error::TrySendError::Closed(_)) => break,
                }
                pacer.wait();
            }
        })?;
        Ok(CameraThread { stop, stats, join: Some(join) })
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

/// Opens the real sensor on a Linux I²C bus (e.g. `/dev/i2c-1`).
pub fn open_linux(
    path: &str,
    sensitivity: super::pixart::Sensitivity,
    flips: super::AxisFlips,
) -> Result<
    super::pixart::PixArt<linux_embedded_hal::I2cdev, linux_embedded_hal::Delay>,
    linux_embedded_hal::i2cdev::linux::LinuxI2CError,
> {
    let bus = linux_embedded_hal::I2cdev::new(path)?;
    Ok(super::pixart::PixArt::new(bus, linux_embedded_hal::Delay, sensitivity, flips))
}
