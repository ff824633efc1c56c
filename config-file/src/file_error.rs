//! Why a program's configuration file cannot be used, with the file and, where known, the line
//! and key; and the steps every such file goes through, in order.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::ConfigError;
use crate::text::TextFileError;

/// Why a configuration file cannot be used (the variants' fields are what their messages say).
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum FileError {
    /// Its text could not be read.
    #[error(transparent)]
    File(#[from] TextFileError),
    /// Not TOML, or not this file's keys and types (serde's message, with its line and column).
    #[error("{}: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    /// A value it may not have, at its line where known.
    #[error("{}:{}: {key}: {reason}", path.display(), line.map_or_else(|| "?".to_string(), |l| l.to_string()))]
    Invalid { path: PathBuf, line: Option<usize>, key: String, reason: String },
}

impl FileError {
    /// `error` in the file `path` whose text is `text`: on the line that sets its key.
    pub fn invalid(text: &str, path: &Path, error: ConfigError) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            line: crate::text::line_of_key(text, &error.key),
            key: error.key,
            reason: error.reason,
        }
    }
}

/// Every number in its range ([`crate::numeric_ranges`]), then serde's parse with its line and
/// column; `path` names the text in errors. What the values must be beyond that is the
/// caller's to check (with [`FileError::invalid`]).
pub fn parse<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T, FileError> {
    crate::numeric_ranges::check_numbers(text).map_err(|e| FileError::Invalid {
        path: path.to_path_buf(),
        line: Some(e.line),
        key: e.key,
        reason: e.reason,
    })?;
    toml::from_str(text).map_err(|e| FileError::Syntax { path: path.to_path_buf(), message: e.to_string() })
}
