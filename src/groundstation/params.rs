//! The tunables a ground station may read and set, named in the ArduPilot habit (upper
//! case, ≤ 16 characters, grouped by prefix, gains ending in `_P`, `_I`, `_D`). Every
//! parameter is a REAL32 on the wire, as ArduPilot sends them; integer parameters (enums,
//! switches, trims) refuse fractional values. Bounds are physical limits for this airframe,
//! and a set that passes its bounds must still pass the whole configuration's validation.

use std::path::Path;

use crate::estimate::Method;
use crate::mission::LostStrictness;
use crate::stack::StackConfig;

/// What to do when the ground station's heartbeat stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GcsLossAction {
    /// Carry on with the mission; only report.
    #[default]
    Continue,
    /// Stay at the tracking position (abort an approach above the landing cut-off).
    Hold,
    /// Approach and land.
    Land,
}

/// Everything the parameter protocol reaches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tunables {
    pub stack: StackConfig,
    pub gcs_loss_timeout_s: f64,
    pub gcs_loss_action: GcsLossAction,
}

pub struct Param {
    pub name: &'static str,
    pub min: f64,
    pub max: f64,
    pub integer: bool,
    pub get: fn(&Tunables) -> f64,
    pub set: fn(&mut Tunables, f64),
}

/// A parameter stored in a numeric field: `real!` for any value, `int!` for whole numbers.
macro_rules! field_param {
    ($name:literal, $min:expr, $max:expr, $integer:expr, |$t:ident| $field:expr) => {
        Param {
            name: $name,
            min: $min,
            max: $max,
            integer: $integer,
            get: |$t| $field as f64,
            set: |$t, v| $field = v as _,
        }
    };
}

macro_rules! real {
    ($name:literal, $min:expr, $max:expr, |$t:ident| $field:expr) => {
        field_param!($name, $min, $max, false, |$t| $field)
    };
}

macro_rules! int {
    ($name:literal, $min:expr, $max:expr, |$t:ident| $field:expr) => {
        field_param!($name, $min, $max, true, |$t| $field)
    };
}

/// A switch: 1 on, 0 off.
macro_rules! flag {
    ($name:literal, |$t:ident| $field:expr) => {
        Param {
            name: $name,
            min: 0.0,
            max: 1.0,
            integer: true,
            get: |$t| bool_code($field),
            set: |$t, v| $field = v != 0.0,
        }
    };
}

fn bool_code(b: bool) -> f64 {
    if b {
        1.0
    } else {
        0.0
    }
}

