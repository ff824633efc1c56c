//! Expedited SDO transfers (CiA 301 §7.2.4.3): reads and writes of up to four bytes of an
//! object dictionary entry, used at start-up to configure each node. Segmented and block
//! transfers are not needed by this robot's configuration and are answered with an abort.

use super::{FunctionCode, NodeId};
use crate::error::DecodeError;
use crate::frame::Frame;

/// An object dictionary address.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ObjectAddress {
    /// The object's index.
    pub index: u16,
    /// Its sub-index.
    pub sub: u8,
}

impl std::fmt::Display for ObjectAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:04X}:{:02X}", self.index, self.sub)
    }
}

/// SDO abort codes used here, named as CiA 301 table 22 describes them.
#[allow(missing_docs)]
pub mod abort {
    pub const COMMAND_SPECIFIER_INVALID: u32 = 0x0504_0001;
    pub const UNSUPPORTED_ACCESS: u32 = 0x0601_0000;
    pub const READ_ONLY: u32 = 0x0601_0002;
    pub const OBJECT_DOES_NOT_EXIST: u32 = 0x0602_0000;
    pub const LENGTH_MISMATCH: u32 = 0x0607_0010;
    pub const SUB_INDEX_DOES_NOT_EXIST: u32 = 0x0609_0011;
    pub const VALUE_OUT_OF_RANGE: u32 = 0x0609_0030;
    pub const WRONG_DEVICE_STATE: u32 = 0x0800_0022;
}

/// Client → server (identifier 0x600 + node): `address` is the object (index, sub-index),
/// `value` its 1–4 bytes little endian, `len` how many, `code` an abort code ([`abort`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum SdoRequest {
    /// Expedited download (write) of 1–4 bytes, little endian in `value`.
    Download {
        address: ObjectAddress,
        value: u32,
        len: u8,
    },
    /// Initiate upload (read).
    Upload {
        address: ObjectAddress,
    },
    Abort {
        address: ObjectAddress,
        code: u32,
    },
}

/// Server → client (identifier 0x580 + node); the fields as in [`SdoRequest`]. `DownloadDone`
/// confirms a write, `Abort` refuses a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum SdoResponse {
    DownloadDone {
        address: ObjectAddress,
    },
    /// Expedited upload response with 1–4 bytes.
    Uploaded {
        address: ObjectAddress,
        value: u32,
        len: u8,
    },
    Abort {
        address: ObjectAddress,
        code: u32,
    },
}

fn address_bytes(address: ObjectAddress) -> [u8; 3] {
    let [lo, hi] = address.index.to_le_bytes();
    [lo, hi, address.sub]
}

fn encode(cob_id: u16, command: u8, address: ObjectAddress, payload: u32) -> Frame {
    let mut data = [0u8; 8];
    data[0] = command;
    data[1..4].copy_from_slice(&address_bytes(address));
    data[4..].copy_from_slice(&payload.to_le_bytes());
    Frame::standard(cob_id, &data)
}

struct Parsed {
    command: u8,
    address: ObjectAddress,
    payload: u32,
}

fn parse(frame: &Frame, what: &'static str) -> Result<Parsed, DecodeError> {
    DecodeError::check_len(frame.id(), what, frame.data(), 8)?;
    let d = frame.data();
    Ok(Parsed {
        command: d[0],
        address: ObjectAddress { index: u16::from_le_bytes([d[1], d[2]]), sub: d[3] },
        payload: u32::from_le_bytes([d[4], d[5], d[6], d[7]]),
    })
}

/// Length of an expedited transfer from its command byte (bits 2–3: 4 − n, bit 1 expedited,
/// bit 0 size indicated); `None` when the transfer is not expedited with size.
fn expedited_len(command: u8) -> Option<u8> {
    (command & 0x03 == 0x03).then(|| 4 - ((command >> 2) & 0x03))
}

fn mask(value: u32, len: u8) -> u32 {
    if len >= 4 { value } else { value & ((1u32 << (8 * u32::from(len))) - 1) }
}

/// An expedited SDO server (CiA 301 §7.2.4.3.3): reads and writes of one entry, answered with
/// the value or an abort code.
pub trait SdoServer {
    /// The entry's value and its length in bytes, or the abort code.
    fn read(&self, address: ObjectAddress) -> Result<(u32, u8), u32>;
    /// Write `len` bytes of `value` to the entry, or say why not with the abort code.
    fn write(&mut self, address: ObjectAddress, value: u32, len: u8) -> Result<(), u32>;

