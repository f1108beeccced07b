//! The recorder on its own thread: the control loop hands each step's record over a
//! bounded channel and never waits for the disk; the thread writes, flushes on a timer
//! (what survives a `kill -9`) and flushes once more when the daemon stops.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::{Recorder, StepRecord};

/// Records the channel holds: four seconds at 250 Hz, far more than a disk hiccup.
const QUEUE_RECORDS: usize = 1024;
/// Longest a full queue is waited for before records are dropped.
pub const FULL_WAIT: Duration = Duration::from_millis(5);

pub struct RecorderThread {
    tx: Option<SyncSender<StepRecord>>,
    join: Option<JoinHandle<()>>,
    /// Records dropped because the queue was full (the disk stalled).
    pub dropped: u64,
    /// The last record was dropped: do not wait for the next.
    behind: bool,
}

impl RecorderThread {
    pub fn spawn(recorder: Recorder, flush_interval: Duration) -> std::io::Result<RecorderThread> {
        let (tx, rx) = mpsc::sync_channel(QUEUE_RECORDS);
        let join = std::thread::Builder::new()
            .name("irland-recorder".into())
            .spawn(move || write_records(recorder, rx, flush_interval))?;
        Ok(RecorderThread { tx: Some(tx), join: Some(join), dropped: 0, behind: false })
    }

    /// Queues a record. A full queue (the disk stalled, or a loop running faster than
    /// real time) is waited for once, at most [`FULL_WAIT`]; while the recorder stays
    /// behind, records are dropped at once and counted, so a dead disk never slows the
    /// loop. After a write error the thread has stopped and records are discarded (the
    /// error was logged once).
    pub fn record(&mut self, r: StepRecord) {
        let Some(tx) = &self.tx else { return };
        let mut r = r;
        let deadline = (!self.behind).then(|| Instant::now() + FULL_WAIT);
        loop {
            match tx.try_send(r) {
                Ok(()) => {
                    self.behind = false;
                    return;
                }
                Err(TrySendError::Full(back)) if deadline.is_some_and(|d| Instant::now() < d) => {
                    r = back;
                    std::thread::yield_now();
                }
                Err(TrySendError::Full(_)) => {
                    if self.dropped.is_multiple_of(1000) {
                        tracing::warn!(dropped = self.dropped + 1, "flight recorder behind: records dropped");
                    }
                    self.dropped += 1;
                    self.behind = true;
                    return;
                }
                Err(TrySendError::Disconnected(_)) => {
                    self.tx = None;
                    return;
                }
            }
        }
    }

    /// Writes what is queued, flushes and stops the thread.
    pub fn finish(mut self) {
        self.tx = None;
        if self.dropped > 0 {
            tracing::warn!(dropped = self.dropped, "flight recorder: records were dropped; the run cannot be replayed");
        }
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

fn write_records(mut recorder: Recorder, rx: Receiver<StepRecord>, flush_interval: Duration) {
    let mut last_flush = Instant::now();
    loop {
        let next = rx.recv_timeout(flush_interval.saturating_sub(last_flush.elapsed()));
        let written = match next {
            Ok(r) => recorder.append(&r),
            Err(RecvTimeoutError::Timeout) => Ok(()),
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let flushed = if last_flush.elapsed() >= flush_interval {
            last_flush = Instant::now();
            recorder.flush()
        } else {
            Ok(())
        };
        if let Err(e) = written.and(flushed) {
            tracing::error!(error = %e, dir = %recorder.dir().display(), "flight recorder: write failed; recording stops");
            return;
        }
    }
    if let Err(e) = recorder.flush() {
        tracing::error!(error = %e, "flight recorder: final flush failed");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(t_s: f64, event: &str) -> StepRecord {
        StepRecord {
            input: crate::record::inputs::InputRecord::blank(t_s),
            frame: None,
            flight: crate::record::FlightRecord { event: event.to_string(), ..crate::record::FlightRecord::blank(t_s) },
        }
    }

    #[test]
    fn records_reach_the_file_by_the_flush_timer_and_all_of_them_on_finish() {
        let root = tempfile::tempdir().unwrap();
        let recorder = Recorder::create(root.path(), 1 << 30).unwrap();
        let flight = recorder.dir().join("flight.csv");
        let mut w = RecorderThread::spawn(recorder, Duration::from_millis(20)).unwrap();
        w.record(record(0.0, "first"));
        std::thread::sleep(Duration::from_millis(200));
        assert!(std::fs::read_to_string(&flight).unwrap().contains("first"), "flushed by the timer");
        for i in 1..500 {
            w.record(record(i as f64 * 0.004, ""));
        }
        w.record(record(2.0, "last"));
        w.finish();
        let text = std::fs::read_to_string(&flight).unwrap();
        assert_eq!(text.lines().count(), 1 + 501, "header and every record");
        assert!(text.lines().last().unwrap().contains("last"));
    }
}