/// The table, in the order `PARAM_REQUEST_LIST` sends it.
pub static PARAMS: &[Param] = &[
    // The take-off's checks (pattern in view, serial switch, autopilot ready, battery) are
    // always on: 1 ("all") as ArduPilot spells it, and nothing else can be set.
    Param { name: "ARMING_CHECK", min: 1.0, max: 1.0, integer: true, get: |_| 1.0, set: |_, _| {} },
    real!("PID_XY_P", 0.0, 30.0, |t| t.stack.control.xy.kp),
    real!("PID_XY_I", 0.0, 10.0, |t| t.stack.control.xy.ki),
    real!("PID_XY_D", 0.0, 20.0, |t| t.stack.control.xy.kd),
    real!("PID_XY_DD", 0.0, 2.0, |t| t.stack.control.xy.kdd),
    real!("PID_XY_IMAX", 0.0, 5.0, |t| t.stack.control.xy.i_limit),
    real!("PID_XY_MAX", 0.1, 6.0, |t| t.stack.control.xy.out_limit),
    real!("PID_Z_P", 0.0, 3000.0, |t| t.stack.control.z.kp),
    real!("PID_Z_I", 0.0, 1000.0, |t| t.stack.control.z.ki),
    real!("PID_Z_D", 0.0, 2000.0, |t| t.stack.control.z.kd),
    real!("PID_Z_IMAX", 0.0, 1000.0, |t| t.stack.control.z.i_limit),
    real!("PID_Z_MAX", 10.0, 1500.0, |t| t.stack.control.z.out_limit),
    real!("PID_YAW_P", 0.0, 10.0, |t| t.stack.control.yaw.kp),
    real!("PID_YAW_I", 0.0, 5.0, |t| t.stack.control.yaw.ki),
    real!("PID_YAW_D", 0.0, 5.0, |t| t.stack.control.yaw.kd),
    real!("PID_YAW_IMAX", 0.0, 3.0, |t| t.stack.control.yaw.i_limit),
    real!("PID_YAW_MAX", 0.1, 5.0, |t| t.stack.control.yaw.out_limit),
    int!("TRIM_PITCH", -500.0, 500.0, |t| t.stack.control.sticks.trim_pitch),
    int!("TRIM_ROLL", -500.0, 500.0, |t| t.stack.control.sticks.trim_roll),
    int!("TRIM_YAW", -500.0, 500.0, |t| t.stack.control.sticks.trim_yaw),
    flag!("CTL_FF", |t| t.stack.control.feed_forward),
    real!("CTL_LATENCY", 0.0, 0.2, |t| t.stack.control.latency_s),
    real!("CTL_TKOFF_BOOST", -300.0, 600.0, |t| t.stack.control.takeoff_boost),
    real!("CTL_LAND_XY_GAIN", 0.5, 3.0, |t| t.stack.control.landing_xy_gain),
    flag!("CTL_LC_GUARD", |t| t.stack.control.limit_cycle_guard),
    real!("CTL_GE_RADIUS", 0.0, 0.5, |t| t.stack.control.ground_effect.rotor_radius_m),
    real!("MIS_TRACK_X", 0.3, 2.5, |t| t.stack.mission.tracking_x_m),
    real!("MIS_LAND_X", 0.2, 1.5, |t| t.stack.mission.landing_x_m),
    real!("MIS_TKOFF_ALT", 0.1, 1.0, |t| t.stack.mission.takeoff_height_m),
    real!("MIS_APPR_ALT", 0.0, 0.5, |t| t.stack.mission.approach_height_m),
    real!("MIS_APPR_DELAY", -1.0, 600.0, |t| t.stack.mission.auto_approach_s),
    real!("MIS_RAMP_SPD", 0.05, 1.0, |t| t.stack.mission.ramp_speed_mps),
    real!("MIS_RAMP_ACC", 0.05, 3.0, |t| t.stack.mission.ramp_accel_mps2),
    real!("MIS_LAND_SPD", 0.05, 0.6, |t| t.stack.mission.landing_descent_mps),
    real!("MIS_LAND_OFS", 0.0, 0.2, |t| t.stack.mission.landing_max_offset_m),
    real!("MIS_LAND_PAUSE", 0.0, 30.0, |t| t.stack.mission.landing_pause_max_s),
    real!("MIS_LAND_GA_OFS", 0.02, 0.3, |t| t.stack.mission.landing_go_around_offset_m),
    int!("MIS_LAND_GA", 0.0, 5.0, |t| t.stack.mission.landing_go_arounds),
    real!("FS_LOST_COAST", 0.05, 2.0, |t| t.stack.mission.lost_coast_s),
    real!("FS_LOST_COAST_TR", 0.05, 2.0, |t| t.stack.mission.lost_coast_tracking_s),
    Param {
        name: "FS_LOST_MODE",
        min: 0.0,
        max: 2.0,
        integer: true,
        get: |t| match t.stack.mission.lost_strictness {
            LostStrictness::HoldAndReacquire => 0.0,
            LostStrictness::ClimbAndRetry => 1.0,
            LostStrictness::Sink => 2.0,
        },
        set: |t, v| {
            t.stack.mission.lost_strictness = match v as i64 {
                0 => LostStrictness::HoldAndReacquire,
                1 => LostStrictness::ClimbAndRetry,
                _ => LostStrictness::Sink,
            }
        },
    },
    int!("FS_LOST_RETRIES", 0.0, 10.0, |t| t.stack.mission.max_retries),
    real!("FS_LOST_REL", 1.0, 60.0, |t| t.stack.mission.lost_release_s),
    real!("FS_GCS_TIMEOUT", 1.0, 60.0, |t| t.gcs_loss_timeout_s),
    Param {
        name: "FS_GCS_ACTION",
        min: 0.0,
        max: 2.0,
        integer: true,
        get: |t| match t.gcs_loss_action {
            GcsLossAction::Continue => 0.0,
            GcsLossAction::Hold => 1.0,
            GcsLossAction::Land => 2.0,
        },
        set: |t, v| {
            t.gcs_loss_action = match v as i64 {
                0 => GcsLossAction::Continue,
                1 => GcsLossAction::Hold,
                _ => GcsLossAction::Land,
            }
        },
    },
    Param {
        name: "EST_METHOD",
        min: 0.0,
        max: 1.0,
        integer: true,
        get: |t| bool_code(t.stack.estimator.method == Method::Paper),
        set: |t, v| t.stack.estimator.method = if v != 0.0 { Method::Paper } else { Method::Refined },
    },
    real!("EST_MIN_CONF", 0.0, 100.0, |t| t.stack.estimator.min_confidence),
    real!("EST_MAX_CHI2", 1.0, 1000.0, |t| t.stack.estimator.max_chi2),
];

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error("no parameter {0}")]
    Unknown(String),
    #[error("{name} = {value} is outside {min}..{max}")]
    OutOfRange { name: &'static str, value: f64, min: f64, max: f64 },
    #[error("{name} takes whole numbers (got {value})")]
    NotInteger { name: &'static str, value: f64 },
    #[error("{name} = {value}: {reason}")]
    Inconsistent { name: &'static str, value: f64, reason: String },
}

/// Former names still accepted (parameter files saved before a rename, old scripts).
const FORMER_NAMES: [(&str, &str); 1] = [("FS_LOST_OFF", "FS_LOST_REL")];

pub fn index_of(name: &str) -> Option<usize> {
    let name = FORMER_NAMES.iter().find(|(old, _)| *old == name).map_or(name, |(_, new)| new);
    PARAMS.iter().position(|p| p.name == name)
}

impl Tunables {
    pub fn get(&self, index: usize) -> f64 {
        (PARAMS[index].get)(self)
    }

    /// Sets `name` to `value` if in bounds and the result validates; unchanged otherwise.
    /// Returns the parameter's index.
    pub fn set(&mut self, name: &str, value: f64) -> Result<usize, SetError> {
        let index = index_of(name).ok_or_else(|| SetError::Unknown(name.to_string()))?;
        let p = &PARAMS[index];
        if !(value.is_finite() && (p.min..=p.max).contains(&value)) {
            return Err(SetError::OutOfRange { name: p.name, value, min: p.min, max: p.max });
        }
        if p.integer && value.fract() != 0.0 {
            return Err(SetError::NotInteger { name: p.name, value });
        }
        let mut next = *self;
        (p.set)(&mut next, value);
        next.stack.validate().map_err(|e| SetError::Inconsistent { name: p.name, value, reason: e.to_string() })?;
        *self = next;
        Ok(index)
    }

    /// Every parameter as `NAME = value` lines (TOML).
    pub fn to_toml(&self) -> String {
        PARAMS.iter().enumerate().map(|(i, p)| format!("{} = {}\n", p.name, self.get(i))).collect()
    }

    /// Writes the table to `path` atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("tmp");
        let body = format!("# irland parameters, written by the ground-station link\n{}", self.to_toml());
        std::fs::write(&tmp, body)?;
        std::fs::rename(&tmp, path)
    }

    /// Applies a file written by [`Tunables::save`]. A missing file changes nothing; a
    /// malformed one, or one naming an unknown parameter or an out-of-range value, is an
    /// error and nothing is applied.
    pub fn load(&mut self, path: &Path) -> Result<(), String> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
        };
        let table: toml::Table = text.parse().map_err(|e| format!("{}: {e}", path.display()))?;
        let mut next = *self;
        for (name, value) in &table {
            let v = value
                .as_float()
                .or_else(|| value.as_integer().map(|i| i as f64))
                .ok_or_else(|| format!("{}: {name} is not a number", path.display()))?;
            next.set(name, v).map_err(|e| format!("{}: {e}", path.display()))?;
        }
        *self = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tunables() -> Tunables {
        Tunables { stack: StackConfig::default(), gcs_loss_timeout_s: 5.0, gcs_loss_action: GcsLossAction::Continue }
    }

    #[test]
    fn names_follow_the_convention_and_defaults_are_in_bounds() {
        let t = tunables();
        for (i, p) in PARAMS.iter().enumerate() {
            assert!(
                p.name.len() <= 16 && p.name.chars().all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
            );
            assert_eq!(index_of(p.name), Some(i), "{} is listed twice", p.name);
            let v = t.get(i);
            assert!((p.min..=p.max).contains(&v), "{} default {v} outside {}..{}", p.name, p.min, p.max);
        }
        assert!(PARAMS.iter().any(|p| p.name == "PID_XY_P"));
    }

    #[test]
    fn every_parameter_reads_back_what_was_set() {
        for (i, p) in PARAMS.iter().enumerate() {
            let mut t = tunables();
            // A value inside the bounds that is also consistent with the rest.
            let v = if p.integer { p.max.min(1.0).max(p.min) } else { p.min + 0.25 * (p.max - p.min) };
            match t.set(p.name, v) {
                Ok(_) => assert_eq!(t.get(i), v, "{}", p.name),
                Err(SetError::Inconsistent { .. }) => assert_eq!(t, tunables(), "{} left a change", p.name),
                Err(e) => panic!("{}: {e}", p.name),
            }
        }
    }

    #[test]
    fn a_former_name_still_sets_its_parameter() {
        let mut t = tunables();
        let i = t.set("FS_LOST_OFF", 12.0).unwrap();
        assert_eq!(PARAMS[i].name, "FS_LOST_REL");
        assert_eq!(t.stack.mission.lost_release_s, 12.0);
    }

    #[test]
    fn out_of_range_fractional_and_inconsistent_sets_change_nothing() {
        let mut t = tunables();
        assert!(matches!(t.set("PID_XY_P", 31.0), Err(SetError::OutOfRange { .. })));
        assert!(matches!(t.set("PID_XY_P", f64::NAN), Err(SetError::OutOfRange { .. })));
        assert!(matches!(t.set("TRIM_ROLL", 1.5), Err(SetError::NotInteger { .. })));
        assert!(matches!(t.set("NO_SUCH", 1.0), Err(SetError::Unknown(_))));
        // Landing farther out than tracking fails the mission's own validation.
        assert!(matches!(t.set("MIS_LAND_X", 1.4), Err(SetError::Inconsistent { .. })));
        assert_eq!(t, tunables());
        t.set("FS_GCS_ACTION", 2.0).unwrap();
        assert_eq!(t.gcs_loss_action, GcsLossAction::Land);
        t.set("EST_METHOD", 1.0).unwrap();
        assert_eq!(t.stack.estimator.method, Method::Paper);
    }

    #[test]
    fn saved_tables_load_back_and_bad_files_apply_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("params.toml");
        let mut t = tunables();
        t.set("PID_XY_P", 7.5).unwrap();
        t.set("TRIM_YAW", -20.0).unwrap();
        t.save(&path).unwrap();
        let mut loaded = tunables();
        loaded.load(&path).unwrap();
        assert_eq!(loaded, t);
        std::fs::write(&path, "PID_XY_P = 8.0\nPID_Z_P = 99999\n").unwrap();
        let mut rejected = tunables();
        let err = rejected.load(&path).unwrap_err();
        assert!(err.contains("PID_Z_P"), "{err}");
        assert_eq!(rejected, tunables());
        let mut missing = tunables();
        missing.load(&dir.path().join("none.toml")).unwrap();
        assert_eq!(missing, tunables());
    }
}
