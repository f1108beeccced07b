//! Relative-motion filter: the UAV's position, velocity and the carrier-induced
//! acceleration in the pattern frame.
//!
//! Per axis a Kalman filter on [p, v, d]: ṗ = v, v̇ = a_uav + d, where a_uav is the
//! UAV's own acceleration from its attitude (rotated into the pattern frame) and d is
//! what the moving, turning carrier adds (random walk). d is the feed-forward that lets
//! the UAV keep up with the carrier instead of lagging it. Measurements are fused at
//! their sample time; [`MotionFilter::predict_to`] extrapolates to the command time.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::invalid::{require_positive, InvalidValue};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionFilterConfig {
    /// 1σ error of the attitude-derived acceleration, m/s².
    pub accel_noise_mps2: f64,
    /// Random-walk density of the carrier acceleration, m/s² per √s.
    pub carrier_accel_walk: f64,
    /// The same, in x and y, with the skids less than `surface_zone_m` above the deck:
    /// there the UAV's own downwash thrown back by the deck, and the ground effect under
    /// each rotor, push it sideways with forces its attitude does not show and that
    /// change faster than a carrier's speed. A filter that expects them follows the
    /// camera more closely.
    pub surface_accel_walk: f64,
    pub surface_zone_m: f64,
    /// Smallest measurement σ used, metres.
    pub min_position_std_m: f64,
    /// Innovations beyond this many σ are rejected as outliers.
    pub gate_sigma: f64,
}

impl Default for MotionFilterConfig {
    fn default() -> Self {
        MotionFilterConfig {
            accel_noise_mps2: 0.4,
            carrier_accel_walk: 0.5,
            surface_accel_walk: 1.5,
            // Two rotor radii of air under the skids (the rotors sit ~10 cm above them).
            surface_zone_m: 0.2,
            min_position_std_m: 0.004,
            gate_sigma: 5.0,
        }
    }
}

impl MotionFilterConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        require_positive(
            "motion",
            &[
                ("accel_noise_mps2", self.accel_noise_mps2),
                ("carrier_accel_walk", self.carrier_accel_walk),
                ("surface_accel_walk", self.surface_accel_walk),
                ("min_position_std_m", self.min_position_std_m),
                ("gate_sigma", self.gate_sigma),
            ],
        )?;
        if !(self.surface_zone_m.is_finite() && self.surface_zone_m >= 0.0) {
            return Err(InvalidValue::new("motion.surface_zone_m", "must be 0 (off) or more"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy)]
struct Axis {
    x: Vector3<f64>,
    p: Matrix3<f64>,
}

impl Axis {
    fn new(pos: f64, std: f64) -> Self {
        Axis { x: Vector3::new(pos, 0.0, 0.0), p: Matrix3::from_diagonal(&Vector3::new(std * std, 0.25, 0.25)) }
    }

    fn transition(dt: f64) -> Matrix3<f64> {
        Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0)
    }

    fn predicted(&self, dt: f64, accel: f64) -> Vector3<f64> {
        Self::transition(dt) * self.x + Vector3::new(0.5 * dt * dt, dt, 0.0) * accel
    }

    fn predict(&mut self, dt: f64, accel: f64, cfg: &MotionFilterConfig, near_surface: bool) {
        let f = Self::transition(dt);
        self.x = self.predicted(dt, accel);
        let qa = cfg.accel_noise_mps2.powi(2);
        let walk = if near_surface { cfg.surface_accel_walk } else { cfg.carrier_accel_walk };
        let qd = walk.powi(2) * dt;
        let g = Vector3::new(0.5 * dt * dt, dt, 0.0);
        self.p =
            f * self.p * f.transpose() + g * g.transpose() * qa + Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, qd));
    }

    /// Returns false when the measurement fails the gate.
    fn update(&mut self, z: f64, r: f64, gate: f64) -> bool {
        let s = self.p[(0, 0)] + r;
        let innovation = z - self.x[0];
        if innovation * innovation > gate * gate * s {
            return false;
        }
        let k = self.p.column(0) / s;
        self.x += k * innovation;
        self.p -= k * self.p.row(0);
        true
    }
}

