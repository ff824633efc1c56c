use std::path::PathBuf;

/// What went wrong writing or reading a recording, with the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not an MCAP file (no leading magic)")]
    NotMcap { path: PathBuf },
    #[error("{path}: topic {topic}: message {index}: {source}")]
    Message { path: PathBuf, topic: String, index: usize, source: serde_json::Error },
    #[error("{path}: metadata `{name}` is missing")]
    MissingMetadata { path: PathBuf, name: String },
    #[error("{path}:{line}: {reason}")]
    CandumpLine { path: PathBuf, line: usize, reason: String },
}
