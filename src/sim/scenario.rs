//! Scenario files: what the carrier does, how the camera and the world misbehave.
//! Every key is optional; the defaults are the paper's circle setup.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Motion {
    Static,
    Straight,
    #[default]
    Circle,
    Rotate,
    FigureEight,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    #[default]
    Cw,
    Ccw,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarrierScenario {
    pub motion: Motion,
    pub speed_mps: f64,
    pub diameter_m: f64,
    pub direction: Direction,
    /// rotate: turn rate while tracking.
    pub rate_dps: f64,
    /// rotate: turn rate during start, approach and landing.
    pub rate_slow_dps: f64,
    /// rotate: axis distance from the pattern, towards the deck.
    pub axis_offset_m: f64,
}

impl Default for CarrierScenario {
    fn default() -> Self {
        CarrierScenario {
            motion: Motion::Circle,
            speed_mps: 0.4,
            diameter_m: 2.5,
            direction: Direction::Cw,
            rate_dps: 50.0,
            rate_slow_dps: 10.0,
            axis_offset_m: 0.3,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraScenario {
    pub pixel_noise_px: f64,
    /// Per frame: a reflection takes one blob's slot.
    pub spurious_blob_rate: f64,
    /// Per frame: one blob missing.
    pub blob_dropout_rate: f64,
    pub latency_ms: f64,
}

impl Default for CameraScenario {
    fn default() -> Self {
        CameraScenario { pixel_noise_px: 0.5, spurious_blob_rate: 0.0, blob_dropout_rate: 0.0, latency_ms: 4.0 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldScenario {
    /// `realistic` (every flight draws its own truth, see `sim::truth`) or `ideal` (the
    /// nominal world with white noise only, for debugging).
    pub model: super::truth::WorldModel,
    /// Parts of the realistic world held nominal (`[world.nominal]`, e.g. `camera = true`).
    pub nominal: super::truth::HeldNominal,
    /// The realistic world's per-flight spread (`[world.spread]`, e.g. `focal = 0.04` for
    /// a lens known to ±4 %); keys left out keep the realistic values.
    pub spread: super::truth::Spread,
    /// Mean wind, m/s (direction drawn per flight).
    pub wind_mps: f64,
    /// Gust strength (1σ of an Ornstein–Uhlenbeck wind component), m/s.
    pub gust_mps: f64,
    /// State of charge at take-off, 0..1.
    pub battery_start: f64,
    /// Take-off mass with payload, kg; 0: the airframe's own (`QuadParams`, 0.68 kg).
    pub mass_kg: f64,
    /// How the autopilot's firmware reads the motor gesture: `directional`,
    /// `toggle-left`, `toggle-right`, `toggle-either`, `disabled`.
    pub gesture_firmware: GestureFirmwareScenario,
    /// The RC pilot holds the thrust stick at hover while serial control is off (a
    /// safety pilot's backup); otherwise the RC thrust is at zero.
    pub rc_pilot_holds_hover: bool,
    /// The autopilot's firmware counts `height` and `dheight` downwards (the protocol
    /// gives their units, not their sign).
    pub height_counts_down: bool,
}

/// `world.gesture_firmware`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GestureFirmwareScenario {
    #[default]
    Directional,
    ToggleLeft,
    ToggleRight,
    ToggleEither,
    Disabled,
}

impl From<GestureFirmwareScenario> for irland_hal::asctec::emulator::GestureFirmware {
    fn from(g: GestureFirmwareScenario) -> Self {
        use irland_hal::asctec::emulator::GestureFirmware;
        match g {
            GestureFirmwareScenario::Directional => GestureFirmware::Directional,
            GestureFirmwareScenario::ToggleLeft => GestureFirmware::ToggleLeft,
            GestureFirmwareScenario::ToggleRight => GestureFirmware::ToggleRight,
            GestureFirmwareScenario::ToggleEither => GestureFirmware::ToggleEither,
            GestureFirmwareScenario::Disabled => GestureFirmware::Disabled,
        }
    }
}

impl Default for WorldScenario {
    fn default() -> Self {
        // 0.05 m/s of indoor air movement (ASHRAE calls < 0.15 m/s still air).
        WorldScenario {
            model: super::truth::WorldModel::Realistic,
            nominal: super::truth::HeldNominal::default(),
            spread: super::truth::Spread::REALISTIC,
            wind_mps: 0.0,
            gust_mps: 0.05,
            battery_start: 1.0,
            mass_kg: 0.0,
            gesture_firmware: GestureFirmwareScenario::Directional,
            rc_pilot_holds_hover: false,
            height_counts_down: false,
        }
    }
}

/// Injected faults. Times are seconds from the start; a negative time: never.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultScenario {
    /// Per camera read.
    pub i2c_error_rate: f64,
    pub serial_byte_error_rate: f64,
    /// No camera frames reach the flight stack from this time on, for `camera_stall_s`.
    pub camera_stall_at_s: f64,
    pub camera_stall_s: f64,
    /// The pilot flips the RC's serial switch off at this time.
    pub rc_switch_off_at_s: f64,
    /// The daemon dies at this time (SIGKILL, a watchdog restart) and runs again after
    /// `restart_gap_s`, knowing nothing of the flight.
    pub restart_at_s: f64,
    pub restart_gap_s: f64,
    /// The camera browns out (keeps acknowledging, loses its registers); while
    /// unconfigured its data reads `camera_brownout_fill` (0xFF or 0x00).
    pub camera_brownout_at_s: f64,
    pub camera_brownout_fill: u8,
    /// The camera's output freezes for `camera_stuck_s`.
    pub camera_stuck_at_s: f64,
    pub camera_stuck_s: f64,
    /// Every camera transaction is not acknowledged for `i2c_nack_s`.
    pub i2c_nack_at_s: f64,
    pub i2c_nack_s: f64,
    /// The serial cable is out for `serial_unplug_s`: no bytes either way.
    pub serial_unplug_at_s: f64,
    pub serial_unplug_s: f64,
    /// The RC link drops: the autopilot enters its emergency mode.
    pub rc_link_lost_at_s: f64,
    /// The pilot moves the flight-mode switch to height mode.
    pub height_mode_at_s: f64,
    /// The servos lose power: they stay where they are.
    pub servo_power_off_at_s: f64,
    /// The servo feedback keeps reading the values of this moment.
    pub servo_feedback_stale_at_s: f64,
}

impl Default for FaultScenario {
    fn default() -> Self {
        FaultScenario {
            i2c_error_rate: 0.0,
            serial_byte_error_rate: 0.0,
            camera_stall_at_s: -1.0,
            camera_stall_s: 0.0,
            rc_switch_off_at_s: -1.0,
            restart_at_s: -1.0,
            restart_gap_s: 1.0,
            camera_brownout_at_s: -1.0,
            camera_brownout_fill: 0xFF,
            camera_stuck_at_s: -1.0,
            camera_stuck_s: 0.0,
            i2c_nack_at_s: -1.0,
            i2c_nack_s: 0.0,
            serial_unplug_at_s: -1.0,
            serial_unplug_s: 0.0,
            rc_link_lost_at_s: -1.0,
            height_mode_at_s: -1.0,
            servo_power_off_at_s: -1.0,
            servo_feedback_stale_at_s: -1.0,
        }
    }
}

/// `start..start + length` contains `t_s` (a negative start: never).
pub fn within(start_s: f64, length_s: f64, t_s: f64) -> bool {
    start_s >= 0.0 && (start_s..start_s + length_s).contains(&t_s)
}

/// `t_s` is at or past `at_s` (a negative time: never).
pub fn since(at_s: f64, t_s: f64) -> bool {
    at_s >= 0.0 && t_s >= at_s
}

impl FaultScenario {
    /// Camera frames are withheld at `t_s`.
    pub fn camera_stalled(&self, t_s: f64) -> bool {
        within(self.camera_stall_at_s, self.camera_stall_s, t_s)
    }

    /// The daemon is not running at `t_s`.
    pub fn daemon_down(&self, t_s: f64) -> bool {
        within(self.restart_at_s, self.restart_gap_s, t_s)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub name: String,
    pub carrier: CarrierScenario,
    pub camera: CameraScenario,
    pub world: WorldScenario,
    pub faults: FaultScenario,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "circle-cw".into(),
            carrier: CarrierScenario::default(),
            camera: CameraScenario::default(),
            world: WorldScenario::default(),
            faults: FaultScenario::default(),
        }
    }
}

/// Names of the built-in scenarios (the paper's four experiments).
pub const BUILT_IN: [&str; 4] = ["circle-cw", "circle-ccw", "rotate-cw", "rotate-ccw"];

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error(
        "unknown scenario {0:?}: built-in ones are circle-cw, circle-ccw, rotate-cw, rotate-ccw, or give a .toml file"
    )]
    Unknown(String),
    #[error("cannot read {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{path}: {source}")]
    Parse { path: String, source: toml::de::Error },
    #[error("{path}: {0}", path = .1)]
    Invalid(String, String),
}

impl Scenario {
    pub fn built_in(name: &str) -> Option<Scenario> {
        let mut s = Scenario { name: name.into(), ..Scenario::default() };
        match name {
            "circle-cw" => {}
            "circle-ccw" => s.carrier.direction = Direction::Ccw,
            "rotate-cw" => s.carrier.motion = Motion::Rotate,
            "rotate-ccw" => {
                s.carrier.motion = Motion::Rotate;
                s.carrier.direction = Direction::Ccw;
            }
            _ => return None,
        }
        Some(s)
    }

