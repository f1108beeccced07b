//! The camera's poller, in two drivers around one poll: a thread for a sensor on a real
//! bus (blocking I²C stays off the async runtime) and a tokio task for sources that never
//! block (the emulator, a replayed file, the bench's UDP stream), which then run on tokio's
//! clock — paused in tests, so a whole mission flies in simulated time.
//!
//! Both poll at a fixed rate on absolute deadlines (no drift), stamp each frame with the
//! middle of its read, and hand it over with `try_send`, so a slow consumer costs dropped
//! frames (counted) but never a late poll.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use super::{IrCamera, IrFrame};

/// What the camera thread reports.
#[derive(Debug, Clone)]
pub enum CameraEvent {
    /// A frame read.
    Frame(IrFrame),
    /// A failed poll; the driver re-initialises on its own after a burst of these.
    Error(String),
}

/// Counters of the camera poller.
#[derive(Debug, Default)]
pub struct CameraStats {
    /// Reads attempted.
    pub polls: AtomicU64,
    /// Reads that failed.
    pub errors: AtomicU64,
    /// Events the consumer had no room for.
    pub dropped: AtomicU64,
}

/// One poll at `now_s()`, stamped with the middle of the read, handed to `tx`. False once
/// the receiver is gone.
fn poll_once<C: IrCamera>(
    camera: &mut C,
    now_s: impl Fn() -> f64,
    stats: &CameraStats,
    tx: &mpsc::Sender<CameraEvent>,
) -> bool {
    let before = now_s();
    let result = camera.read_frame(before);
    let after = now_s();
    stats.polls.fetch_add(1, Ordering::Relaxed);
    let event = match result {
        Ok(mut frame) => {
            frame.t_sample_s = before + (after - before) / 2.0;
            CameraEvent::Frame(frame)
        }
        Err(e) => {
            stats.errors.fetch_add(1, Ordering::Relaxed);
            CameraEvent::Error(e.to_string())
        }
    };
    match tx.try_send(event) {
        Ok(()) => true,
        Err(mpsc::error::TrySendError::Full(_)) => {
            stats.dropped.fetch_add(1, Ordering::Relaxed);
            true
        }
        Err(mpsc::error::TrySendError::Closed(_)) => false,
    }
}

/// A running camera thread; dropping it does not stop it, [`CameraThread::stop`] does.
pub struct CameraThread {
    stop: Arc<AtomicBool>,
    /// Poll, error and drop counters.
    pub stats: Arc<CameraStats>,
    join: Option<JoinHandle<()>>,
}

impl CameraThread {
    /// Starts polling `camera` at `rate_hz` on a thread; times are seconds since `origin`
    /// on the system's monotonic clock.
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
            let now_s = || origin.elapsed().as_secs_f64();
            while !stop_t.load(Ordering::Relaxed) && poll_once(&mut camera, now_s, &stats_t, &tx) {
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

/// A camera polled by a tokio task on tokio's clock; [`CameraTask::stop`] ends it.
pub struct CameraTask {
    /// Poll, error and drop counters.
    pub stats: Arc<CameraStats>,
    task: tokio::task::JoinHandle<()>,
}

impl CameraTask {
    /// Starts polling `camera` at `rate_hz` on the current runtime; times are seconds
    /// since `origin`. Only for sources whose reads never block.
    pub fn spawn<C>(mut camera: C, rate_hz: f64, origin: tokio::time::Instant, tx: mpsc::Sender<CameraEvent>) -> Self
    where
        C: IrCamera + Send + 'static,
    {
        let stats = Arc::new(CameraStats::default());
        let stats_t = stats.clone();
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let task = tokio::spawn(async move {
            let mut ticker = tokio::time::interval(period);
            ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let now_s = || origin.elapsed().as_secs_f64();
            loop {
                ticker.tick().await;
                if !poll_once(&mut camera, now_s, &stats_t, &tx) {
                    break;
                }
            }
        });
        CameraTask { stats, task }
    }

    /// Ends the task.
    pub fn stop(self) {
        self.task.abort();
    }
}

/// Opens the real sensor on a Linux I²C bus (e.g. `/dev/i2c-1`).
pub fn open_linux(
    path: &str,
    sensitivity: super::pixart::Sensitivity,
    flips: super::AxisFlips,
) -> Result<
    super::pixart::PixArt<crate::linux_i2c::LinuxI2c, linux_embedded_hal::Delay>,
    linux_embedded_hal::i2cdev::linux::LinuxI2CError,
> {
    let bus = crate::linux_i2c::LinuxI2c::open(path)?;
    Ok(super::pixart::PixArt::new(bus, linux_embedded_hal::Delay, sensitivity, flips))
}
