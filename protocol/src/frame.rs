//! The CAN frame as every core and transport sees it.
//!
//! Classic CAN (ISO 11898-1): an 11-bit or 29-bit identifier and 0–8 data bytes. The payload is
//! stored inline so frames are `Copy` and the hot path never allocates; CAN FD (up to 64 bytes)
//! would add a variant of its payload rather than change this type's users.

use std::fmt;

use thiserror::Error;

/// Largest classic CAN payload in bytes.
pub const MAX_CLASSIC_DATA_LEN: usize = 8;

/// A CAN identifier: standard (11 bit) or extended (29 bit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// An 11-bit identifier.
    Standard(u16),
    /// A 29-bit identifier.
    Extended(u32),
}

impl CanId {
    /// A standard identifier; fails above 0x7FF.
    pub fn standard(id: u16) -> Result<Self, FrameError> {
        if id > 0x7FF {
            return Err(FrameError::IdOutOfRange { id: u32::from(id), bits: 11 });
        }
        Ok(Self::Standard(id))
    }

    /// An extended identifier; fails above 0x1FFF_FFFF.
    pub fn extended(id: u32) -> Result<Self, FrameError> {
        if id > 0x1FFF_FFFF {
            return Err(FrameError::IdOutOfRange { id, bits: 29 });
        }
        Ok(Self::Extended(id))
    }

    /// The numeric identifier without the format flag.
    pub fn raw(self) -> u32 {
        match self {
            Self::Standard(id) => u32::from(id),
            Self::Extended(id) => id,
        }
    }

    /// Whether it is 29 bits.
    pub fn is_extended(self) -> bool {
        matches!(self, Self::Extended(_))
    }
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Standard(id) => write!(f, "{id:03X}"),
            Self::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// A classic CAN data frame.
///
/// Laid out with the payload first and 8-byte aligned: frames are copied through every queue of
/// the lockstep runner, and whole aligned words copy without store-forwarding stalls.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
#[repr(C, align(8))]
pub struct Frame {
    data: [u8; MAX_CLASSIC_DATA_LEN],
    id: CanId,
    len: u8,
}

impl Frame {
    /// A frame with the given identifier and payload; fails on more than 8 bytes.
    pub fn new(id: CanId, payload: &[u8]) -> Result<Self, FrameError> {
        if payload.len() > MAX_CLASSIC_DATA_LEN {
            return Err(FrameError::PayloadTooLong { id, len: payload.len() });
        }
        let mut data = [0; MAX_CLASSIC_DATA_LEN];
        data[..payload.len()].copy_from_slice(payload);
        Ok(Self { id, len: payload.len() as u8, data })
    }

    /// A standard-identifier frame from values the caller knows are in range (protocol constants).
    ///
    /// # Panics
    /// On an identifier above 0x7FF or a payload over 8 bytes: both are programming errors in
    /// this crate's own encoders, never the result of received data.
    pub(crate) fn standard(id: u16, payload: &[u8]) -> Self {
        match CanId::standard(id).and_then(|id| Self::new(id, payload)) {
            Ok(frame) => frame,
            Err(error) => panic!("encoder built an invalid frame: {error}"),
        }
    }

    /// Its identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// Its data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// Data length code: the number of data bytes for classic CAN.
    pub fn dlc(&self) -> u8 {
        self.len
    }
}

impl fmt::Debug for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

/// candump's compact form, `181#0011223344`.
impl fmt::Display for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}#", self.id)?;
        for byte in self.data() {
            write!(f, "{byte:02X}")?;
        }
        Ok(())
    }
}

/// cansend's and candump's compact form back: `181#0011223344`, `00001234#` (3 hex digits
/// for a standard identifier, 8 for an extended one).
impl std::str::FromStr for Frame {
    type Err = FrameError;

