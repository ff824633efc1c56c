//! candump-format logs, as `candump -L` writes them and `canplayer`, `log2asc`, cantools and
//! SavvyCAN read them: `(seconds.microseconds) interface id#data`, one frame per line, the
//! identifier as 3 hex digits (11-bit) or 8 (29-bit), the data as hex bytes.
//!
//! Lockstep runs write the run's own clock (from 0 s); real-time runs their wall clock.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use cmor_protocol::{CanId, Frame};

use crate::RecordError;
use crate::digits::{Text, six_digits};

/// One line of a candump log, without its newline.
pub fn format_line(time: Duration, interface: &str, frame: &Frame) -> String {
    let mut line = Vec::with_capacity(48);
    push_line(&mut line, time, interface, frame);
    String::from_utf8(line).unwrap_or_default()
}

// Every frame of every run goes through here: bytes and digits by hand, not through `fmt`,
// the line built in place and copied out once.
fn push_line(line: &mut Vec<u8>, time: Duration, interface: &str, frame: &Frame) {
    // "(" 20 digits ".123456) ", the interface, " " 8 digits "#" 16 hex digits.
    let mut text = Text::<{ 40 + 8 + 1 + 16 }>::new();
    text.put_byte(b'(');
    text.put_decimal(time.as_secs());
    text.put_byte(b'.');
    text.put(&six_digits(time.subsec_micros()));
    text.put(b") ");
    line.extend_from_slice(text.as_bytes());
    line.extend_from_slice(interface.as_bytes());
    let mut text = Text::<{ 1 + 8 + 1 + 16 }>::new();
    text.put_byte(b' ');
    match frame.id() {
        CanId::Standard(id) => text.put_hex(u32::from(id), 3),
        CanId::Extended(id) => text.put_hex(id, 8),
    }
    text.put_byte(b'#');
    text.put_hex_bytes(frame.data());
    line.extend_from_slice(text.as_bytes());
}

/// Parse one line of a candump log: (time, interface, frame). Remote and CAN FD frames are
/// reported as unsupported.
pub fn parse_line(line: &str) -> Result<(Duration, String, Frame), String> {
    let mut parts = line.split_whitespace();
    let stamp = parts.next().ok_or("empty line")?;
    let seconds = stamp
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(|| format!("timestamp `{stamp}` is not `(seconds.micros)`"))?;
    let (whole, fraction) = seconds.split_once('.').ok_or_else(|| format!("timestamp `{seconds}` has no `.`"))?;
    let whole: u64 = whole.parse().map_err(|_| format!("timestamp seconds `{whole}` is not a number"))?;
    if fraction.len() != 6 || !fraction.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("timestamp fraction `{fraction}` is not 6 digits"));
    }
    let micros: u32 = fraction.parse().map_err(|_| format!("timestamp fraction `{fraction}` is not a number"))?;
    let interface = parts.next().ok_or("no interface")?.to_string();
    let body = parts.next().ok_or("no frame")?;
    if let Some(extra) = parts.next() {
        return Err(format!("unexpected `{extra}` after the frame"));
    }
    let frame: Frame = body.parse().map_err(|e: cmor_protocol::FrameError| e.to_string())?;
    Ok((Duration::new(whole, micros * 1000), interface, frame))
}

/// A candump log being written.
#[derive(Debug)]
pub struct CandumpLog {
    path: PathBuf,
    interface: String,
    out: BufWriter<File>,
    line: Vec<u8>,
}

impl CandumpLog {
    /// A new log at `path` whose lines name the bus `interface`.
    pub fn create(path: &Path, interface: &str) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Io { path: path.to_path_buf(), source })?;
        Ok(Self {
            path: path.to_path_buf(),
            interface: interface.to_string(),
            out: BufWriter::with_capacity(1 << 16, file),
            line: Vec::with_capacity(64),
        })
    }

    /// One frame's line, at `time` since the run's start.
    pub fn write(&mut self, time: Duration, frame: &Frame) -> Result<(), RecordError> {
        self.line.clear();
        push_line(&mut self.line, time, &self.interface, frame);
        self.line.push(b'\n');
        self.out.write_all(&self.line).map_err(|source| RecordError::Io { path: self.path.clone(), source })
    }

    /// Write out what is buffered.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush().map_err(|source| RecordError::Io { path: self.path.clone(), source })
    }
}

/// Read a whole candump log; an error names the file and line.
pub fn read_log(path: &Path) -> Result<Vec<(Duration, String, Frame)>, RecordError> {
    let text = std::fs::read_to_string(path).map_err(|source| RecordError::Io { path: path.to_path_buf(), source })?;
    text.lines()
        .enumerate()
        .filter(|(_, line)| !line.trim().is_empty())
        .map(|(index, line)| {
            parse_line(line).map_err(|reason| RecordError::CandumpLine {
                path: path.to_path_buf(),
                line: index + 1,
                reason,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_standard_and_extended_frames_like_candump() {
        let pdo = Frame::new(CanId::standard(0x181).unwrap(), &[0x00, 0x11, 0x22, 0xAB]).unwrap();
        assert_eq!(
            format_line(Duration::new(1_700_000_000, 1_500), "vcan0", &pdo),
            "(1700000000.000001) vcan0 181#001122AB"
        );
        let sync = Frame::new(CanId::standard(0x80).unwrap(), &[]).unwrap();
        assert_eq!(format_line(Duration::from_millis(2), "vcan0", &sync), "(0.002000) vcan0 080#");
        let extended = Frame::new(CanId::extended(0x1234_5678).unwrap(), &[1]).unwrap();
        assert_eq!(format_line(Duration::ZERO, "vcan1", &extended), "(0.000000) vcan1 12345678#01");
    }

    #[test]
    fn parses_what_it_formats() {
        let frame = Frame::new(CanId::standard(0x7FF).unwrap(), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        let line = format_line(Duration::new(12, 345_678_000), "can0", &frame);
        assert_eq!(parse_line(&line).unwrap(), (Duration::new(12, 345_678_000), "can0".to_string(), frame));
    }

    #[test]
    fn rejects_malformed_lines_with_the_reason() {
        for (line, reason) in [
            ("", "empty"),
            ("0.1 vcan0 123#", "not `(seconds.micros)`"),
            ("(0.1) vcan0 123#", "not 6 digits"),
            ("(0.000001) vcan0 1234#", "not 3 or 8"),
            ("(0.000001) vcan0 123#ABC", "not an even number of hex digits"),
            ("(0.000001) vcan0 123#R", "remote"),
            ("(0.000001) vcan0 123##1", "CAN FD"),
            ("(0.000001) vcan0 800#", "11 bits"),
            ("(0.000001) vcan0 123#00112233445566778899", "8"),
        ] {
            let error = parse_line(line).unwrap_err();
            assert!(error.contains(reason), "{line}: {error}");
        }
    }
}
