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
