//! Lowers the lateral loop's gain when the tilt command swings between its limits.
//!
//! The position gains are set for an attitude loop of a certain speed. On a vehicle whose
//! loop is slower, or later, than that (a heavier payload, a different autopilot setting)
//! the lateral loop loses its phase margin and settles into a limit cycle: the tilt command
//! slams from one limit to the other a few times a second, and near the deck one swing
//! carries the skids past its edge. The guard watches for that signature — the output
//! crossing from one limit to the other within a quarter of a second, over and over —
//! and lowers the gain in steps until it stops, the way ArduPilot's slew-rate limiter
//! (`ATC_RAT_*_SMAX`) lowers P and D on an oscillating rate loop. Noise does not trip
//! it: it moves the command fast, but does not carry it to both limits in turn.

/// A reversal counts if the output saturated the other way at most this long ago. A path
/// reverses its tilt over seconds; a limit cycle slams across in a tenth of one.
const MAX_SWITCH_S: f64 = 0.25;
/// Reversals come at most this far apart to count as one run (swings of 0.8 Hz and up).
const RUN_GAP_S: f64 = 0.6;
/// Reversals in a run (two full swings) that make a limit cycle.
const REVERSALS: u32 = 4;
/// Each limit cycle found takes the gain down by this factor ...
const STEP_DOWN: f64 = 0.75;
/// ... but never below this much of the configured gain.
const MIN_MODIFIER: f64 = 0.5;
/// After this long without a reversal, the gain climbs back ...
const RECOVER_AFTER_S: f64 = 10.0;
/// ... at this rate (fraction of the configured gain per second).
const RECOVER_PER_S: f64 = 0.02;

/// The guard's state over both lateral axes (one attitude loop serves both).
#[derive(Debug, Clone)]
pub struct LimitCycleGuard {
    /// Per axis: the time and sign of the last saturated output.
    last_saturated: [Option<(f64, f64)>; 2],
    /// Reversals in the current run and the time of the run's first one.
    run: u32,
    run_began_s: f64,
    last_reversal_s: f64,
    last_s: Option<f64>,
    modifier: f64,
}

impl Default for LimitCycleGuard {
    fn default() -> Self {
        LimitCycleGuard {
            last_saturated: [None; 2],
            run: 0,
            run_began_s: f64::NEG_INFINITY,
            last_reversal_s: f64::NEG_INFINITY,
            last_s: None,
            modifier: 1.0,
        }
    }
}

impl LimitCycleGuard {
    /// The factor on the lateral gain: 1 until a limit cycle is seen.
    pub fn modifier(&self) -> f64 {
        self.modifier
    }