    fn from_str(text: &str) -> Result<Self, FrameError> {
        let syntax = |reason: String| FrameError::Syntax { text: text.chars().take(40).collect(), reason };
        let (id_hex, data_hex) = text.split_once('#').ok_or_else(|| syntax("no `#`".into()))?;
        if data_hex.starts_with('#') {
            return Err(syntax("CAN FD frames (`##`) are not supported".into()));
        }
        if data_hex.starts_with(['R', 'r']) {
            return Err(syntax("remote frames are not supported".into()));
        }
        let hex = |digits: &str| digits.bytes().all(|b| b.is_ascii_hexdigit());
        if !hex(id_hex) {
            return Err(syntax(format!("identifier `{id_hex}` is not hex")));
        }
        let id = match id_hex.len() {
            3 => CanId::standard(u16::from_str_radix(id_hex, 16).map_err(|e| syntax(e.to_string()))?)?,
            8 => CanId::extended(u32::from_str_radix(id_hex, 16).map_err(|e| syntax(e.to_string()))?)?,
            n => return Err(syntax(format!("identifier `{id_hex}` has {n} digits, not 3 or 8"))),
        };
        if !hex(data_hex) || data_hex.len() % 2 != 0 {
            return Err(syntax(format!("data `{data_hex}` is not an even number of hex digits")));
        }
        if data_hex.len() > 2 * MAX_CLASSIC_DATA_LEN {
            return Err(FrameError::PayloadTooLong { id, len: data_hex.len() / 2 });
        }
        let mut data = [0; MAX_CLASSIC_DATA_LEN];
        for (i, byte) in data.iter_mut().take(data_hex.len() / 2).enumerate() {
            *byte = u8::from_str_radix(&data_hex[2 * i..2 * i + 2], 16).map_err(|e| syntax(e.to_string()))?;
        }
        Self::new(id, &data[..data_hex.len() / 2])
    }
}

/// A frame that cannot be built, or a frame's text (`ID#DATA`) that is not one; the fields are
/// what the messages say.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[allow(missing_docs)]
pub enum FrameError {
    #[error("`{text}` is not a frame `ID#DATA`: {reason}")]
    Syntax { text: String, reason: String },
    #[error("CAN id 0x{id:X} does not fit in {bits} bits")]
    IdOutOfRange { id: u32, bits: u8 },
    #[error("frame {id}: payload of {len} bytes exceeds the classic CAN maximum of 8")]
    PayloadTooLong { id: CanId, len: usize },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_id_above_11_bits_is_rejected() {
        assert_eq!(CanId::standard(0x800), Err(FrameError::IdOutOfRange { id: 0x800, bits: 11 }));
    }

    #[test]
    fn payload_over_eight_bytes_is_rejected() {
        let id = CanId::Standard(0x181);
        assert!(matches!(Frame::new(id, &[0; 9]), Err(FrameError::PayloadTooLong { len: 9, .. })));
    }

    #[test]
    fn the_compact_form_parses_back_and_bad_text_says_why() {
        for text in ["181#0011AB", "000#8000", "080#", "00001234#0102030405060708"] {
            assert_eq!(text.parse::<Frame>().unwrap().to_string(), text);
        }
        for (text, why) in [
            ("181", "no `#`"),
            ("18#00", "2 digits"),
            ("181#0", "even number"),
            ("181#zz", "even number"),
            ("+81#00", "not hex"),
            ("181##00", "CAN FD"),
            ("181#R", "remote"),
        ] {
            let error = text.parse::<Frame>().unwrap_err().to_string();
            assert!(error.contains(why), "{text}: {error}");
        }
        assert!(matches!("181#000000000000000000".parse::<Frame>(), Err(FrameError::PayloadTooLong { len: 9, .. })));
        assert!(matches!("800#".parse::<Frame>(), Err(FrameError::IdOutOfRange { .. })));
    }

    #[test]
    fn display_matches_candump_compact_form() {
        let frame = Frame::new(CanId::Standard(0x181), &[0x00, 0x11, 0xAB]).unwrap();
        assert_eq!(frame.to_string(), "181#0011AB");
        let frame = Frame::new(CanId::Extended(0x1234), &[]).unwrap();
        assert_eq!(frame.to_string(), "00001234#");
    }
}