/// The filter's estimate at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    pub position_m: Vector3<f64>,
    pub velocity_mps: Vector3<f64>,
    /// Acceleration the carrier's motion imposes in the pattern frame.
    pub carrier_accel_mps2: Vector3<f64>,
    pub position_std_m: Vector3<f64>,
}

/// Gated measurements in a row that restart the filter from the measurement: a long run
/// in sight of the pattern (the filter has diverged) ...
const RESTART_AFTER_REJECTS: u32 = 25;
/// ... a short one after a blind spell, whose prediction is a guess, if its measurements
/// agree with each other (a run of gross errors does not). Seen again from far off, the
/// pattern may stay in view for only a tenth of a second: a long run would leave it
/// unseen.
const RESTART_AFTER_REJECTS_BLIND: u32 = 3;
/// How far apart two measurements in a row may be to agree.
const RESTART_AGREE_M: f64 = 0.1;
/// Longer than this without a measurement taken is a blind spell.
const BLIND_SPELL_S: f64 = 0.5;

#[derive(Debug, Clone)]
pub struct MotionFilter {
    cfg: MotionFilterConfig,
    axes: Option<[Axis; 3]>,
    t_s: f64,
    /// When a measurement was last taken in.
    accepted_s: f64,
    /// Consecutive gated measurements (a run means the filter has diverged), the last
    /// of them, and how many of the run agreed with the one before.
    rejected_in_row: u32,
    last_rejected: Option<Vector3<f64>>,
    agreeing_in_row: u32,
    near_surface: bool,
}

impl MotionFilter {
    pub fn new(cfg: MotionFilterConfig) -> Self {
        MotionFilter {
            cfg,
            axes: None,
            t_s: 0.0,
            accepted_s: 0.0,
            rejected_in_row: 0,
            last_rejected: None,
            agreeing_in_row: 0,
            near_surface: false,
        }
    }

    pub fn reset(&mut self) {
        self.axes = None;
        self.end_rejected_run();
    }

    fn end_rejected_run(&mut self) {
        self.rejected_in_row = 0;
        self.last_rejected = None;
        self.agreeing_in_row = 0;
    }

    /// New noise settings; the state is kept.
    pub fn set_config(&mut self, cfg: MotionFilterConfig) {
        self.cfg = cfg;
    }

    /// The skids' height above the deck as the stack sees it; within `surface_zone_m`
    /// the filter expects the deck's disturbances. Unknown counts as away from it.
    pub fn set_skid_height(&mut self, skid_height_m: Option<f64>) {
        let zone = self.cfg.surface_zone_m;
        self.near_surface = zone > 0.0 && skid_height_m.is_some_and(|h| h < zone);
    }

    pub fn initialised(&self) -> bool {
        self.axes.is_some()
    }

    /// Time of the filter state.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Advances to `t_s` with the UAV's own acceleration (pattern frame).
    pub fn predict(&mut self, t_s: f64, uav_accel: Vector3<f64>) {
        let Some(axes) = self.axes.as_mut() else {
            return;
        };
        let dt = t_s - self.t_s;
        if dt.is_nan() || dt <= 0.0 || !uav_accel.iter().all(|a| a.is_finite()) {
            return;
        }
        let dt = dt.min(0.5);
        for (i, a) in axes.iter_mut().enumerate() {
            // Sideways only: the deck's extra lift is the hover estimate's to learn, and
            // the take-off's lift-off and the touchdown are judged on this height.
            a.predict(dt, uav_accel[i], &self.cfg, self.near_surface && i < 2);
        }
        self.t_s = t_s;
    }

