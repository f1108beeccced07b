//! Sample times. Every measurement carries the time it was taken, in seconds on a
//! monotonic clock whose origin the daemon (or the simulator) chooses.

/// Seconds on the run's monotonic clock.
pub type Seconds = f64;

use std::time::{Duration, Instant};

/// Paces a loop on absolute deadlines, so that the period does not drift with the loop's
/// own run time; after an overrun of more than a period it re-anchors instead of
/// bursting to catch up.
#[derive(Debug, Clone, Copy)]
pub struct Pacer {
    period: Duration,
    deadline: Instant,
}

impl Pacer {
    /// A pacer whose first deadline is one `period` from now.
    pub fn new(period: Duration) -> Self {
        Pacer { period, deadline: Instant::now() }
    }

    /// Sleeps until the next deadline.
    pub fn wait(&mut self) {
        self.deadline += self.period;
        let now = Instant::now();
        if self.deadline > now {
            std::thread::sleep(self.deadline - now);
        } else if now - self.deadline > self.period {
            self.deadline = now;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_average_period() {
        let mut p = Pacer::new(Duration::from_millis(2));
        let t0 = Instant::now();
        for _ in 0..50 {
            p.wait();
        }
        let ms = t0.elapsed().as_secs_f64() * 1000.0;
        assert!((95.0..140.0).contains(&ms), "{ms} ms for 50 × 2 ms");
    }
}
