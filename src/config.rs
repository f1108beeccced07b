//! The daemon's configuration: one TOML file, typed, every key with its unit, checked
//! once at start-up before any device opens. `--set section.key=value` overrides any key
//! with the value written as in the file.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::control::pan_tilt::PanTiltConfig;
use crate::control::safety::SafetyConfig;
use crate::control::ControlConfig;
use crate::estimate::motion::MotionFilterConfig;
use crate::estimate::EstimatorConfig;
use crate::groundstation::params::Tunables;
use crate::groundstation::GroundstationConfig;
use crate::invalid::{require_within, InvalidValue};
use crate::mission::MissionConfig;
use crate::stack::StackConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraBackend {
    /// The PixArt sensor on a Linux I²C bus.
    Pixart,
    /// The simulated world's sensor through the register-level emulator.
    #[default]
    Sim,
    /// Frames from a recorded CSV (the `irland estimate` input format).
    Replay,
    /// Frames streamed by `irland hil --frames-to`.
    Udp,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    pub backend: CameraBackend,
    pub i2c_path: PathBuf,
    pub rate_hz: f64,
    /// `wii1`…`wii5`, `marcan`, `inio`, `kestrel`, or `custom` with the two blocks.
    pub sensitivity: String,
    pub custom_block1: Vec<u8>,
    pub custom_block2: Vec<u8>,
    /// Mirror the sensor's raw axes into the image convention (u right, v down).
    pub flip_u: bool,
    pub flip_v: bool,
    pub replay_file: Option<PathBuf>,
    pub udp_listen: String,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            backend: CameraBackend::Sim,
            i2c_path: "/dev/i2c-1".into(),
            rate_hz: 250.0,
            sensitivity: "wii3".into(),
            custom_block1: Vec::new(),
            custom_block2: Vec::new(),
            flip_u: false,
            flip_v: false,
            replay_file: None,
            udp_listen: "127.0.0.1:9750".into(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ServoBackend {
    /// Raspberry Pi hardware PWM.
    Rppal,
    /// Linux sysfs PWM (`/sys/class/pwm`).
    Sysfs,
    #[default]
    Sim,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeedbackBackend {
    /// Potentiometer wipers on an ADS1115 (pan AIN0, tilt AIN1).
    Ads1115,
    /// A first-order model of the servo (no sensor fitted).
    Model,
    #[default]
    Sim,
}

/// One servo's calibration as the config file writes it: the HAL's
/// [`irland_hal::servo::ServoCalibration`] plus the potentiometer, kept here so that the
/// HAL stays free of serde and config concerns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoCalibrationConfig {
    pub pulse_min_us: f64,
    pub pulse_neutral_us: f64,
    pub pulse_max_us: f64,
    pub deg_per_us: f64,
    pub reversed: bool,
    pub max_slew_dps: f64,
    /// Potentiometer: volts at the neutral angle and degrees per volt.
    pub pot_volts_at_neutral: f64,
    pub pot_deg_per_volt: f64,
}

impl Default for ServoCalibrationConfig {
    fn default() -> Self {
        let c = irland_hal::servo::ServoCalibration::default();
        ServoCalibrationConfig {
            pulse_min_us: c.pulse_min_us,
            pulse_neutral_us: c.pulse_neutral_us,
            pulse_max_us: c.pulse_max_us,
            deg_per_us: c.deg_per_us,
            reversed: c.reversed,
            max_slew_dps: c.max_slew_dps,
            pot_volts_at_neutral: 1.65,
            pot_deg_per_volt: 60.0,
        }
    }
}

impl ServoCalibrationConfig {
    pub fn calibration(&self) -> irland_hal::servo::ServoCalibration {
        irland_hal::servo::ServoCalibration {
            pulse_min_us: self.pulse_min_us,
            pulse_neutral_us: self.pulse_neutral_us,
            pulse_max_us: self.pulse_max_us,
            deg_per_us: self.deg_per_us,
            reversed: self.reversed,
            max_slew_dps: self.max_slew_dps,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoConfig {
    pub backend: ServoBackend,
    pub feedback: FeedbackBackend,
    pub sysfs_root: PathBuf,
    pub sysfs_chip: u32,
    /// PWM channels (rppal: 0 = GPIO 12/18, 1 = GPIO 13/19; sysfs: pwmN).
    pub pan_channel: u32,
    pub tilt_channel: u32,
    /// rppal: the pwmchip to use instead of the one rppal picks for the board (a Pi 5's
    /// RP1 chip number depends on the kernel; `ls /sys/class/pwm`). None: rppal's choice.
    pub rppal_pwmchip: Option<u8>,
    pub ads1115_i2c_path: PathBuf,
    pub rate_hz: f64,
    pub pan: ServoCalibrationConfig,
    pub tilt: ServoCalibrationConfig,
}

impl Default for ServoConfig {
    fn default() -> Self {
        ServoConfig {
            backend: ServoBackend::Sim,
            feedback: FeedbackBackend::Sim,
            sysfs_root: "/sys/class/pwm".into(),
            sysfs_chip: 0,
            pan_channel: 0,
            tilt_channel: 1,
            rppal_pwmchip: None,
            ads1115_i2c_path: "/dev/i2c-1".into(),
            rate_hz: 50.0,
            pan: ServoCalibrationConfig::default(),
            tilt: ServoCalibrationConfig::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AutopilotBackend {
    /// The AscTec autopilot on a serial port (protocol A, LL Serial 0).
    Asctec,
    /// The HAL's AscTec emulator in the simulated world, over an in-process stream.
    #[default]
    Sim,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutopilotConfig {
    pub backend: AutopilotBackend,
    pub port: String,
    pub baud: u32,
    /// Keep-alive and telemetry-poll tick.
    pub command_rate_hz: f64,
    /// Commands made from fresh camera frames go out at once, at most this often (the
    /// serial budget: docs/performance.md).
    pub max_command_rate_hz: f64,
    /// Which yaw deflection the low-level firmware takes to switch the motors:
    /// `directional` (−2047 starts, +2047 stops), `toggle-left`, `toggle-right`. The other
    /// sign is tried before a gesture is given up.
    pub motor_gesture: MotorGestureConfig,
    /// Gesture attempts with the configured sign (as many follow with the other sign).
    pub gesture_attempts: u32,
    /// Read LL_STATUS's flightMode word: take off only in attitude mode with the serial
    /// interface active, release on emergency or a mode change in the air, and check the
    /// switch bit against the RC channel. Off only for a firmware whose word differs.
    pub use_flight_mode: bool,
    /// IMU_CALCDATA's sign conventions, which the drivers disagree about
    /// (`ref/asctec-hl-protocol.md` §9.3): irland wants roll positive right wing down,
    /// pitch positive nose up, yaw (heading) counter-clockwise. Set a flag to flip one.
    pub invert_imu_roll: bool,
    pub invert_imu_pitch: bool,
    pub invert_imu_yaw: bool,
}

impl Default for AutopilotConfig {
    fn default() -> Self {
        AutopilotConfig {
            backend: AutopilotBackend::Sim,
            port: "/dev/ttyAMA0".into(),
            baud: 57600,
            command_rate_hz: 50.0,
            max_command_rate_hz: 250.0,
            motor_gesture: MotorGestureConfig::Directional,
            gesture_attempts: 2,
            use_flight_mode: true,
            invert_imu_roll: false,
            invert_imu_pitch: false,
            invert_imu_yaw: false,
        }
    }
}

/// `autopilot.motor_gesture` (see [`irland_hal::asctec::link::MotorGesture`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotorGestureConfig {
    #[default]
    Directional,
    ToggleLeft,
    ToggleRight,
}

impl From<MotorGestureConfig> for irland_hal::asctec::link::MotorGesture {
    fn from(g: MotorGestureConfig) -> Self {
        use irland_hal::asctec::link::MotorGesture;
        match g {
            MotorGestureConfig::Directional => MotorGesture::Directional,
            MotorGestureConfig::ToggleLeft => MotorGesture::ToggleLeft,
            MotorGestureConfig::ToggleRight => MotorGesture::ToggleRight,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Folder for flight logs; empty: no recording.
    pub dir: Option<PathBuf>,
    pub flush_interval_ms: u64,
    /// Oldest logs are deleted beyond this total size.
    pub max_total_mb: u64,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig { dir: None, flush_interval_ms: 100, max_total_mb: 512 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Built-in scenario name or a scenario file.
    pub scenario: String,
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig { scenario: "circle-cw".into(), seed: 1 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Exit after landing and motors off (simulation: one mission per run).
    pub exit_after_landing: bool,
    /// No camera frame for this long: the control step runs without one (failsafe).
    pub camera_stale_ms: u64,
    /// Give up the whole run after this long (0: never).
    pub max_run_s: f64,
    /// Where the daemon keeps what must survive a restart (the airborne marker); the
    /// systemd unit's `StateDirectory=` is `/var/lib/irland`. None: nothing is kept.
    pub state_dir: Option<PathBuf>,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig { exit_after_landing: false, camera_stale_ms: 40, max_run_s: 0.0, state_dir: None }
    }
}

/// The whole configuration file. The flight stack's sections are listed one by one
/// rather than flattened from [`StackConfig`], because serde's `flatten` cannot be
/// combined with `deny_unknown_fields`; [`Config::stack`] assembles them.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub daemon: DaemonConfig,
    pub camera: CameraConfig,
    pub servos: ServoConfig,
    pub autopilot: AutopilotConfig,
    pub groundstation: GroundstationConfig,
    pub record: RecordConfig,
    pub sim: SimConfig,
    pub estimator: EstimatorConfig,
    pub motion: MotionFilterConfig,
    pub mission: MissionConfig,
    pub control: ControlConfig,
    pub pan_tilt: PanTiltConfig,
    pub safety: SafetyConfig,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("--set {arg}: {message}")]
    Override { arg: String, message: String },
    #[error("{path}{line}: {key}: {message}", line = .line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid { path: String, line: Option<usize>, key: String, message: String },
}

/// Line (1-based) of the dotted key `section.key` in a TOML text, from the parser's
/// spans; `None` when the text does not write that key (a default or an override).
pub fn line_of(text: &str, dotted: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut parts = dotted.split('.').peekable();
    while let Some(part) = parts.next() {
        let (key, value) = table.iter().find(|(k, _)| k.get_ref().as_ref() == part)?;
        if parts.peek().is_none() {
            let start = key.span().start;
            return Some(text[..start].matches('\n').count() + 1);
        }
        match value.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => return None,
        }
    }
    None
}

fn set_dotted(table: &mut toml::Table, dotted: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<&str> = dotted.split('.').collect();
    let last = parts.pop().filter(|k| !k.is_empty()).ok_or("empty key")?;
    let mut t = table;
    for p in parts {
        let entry = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = entry.as_table_mut().ok_or_else(|| format!("{p} is not a section"))?;
    }
    t.insert(last.to_string(), value);
    Ok(())
}

impl Config {
    /// The paper's method as the paper flew it, for comparison runs (`irland sim
    /// --estimator paper`): its closed-form estimator, its pure-feedback PIDs, and a
    /// landing that descends without pausing or going around.
    pub fn paper_mode() -> Config {
        let mut cfg = Config::default();
        cfg.fly_paper_mode();
        cfg
    }

    /// Turns this configuration into paper mode: the paper's estimator and controllers,
    /// no landing pause and no go-around. The stick mapping (signs, trims) is the
    /// vehicle's and stays.
    pub fn fly_paper_mode(&mut self) {
        self.estimator.method = crate::estimate::Method::Paper;
        self.control = ControlConfig { sticks: self.control.sticks, ..ControlConfig::paper() };
        self.mission.landing_max_offset_m = 0.0;
        self.mission.landing_go_arounds = 0;
    }

    /// Reads, overrides and validates a configuration.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Config, ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: p.clone(), source })?;
        Config::parse(&text, &p, overrides)
    }

    pub fn parse(text: &str, path: &str, overrides: &[String]) -> Result<Config, ConfigError> {
        Config::parse_adjusted(text, path, overrides, |_| {})
    }

    /// As [`Config::parse`], with `adjust` applied to the file's values before the
    /// overrides (`irland sim --estimator paper --config FILE --set …`).
    pub fn parse_adjusted(
        text: &str,
        path: &str,
        overrides: &[String],
        adjust: impl FnOnce(&mut Config),
    ) -> Result<Config, ConfigError> {
        // Parse the file alone first, so that its errors carry its line numbers.
        let mut cfg: Config =
            toml::from_str(text).map_err(|e| ConfigError::Parse { path: path.into(), message: e.to_string() })?;
        adjust(&mut cfg);
        if !overrides.is_empty() {
            // On the whole configuration as read: a key set in a section the file leaves to
            // its defaults (`control.xy.kd` with no `[control.xy]`) keeps the section's other
            // values.
            let mut table = toml::Table::try_from(&cfg)
                .map_err(|e| ConfigError::Parse { path: path.into(), message: e.to_string() })?;
            for arg in overrides {
                let err = |message: String| ConfigError::Override { arg: arg.clone(), message };
                let (key, value) = arg.split_once('=').ok_or_else(|| err("expected KEY=VALUE".into()))?;
                // A value written as in TOML; a bare word the shell left unquoted
                // (`--set camera.backend=udp`) is taken as a string.
                let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
                    .ok()
                    .and_then(|mut t| t.remove("v"))
                    .unwrap_or_else(|| toml::Value::String(value.to_string()));
                set_dotted(&mut table, key.trim(), parsed).map_err(err)?;
            }
            cfg = Config::deserialize(toml::Value::Table(table))
                .map_err(|e| ConfigError::Override { arg: overrides.join(" "), message: e.to_string() })?;
        }
        cfg.validate().map_err(|e| ConfigError::Invalid {
            path: path.into(),
            line: line_of(text, &e.key),
            key: e.key,
            message: e.message,
        })?;
        Ok(cfg)
    }

    pub fn stack(&self) -> StackConfig {
        StackConfig {
            estimator: self.estimator,
            motion: self.motion,
            mission: self.mission,
            control: self.control,
            pan_tilt: self.pan_tilt,
            safety: self.safety,
        }
    }

    /// The tunables the ground-station link serves: the stack's sections and the GCS-loss
    /// settings, with the persisted parameter file (if any) applied on top.
    pub fn tunables(&self) -> Result<Tunables, String> {
        let mut t = Tunables {
            stack: self.stack(),
            gcs_loss_timeout_s: self.groundstation.loss_timeout_s,
            gcs_loss_action: self.groundstation.loss_action,
        };
        if let Some(p) = &self.groundstation.param_file {
            t.load(p).map_err(|e| format!("groundstation.param_file: {e}"))?;
        }
        Ok(t)
    }

    /// This config with the stack sections and the GCS-loss settings taken from
    /// `tunables`: what the run actually flies once the parameter file is applied.
    pub fn with_tunables(&self, tunables: &Tunables) -> Config {
        let s = tunables.stack;
        let mut cfg = Config {
            estimator: s.estimator,
            motion: s.motion,
            mission: s.mission,
            control: s.control,
            pan_tilt: s.pan_tilt,
            safety: s.safety,
            ..self.clone()
        };
        cfg.groundstation.loss_timeout_s = tunables.gcs_loss_timeout_s;
        cfg.groundstation.loss_action = tunables.gcs_loss_action;
        cfg
    }

    /// Semantic checks; the error names the key.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let bad = |k: &str, m: String| Err(InvalidValue::new(k, m));
        require_within("camera.rate_hz", self.camera.rate_hz, 1.0, 1000.0)?;
        match self.camera.sensitivity.as_str() {
            "custom" if self.camera.custom_block1.len() != 9 || self.camera.custom_block2.len() != 2 => {
                return bad(
                    "camera.custom_block1",
                    "custom sensitivity needs 9 bytes in custom_block1 and 2 in custom_block2".into(),
                );
            }
            "custom" => {}
            name if irland_hal::camera::pixart::Sensitivity::from_name(name).is_none() => {
                return bad(
                    "camera.sensitivity",
                    format!("{name:?} is not one of wii1…wii5, marcan, inio, kestrel, custom"),
                );
            }
            _ => {}
        }
        if let Err(e) = self.sensitivity().validate() {
            return bad("camera.sensitivity", e.into());
        }
        if self.camera.backend == CameraBackend::Replay && self.camera.replay_file.is_none() {
            return bad("camera.replay_file", "camera.backend = \"replay\" needs camera.replay_file".into());
        }
        if self.camera.backend == CameraBackend::Udp && self.camera.udp_listen.parse::<std::net::SocketAddr>().is_err()
        {
            return bad(
                "camera.udp_listen",
                format!("{:?} is not an address like 127.0.0.1:9750", self.camera.udp_listen),
            );
        }
        for (k, c) in [("servos.pan", &self.servos.pan), ("servos.tilt", &self.servos.tilt)] {
            if let Err(e) = c.calibration().validate() {
                return bad(&format!("{k}.pulse_min_us"), e.into());
            }
        }
        for (k, c) in [("servos.pan", &self.servos.pan), ("servos.tilt", &self.servos.tilt)] {
            if !(c.pot_deg_per_volt.is_finite() && c.pot_deg_per_volt != 0.0 && c.pot_volts_at_neutral.is_finite()) {
                return bad(
                    &format!("{k}.pot_deg_per_volt"),
                    "the potentiometer needs a finite, non-zero scale (negative: wired the other way)".into(),
                );
            }
        }
        require_within("servos.rate_hz", self.servos.rate_hz, 10.0, 400.0)?;
        require_within("autopilot.command_rate_hz", self.autopilot.command_rate_hz, 1.0, 200.0)?;
        let c = &self.autopilot;
        require_within("autopilot.gesture_attempts", c.gesture_attempts, 1, 5)?;
        if !(c.max_command_rate_hz >= c.command_rate_hz && c.max_command_rate_hz <= 500.0) {
            return bad(
                "autopilot.max_command_rate_hz",
                format!("{} Hz must be within autopilot.command_rate_hz – 500", c.max_command_rate_hz),
            );
        }
        // 17 bytes a command, ten bits a byte; 10 % of the line kept for the polls.
        let line_hz = c.baud as f64 / 10.0 / 17.0 * 0.9;
        if c.max_command_rate_hz > line_hz {
            return bad(
                "autopilot.max_command_rate_hz",
                format!("{} Hz exceeds what {} baud carries ({line_hz:.0} Hz)", c.max_command_rate_hz, c.baud),
            );
        }
        if ![9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600].contains(&self.autopilot.baud) {
            return bad("autopilot.baud", format!("{} is not a standard baud rate", self.autopilot.baud));
        }
        if self.autopilot.backend == AutopilotBackend::Asctec && self.autopilot.port.is_empty() {
            return bad("autopilot.port", "the asctec backend needs a serial port".into());
        }
        if self.daemon.camera_stale_ms == 0 {
            return bad("daemon.camera_stale_ms", "must be positive".into());
        }
        if let Err((key, m)) = self.groundstation.validate() {
            return bad(&format!("groundstation.{key}"), m);
        }
        if self.uses_sim() {
            if let Err(e) = crate::sim::scenario::Scenario::load(&self.sim.scenario) {
                return bad("sim.scenario", e.to_string());
            }
        }
        self.stack().validate()
    }

    /// Any backend is simulated.
    pub fn uses_sim(&self) -> bool {
        self.camera.backend == CameraBackend::Sim
            || self.autopilot.backend == AutopilotBackend::Sim
            || self.servos.backend == ServoBackend::Sim
    }

    pub fn sensitivity(&self) -> irland_hal::camera::pixart::Sensitivity {
        use irland_hal::camera::pixart::Sensitivity;
        if self.camera.sensitivity == "custom" {
            let mut block1 = [0u8; 9];
            let mut block2 = [0u8; 2];
            if self.camera.custom_block1.len() == 9 && self.camera.custom_block2.len() == 2 {
                block1.copy_from_slice(&self.camera.custom_block1);
                block2.copy_from_slice(&self.camera.custom_block2);
            }
            return Sensitivity::Custom { block1, block2 };
        }
        Sensitivity::from_name(&self.camera.sensitivity).unwrap_or(Sensitivity::WiiLevel(3))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_key_names_key_and_line() {
        let e = Config::parse("[camera]\nbackend = \"sim\"\nrate = 3\n", "x.toml", &[]).unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("rate") && e.contains("line 3"), "{e}");
    }

    #[test]
    fn wrong_type_is_reported() {
        let e = Config::parse("[mission]\nauto_takeoff = \"yes\"\n", "x.toml", &[]).unwrap_err().to_string();
        assert!(e.contains("auto_takeoff") || e.contains("line 2"), "{e}");
    }

    #[test]
    fn out_of_range_value_names_key_file_and_line() {
        let e = Config::parse(
            "[control.xy]\nkp = -1.0\nki = 0.0\nkd = 1.0\ni_limit = 1.0\nout_limit = 2.0\n",
            "g.toml",
            &[],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("g.toml") && e.contains("control.xy"), "{e}");
        let e = Config::parse("[mission]\ntracking_x_m = 4.0\n", "m.toml", &[]).unwrap_err().to_string();
        assert!(e.contains("m.toml:2") && e.contains("mission.tracking_x_m"), "{e}");
        let e = Config::parse("[motion]\nsurface_accel_walk = -1.5\n", "f.toml", &[]).unwrap_err().to_string();
        assert!(e.contains("f.toml:2") && e.contains("motion.surface_accel_walk"), "{e}");
        let e = Config::parse(
            "[control.ground_effect]
rotor_radius_m = 2.0
",
            "r.toml",
            &[],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("r.toml:2") && e.contains("control.ground_effect.rotor_radius_m"), "{e}");
    }

    #[test]
    fn overrides_take_typed_values() {
        let c = Config::parse(
            "[mission]\nauto_takeoff = true\n",
            "x.toml",
            &[
                "mission.auto_takeoff=false".into(),
                "camera.backend=\"replay\"".into(),
                "camera.replay_file=\"a.csv\"".into(),
            ],
        )
        .unwrap();
        assert!(!c.mission.auto_takeoff);
        assert_eq!(c.camera.backend, CameraBackend::Replay);
        let e = Config::parse("", "x.toml", &["mission.auto_takeoff=maybe".into()]).unwrap_err().to_string();
        assert!(e.contains("--set mission.auto_takeoff=maybe") && e.contains("boolean"), "{e}");
        let c = Config::parse("", "x.toml", &["camera.backend=udp".into()]).unwrap();
        assert_eq!(c.camera.backend, CameraBackend::Udp, "an unquoted word is a string");
        let e = Config::parse("", "x.toml", &["camera.nope=1".into()]).unwrap_err().to_string();
        assert!(e.contains("nope"), "{e}");
    }

    #[test]
    fn an_override_in_a_section_the_file_leaves_out_keeps_its_other_defaults() {
        // `[control.xy]` has no defaults of its own (x/y, z and yaw differ): the override
        // lands on the configuration as read, not on an empty section.
        let c = Config::parse(
            "[mission]
auto_takeoff = true
",
            "x.toml",
            &["control.xy.kdd=0".into()],
        )
        .unwrap();
        let d = Config::default();
        assert_eq!(c.control.xy.kdd, 0.0);
        assert_eq!((c.control.xy.kp, c.control.xy.kd), (d.control.xy.kp, d.control.xy.kd));
        assert!(c.mission.auto_takeoff, "the file's own values stay");
        let c = Config::parse(
            "[control.z]\nkp = 900.0\nki = 0.0\nkd = 400.0\ni_limit = 0.0\nout_limit = 800.0\n",
            "x.toml",
            &["control.z.kp=1000".into()],
        )
        .unwrap();
        assert_eq!((c.control.z.kp, c.control.z.kd), (1000.0, 400.0));
    }

    #[test]
    fn lines_come_from_the_parser_not_from_guessing() {
        let text =
            "# x = 1\n[control]\nlatency_s = 0.01\n\n[control.xy]\nkp = 1.0 # kp = 2\n[mission]\n  tracking_x_m=1.5\n";
        assert_eq!(line_of(text, "control.latency_s"), Some(3));
        assert_eq!(line_of(text, "control.xy.kp"), Some(6));
        assert_eq!(line_of(text, "mission.tracking_x_m"), Some(8));
        assert_eq!(line_of(text, "mission.landing_x_m"), None);
        assert_eq!(line_of("[mission]\ntracking_x_m = 1.0\n[other]\nx = 1", "other.tracking_x_m"), None);
        let e = Config::parse(
            "[control.xy]\nkp = 1.0\nki = 0.0\nkd = -1.0\ni_limit = 1.0\nout_limit = 2.0\n",
            "g.toml",
            &[],
        )
        .unwrap_err();
        assert!(matches!(&e, ConfigError::Invalid { key, line: Some(4), .. } if key == "control.xy.kd"), "{e}");
    }

    #[test]
    fn replay_without_file_is_rejected() {
        let e = Config::parse("[camera]\nbackend = \"replay\"\n", "x.toml", &[]).unwrap_err().to_string();
        assert!(e.contains("camera.replay_file"), "{e}");
    }
}
