//! Sample times. Every measurement carries the time it was taken, in seconds on a
//! monotonic clock whose origin the daemon (or the simulator) chooses.

/// Seconds on the run's monotonic clock.
pub type Seconds = f64;