    /// Fuses a position measurement taken at `t_s` (after predicting to it). Returns
    /// false if it was gated out.
    pub fn update(&mut self, t_s: f64, position: Vector3<f64>, std: Vector3<f64>, uav_accel: Vector3<f64>) -> bool {
        if !position.iter().chain(std.iter()).all(|v| v.is_finite()) {
            return false;
        }
        let min = self.cfg.min_position_std_m;
        if self.axes.is_none() {
            self.axes = Some([0, 1, 2].map(|i| Axis::new(position[i], std[i].max(min))));
            self.t_s = t_s;
            self.accepted_s = t_s;
            return true;
        }
        let blind = t_s - self.accepted_s > BLIND_SPELL_S;
        self.predict(t_s, uav_accel);
        let gate = self.cfg.gate_sigma;
        let axes = self.axes.as_mut().expect("initialised above");
        let mut ok = true;
        for i in 0..3 {
            ok &= axes[i].update(position[i], std[i].max(min).powi(2), gate);
        }
        if ok {
            self.end_rejected_run();
            self.accepted_s = t_s;
        } else {
            let agrees = self.last_rejected.is_some_and(|q| (q - position).norm() <= RESTART_AGREE_M);
            self.rejected_in_row += 1;
            self.agreeing_in_row = if agrees { self.agreeing_in_row + 1 } else { 1 };
            self.last_rejected = Some(position);
            if self.rejected_in_row > RESTART_AFTER_REJECTS
                || (blind && self.agreeing_in_row > RESTART_AFTER_REJECTS_BLIND)
            {
                // Persistently inconsistent: restart from the measurement.
                self.axes = Some([0, 1, 2].map(|i| Axis::new(position[i], std[i].max(min))));
                self.end_rejected_run();
            }
        }
        ok
    }

