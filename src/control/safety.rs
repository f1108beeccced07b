//! The one clamp and rate limit every stick command passes on its way to the autopilot.

use irland_hal::asctec::codec::{ctrl, CtrlInput};
use serde::{Deserialize, Serialize};

use crate::invalid::{require_within, InvalidValue};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Largest roll/pitch command, degrees.
    pub max_tilt_deg: f64,
    /// Largest yaw stick (below the ±2047 motor gesture).
    pub max_yaw_stick: i16,
    pub max_thrust_stick: i16,
    /// Largest change of the thrust stick per second.
    pub max_thrust_rate_per_s: f64,
    /// Largest change of the roll/pitch command per second, degrees.
    pub max_tilt_rate_dps: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            max_tilt_deg: 20.0,
            max_yaw_stick: 1200,
            max_thrust_stick: 3600,
            max_thrust_rate_per_s: 6000.0,
            max_tilt_rate_dps: 400.0,
        }
    }
}

impl SafetyConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        require_within("safety.max_tilt_deg", self.max_tilt_deg, 0.0, 45.0)?;
        if !(0..=1700).contains(&self.max_yaw_stick) {
            return Err(InvalidValue::new(
                "safety.max_yaw_stick",
                "must be within 0–1700 (±2047 is the motor gesture)",
            ));
        }
        require_within("safety.max_thrust_stick", self.max_thrust_stick, 0, 4095)?;
        if self.max_thrust_rate_per_s.is_nan() || self.max_thrust_rate_per_s <= 0.0 {
            return Err(InvalidValue::new("safety.max_thrust_rate_per_s", "must be positive"));
        }
        if self.max_tilt_rate_dps.is_nan() || self.max_tilt_rate_dps <= 0.0 {
            return Err(InvalidValue::new("safety.max_tilt_rate_dps", "must be positive"));
        }
        Ok(())
    }
}

/// Stick units per degree of roll/pitch (25 millidegrees per unit).
pub const STICK_PER_DEG: f64 = 40.0;

#[derive(Debug, Clone)]
pub struct CommandClamp {
    cfg: SafetyConfig,
    last: Option<(CtrlInput, f64)>,
    pub clamped: u64,
}

impl CommandClamp {
    pub fn new(cfg: SafetyConfig) -> Self {
        CommandClamp { cfg, last: None, clamped: 0 }
    }

    /// Clamps `c` to the limits and to the rate limits relative to the previous command.
    pub fn apply(&mut self, c: CtrlInput, now_s: f64) -> CtrlInput {
        let tilt = (self.cfg.max_tilt_deg * STICK_PER_DEG).round() as i16;
        let mut out = CtrlInput {
            pitch: c.pitch.clamp(-tilt, tilt),
            roll: c.roll.clamp(-tilt, tilt),
            yaw: c.yaw.clamp(-self.cfg.max_yaw_stick, self.cfg.max_yaw_stick),
            thrust: c.thrust.clamp(0, self.cfg.max_thrust_stick),
            ctrl: c.ctrl & ctrl::ALL_AXES,
        };
        if let Some((prev, t)) = self.last {
            let dt = (now_s - t).clamp(0.0, 0.1);
            let limit = |v: i16, p: i16, rate: f64| {
                let step = (rate * dt).max(1.0) as i32;
                (v as i32).clamp(p as i32 - step, p as i32 + step) as i16
            };
            let tilt_rate = self.cfg.max_tilt_rate_dps * STICK_PER_DEG;
            out.pitch = limit(out.pitch, prev.pitch, tilt_rate);
            out.roll = limit(out.roll, prev.roll, tilt_rate);
            // Thrust may always drop at once (cutting power is the safe direction).
            if out.thrust > prev.thrust {
                out.thrust = limit(out.thrust, prev.thrust, self.cfg.max_thrust_rate_per_s);
            }
        }
        if out != (CtrlInput { ctrl: c.ctrl & ctrl::ALL_AXES, ..c }) {
            self.clamped += 1;
        }
        self.last = Some((out, now_s));
        out
    }

    /// New limits, applied from the next command on.
    pub fn set_config(&mut self, cfg: SafetyConfig) {
        self.cfg = cfg;
    }

    /// Forgets the previous command (after motors off or a hand-over).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamps_and_rate_limits() {
        let mut c = CommandClamp::new(SafetyConfig::default());
        let out = c.apply(CtrlInput { pitch: 2000, roll: -2000, yaw: 2047, thrust: 4095, ctrl: 0x7F }, 0.0);
        assert_eq!(out, CtrlInput { pitch: 800, roll: -800, yaw: 1200, thrust: 3600, ctrl: 0x0F });
        let out = c.apply(CtrlInput { pitch: -800, roll: 800, yaw: 0, thrust: 3600, ctrl: 0x0F }, 0.004);
        // 400 °/s · 40/° · 4 ms = 64 units per step
        assert_eq!((out.pitch, out.roll), (736, -736));
        let out = c.apply(CtrlInput { thrust: 0, ctrl: 0x0F, ..CtrlInput::default() }, 0.008);
        assert_eq!(out.thrust, 0, "thrust cuts are never delayed");
        assert!(c.clamped >= 2);
    }
}