    /// The answer to a client's request.
    fn serve(&mut self, request: SdoRequest) -> SdoResponse {
        match request {
            SdoRequest::Download { address, value, len } => match self.write(address, value, len) {
                Ok(()) => SdoResponse::DownloadDone { address },
                Err(code) => SdoResponse::Abort { address, code },
            },
            SdoRequest::Upload { address } => match self.read(address) {
                Ok((value, len)) => SdoResponse::Uploaded { address, value, len },
                Err(code) => SdoResponse::Abort { address, code },
            },
            SdoRequest::Abort { address, .. } => SdoResponse::Abort { address, code: abort::COMMAND_SPECIFIER_INVALID },
        }
    }
}

impl SdoRequest {
    /// The frame to `server` (identifier 0x600 + node).
    pub fn encode(&self, server: NodeId) -> Frame {
        let cob_id = FunctionCode::SdoRequest(server).cob_id();
        match *self {
            Self::Download { address, value, len } => {
                let len = len.clamp(1, 4);
                encode(cob_id, 0x23 | ((4 - len) << 2), address, mask(value, len))
            }
            Self::Upload { address } => encode(cob_id, 0x40, address, 0),
            Self::Abort { address, code } => encode(cob_id, 0x80, address, code),
        }
    }

    /// The request in `frame`.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let p = parse(frame, "SDO request")?;
        let invalid = |what| DecodeError::InvalidValue { id: frame.id(), what, value: u32::from(p.command) };
        match p.command >> 5 {
            1 => {
                let len = expedited_len(p.command).ok_or(invalid("SDO download (only expedited is supported)"))?;
                Ok(Self::Download { address: p.address, value: mask(p.payload, len), len })
            }
            2 => Ok(Self::Upload { address: p.address }),
            4 => Ok(Self::Abort { address: p.address, code: p.payload }),
            _ => Err(invalid("SDO client command specifier")),
        }
    }
}

impl SdoResponse {
    /// The frame from `server` (identifier 0x580 + node).
    pub fn encode(&self, server: NodeId) -> Frame {
        let cob_id = FunctionCode::SdoResponse(server).cob_id();
        match *self {
            Self::DownloadDone { address } => encode(cob_id, 0x60, address, 0),
            Self::Uploaded { address, value, len } => {
                let len = len.clamp(1, 4);
                encode(cob_id, 0x43 | ((4 - len) << 2), address, mask(value, len))
            }
            Self::Abort { address, code } => encode(cob_id, 0x80, address, code),
        }
    }

    /// The response in `frame`.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let p = parse(frame, "SDO response")?;
        let invalid = |what| DecodeError::InvalidValue { id: frame.id(), what, value: u32::from(p.command) };
        match p.command >> 5 {
            3 => Ok(Self::DownloadDone { address: p.address }),
            2 => {
                let len = expedited_len(p.command).ok_or(invalid("SDO upload (only expedited is supported)"))?;
                Ok(Self::Uploaded { address: p.address, value: mask(p.payload, len), len })
            }
            4 => Ok(Self::Abort { address: p.address, code: p.payload }),
            _ => Err(invalid("SDO server command specifier")),
        }
    }

    /// The object it concerns.
    pub fn address(&self) -> ObjectAddress {
        match *self {
            Self::DownloadDone { address } | Self::Uploaded { address, .. } | Self::Abort { address, .. } => address,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NODE: NodeId = NodeId::from_const(1);
    const MODES: ObjectAddress = ObjectAddress { index: 0x6060, sub: 0 };

    #[test]
    fn one_byte_download_uses_command_2f() {
        let request = SdoRequest::Download { address: MODES, value: 9, len: 1 };
        let frame = request.encode(NODE);
        assert_eq!(frame.to_string(), "601#2F60600009000000");
        assert_eq!(SdoRequest::decode(&frame), Ok(request));
    }

    #[test]
    fn four_byte_upload_response_round_trips() {
        let response =
            SdoResponse::Uploaded { address: ObjectAddress { index: 0x1016, sub: 1 }, value: 0x007F_0064, len: 4 };
        let frame = response.encode(NODE);
        assert_eq!(frame.to_string(), "581#431610016400 7F00".replace(' ', ""));
        assert_eq!(SdoResponse::decode(&frame), Ok(response));
    }

    #[test]
    fn abort_carries_its_code() {
        let abort = SdoResponse::Abort { address: MODES, code: abort::OBJECT_DOES_NOT_EXIST };
        assert_eq!(SdoResponse::decode(&abort.encode(NODE)), Ok(abort));
    }

    #[test]
    fn segmented_download_is_rejected_not_misread() {
        let frame = Frame::standard(0x601, &[0x21, 0x60, 0x60, 0, 10, 0, 0, 0]);
        assert!(matches!(SdoRequest::decode(&frame), Err(DecodeError::InvalidValue { .. })));
    }
}
