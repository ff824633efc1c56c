//! Reading a configuration file (the controller's, a scenario) from disk without trusting it:
//! only a regular file (a FIFO or a device would block or never end), of bounded size, valid
//! UTF-8 (a bad byte is reported with its line and column).

use std::io::Read as _;
use std::path::{Path, PathBuf};

/// The largest configuration file read: scenarios are a few kilobytes.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Why a configuration file's text could not be read, with the file (the variants' fields are
/// what their messages say).
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum TextFileError {
    /// The operating system refused.
    #[error("{}: cannot read: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    /// A FIFO, a device, a directory: reading it could block or never end.
    #[error("{}: not a regular file ({kind})", path.display())]
    NotARegularFile { path: PathBuf, kind: &'static str },
    /// Larger than such a file may be.
    #[error("{}: {bytes} bytes, more than the {limit} such a file may have", path.display())]
    TooLarge { path: PathBuf, bytes: u64, limit: u64 },
    /// A byte that is not UTF-8, at its line and column.
    #[error("{}:{line}:{column}: not UTF-8 (byte 0x{byte:02X})", path.display())]
    NotUtf8 { path: PathBuf, line: usize, column: usize, byte: u8 },
}

fn kind_of(file_type: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if file_type.is_dir() {
        "a directory"
    } else if file_type.is_fifo() {
        "a FIFO"
    } else if file_type.is_char_device() {
        "a character device"
    } else if file_type.is_block_device() {
        "a block device"
    } else if file_type.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

/// The text of a configuration file.
pub fn read(path: &Path) -> Result<String, TextFileError> {
    read_bounded(path, MAX_CONFIG_BYTES)
}

/// The text of a file of at most `limit` bytes (a summary, a results file).
pub fn read_bounded(path: &Path, limit: u64) -> Result<String, TextFileError> {
    let read_error = |source| TextFileError::Read { path: path.to_path_buf(), source };
    // Follows symbolic links, as opening does; a FIFO is refused before it is opened.
    let metadata = std::fs::metadata(path).map_err(read_error)?;
    if !metadata.is_file() {
        return Err(TextFileError::NotARegularFile { path: path.to_path_buf(), kind: kind_of(metadata.file_type()) });
    }
    if metadata.len() > limit {
        return Err(TextFileError::TooLarge { path: path.to_path_buf(), bytes: metadata.len(), limit });
    }
    let file = std::fs::File::open(path).map_err(read_error)?;
    let mut bytes = Vec::new();
    // Bounded again: the file may have grown since it was looked at.
    file.take(limit + 1).read_to_end(&mut bytes).map_err(read_error)?;
    if bytes.len() as u64 > limit {
        return Err(TextFileError::TooLarge { path: path.to_path_buf(), bytes: bytes.len() as u64, limit });
    }
    String::from_utf8(bytes).map_err(|error| {
        let bad_at = error.utf8_error().valid_up_to();
        let bytes = error.as_bytes();
        let valid = std::str::from_utf8(&bytes[..bad_at]).unwrap_or_default();
        let (line, column) = crate::numeric_ranges::line_and_column(valid, valid.len());
        TextFileError::NotUtf8 { path: path.to_path_buf(), line, column, byte: bytes[bad_at] }
    })
}

/// One step of a dotted key: a table's key or an array's index.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Segment {
    Key(String),
    Index(usize),
}

/// `plant.friction.changes[1].at_s`, `sweep."trajectory.radius_m"` → its segments.
fn segments(dotted: &str) -> Vec<Segment> {
    let mut out = Vec::new();
    let mut chars = dotted.chars().peekable();
    let mut current = String::new();
    // A quoted key may be empty (`sweep.""`).
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match c {
            '"' => {
                quoted = true;
                for inner in chars.by_ref() {
                    if inner == '"' {
                        break;
                    }
                    current.push(inner);
                }
            }
            '.' => {
                if !current.is_empty() || std::mem::take(&mut quoted) {
                    out.push(Segment::Key(std::mem::take(&mut current)));
                }
            }
            '[' => {
                if !current.is_empty() || std::mem::take(&mut quoted) {
                    out.push(Segment::Key(std::mem::take(&mut current)));
                }
                let index: String = chars.by_ref().take_while(|c| *c != ']').collect();
                if let Ok(index) = index.parse() {
                    out.push(Segment::Index(index));
                }
            }
            other => current.push(other),
        }
    }
    if !current.is_empty() || quoted {
        out.push(Segment::Key(current));
    }
    out
}