    /// The state extrapolated to `t_s` without changing the filter.
    pub fn predict_to(&self, t_s: f64, uav_accel: Vector3<f64>) -> Option<MotionState> {
        let axes = self.axes.as_ref()?;
        let dt = (t_s - self.t_s).clamp(0.0, 1.0);
        let x = [0, 1, 2].map(|i| axes[i].predicted(dt, uav_accel[i]));
        Some(MotionState {
            position_m: Vector3::new(x[0][0], x[1][0], x[2][0]),
            velocity_mps: Vector3::new(x[0][1], x[1][1], x[2][1]),
            carrier_accel_mps2: Vector3::new(x[0][2], x[1][2], x[2][2]),
            position_std_m: Vector3::new(axes[0].p[(0, 0)].sqrt(), axes[1].p[(0, 0)].sqrt(), axes[2].p[(0, 0)].sqrt()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn after_a_blind_spell_a_few_measurements_far_from_the_guess_restart_it_in_sight_a_burst_does_not() {
        let std = Vector3::repeat(0.01);
        let (held, elsewhere) = (Vector3::new(1.2, 0.0, 0.2), Vector3::new(0.9, 0.9, 0.2));
        let tracking = || {
            let mut f = MotionFilter::new(MotionFilterConfig::default());
            for i in 0..500 {
                assert!(f.update(i as f64 * 0.004, held, std, Vector3::zeros()));
            }
            f
        };
        // Updates (4 ms apart from `t0`) until one is taken in; how many it took.
        let taken_after = |f: &mut MotionFilter, t0: f64, p: Vector3<f64>, most: usize| {
            (1..=most).find(|&n| f.update(t0 + n as f64 * 0.004, p, std, Vector3::zeros()))
        };

        // A 1.5 s stall, and the pattern seen again 1.3 m from where the UAV was.
        let mut f = tracking();
        let n = taken_after(&mut f, 3.5, elsewhere, 30);
        assert_eq!(n, Some(RESTART_AFTER_REJECTS_BLIND as usize + 2), "restarted, then taken");
        let p = f.predict_to(3.5 + 0.004 * 6.0, Vector3::zeros()).unwrap().position_m;
        assert!((p - elsewhere).norm() < 0.02, "{p}");

        // After the stall, gross errors scattered far apart do not restart it.
        let mut f = tracking();
        let scattered = (1..=10).find(|&n| {
            let p = elsewhere + Vector3::new(0.0, 0.3 * (n % 2) as f64, 0.0);
            f.update(3.5 + n as f64 * 0.004, p, std, Vector3::zeros())
        });
        assert_eq!(scattered, None);

        // In sight, a burst of outliers as long is refused, and only a long run restarts.
        let mut f = tracking();
        assert_eq!(taken_after(&mut f, 2.0, elsewhere, 10), None);
        let mut f = tracking();
        assert_eq!(taken_after(&mut f, 2.0, elsewhere, 40), Some(RESTART_AFTER_REJECTS as usize + 2));
    }

    #[test]
    fn learns_a_constant_carrier_acceleration() {
        // The UAV holds still (a_uav = 0) while the frame accelerates at 0.3 m/s² in x.
        let mut f = MotionFilter::new(MotionFilterConfig::default());
        let std = Vector3::repeat(0.01);
        for i in 0..2000 {
            let t = i as f64 * 0.004;
            let p = Vector3::new(1.0 + 0.15 * t * t, 0.0, 0.2);
            f.update(t, p, std, Vector3::zeros());
        }
        let s = f.predict_to(8.0, Vector3::zeros()).unwrap();
        assert!((s.carrier_accel_mps2.x - 0.3).abs() < 0.05, "{:?}", s.carrier_accel_mps2);
        assert!((s.velocity_mps.x - 0.3 * 8.0).abs() < 0.05);
    }

    /// Position error 0.15 s after an unmodelled push of 1 m/s² starts (downwash the
    /// attitude does not show), with the skids at `skid_height_m`.
    fn lag_after_a_push_m(skid_height_m: Option<f64>) -> f64 {
        let mut f = MotionFilter::new(MotionFilterConfig::default());
        let std = Vector3::repeat(0.004);
        let (mut p, mut v, mut worst) = (0.0, 0.0, 0.0f64);
        for i in 0..500 {
            let t = i as f64 * 0.004;
            if t >= 1.0 {
                v += 1.0 * 0.004;
                p += v * 0.004;
            }
            f.set_skid_height(skid_height_m);
            f.update(t, Vector3::new(0.6, p, 0.0), std, Vector3::zeros());
            if (1.0..=1.15).contains(&t) {
                worst = worst.max((f.predict_to(t, Vector3::zeros()).unwrap().position_m.y - p).abs());
            }
        }
        worst
    }

    #[test]
    fn follows_a_push_more_closely_near_the_deck() {
        let (near, away, unknown) =
            (lag_after_a_push_m(Some(0.05)), lag_after_a_push_m(Some(0.5)), lag_after_a_push_m(None));
        assert!(near < 0.8 * away, "near the deck {near} m, away {away} m");
        assert_eq!(unknown, away, "an unknown height counts as away from the deck");
    }

    #[test]
    fn gates_a_wild_measurement_and_ignores_nan() {
        let mut f = MotionFilter::new(MotionFilterConfig::default());
        for i in 0..500 {
            f.update(i as f64 * 0.004, Vector3::new(1.0, 0.0, 0.2), Vector3::repeat(0.005), Vector3::zeros());
        }
        assert!(!f.update(2.0, Vector3::new(3.0, 0.0, 0.2), Vector3::repeat(0.005), Vector3::zeros()));
        assert!(!f.update(2.004, Vector3::new(f64::NAN, 0.0, 0.2), Vector3::repeat(0.005), Vector3::zeros()));
        let s = f.predict_to(2.004, Vector3::zeros()).unwrap();
        assert!((s.position_m.x - 1.0).abs() < 0.01);
    }
}

/// Turn rate of the carrier from the UAV's inertial heading (IMU) minus its yaw relative
/// to the pattern: an α–β–γ filter on the carrier's heading (heading, rate and rate of
/// the rate), fused at sample times. The third state follows a carrier spinning up (a
/// ramp in rate) without the lag an α–β filter has there, and gives the angular
/// acceleration the feed-forward needs while the turn rate changes.
#[derive(Debug, Clone, Default)]
pub struct TurnRateFilter {
    state: Option<(f64, f64, f64, f64)>, // (t, heading, rate, angular acceleration)
    /// When the filter (re)started: from a rate of zero it must find the rate first, and
    /// that transient is no spin-up of the carrier.
    started_s: f64,
}

impl TurnRateFilter {
    /// Gains per update (at ~250 Hz) at the configured pixel noise: the rate settles
    /// within ~0.2 s of a spin-up while the yaw estimate's noise (≈ 2° per frame) stays
    /// out of the feed-forward (measured in docs/simulation-findings.md: rotate and circle
    /// tracking, and the noisy camera).
    const ALPHA: f64 = 0.12;
    const BETA: f64 = 0.006;
    const GAMMA: f64 = 0.00008;
    /// No carrier turns faster (a Pioneer 2-DX with a deck: well under 115 °/s); beyond
    /// it the estimate is a fault (the yaw estimate and the IMU disagreeing), not a turn.
    const MAX_RATE_RPS: f64 = 2.0;
    /// Nor does it spin up faster (the scenarios' 60 °/s² is ~1 rad/s²).
    const MAX_ACCEL_RPS2: f64 = 3.0;
    /// Angular accelerations below this are the estimate's noise, not a spin-up: the
    /// feed-forward takes only what exceeds it.
    const ACCEL_DEAD_BAND_RPS2: f64 = 0.4;
    /// The angular acceleration is used this long after the last heading sample.
    const ACCEL_HOLD_S: f64 = 0.1;
    /// …and only this long after a (re)start, once the rate has been found.
    const ACCEL_SETTLE_S: f64 = 0.5;
    /// After a dropout this long the filter starts again from the next heading.
    const GAP_RESET_S: f64 = 0.5;
    /// Share of the heading's jump over a shorter gap taken as the rate's error.
    const GAP_RATE_SHARE: f64 = 0.5;
    /// Samples closer than this to the last one are the same sensor update seen twice:
    /// the rate gain β/dt would turn their noise into a huge rate.
    const MIN_DT_S: f64 = 0.002;

    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Fuses one carrier-heading sample (radians, any wrap) taken at `t_s`, from frames
    /// whose pixel noise is `noise_factor` times the configured one: noisier frames get a
    /// longer memory, as a Kalman filter's gains fall with the measurement noise (its
    /// bandwidth as the noise's −1/3 power for a rate that changes by random jerks).
    pub fn update(&mut self, t_s: f64, heading_rad: f64, noise_factor: f64) {
        if !heading_rad.is_finite() {
            return;
        }
        let Some((t0, h0, r0, a0)) = self.state else {
            self.started_s = t_s;
            self.state = Some((t_s, heading_rad, 0.0, 0.0));
            return;
        };
        let dt = t_s - t0;
        if (0.0..Self::MIN_DT_S).contains(&dt) {
            return;
        }
        if dt.is_nan() || dt > Self::GAP_RESET_S {
            self.started_s = t_s;
            self.state = Some((t_s, heading_rad, if dt > Self::GAP_RESET_S { 0.0 } else { r0 }, 0.0));
            return;
        }
        if dt <= 0.0 {
            self.state = Some((t_s, heading_rad, r0, 0.0));
            return;
        }
        let wrap = crate::estimate::geometry::wrap_angle;
        if dt > Self::ACCEL_HOLD_S {
            // After a gap the prediction (the spin-up not extrapolated across it) has
            // drifted by the rate's error times the gap. The fixed gains, sized for samples
            // 4 ms apart, would take that jump in slowly and wind it into the rate and its
            // rate: they rang by up to 1 rad/s. A Kalman filter's gains grow over a gap
            // instead; here the heading is taken as seen, and half the jump over the gap
            // goes into the rate (the rest may be the sample's noise or the turn's change
            // within the gap).
            let innovation = wrap(heading_rad - (h0 + r0 * dt));
            let rate = (r0 + Self::GAP_RATE_SHARE * innovation / dt).clamp(-Self::MAX_RATE_RPS, Self::MAX_RATE_RPS);
            self.state = Some((t_s, heading_rad, rate, 0.0));
            return;
        }
        // A steady-state Kalman filter's α, β, γ scale as s, s², s³ with its bandwidth s.
        let s = noise_factor.clamp(0.25, 16.0).cbrt().recip();
        let (alpha, beta, gamma) = (Self::ALPHA * s, Self::BETA * s * s, Self::GAMMA * s.powi(3));
        let predicted = h0 + r0 * dt + 0.5 * a0 * dt * dt;
        let innovation = wrap(heading_rad - predicted);
        let rate = (r0 + a0 * dt + beta / dt * innovation).clamp(-Self::MAX_RATE_RPS, Self::MAX_RATE_RPS);
        let accel = (a0 + 2.0 * gamma / (dt * dt) * innovation).clamp(-Self::MAX_ACCEL_RPS2, Self::MAX_ACCEL_RPS2);
        self.state = Some((t_s, predicted + alpha * innovation, rate, accel));
    }

    /// The carrier's heading at `t_s`, carried on at the estimated rate.
    pub fn heading_at(&self, t_s: f64) -> Option<f64> {
        self.state.map(|(t, h, r, _)| h + r * (t_s - t))
    }

    /// Estimated turn rate, rad/s (counter-clockwise positive).
    pub fn rate_rps(&self) -> f64 {
        self.state.map_or(0.0, |s| s.2)
    }

    /// Angular acceleration of the carrier for the feed-forward at `now_s`, rad/s²: the
    /// estimate beyond its dead band (zero in a steady turn), and zero once the heading
    /// has not been seen for 0.1 s — a spin-up is brief, and carried on
    /// through a camera dropout it would push the UAV off for the whole dropout.
    pub fn accel_rps2(&self, now_s: f64) -> f64 {
        match self.state {
            Some((t, _, _, a)) if now_s - t <= Self::ACCEL_HOLD_S && t - self.started_s >= Self::ACCEL_SETTLE_S => {
                a.signum() * (a.abs() - Self::ACCEL_DEAD_BAND_RPS2).max(0.0)
            }
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod turn_rate_tests {
    use super::*;

    #[test]
    fn follows_a_steady_turn_across_the_wrap() {
        let mut f = TurnRateFilter::default();
        let rate = 50f64.to_radians();
        for i in 0..2000 {
            let t = i as f64 * 0.005;
            f.update(t, crate::estimate::geometry::wrap_angle(rate * t), 1.0);
        }
        assert!((f.rate_rps() - rate).abs() < 0.01, "{}", f.rate_rps());
    }

    /// A carrier spinning up from rest to 50 °/s at 60 °/s², sampled at 250 Hz.
    fn spin_up(t: f64) -> f64 {
        let (a, w) = (60f64.to_radians(), 50f64.to_radians());
        let t_ramp = w / a;
        if t < t_ramp {
            0.5 * a * t * t
        } else {
            0.5 * a * t_ramp * t_ramp + w * (t - t_ramp)
        }
    }

    #[test]
    fn a_spin_up_is_followed_with_its_acceleration_and_no_lasting_lag() {
        let mut f = TurnRateFilter::default();
        let mut during_ramp = Vec::new();
        for i in 0..500 {
            let t = i as f64 * 0.004;
            f.update(t, crate::estimate::geometry::wrap_angle(spin_up(t)), 1.0);
            if (0.4..0.8).contains(&t) {
                during_ramp.push(f.accel_rps2(t));
            }
        }
        let mean = during_ramp.iter().sum::<f64>() / during_ramp.len() as f64;
        assert!(mean > 0.4, "the spin-up's acceleration beyond the dead band reaches the feed-forward: {mean}");
        assert!((f.rate_rps() - 50f64.to_radians()).abs() < 0.02, "{}", f.rate_rps());
        assert_eq!(f.accel_rps2(2.0), 0.0, "a steady turn has no angular acceleration");
        assert_eq!(f.accel_rps2(2.5), 0.0, "nor one carried on through a gap");

        // After a gap the filter starts again from rate zero: finding the rate is no
        // spin-up, and nothing is fed forward until it has settled.
        let mut seen = Vec::new();
        for i in 0..200 {
            let t = 3.0 + i as f64 * 0.004;
            f.update(t, crate::estimate::geometry::wrap_angle(spin_up(t)), 1.0);
            seen.push((t, f.accel_rps2(t)));
        }
        assert!(seen.iter().filter(|(t, _)| *t < 3.5).all(|(_, a)| *a == 0.0), "{seen:?}");
    }

    #[test]
    fn after_a_short_gap_the_rate_settles_without_ringing() {
        // A steady 50 °/s turn, then no heading for 0.25 s (an LED hidden) while the
        // carrier slows to 10 °/s at 60 °/s² (the rotate scenario's spin-down).
        let (fast, slow, a) = (50f64.to_radians(), 10f64.to_radians(), 60f64.to_radians());
        let t_ramp = (fast - slow) / a;
        let heading = |t: f64| {
            if t < 2.0 {
                fast * t
            } else if t < 2.0 + t_ramp {
                fast * t - 0.5 * a * (t - 2.0).powi(2)
            } else {
                fast * 2.0 + (fast * t_ramp - 0.5 * a * t_ramp * t_ramp) + slow * (t - 2.0 - t_ramp)
            }
        };
        let mut f = TurnRateFilter::default();
        let mut after = Vec::new();
        for i in 0..1000 {
            let t = i as f64 * 0.004;
            if (2.0..2.25).contains(&t) {
                continue;
            }
            f.update(t, crate::estimate::geometry::wrap_angle(heading(t)), 1.0);
            if t > 2.25 {
                after.push((f.rate_rps(), f.accel_rps2(t)));
            }
        }
        // The rate goes from 50 °/s to 10 °/s without swinging past either, and the
        // angular acceleration fed forward stays near the spin-down's (1.05 rad/s², less
        // the dead band): taken in at the fixed gains, the gap's jump rang it up to 2.0.
        let (lo, hi) = after.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), r| (l.min(r.0), h.max(r.0)));
        assert!(lo > slow - 0.1 && hi < fast + 0.05, "rate within {lo:.2}–{hi:.2} rad/s");
        let swing = after.iter().map(|r| r.1.abs()).fold(0.0, f64::max);
        assert!(swing < 1.4, "angular acceleration up to {swing:.2} rad/s²");
        assert!((f.rate_rps() - slow).abs() < 0.02, "{}", f.rate_rps());
    }

    #[test]
    fn noisier_frames_give_a_calmer_rate() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let spread = |noise_factor: f64| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let n = Normal::new(0.0, 0.035 * noise_factor).unwrap();
            let mut f = TurnRateFilter::default();
            let mut rates = Vec::new();
            for i in 0..5000 {
                f.update(i as f64 * 0.004, n.sample(&mut rng), noise_factor);
                if i > 1000 {
                    rates.push(f.rate_rps());
                }
            }
            (rates.iter().map(|r| r * r).sum::<f64>() / rates.len() as f64).sqrt()
        };
        let (calm, noisy) = (spread(1.0), spread(4.0));
        // Four times the noise, but a longer memory: less than four times the spread.
        assert!(noisy < 3.0 * calm, "rate σ {calm} at the configured noise, {noisy} at 4×");
    }

    #[test]
    fn a_sample_right_after_another_does_not_kick_the_rate() {
        let mut f = TurnRateFilter::default();
        for i in 0..200 {
            f.update(i as f64 * 0.005, 0.0, 1.0);
        }
        // A noisy heading 0.1 ms after the last sample (the same sensor update twice).
        f.update(199.0 * 0.005 + 1e-4, 0.05, 1.0);
        assert!(f.rate_rps().abs() < 0.01, "{}", f.rate_rps());
    }
}

/// The UAV's motion relative to the pattern carried on without it: from the last
/// filtered state, integrated on the accelerations the stack believes in (its own from the
/// IMU attitude, the turning frame's). Only where to look for the pattern is taken from it;
/// it is not fed back into the filter or the control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadReckoning {
    t_s: f64,
    pub position_m: Vector3<f64>,
    pub velocity_mps: Vector3<f64>,
}

impl DeadReckoning {
    pub fn start(t_s: f64, state: &MotionState) -> Self {
        DeadReckoning { t_s, position_m: state.position_m, velocity_mps: state.velocity_mps }
    }

    /// Advances to `t_s` under `accel_mps2` (pattern frame), one semi-implicit Euler step.
    pub fn advance(&mut self, t_s: f64, accel_mps2: Vector3<f64>) {
        let dt = (t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = t_s;
        self.velocity_mps += accel_mps2 * dt;
        self.position_m += self.velocity_mps * dt;
    }
}

#[cfg(test)]
mod dead_reckoning_tests {
    use super::*;

    #[test]
    fn carries_the_motion_on_under_an_acceleration() {
        let state = MotionState {
            position_m: Vector3::new(1.2, 0.0, 0.3),
            velocity_mps: Vector3::new(0.0, 0.4, 0.0),
            carrier_accel_mps2: Vector3::zeros(),
            position_std_m: Vector3::repeat(0.01),
        };
        let mut d = DeadReckoning::start(0.0, &state);
        for i in 1..=250 {
            d.advance(i as f64 * 0.004, Vector3::new(0.2, 0.0, 0.0));
        }
        // One second: 0.4 m along y, ½·0.2·1² along x.
        let want = Vector3::new(1.3, 0.4, 0.3);
        assert!((d.position_m - want).norm() < 0.002, "{:?}", d.position_m);
        assert!((d.velocity_mps - Vector3::new(0.2, 0.4, 0.0)).norm() < 1e-9);
        // A gap is taken as at most 0.1 s: a stale start cannot fling the track away.
        d.advance(100.0, Vector3::new(10.0, 0.0, 0.0));
        assert!((d.velocity_mps.x - 1.2).abs() < 1e-9, "{:?}", d.velocity_mps);
    }
}

/// Apparent acceleration in the pattern frame of a body at `p` moving at `v` while the
/// frame turns at `turn_rate_rps` about z and spins up at `turn_accel_rps2`: centrifugal
/// w²·p, Coriolis −2ω×v and Euler −ω̇×p. What remains for the filter's carrier term is
/// the pattern origin's own acceleration, which is constant in a steady turn.
pub fn frame_acceleration(
    turn_rate_rps: f64,
    turn_accel_rps2: f64,
    p: &Vector3<f64>,
    v: &Vector3<f64>,
) -> Vector3<f64> {
    let (w, e) = (turn_rate_rps, turn_accel_rps2);
    Vector3::new(w * w * p.x + 2.0 * w * v.y + e * p.y, w * w * p.y - 2.0 * w * v.x - e * p.x, 0.0)
}

#[cfg(test)]
mod frame_tests {
    use super::*;

    #[test]
    fn a_body_at_rest_in_the_world_circles_in_a_turning_frame() {
        // In a frame turning at w, a world-fixed point at radius r moves at v = −ω×p and
        // accelerates centripetally: w²p (centrifugal) − 2ω×v = w²p − 2w²p = −w²p.
        let w = 0.5;
        let p = Vector3::new(1.0, 0.0, 0.0);
        let v = Vector3::new(0.0, -w * 1.0, 0.0);
        let a = frame_acceleration(w, 0.0, &p, &v);
        assert!((a - Vector3::new(-w * w, 0.0, 0.0)).norm() < 1e-12, "{a:?}");
    }

    #[test]
    fn a_frame_spinning_up_pushes_a_body_at_rest_in_it_backwards() {
        // A point fixed in the world at (1, 0) seen from a frame starting to turn
        // counter-clockwise: it falls behind, towards −y, at ω̇·r.
        let a = frame_acceleration(0.0, 2.0, &Vector3::new(1.0, 0.0, 0.0), &Vector3::zeros());
        assert!((a - Vector3::new(0.0, -2.0, 0.0)).norm() < 1e-12, "{a:?}");
    }
}
