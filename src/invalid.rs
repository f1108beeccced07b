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
