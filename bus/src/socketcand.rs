//! The socketcand protocol (the TCP/ASCII gateway to a CAN bus that python-can's `socketcand`
//! interface, SavvyCAN and Kayak speak), sans IO: what a client sends, what a server answers,
//! and the splitting of a TCP byte stream into `< … >` messages. Raw mode only: the client gets
//! every frame of the bus as `< frame ID SECONDS DATA >` and sends `< send ID LEN B0 B1 … >`.
//!
//! ```text
//! server: < hi >
//! client: < open vcan0 >      server: < ok >
//! client: < rawmode >         server: < ok >
//! server: < frame 181 12.345678 2706E8030000 >
//! client: < send 201 6 f 0 e8 3 0 0 >
//! ```

use std::time::Duration;

use cmor_protocol::{CanId, Frame};

/// The server's greeting on a new connection.
pub const GREETING: &str = "< hi >";
/// The answer to a command that was carried out.
pub const OK: &str = "< ok >";
/// The longest message accepted: `< send 1FFFFFFF 8 ff ff ff ff ff ff ff ff >` is 42 bytes;
/// anything far longer is not socketcand.
pub const MAX_MESSAGE_BYTES: usize = 256;

/// A client command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// `< open NAME >`: join the bus of this name.
    Open(String),
    /// `< rawmode >`: every frame of the bus, from now on.
    RawMode,
    /// `< send ID LEN DATA… >`: put this frame on the bus.
    Send(Frame),
    /// Any other socketcand command (broadcast, control mode, …), by name: not offered here.
    Unsupported(String),
}

/// A message that is not what socketcand's grammar allows, with what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SocketcandError {
    /// No `< … >` around it.
    #[error("not a socketcand message (no `< … >`): {0:?}")]
    NotFramed(String),
    /// A message longer than any socketcand message.
    #[error("message longer than {MAX_MESSAGE_BYTES} bytes")]
    TooLong,
    /// A `send` whose identifier, length or bytes do not make a CAN frame.
    #[error("bad frame in {message:?}: {reason}")]
    BadFrame {
        /// The message.
        message: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl Command {
    /// The command in one message (`< … >` included).
    pub fn parse(message: &str) -> Result<Self, SocketcandError> {
        let inner = message
            .trim()
            .strip_prefix('<')
            .and_then(|m| m.strip_suffix('>'))
            .ok_or_else(|| SocketcandError::NotFramed(message.to_string()))?;
        let mut words = inner.split_whitespace();
        Ok(match words.next() {
            Some("open") => Self::Open(words.next().unwrap_or_default().to_string()),
            Some("rawmode") => Self::RawMode,
            Some("send") => Self::Send(parse_send(message, words)?),
            Some(other) => Self::Unsupported(other.to_string()),
            None => Self::Unsupported(String::new()),
        })
    }
}

fn parse_send<'a>(message: &str, mut words: impl Iterator<Item = &'a str>) -> Result<Frame, SocketcandError> {
    let bad = |reason: String| SocketcandError::BadFrame { message: message.to_string(), reason };
    let id_text = words.next().ok_or_else(|| bad("no identifier".into()))?;
    let raw = u32::from_str_radix(id_text, 16).map_err(|e| bad(format!("identifier {id_text:?}: {e}")))?;
    // As socketcand: three hex digits name a standard identifier, eight an extended one.
    let id = if id_text.len() <= 3 {
        u16::try_from(raw).ok().and_then(|raw| CanId::standard(raw).ok())
    } else {
        CanId::extended(raw).ok()
    }
    .ok_or_else(|| bad(format!("identifier {id_text} out of range")))?;
    let len_text = words.next().ok_or_else(|| bad("no length".into()))?;
    let len = usize::from_str_radix(len_text, 16).map_err(|e| bad(format!("length {len_text:?}: {e}")))?;
    let data = words
        .map(|byte| u8::from_str_radix(byte, 16).map_err(|e| bad(format!("byte {byte:?}: {e}"))))
        .collect::<Result<Vec<u8>, _>>()?;
    if data.len() != len {
        return Err(bad(format!("length {len} but {} bytes", data.len())));
    }
    Frame::new(id, &data).map_err(|e| bad(e.to_string()))
}

/// A frame of the bus as the client receives it: `< frame ID SECONDS.MICROS DATA >`, the
/// identifier in 3 hex digits (standard) or 8 (extended), the data in hex without spaces.
pub fn frame_message(frame: &Frame, at: Duration) -> String {
    let id = match frame.id() {
        CanId::Standard(raw) => format!("{raw:03X}"),
        CanId::Extended(raw) => format!("{raw:08X}"),
    };
    let data: String = frame.data().iter().map(|b| format!("{b:02X}")).collect();
    format!("< frame {id} {}.{:06} {data} >", at.as_secs(), at.subsec_micros())
}

