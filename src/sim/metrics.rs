//! Error statistics in the layout of the paper's tables: mean, standard deviation and
//! largest absolute value of x, y, z (cm) and ψ (degrees).

use serde::{Deserialize, Serialize};

/// Running sums of an N-channel signal: count, sums, sums of squares and the largest
/// magnitude per channel.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sums<const N: usize> {
    n: u64,
    sum: [f64; N],
    sum_sq: [f64; N],
    max_abs: [f64; N],
}

impl<const N: usize> Default for Sums<N> {
    fn default() -> Self {
        Sums { n: 0, sum: [0.0; N], sum_sq: [0.0; N], max_abs: [0.0; N] }
    }
}

impl<const N: usize> Sums<N> {
    /// A sample with any channel not finite is left out whole.
    fn add(&mut self, v: [f64; N]) {
        if v.iter().any(|x| !x.is_finite()) {
            return;
        }
        self.n += 1;
        for (i, x) in v.iter().enumerate() {
            self.sum[i] += x;
            self.sum_sq[i] += x * x;
            self.max_abs[i] = self.max_abs[i].max(x.abs());
        }
    }

    fn merge(&mut self, o: &Self) {
        self.n += o.n;
        for i in 0..N {
            self.sum[i] += o.sum[i];
            self.sum_sq[i] += o.sum_sq[i];
            self.max_abs[i] = self.max_abs[i].max(o.max_abs[i]);
        }
    }

    /// Mean, standard deviation and largest magnitude per channel, to 0.01.
    fn moments(&self) -> [[f64; N]; 3] {
        let n = self.n.max(1) as f64;
        let mean: [f64; N] = std::array::from_fn(|i| self.sum[i] / n);
        let std: [f64; N] = std::array::from_fn(|i| (self.sum_sq[i] / n - mean[i] * mean[i]).max(0.0).sqrt());
        [mean, std, self.max_abs].map(|a| a.map(round2))
    }
}

/// Running sums of one four-channel error signal (x, y, z, yaw).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorAcc(Sums<4>);

impl ErrorAcc {
    /// Adds one sample: metres for x, y, z and radians for yaw (stored as cm and degrees).
    pub fn add(&mut self, dx_m: f64, dy_m: f64, dz_m: f64, dyaw_rad: f64) {
        self.0.add([dx_m * 100.0, dy_m * 100.0, dz_m * 100.0, dyaw_rad.to_degrees()]);
    }

    pub fn merge(&mut self, o: &ErrorAcc) {
        self.0.merge(&o.0);
    }

    pub fn stats(&self) -> PhaseStats {
        let c = |a: [f64; 4]| Channels { x_cm: a[0], y_cm: a[1], z_cm: a[2], yaw_deg: a[3] };
        let [mean, std, max_abs] = self.0.moments();
        PhaseStats { samples: self.0.n, mean: c(mean), std: c(std), max_abs: c(max_abs) }
    }
}

fn round2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Channels {
    pub x_cm: f64,
    pub y_cm: f64,
    pub z_cm: f64,
    pub yaw_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhaseStats {
    pub samples: u64,
    pub mean: Channels,
    pub std: Channels,
    pub max_abs: Channels,
}

/// The phases reported, in the paper's order.
pub const PHASES: [&str; 4] = ["departure", "tracking", "approach", "landing"];

/// One accumulator per phase.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseAccs(pub [ErrorAcc; 4]);

impl PhaseAccs {
    pub fn merge(&mut self, o: &PhaseAccs) {
        for i in 0..4 {
            self.0[i].merge(&o.0[i]);
        }
    }
}

/// Running sums of the commanded tilt (pitch and roll, degrees) over one phase: what the
/// accuracy costs. Estimation noise the controller passes on to the sticks shakes the
/// vehicle and its camera and drains the battery, and none of it shows in the position
/// errors once the attitude loop has filtered it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TiltAcc(Sums<2>);

impl TiltAcc {
    pub fn add(&mut self, pitch_deg: f64, roll_deg: f64) {
        self.0.add([pitch_deg, roll_deg]);
    }

    pub fn merge(&mut self, o: &TiltAcc) {
        self.0.merge(&o.0);
    }

    pub fn stats(&self) -> TiltStats {
        let c = |a: [f64; 2]| PitchRoll { pitch_deg: a[0], roll_deg: a[1] };
        let [mean, std, max_abs] = self.0.moments();
        TiltStats { samples: self.0.n, mean: c(mean), std: c(std), max_abs: c(max_abs) }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PitchRoll {
    pub pitch_deg: f64,
    pub roll_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TiltStats {
    pub samples: u64,
    pub mean: PitchRoll,
    pub std: PitchRoll,
    pub max_abs: PitchRoll,
}

/// One tilt accumulator per phase.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseTilts(pub [TiltAcc; 4]);

impl PhaseTilts {
    pub fn merge(&mut self, o: &PhaseTilts) {
        for i in 0..4 {
            self.0[i].merge(&o.0[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_and_max() {
        let mut a = ErrorAcc::default();
        a.add(0.01, 0.0, 0.0, 0.0);
        a.add(0.03, 0.0, 0.0, 0.0);
        let mut b = ErrorAcc::default();
        b.add(-0.02, 0.0, 0.0, f64::NAN);
        b.add(-0.02, 0.0, 0.0, 0.0);
        a.merge(&b);
        let s = a.stats();
        assert_eq!(s.samples, 3);
        assert!((s.mean.x_cm - 0.67).abs() < 0.01);
        assert_eq!(s.max_abs.x_cm, 3.0);
        assert!(s.std.x_cm > 2.0);
    }

    #[test]
    fn tilt_mean_spread_and_largest() {
        let mut a = TiltAcc::default();
        for roll in [4.0, -4.0, 4.0, -4.0] {
            a.add(1.0, roll);
        }
        let mut b = TiltAcc::default();
        b.add(f64::NAN, 0.0);
        b.add(1.0, -10.0);
        a.merge(&b);
        let s = a.stats();
        assert_eq!(s.samples, 5);
        assert_eq!((s.mean.pitch_deg, s.std.pitch_deg), (1.0, 0.0), "a steady lean has no spread");
        assert_eq!(s.mean.roll_deg, -2.0);
        assert!((s.std.roll_deg - 28.8f64.sqrt()).abs() < 0.01, "{}", s.std.roll_deg);
        assert_eq!(s.max_abs.roll_deg, 10.0);
    }
}
