//! Adaptive hover thrust t_h: an accumulator raises it while the UAV stays below the
//! desired height and lowers it while above (the paper's answer to an unknown battery).

use serde::{Deserialize, Serialize};

use crate::invalid::{require_within, InvalidValue};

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

/// The rotors, for the deck's ground effect (config `[control.ground_effect]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundEffectConfig {
    /// Propeller radius; 0 leaves the ground effect uncompensated.
    pub rotor_radius_m: f64,
    /// Rotor plane above the skids' feet.
    pub rotor_height_above_skids_m: f64,
}

impl Default for GroundEffectConfig {
    /// A Hummingbird: 8-inch propellers about 10 cm above the skids.
    fn default() -> Self {
        GroundEffectConfig { rotor_radius_m: 0.10, rotor_height_above_skids_m: 0.10 }
    }
}

impl GroundEffectConfig {
    pub const OFF: GroundEffectConfig = GroundEffectConfig { rotor_radius_m: 0.0, rotor_height_above_skids_m: 0.10 };

    /// Thrust in ground effect over thrust out of it with the skids `skid_height_m` above
    /// a surface: Cheeseman & Bennett's single rotor, 1/(1 − (R/4z)²). It is the weakest
    /// of the textbook laws (a quadrotor's neighbouring rotors add to it), and the height
    /// loop still corrects what it misses. The law diverges at z = R/4; below R/2 it is
    /// held (at most 4/3; 1.067 with the defaults, the skids on the deck).
    pub fn thrust_ratio(&self, skid_height_m: f64) -> f64 {
        let r = self.rotor_radius_m;
        if r <= 0.0 || !skid_height_m.is_finite() {
            return 1.0;
        }
        let z = (skid_height_m.max(0.0) + self.rotor_height_above_skids_m).max(0.5 * r);
        1.0 / (1.0 - (r / (4.0 * z)).powi(2))
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        require_within("control.ground_effect.rotor_radius_m", self.rotor_radius_m, 0.0, 0.5)?;
        require_within("control.ground_effect.rotor_height_above_skids_m", self.rotor_height_above_skids_m, 0.0, 0.5)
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
    fn the_ground_effect_grows_towards_the_deck_and_stays_bounded() {
        let ge = GroundEffectConfig::default();
        let on_deck = ge.thrust_ratio(0.0);
        // R 0.1 m, rotors 0.1 m above the skids: 1/(1 − (0.1/0.4)²).
        assert!((on_deck - 1.0 / (1.0 - 0.0625)).abs() < 1e-12, "{on_deck}");
        assert!(ge.thrust_ratio(-0.05) == on_deck, "below the deck is on it");
        assert!(ge.thrust_ratio(0.05) < on_deck && ge.thrust_ratio(0.05) > ge.thrust_ratio(0.2));
        assert!(ge.thrust_ratio(0.3) < 1.005);
        assert_eq!(ge.thrust_ratio(f64::NAN), 1.0);
        assert_eq!(GroundEffectConfig::OFF.thrust_ratio(0.0), 1.0);
        // Rotors level with the skids: held at z = R/2, never the law's pole at R/4.
        let low = GroundEffectConfig { rotor_radius_m: 0.1, rotor_height_above_skids_m: 0.0 };
        assert!((low.thrust_ratio(0.0) - 4.0 / 3.0).abs() < 1e-12);
        assert!(GroundEffectConfig { rotor_radius_m: -0.1, ..ge }.validate().is_err());
    }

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
