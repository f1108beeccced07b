//! PID with a second-derivative term, anti-windup, dt guards and NaN rejection.

use serde::{Deserialize, Serialize};

/// Gains and limits of one PID. Units follow the loop (e.g. m → m/s² for position).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Gain on the error's second derivative (the paper's K_d').
    #[serde(default)]
    pub kdd: f64,
    /// Bound of the integral term's contribution.
    pub i_limit: f64,
    /// Bound of the output.
    pub out_limit: f64,
    /// Time constant of the low-pass on a differenced error rate (0: none). A measured
    /// rate passed to [`Pid::step`] is used as it is.
    #[serde(default)]
    pub d_filter_s: f64,
}

impl PidGains {
    /// Checks the gains; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        let all = [
            ("kp", self.kp),
            ("ki", self.ki),
            ("kd", self.kd),
            ("kdd", self.kdd),
            ("i_limit", self.i_limit),
            ("out_limit", self.out_limit),
            ("d_filter_s", self.d_filter_s),
        ];
        if let Some((field, _)) = all.iter().find(|(_, g)| !g.is_finite() || *g < 0.0) {
            return Err((field, "gains and limits must be finite and not negative"));
        }
        if self.out_limit == 0.0 {
            return Err(("out_limit", "must be positive"));
        }
        Ok(())
    }
}

/// Longest step the controller integrates over; longer gaps restart the derivative.
pub const MAX_DT_S: f64 = 0.25;

/// PID state.
#[derive(Debug, Clone)]
pub struct Pid {
    pub gains: PidGains,
    integral: f64,
    prev: Option<(f64, f64, f64)>, // (t, error, error rate)
    dd_filtered: f64,
    output: f64,
    /// The integral is held (neither grows nor decays) while set.
    pub hold_integral: bool,
}

impl Pid {
    pub fn new(gains: PidGains) -> Self {
        Pid { gains, integral: 0.0, prev: None, dd_filtered: 0.0, output: 0.0, hold_integral: false }
    }

    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.prev = None;
        self.dd_filtered = 0.0;
        self.output = 0.0;
    }

    pub fn integral_term(&self) -> f64 {
        self.gains.ki * self.integral
    }

    /// One step. `rate` is the error's time derivative when it is measured (e.g. from
    /// a velocity estimate); otherwise it is differenced. A non-finite input leaves the
    /// state untouched and repeats the last output.
    pub fn step(&mut self, error: f64, rate: Option<f64>, now_s: f64) -> f64 {
        if !error.is_finite() || !now_s.is_finite() || rate.is_some_and(|r| !r.is_finite()) {
            return self.output;
        }
        let g = self.gains;
        let dt = self.prev.map(|(t, _, _)| now_s - t).filter(|dt| *dt > 1e-6 && *dt <= MAX_DT_S);
        let de = match (rate, dt, self.prev) {
            (Some(r), _, _) => r,
            (None, Some(dt), Some((_, e0, de0))) => {
                let raw = (error - e0) / dt;
                de0 + dt / (dt + g.d_filter_s) * (raw - de0)
            }
            _ => 0.0,
        };
        if let (Some(dt), Some((_, _, de0))) = (dt, self.prev) {
            let dd = (de - de0) / dt;
            // First-order filter (~20 ms) on the noisy second difference.
            let a = dt / (dt + 0.02);
            self.dd_filtered += a * (dd - self.dd_filtered);
        } else {
            self.dd_filtered = 0.0;
        }
        let unclamped_pd = g.kp * error + g.kd * de + g.kdd * self.dd_filtered;
        if let Some(dt) = dt {
            // Conditional integration: stop integrating into a saturated output.
            let trial = unclamped_pd + g.ki * (self.integral + error * dt);
            let saturating = trial.abs() > g.out_limit && trial.signum() == error.signum();
            if !saturating && !self.hold_integral && g.ki > 0.0 {
                self.integral = (self.integral + error * dt).clamp(-g.i_limit / g.ki, g.i_limit / g.ki);
            }
        }
        self.prev = Some((now_s, error, de));
        self.output = (unclamped_pd + g.ki * self.integral).clamp(-g.out_limit, g.out_limit);
        self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> PidGains {
        PidGains { kp: 2.0, ki: 1.0, kd: 0.5, kdd: 0.0, i_limit: 1.0, out_limit: 3.0, d_filter_s: 0.0 }
    }

    #[test]
    fn proportional_and_derivative_terms() {
        let mut p = Pid::new(PidGains { ki: 0.0, ..gains() });
        assert_eq!(p.step(1.0, None, 0.0), 2.0);
        // error falls by 0.1 in 0.1 s: rate −1 → 2·0.9 − 0.5
        assert!((p.step(0.9, None, 0.1) - 1.3).abs() < 1e-12);
        assert!((p.step(0.9, Some(2.0), 0.2) - 2.8).abs() < 1e-12);
    }

    #[test]
    fn integral_is_bounded_and_does_not_wind_up() {
        let mut p = Pid::new(gains());
        for i in 0..10_000 {
            p.step(10.0, Some(0.0), i as f64 * 0.01);
        }
        // saturated at +3; error reverses: output must leave saturation at once
        assert!(p.integral_term() <= 1.0 + 1e-12);
        let out = p.step(-1.0, Some(0.0), 100.01);
        assert!(out < 0.0, "{out}");
    }

    #[test]
    fn zero_and_huge_dt_do_not_blow_up() {
        let mut p = Pid::new(gains());
        p.step(1.0, None, 1.0);
        let a = p.step(2.0, None, 1.0); // dt = 0
        assert!(a.is_finite() && a <= 3.0);
        let b = p.step(2.0, None, 100.0); // gap: derivative restarts
        assert!(b.is_finite());
    }

    #[test]
    fn nan_input_repeats_the_last_output() {
        let mut p = Pid::new(gains());
        let a = p.step(0.5, None, 0.0);
        assert_eq!(p.step(f64::NAN, None, 0.01), a);
        assert_eq!(p.step(0.5, Some(f64::INFINITY), 0.02), a);
        assert!(p.step(0.5, None, 0.03).is_finite());
    }

    #[test]
    fn second_derivative_term_reacts_to_acceleration() {
        let mut p = Pid::new(PidGains { kp: 0.0, ki: 0.0, kd: 0.0, kdd: 1.0, ..gains() });
        let mut out = 0.0;
        for i in 0..50 {
            let t = i as f64 * 0.004;
            out = p.step(0.5 * t * t, None, t); // constant second derivative 1
        }
        assert!((out - 1.0).abs() < 0.05, "{out}");
    }
}
