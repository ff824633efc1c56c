use std::path::PathBuf;

/// What went wrong writing or reading a recording, with the file it concerns.
/// (The variants' fields are what their messages say.)
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum RecordError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// The file is not an MCAP file.
    #[error("{path}: not an MCAP file (no leading magic)")]
    NotMcap { path: PathBuf },
    /// A message's bytes are not its topic's protobuf type.
    #[error("{path}: topic {topic}: message {index}: {source}")]
    Message { path: PathBuf, topic: String, index: usize, source: prost::DecodeError },
    /// Metadata a run always stores is missing.
    #[error("{path}: metadata `{name}` is missing")]
    MissingMetadata { path: PathBuf, name: String },
    /// A candump log's line is not a candump line.
    #[error("{path}:{line}: {reason}")]
    CandumpLine { path: PathBuf, line: usize, reason: String },
}
