//! Adaptive hover thrust t_h: an accumulator raises it while the UAV stays below the
//! desired height and lowers it while above (the paper's answer to an unknown battery).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoverThrustConfig {
    /// Starting value for a full battery, stick units (0–4095).
    pub initial: f64,
    /// Adaptation rate, stick units per second per metre of height error.
    pub rate_per_m_s: f64,
    pub min: f64,
    pub max: f64,
}

impl Default for HoverThrustConfig {
    fn default() -> Self {
        HoverThrustConfig { initial: 2100.0, rate_per_m_s: 600.0, min: 1500.0, max: 3200.0 }
    }
}

#[derive(Debug, Clone)]
pub struct HoverThrust {
    cfg: HoverThrustConfig,
    value: f64,
    last_s: Option<f64>,
}

impl HoverThrust {
    pub fn new(cfg: HoverThrustConfig) -> Self {
        HoverThrust { cfg, value: cfg.initial, last_s: None }
    }

    pub fn value(&self) -> f64 {
        self.value
    }

    /// New limits and rate; the estimate learnt so far is kept (within the new limits).
    pub fn set_config(&mut self, cfg: HoverThrustConfig) {
        self.cfg = cfg;
        self.value = self.value.clamp(cfg.min, cfg.max);
    }

    /// Adapts on the height error (desired − actual, metres). `adapt` is false while the
    /// UAV sits on the deck or lands, where the error says nothing about the battery.
    pub fn step(&mut self, height_error_m: f64, adapt: bool, now_s: f64) -> f64 {
        let dt = self.last_s.map_or(0.0, |t| (now_s - t).clamp(0.0, 0.1));
        self.last_s = Some(now_s);
        if adapt && height_error_m.is_finite() {
            self.value = (self.value + self.cfg.rate_per_m_s * height_error_m.clamp(-0.3, 0.3) * dt)
                .clamp(self.cfg.min, self.cfg.max);
        }
        self.value
    }

    /// Bumps the estimate (the take-off boost).
    pub fn set(&mut self, value: f64) {
        self.value = value.clamp(self.cfg.min, self.cfg.max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rises_while_below_and_stays_bounded() {
        let mut h = HoverThrust::new(HoverThrustConfig::default());
        h.step(0.1, true, 0.0);
        let up = h.step(0.1, true, 0.1);
        assert!((up - (2100.0 + 6.0)).abs() < 1e-9);
        let same = h.step(0.5, false, 2.0);
        assert_eq!(same, up);
        for i in 3..1000 {
            h.step(1.0, true, i as f64 * 0.1);
        }
        assert_eq!(h.value(), 3200.0);
    }
}
