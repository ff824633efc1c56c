//! What is wrong with a configuration's values, by key.

/// A value a configuration may not have: its dotted key (`faults[2].rate`, `bus.bitrate_bps`)
/// and why. The file and line are added where the text is known (a scenario's error, a
/// program's file error).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct ConfigError {
    /// The value's dotted key.
    pub key: String,
    /// What is wrong with it.
    pub reason: String,
}

impl ConfigError {
    /// The error `reason` about the value at `key`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { key: key.into(), reason: reason.into() }
    }
}
