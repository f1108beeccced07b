//! Run-time measurements the daemon reports when it stops: latency from a frame's sample
//! time to the command request built from it, the camera's poll intervals, resident
//! memory and CPU. Fixed-size histograms, so the control path does not allocate.

/// Histogram of durations in 10 µs bins up to 100 ms (longer ones land in the last bin).
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Box<[u32; 10_000]>,
    count: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram { bins: Box::new([0; 10_000]), count: 0 }
    }
}

impl Histogram {
    pub fn add(&mut self, seconds: f64) {
        if !seconds.is_finite() || seconds < 0.0 {
            return;
        }
        let bin = ((seconds * 1e5) as usize).min(self.bins.len() - 1);
        self.bins[bin] += 1;
        self.count += 1;
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q`-quantile in milliseconds (upper edge of its bin).
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let target = (q * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, n) in self.bins.iter().enumerate() {
            seen += *n as u64;
            if seen >= target {
                return Some((i + 1) as f64 * 0.01);
            }
        }
        Some(self.bins.len() as f64 * 0.01)
    }
}

/// Resident memory of this process, MB (Linux).
pub fn resident_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = status.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// CPU time (user + system) used by this process so far, seconds (Linux, 100 Hz ticks).
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name in parentheses; utime and stime are 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// What a run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Performance {
    /// Frame sample time → command request, p50 / p99, ms.
    pub latency_ms: Option<(f64, f64)>,
    /// Frame sample time → last byte of the command on the wire, p50 / p99, ms.
    pub sample_to_wire_ms: Option<(f64, f64)>,
    /// Interval between camera polls, p50 / p99, ms.
    pub poll_interval_ms: Option<(f64, f64)>,
    pub resident_mb: Option<f64>,
    /// CPU time over wall time, % of one core.
    pub cpu_percent: Option<f64>,
    pub frames: u64,
    /// Stick commands written to the autopilot per second, on average.
    pub commands_per_s: f64,
}

impl std::fmt::Display for Performance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let pair = |p: Option<(f64, f64)>| p.map_or("–".into(), |(a, b)| format!("p50 {a:.2} ms, p99 {b:.2} ms"));
        write!(
            f,
            "{} frames; {:.0} commands/s; sample → command request {}; sample → command on the wire {}; \
             camera poll interval {}; resident {}; CPU {}",
            self.frames,
            self.commands_per_s,
            pair(self.latency_ms),
            pair(self.sample_to_wire_ms),
            pair(self.poll_interval_ms),
            self.resident_mb.map_or("–".into(), |m| format!("{m:.1} MB")),
            self.cpu_percent.map_or("–".into(), |c| format!("{c:.1} % of a core")),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = Histogram::default();
        for i in 0..1000 {
            h.add(i as f64 * 1e-5); // 0 … 9.99 ms
        }
        assert!((h.quantile_ms(0.5).unwrap() - 5.0).abs() < 0.02);
        assert!((h.quantile_ms(0.99).unwrap() - 9.9).abs() < 0.02);
        h.add(f64::NAN);
        h.add(5.0);
        assert_eq!(h.count(), 1001);
        assert!(Histogram::default().quantile_ms(0.5).is_none());
        assert!(resident_mb().unwrap() > 0.0);
        assert!(cpu_seconds().unwrap() >= 0.0);
    }
}
