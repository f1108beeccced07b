//! Whether the autopilot's height rate can be trusted for a blind hold.
//!
//! IMU_CALCDATA's `dheight` is documented in mm/s but not with a sign, and a firmware
//! that counts it downwards or in other units would turn the blind hold's height feedback
//! into a push away from the hold. So it is used only once it has been seen to agree with
//! the camera: while the pattern is in view the vertical velocities of both are compared
//! (the carrier moves on the ground, so the relative vertical velocity is the UAV's own)
//! over the last seconds. Both are noisy, the camera's velocity as much as the autopilot's
//! rate, so neither one-sided least-squares slope is the scale: the autopilot's rate on
//! the camera's is pulled towards 0 by the camera's noise (0.5 where the scale is 1, in
//! some flights of the realistic world), the other way round away from it. Their
//! geometric mean (the reduced-major-axis slope, the ratio of the two RMS values with the
//! sign of their covariance) is pulled by neither alone. A slope near 1, a clearly
//! positive correlation and enough vertical motion to judge are agreement.

/// Memory of the comparison (exponential forgetting).
const WINDOW_S: f64 = 5.0;
/// Vertical motion needed to judge: the camera's vertical speed, RMS over the window.
const MIN_MOTION_MPS: f64 = 0.05;
/// Slopes counted as agreement (the camera's velocity is filtered, the autopilot's fused).
const SLOPE_RANGE: (f64, f64) = (0.6, 1.6);
/// Smallest correlation counted as agreement: below it the two share too little for the
/// ratio of their RMS values to be a scale.
const MIN_CORRELATION: f64 = 0.3;

#[derive(Debug, Clone, Default)]
pub struct HeightRateCheck {
    /// Forgetting sums: Σ1, Σv², Σv·c, Σc² (v camera, c autopilot).
    n: f64,
    vv: f64,
    vc: f64,
    cc: f64,
    last_s: Option<f64>,
    trusted: bool,
}

impl HeightRateCheck {
    /// One comparison: the camera's vertical velocity (pattern frame, up) and the
    /// autopilot's height rate, both at `t_s`.
    pub fn observe(&mut self, t_s: f64, camera_mps: f64, autopilot_mps: f64) {
        if !(camera_mps.is_finite() && autopilot_mps.is_finite()) {
            return;
        }
        let dt = self.last_s.map_or(0.0, |t| (t_s - t).max(0.0));
        self.last_s = Some(t_s);
        let keep = (-dt / WINDOW_S).exp();
        self.n = keep * self.n + 1.0;
        self.vv = keep * self.vv + camera_mps * camera_mps;
        self.vc = keep * self.vc + camera_mps * autopilot_mps;
        self.cc = keep * self.cc + autopilot_mps * autopilot_mps;
        if self.vv / self.n >= MIN_MOTION_MPS * MIN_MOTION_MPS && self.cc > 0.0 {
            let correlation = self.vc / (self.vv * self.cc).sqrt();
            let slope = self.vc.signum() * (self.cc / self.vv).sqrt();
            self.trusted = correlation >= MIN_CORRELATION && (SLOPE_RANGE.0..=SLOPE_RANGE.1).contains(&slope);
        }
    }

    /// The last judgement made with enough motion (false until then).
    pub fn trusted(&self) -> bool {
        self.trusted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A climb and sink at 0.3 m/s (a take-off and a departure), the autopilot reading
    /// `scale` times the truth plus noise.
    fn fly(check: &mut HeightRateCheck, scale: f64, amplitude_mps: f64) {
        for i in 0..2500 {
            let t = i as f64 * 0.004;
            let v = amplitude_mps * (t * 1.3).sin();
            let noise = 0.1 * ((i * 7919 % 1000) as f64 / 500.0 - 1.0);
            check.observe(t, v, scale * v + noise);
        }
    }

    #[test]
    fn trusts_a_height_rate_that_agrees_with_the_camera() {
        let mut c = HeightRateCheck::default();
        assert!(!c.trusted(), "nothing seen yet");
        fly(&mut c, 1.0, 0.3);
        assert!(c.trusted());
    }

    #[test]
    fn distrusts_a_flipped_or_misscaled_height_rate() {
        for scale in [-1.0, 10.0, 0.1, 0.0] {
            let mut c = HeightRateCheck::default();
            fly(&mut c, scale, 0.3);
            assert!(!c.trusted(), "scale {scale}");
        }
        // Trusted first, then the readings turn: trust is withdrawn.
        let mut c = HeightRateCheck::default();
        fly(&mut c, 1.0, 0.3);
        fly(&mut c, -1.0, 0.3);
        assert!(!c.trusted());
    }

    /// The camera's vertical velocity as noisy as the motion it measures: the autopilot's
    /// rate on it has a slope of ~0.5, the other way round ~2; a rate in metres per
    /// second is still trusted, one ten times too large or flipped is not.
    #[test]
    fn a_noisy_camera_does_not_hide_a_height_rate_that_agrees() {
        let fly_noisy = |scale: f64| {
            let mut c = HeightRateCheck::default();
            for i in 0..2500 {
                let t = i as f64 * 0.004;
                let v = 0.15 * (t * 1.3).sin();
                let camera_noise = 0.2 * ((i * 7919 % 1000) as f64 / 500.0 - 1.0);
                let autopilot_noise = 0.1 * ((i * 104_729 % 997) as f64 / 498.5 - 1.0);
                c.observe(t, v + camera_noise, scale * v + autopilot_noise);
            }
            c.trusted()
        };
        assert!(fly_noisy(1.0));
        for scale in [-1.0, 10.0, 0.1, 0.0] {
            assert!(!fly_noisy(scale), "scale {scale}");
        }
    }

    #[test]
    fn a_hover_without_vertical_motion_does_not_judge() {
        let mut c = HeightRateCheck::default();
        fly(&mut c, -1.0, 0.01);
        assert!(!c.trusted(), "no judgement: not trusted");
        let mut c = HeightRateCheck::default();
        fly(&mut c, 1.0, 0.3);
        // A long still hover with a biased reading keeps the earlier judgement.
        for i in 0..5000 {
            c.observe(10.0 + i as f64 * 0.004, 0.0, 0.05);
        }
        assert!(c.trusted());
    }
}