    /// Looks at one step's lateral outputs (before their clamp at `limit`). Returns a word
    /// for the operator when it lowers the gain.
    pub fn observe(&mut self, now_s: f64, outputs: [f64; 2], limit: f64) -> Option<String> {
        let dt = self.last_s.map_or(0.0, |t| (now_s - t).max(0.0));
        self.last_s = Some(now_s);
        let mut reversed = false;
        for (last, out) in self.last_saturated.iter_mut().zip(outputs) {
            if out.is_nan() || out.abs() < limit {
                continue;
            }
            let sign = out.signum();
            reversed |= last.is_some_and(|(t, s)| s != sign && now_s - t <= MAX_SWITCH_S);
            *last = Some((now_s, sign));
        }
        if reversed {
            if self.run == 0 || now_s - self.last_reversal_s > RUN_GAP_S {
                self.run = 0;
                self.run_began_s = now_s;
            }
            self.run += 1;
            self.last_reversal_s = now_s;
            if self.run >= REVERSALS {
                let swings_hz = f64::from(self.run - 1) / (2.0 * (now_s - self.run_began_s)).max(1e-3);
                self.run = 0;
                let lowered = (self.modifier * STEP_DOWN).max(MIN_MODIFIER);
                if lowered < self.modifier {
                    self.modifier = lowered;
                    return Some(format!(
                        "control: the tilt swings between its limits at {swings_hz:.1} Hz, lateral gain lowered to {:.0} %",
                        100.0 * self.modifier
                    ));
                }
            }
        } else if now_s - self.last_reversal_s > RECOVER_AFTER_S {
            self.modifier = (self.modifier + RECOVER_PER_S * dt).min(1.0);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMIT: f64 = 3.5;
    const DT: f64 = 0.004;

    /// Runs `outputs(t)` for `seconds` from `from_s`; returns the notices.
    fn run(g: &mut LimitCycleGuard, from_s: f64, seconds: f64, outputs: impl Fn(f64) -> [f64; 2]) -> Vec<String> {
        let steps = (seconds / DT).round() as usize;
        (0..steps)
            .filter_map(|i| {
                let t = from_s + i as f64 * DT;
                g.observe(t, outputs(t), LIMIT)
            })
            .collect()
    }

    fn swing(hz: f64, amplitude: f64) -> impl Fn(f64) -> [f64; 2] {
        move |t| [0.0, amplitude * (std::f64::consts::TAU * hz * t).sin()]
    }

    #[test]
    fn a_swing_between_the_limits_lowers_the_gain_in_steps_down_to_its_floor() {
        let mut g = LimitCycleGuard::default();
        let told = run(&mut g, 0.0, 1.2, swing(2.0, 5.0));
        assert_eq!(told.len(), 1, "{told:?}");
        assert!(told[0].contains("2.0 Hz") && told[0].contains("75 %"), "{}", told[0]);
        assert_eq!(g.modifier(), STEP_DOWN);
        let told = run(&mut g, 1.2, 10.0, swing(2.0, 5.0));
        assert_eq!(told.len(), 2, "0.75 → 0.5625 → 0.5, then no more: {told:?}");
        assert!(told.iter().all(|t| t.contains("2.0 Hz")), "each run timed on its own: {told:?}");
        assert_eq!(g.modifier(), MIN_MODIFIER, "bounded below");
    }

    #[test]
    fn noise_short_of_the_limits_a_slow_swing_and_a_one_sided_push_leave_it_alone() {
        let mut g = LimitCycleGuard::default();
        // Fast, large noise that stays inside the limits.
        assert!(run(&mut g, 0.0, 5.0, |t| [3.4 * (t * 300.0).sin(), 3.4 * (t * 470.0).cos()]).is_empty());
        // Full swings, but slower than 1 Hz: the path, not a limit cycle.
        assert!(run(&mut g, 5.0, 10.0, swing(0.5, 5.0)).is_empty());
        // A spin-up: saturated one way for seconds.
        assert!(run(&mut g, 15.0, 3.0, |_| [4.0, 4.0]).is_empty());
        assert_eq!(g.modifier(), 1.0);
    }

    #[test]
    fn the_gain_climbs_back_after_a_calm_spell_and_not_before() {
        let mut g = LimitCycleGuard::default();
        run(&mut g, 0.0, 1.2, swing(2.0, 5.0));
        let calm = |_| [0.0, 0.0];
        run(&mut g, 1.2, RECOVER_AFTER_S - 1.0, calm);
        assert_eq!(g.modifier(), STEP_DOWN, "held while the swing may come back");
        run(&mut g, 1.2 + RECOVER_AFTER_S - 1.0, 5.0, calm);
        let climbed = g.modifier();
        assert!(climbed > STEP_DOWN && climbed < 1.0, "{climbed}");
        run(&mut g, 20.0, 60.0, calm);
        assert_eq!(g.modifier(), 1.0, "back to the configured gain, no further");
    }

    #[test]
    fn swings_on_either_axis_count_and_a_pause_between_reversals_starts_over() {
        let mut g = LimitCycleGuard::default();
        // Pitch saturating each way in turn, 0.3 s apart.
        let told = run(&mut g, 0.0, 1.5, |t| [5.0 * (std::f64::consts::TAU * 1.6 * t).cos(), 0.0]);
        assert_eq!(told.len(), 1);
        // Two reversals, a second of calm, two more: no run of four.
        let mut g = LimitCycleGuard::default();
        let burst = |t0: f64| move |t: f64| if t - t0 < 0.7 { swing(2.0, 5.0)(t - t0) } else { [0.0, 0.0] };
        assert!(run(&mut g, 0.0, 2.0, burst(0.0)).is_empty());
        assert!(run(&mut g, 2.0, 2.0, burst(2.0)).is_empty());
        assert_eq!(g.modifier(), 1.0);
    }
}