    /// A built-in name or a TOML file.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        if let Some(s) = Scenario::built_in(name_or_path) {
            return Ok(s);
        }
        if !name_or_path.ends_with(".toml") && !std::path::Path::new(name_or_path).exists() {
            return Err(ScenarioError::Unknown(name_or_path.into()));
        }
        let text = std::fs::read_to_string(name_or_path)
            .map_err(|source| ScenarioError::Read { path: name_or_path.into(), source })?;
        Scenario::parse(&text, name_or_path)
    }

    pub fn parse(text: &str, path: &str) -> Result<Scenario, ScenarioError> {
        let mut s: Scenario =
            toml::from_str(text).map_err(|source| ScenarioError::Parse { path: path.into(), source })?;
        if s.name.is_empty() || s.name == Scenario::default().name && !text.contains("name") {
            s.name = std::path::Path::new(path).file_stem().and_then(|n| n.to_str()).unwrap_or("scenario").into();
        }
        s.validate().map_err(|e| ScenarioError::Invalid(e, path.into()))?;
        Ok(s)
    }

    pub fn validate(&self) -> Result<(), String> {
        let c = &self.carrier;
        let checks = [
            ("carrier.speed_mps", c.speed_mps, 0.0, 3.0),
            ("carrier.diameter_m", c.diameter_m, 0.5, 100.0),
            ("carrier.rate_dps", c.rate_dps, 0.0, 180.0),
            ("carrier.rate_slow_dps", c.rate_slow_dps, 0.0, 180.0),
            ("carrier.axis_offset_m", c.axis_offset_m, -2.0, 2.0),
            ("camera.pixel_noise_px", self.camera.pixel_noise_px, 0.0, 20.0),
            ("camera.spurious_blob_rate", self.camera.spurious_blob_rate, 0.0, 1.0),
            ("camera.blob_dropout_rate", self.camera.blob_dropout_rate, 0.0, 1.0),
            ("camera.latency_ms", self.camera.latency_ms, 0.0, 200.0),
            ("world.wind_mps", self.world.wind_mps, 0.0, 10.0),
            ("world.gust_mps", self.world.gust_mps, 0.0, 10.0),
            ("world.battery_start", self.world.battery_start, 0.05, 1.0),
            ("world.mass_kg", self.world.mass_kg, 0.0, 3.0),
            ("faults.i2c_error_rate", self.faults.i2c_error_rate, 0.0, 1.0),
            ("faults.serial_byte_error_rate", self.faults.serial_byte_error_rate, 0.0, 0.1),
            ("faults.camera_stall_s", self.faults.camera_stall_s, 0.0, 60.0),
            ("faults.restart_gap_s", self.faults.restart_gap_s, 0.0, 30.0),
            ("faults.camera_stuck_s", self.faults.camera_stuck_s, 0.0, 60.0),
            ("faults.i2c_nack_s", self.faults.i2c_nack_s, 0.0, 60.0),
            ("faults.serial_unplug_s", self.faults.serial_unplug_s, 0.0, 60.0),
        ];
        for (key, v, lo, hi) in checks {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!("{key} = {v} is outside {lo}..{hi}"));
            }
        }
        self.world.spread.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_name_key_and_line() {
        let e = Scenario::parse("name = \"x\"\n[carrier]\nspeed = 1.0\n", "x.toml").unwrap_err().to_string();
        assert!(e.contains("speed") && e.contains("line 3"), "{e}");
    }

    #[test]
    fn defaults_are_the_paper_circle() {
        let s = Scenario::parse("", "empty.toml").unwrap();
        assert_eq!(s.carrier.motion, Motion::Circle);
        assert_eq!(s.carrier.diameter_m, 2.5);
        assert_eq!(s.name, "empty");
    }

    #[test]
    fn a_spread_key_overrides_one_tolerance_and_the_others_stay_realistic() {
        let s = Scenario::parse("[world.spread]\nfocal = 0.04\nmass_kg = [0.6, 0.9]\n", "s.toml").unwrap();
        let realistic = super::super::truth::Spread::REALISTIC;
        assert_eq!(s.world.spread.focal, 0.04);
        assert_eq!(s.world.spread.mass_kg, (0.6, 0.9));
        assert_eq!(s.world.spread.k1, realistic.k1);
        assert_eq!(Scenario::parse("", "e.toml").unwrap().world.spread, realistic);
    }

    #[test]
    fn a_spread_without_a_distribution_is_rejected_by_name() {
        for (text, key) in [
            ("focal = -0.01", "world.spread.focal"),
            ("mass_kg = [0.9, 0.6]", "world.spread.mass_kg"),
            ("k1 = [0.0, -0.1]", "world.spread.k1"),
            ("battery_soc = [0.0, 1.0]", "world.spread.battery_soc"),
            ("trim_deg = nan", "world.spread.trim_deg"),
        ] {
            let e = Scenario::parse(&format!("[world.spread]\n{text}\n"), "s.toml").unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
        let e = Scenario::parse("[world.spread]\nfocus = 0.1\n", "s.toml").unwrap_err().to_string();
        assert!(e.contains("focus"), "{e}");
    }

    #[test]
    fn out_of_range_values_are_rejected() {
        let e = Scenario::parse("[world]\nbattery_start = 2.0\n", "b.toml").unwrap_err().to_string();
        assert!(e.contains("world.battery_start"), "{e}");
    }

    #[test]
    fn built_ins_exist() {
        for n in BUILT_IN {
            assert_eq!(Scenario::built_in(n).unwrap().name, n);
        }
        assert!(matches!(Scenario::load("nope"), Err(ScenarioError::Unknown(_))));
    }
}
