//! The error of a failed value check, naming the config key it concerns, so that the
//! config loader can point at the key's line without guessing it from the message.

/// A value that fails a check, with its dotted config key (`mission.tracking_x_m`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct InvalidValue {
    pub key: String,
    pub message: String,
}

impl InvalidValue {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        InvalidValue { key: key.into(), message: message.into() }
    }
}

/// Every value must be finite and above zero; the first that is not is named as
/// `section.key`.
pub fn require_positive(section: &str, values: &[(&str, f64)]) -> Result<(), InvalidValue> {
    match values.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        Some((k, v)) => Err(InvalidValue::new(format!("{section}.{k}"), format!("must be positive (got {v})"))),
        None => Ok(()),
    }
}

/// The value must lie within `lo..=hi` (NaN does not); the error names `key` and gives
/// the range and the value found.
pub fn require_within<T: PartialOrd + Copy + std::fmt::Display>(
    key: &str,
    value: T,
    lo: T,
    hi: T,
) -> Result<(), InvalidValue> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(InvalidValue::new(key, format!("must be within {lo}–{hi} (got {value})")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_outside_its_range_is_named_with_the_range_and_nan_is_outside() {
        assert_eq!(require_within("control.latency_s", 0.5, 0.0, 0.5), Ok(()));
        let e = require_within("control.latency_s", 0.6, 0.0, 0.5).unwrap_err();
        assert_eq!((e.key.as_str(), e.message.as_str()), ("control.latency_s", "must be within 0–0.5 (got 0.6)"));
        assert!(require_within("camera.rate_hz", f64::NAN, 1.0, 1000.0).is_err());
        assert!(require_within("autopilot.gesture_attempts", 0u32, 1, 5).is_err());
        let e = require_positive("motion", &[("gate_sigma", 5.0), ("accel_noise_mps2", -1.0)]).unwrap_err();
        assert_eq!(e.key, "motion.accel_noise_mps2");
    }
}