/// The 1-based line where a dotted key is written, from toml's own spans; where the key is
/// not written (a default), the line of the nearest table above it that is; `None` when
/// nothing of it is.
pub fn line_of_key(text: &str, dotted: &str) -> Option<usize> {
    let document = toml::de::DeTable::parse(text).ok()?;
    let mut found: Option<usize> = None;
    let mut value: Option<&toml::de::DeValue<'_>> = None;
    let mut table = Some(document.get_ref());
    for segment in segments(dotted) {
        match segment {
            Segment::Key(key) => {
                let Some((name, item)) = table.and_then(|t| t.iter().find(|(name, _)| name.get_ref() == &key)) else {
                    break;
                };
                found = Some(name.span().start);
                value = Some(item.get_ref());
            }
            Segment::Index(i) => {
                let Some(toml::de::DeValue::Array(items)) = value else { break };
                let Some(item) = items.get(i) else { break };
                found = Some(item.span().start);
                value = Some(item.get_ref());
            }
        }
        table = match value {
            Some(toml::de::DeValue::Table(inner)) => Some(inner),
            _ => None,
        };
    }
    found.map(|offset| crate::numeric_ranges::line_and_column(text, offset).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str, bytes: &[u8]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("cmor-config-text-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    #[test]
    fn a_bad_byte_is_reported_with_its_line_and_column() {
        let path = temp("bad.toml", b"name = \"x\"\nduration_s = 1.0 # \xFF\n");
        let error = read(&path).unwrap_err().to_string();
        assert!(error.ends_with("bad.toml:2:20: not UTF-8 (byte 0xFF)"), "{error}");
    }

    #[test]
    fn devices_fifos_and_directories_are_refused_without_reading() {
        for (path, kind) in
            [("/dev/zero", "a character device"), ("/dev/null", "a character device"), ("/tmp", "a directory")]
        {
            let error = read(Path::new(path)).unwrap_err().to_string();
            assert!(error.contains(kind), "{path}: {error}");
        }
        let fifo = std::env::temp_dir().join(format!("cmor-fifo-{}", std::process::id()));
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.is_ok_and(|s| s.success()) {
            let error = read(&fifo).unwrap_err().to_string();
            assert!(error.contains("a FIFO"), "{error}");
            std::fs::remove_file(&fifo).unwrap();
        }
    }

    #[test]
    fn keys_are_found_on_their_lines_through_tables_arrays_and_quotes() {
        let text = "name = \"x\"\n[trajectory]\nradius_m = 1.5\n\n[[faults]]\nstart_s = 1.0\n[[faults]]\nstart_s = 2.0\n\
                    [sweep]\n\"trajectory.radius_m\" = [1.0]\n[plant]\nfriction.mu = 0.5\n";
        assert_eq!(line_of_key(text, "trajectory.radius_m"), Some(3));
        assert_eq!(line_of_key(text, "faults[1].start_s"), Some(8));
        assert_eq!(line_of_key(text, "sweep.\"trajectory.radius_m\""), Some(10));
        assert_eq!(line_of_key(text, "plant.friction.mu"), Some(12));
        // A default: the table it would be in.
        assert_eq!(line_of_key(text, "trajectory.speed_m_s"), Some(2));
        assert_eq!(line_of_key(text, "limits.max_speed_m_s"), None);
    }

    #[test]
    fn a_file_over_the_bound_is_refused() {
        let path = temp("big.toml", &vec![b'#'; MAX_CONFIG_BYTES as usize + 1]);
        assert!(matches!(read(&path), Err(TextFileError::TooLarge { .. })));
        let path = temp("fine.toml", b"a = 1\n");
        assert_eq!(read(&path).unwrap(), "a = 1\n");
    }
}