/// An error message for the client (`< error … >`).
pub fn error_message(what: &str) -> String {
    format!("< error {} >", what.replace(['<', '>'], ""))
}

/// Splits a TCP byte stream into `< … >` messages, however the stream is cut.
#[derive(Debug, Default)]
pub struct MessageSplitter {
    pending: Vec<u8>,
}

impl MessageSplitter {
    /// Bytes received; every complete message in them (and in what came before), in order.
    /// Bytes outside `< … >` are dropped; a message past [`MAX_MESSAGE_BYTES`] is an error and
    /// is dropped too, so that a client sending garbage cannot grow the buffer.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Result<String, SocketcandError>> {
        let mut messages = Vec::new();
        for &byte in bytes {
            match byte {
                b'<' => {
                    self.pending.clear();
                    self.pending.push(byte);
                }
                b'>' if !self.pending.is_empty() => {
                    self.pending.push(byte);
                    messages.push(Ok(String::from_utf8_lossy(&self.pending).into_owned()));
                    self.pending.clear();
                }
                _ if self.pending.is_empty() => {}
                _ if self.pending.len() >= MAX_MESSAGE_BYTES => {
                    self.pending.clear();
                    messages.push(Err(SocketcandError::TooLong));
                }
                _ => self.pending.push(byte),
            }
        }
        messages
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_handshake_and_a_send_parse() {
        assert_eq!(Command::parse("< open vcan0 >"), Ok(Command::Open("vcan0".into())));
        assert_eq!(Command::parse("< rawmode >"), Ok(Command::RawMode));
        let sent = Command::parse("< send 201 6 f 0 e8 3 0 0 >").unwrap();
        let frame = Frame::new(CanId::Standard(0x201), &[0x0F, 0, 0xE8, 3, 0, 0]).unwrap();
        assert_eq!(sent, Command::Send(frame));
        assert_eq!(
            Command::parse("< send 12345678 0 >"),
            Ok(Command::Send(Frame::new(CanId::Extended(0x1234_5678), &[]).unwrap()))
        );
        assert_eq!(Command::parse("< bcmmode >"), Ok(Command::Unsupported("bcmmode".into())));
    }

    #[test]
    fn bad_sends_say_what_is_wrong() {
        for (message, says) in [
            ("< send 201 3 1 2 >", "length 3 but 2 bytes"),
            ("< send 901 0 >", "out of range"),
            ("< send 201 9 1 2 3 4 5 6 7 8 9 >", "bad frame"),
            ("< send zz 0 >", "identifier \"zz\""),
        ] {
            let error = Command::parse(message).unwrap_err().to_string();
            assert!(error.contains(says), "{message}: {error}");
        }
        assert!(matches!(Command::parse("send 201 0"), Err(SocketcandError::NotFramed(_))));
    }

    #[test]
    fn frames_go_out_as_socketcand_writes_them() {
        let frame = Frame::new(CanId::Standard(0x181), &[0x27, 0x06, 0xE8, 0x03, 0, 0]).unwrap();
        assert_eq!(frame_message(&frame, Duration::from_micros(12_345_678)), "< frame 181 12.345678 2706E8030000 >");
        let sync = Frame::new(CanId::Standard(0x80), &[]).unwrap();
        assert_eq!(frame_message(&sync, Duration::ZERO), "< frame 080 0.000000  >");
    }

    #[test]
    fn a_stream_cut_anywhere_gives_the_same_messages_and_garbage_is_bounded() {
        let stream = b"< open vcan0 >junk< rawmode >< send 201 1 ff >";
        for cut in 0..stream.len() {
            let mut splitter = MessageSplitter::default();
            let mut messages = splitter.push(&stream[..cut]);
            messages.extend(splitter.push(&stream[cut..]));
            let messages: Vec<String> = messages.into_iter().map(Result::unwrap).collect();
            assert_eq!(messages, ["< open vcan0 >", "< rawmode >", "< send 201 1 ff >"], "cut at {cut}");
        }
        let mut splitter = MessageSplitter::default();
        let flood = [b"<".as_slice(), &[b'x'; 10_000]].concat();
        let results = splitter.push(&flood);
        assert!(results.iter().all(|r| *r == Err(SocketcandError::TooLong)) && !results.is_empty());
        assert!(splitter.pending.len() <= MAX_MESSAGE_BYTES);
    }
}
