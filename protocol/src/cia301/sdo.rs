//! SDO transfers (CiA 301 §7.2.4.3) on the wire: expedited reads and writes of up to four bytes
//! of an object dictionary entry, segmented upload and download of longer values (seven bytes a
//! frame, toggled), and the block transfer's initiate, acknowledge and end services (the
//! sub-block's segments themselves carry no command specifier: [`super::sdo_block`]). What no
//! service defines is decoded as [`SdoRequest::Unsupported`], which a server answers with an
//! abort (0x05040001), never with silence.

pub use super::sdo_block::BlockSegment;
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
    pub const TOGGLE_BIT_NOT_ALTERNATED: u32 = 0x0503_0000;
    pub const SDO_PROTOCOL_TIMED_OUT: u32 = 0x0504_0000;
    pub const COMMAND_SPECIFIER_INVALID: u32 = 0x0504_0001;
    pub const INVALID_BLOCK_SIZE: u32 = 0x0504_0002;
    pub const INVALID_SEQUENCE_NUMBER: u32 = 0x0504_0003;
    pub const CRC_ERROR: u32 = 0x0504_0004;
    pub const UNSUPPORTED_ACCESS: u32 = 0x0601_0000;
    pub const READ_ONLY: u32 = 0x0601_0002;
    pub const OBJECT_DOES_NOT_EXIST: u32 = 0x0602_0000;
    pub const CANNOT_MAP: u32 = 0x0604_0041;
    pub const MAPPING_TOO_LONG: u32 = 0x0604_0042;
    pub const LENGTH_MISMATCH: u32 = 0x0607_0010;
    pub const LENGTH_TOO_HIGH: u32 = 0x0607_0012;
    pub const LENGTH_TOO_LOW: u32 = 0x0607_0013;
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
    /// Upload segment request of a segmented upload, with its toggle bit.
    UploadSegment {
        toggle: bool,
    },
    /// Initiate a segmented download of `size` bytes (`None`: not indicated).
    DownloadInitiate {
        address: ObjectAddress,
        size: Option<u32>,
    },
    /// One segment of a segmented download: `len` (0–7) bytes of `data`, `last` on the final one.
    DownloadSegment {
        toggle: bool,
        data: [u8; 7],
        len: u8,
        last: bool,
    },
    /// Initiate a block upload: the client takes sub-blocks of `block_size` (1–127) segments,
    /// checks a CRC if `crc`, and lets the server answer by a plain upload when the value is
    /// `protocol_switch_threshold` bytes or fewer (0: never).
    BlockUploadInitiate {
        address: ObjectAddress,
        crc: bool,
        block_size: u8,
        protocol_switch_threshold: u8,
    },
    /// Start the block upload's first sub-block.
    BlockUploadStart,
    /// Sub-block received up to segment `ack_sequence`; the next has `block_size` segments.
    BlockUploadAck {
        ack_sequence: u8,
        block_size: u8,
    },
    /// The client's end of a block upload (after the server's end and CRC).
    BlockUploadEnd,
    /// Initiate a block download of `size` bytes (`None`: not indicated), with a CRC if `crc`.
    BlockDownloadInitiate {
        address: ObjectAddress,
        crc: bool,
        size: Option<u32>,
    },
    /// End of a block download: `unused` bytes of the last segment carried no data; `crc` of
    /// all the data (0 if either side does not support CRCs).
    BlockDownloadEnd {
        unused: u8,
        crc: u16,
    },
    /// A request no SDO service defines (an unknown command specifier); `command` is its first
    /// byte.
    Unsupported {
        address: ObjectAddress,
        command: u8,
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
    /// Initiate a segmented upload of `size` bytes.
    UploadInitiated {
        address: ObjectAddress,
        size: u32,
    },
    /// One segment of a segmented upload: `len` (0–7) bytes of `data`, `last` on the final one.
    UploadSegment {
        toggle: bool,
        data: [u8; 7],
        len: u8,
        last: bool,
    },
    /// A segment of a segmented download received.
    DownloadSegmentDone {
        toggle: bool,
    },
    /// Block download accepted: sub-blocks of `block_size` segments; the server checks a CRC if
    /// `crc`.
    BlockDownloadInitiated {
        address: ObjectAddress,
        crc: bool,
        block_size: u8,
    },
    /// Sub-block received up to segment `ack_sequence`; the next may have `block_size` segments.
    BlockDownloadAck {
        ack_sequence: u8,
        block_size: u8,
    },
    /// The block download is written.
    BlockDownloadEnded,
    /// Block upload of `size` bytes (`None`: not indicated) follows, with a CRC if `crc`.
    BlockUploadInitiated {
        address: ObjectAddress,
        crc: bool,
        size: Option<u32>,
    },
    /// End of a block upload: `unused` bytes of the last segment carried no data, `crc` of all
    /// the data.
    BlockUploadEnd {
        unused: u8,
        crc: u16,
    },
    /// One segment of a block upload's sub-block. A segment has no command specifier, so
    /// [`SdoResponse::decode`] never yields one: only a client in a block upload knows a frame
    /// is one ([`BlockSegment::decode`]).
    BlockSegment(BlockSegment),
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

/// A frame of a command byte and seven bytes (a segment, an acknowledge, an end).
fn frame_of(cob_id: u16, command: u8, rest: [u8; 7]) -> Frame {
    let mut bytes = [0u8; 8];
    bytes[0] = command;
    bytes[1..].copy_from_slice(&rest);
    Frame::standard(cob_id, &bytes)
}

/// A segment's command byte: toggle (bit 4), bytes without data (bits 1–3), last (bit 0).
fn segment_command(specifier: u8, toggle: bool, len: u8, last: bool) -> u8 {
    specifier << 5 | u8::from(toggle) << 4 | (7 - len.min(7)) << 1 | u8::from(last)
}

fn segment_of(d: &[u8]) -> (bool, [u8; 7], u8, bool) {
    let mut data = [0u8; 7];
    data.copy_from_slice(&d[1..8]);
    (d[0] & 0x10 != 0, data, 7 - ((d[0] >> 1) & 0x07), d[0] & 0x01 != 0)
}

/// A size that bit 1 of the command says is indicated.
fn size_if(command: u8, payload: u32) -> Option<u32> {
    (command & 0x02 != 0).then_some(payload)
}

fn crc_of(d: &[u8]) -> u16 {
    u16::from_le_bytes([d[1], d[2]])
}

impl SdoRequest {
    /// The frame to `server` (identifier 0x600 + node).
    pub fn encode(&self, server: NodeId) -> Frame {
        let cob_id = FunctionCode::SdoRequest(server).cob_id();
        let crc_bit = |crc: bool| u8::from(crc) << 2;
        let size_bit = |size: Option<u32>| u8::from(size.is_some()) << 1;
        match *self {
            Self::Download { address, value, len } => {
                let len = len.clamp(1, 4);
                encode(cob_id, 0x23 | ((4 - len) << 2), address, mask(value, len))
            }
            Self::Upload { address } => encode(cob_id, 0x40, address, 0),
            Self::Abort { address, code } => encode(cob_id, 0x80, address, code),
            Self::UploadSegment { toggle } => frame_of(cob_id, 0x60 | (u8::from(toggle) << 4), [0; 7]),
            Self::DownloadInitiate { address, size } => {
                encode(cob_id, 0x20 | u8::from(size.is_some()), address, size.unwrap_or(0))
            }
            Self::DownloadSegment { toggle, data, len, last } => {
                frame_of(cob_id, segment_command(0, toggle, len, last), data)
            }
            Self::BlockUploadInitiate { address, crc, block_size, protocol_switch_threshold } => encode(
                cob_id,
                0xA0 | crc_bit(crc),
                address,
                u32::from_le_bytes([block_size, protocol_switch_threshold, 0, 0]),
            ),
            Self::BlockUploadEnd => frame_of(cob_id, 0xA1, [0; 7]),
            Self::BlockUploadAck { ack_sequence, block_size } => {
                frame_of(cob_id, 0xA2, [ack_sequence, block_size, 0, 0, 0, 0, 0])
            }
            Self::BlockUploadStart => frame_of(cob_id, 0xA3, [0; 7]),
            Self::BlockDownloadInitiate { address, crc, size } => {
                encode(cob_id, 0xC0 | crc_bit(crc) | size_bit(size), address, size.unwrap_or(0))
            }
            Self::BlockDownloadEnd { unused, crc } => {
                let [lo, hi] = crc.to_le_bytes();
                frame_of(cob_id, 0xC1 | (unused.min(7) << 2), [lo, hi, 0, 0, 0, 0, 0])
            }
            Self::Unsupported { address, command } => encode(cob_id, command, address, 0),
        }
    }

    /// The request in `frame`, by its command specifier. A block download's segments have
    /// none ([`BlockSegment::decode`] reads them); a specifier no service defines decodes as
    /// [`SdoRequest::Unsupported`], for the server to refuse.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let p = parse(frame, "SDO request")?;
        let d = frame.data();
        let address = p.address;
        Ok(match p.command >> 5 {
            0 => {
                let (toggle, data, len, last) = segment_of(d);
                Self::DownloadSegment { toggle, data, len, last }
            }
            1 => match p.command & 0x03 {
                0x03 => {
                    let len = 4 - ((p.command >> 2) & 0x03);
                    Self::Download { address, value: mask(p.payload, len), len }
                }
                // Expedited without a size: the server takes the entry's width.
                0x02 => Self::Download { address, value: p.payload, len: 0 },
                0x01 => Self::DownloadInitiate { address, size: Some(p.payload) },
                _ => Self::DownloadInitiate { address, size: None },
            },
            2 => Self::Upload { address },
            3 => Self::UploadSegment { toggle: p.command & 0x10 != 0 },
            4 => Self::Abort { address, code: p.payload },
            5 => match p.command & 0x03 {
                0 => Self::BlockUploadInitiate {
                    address,
                    crc: p.command & 0x04 != 0,
                    block_size: d[4],
                    protocol_switch_threshold: d[5],
                },
                1 => Self::BlockUploadEnd,
                2 => Self::BlockUploadAck { ack_sequence: d[1], block_size: d[2] },
                _ => Self::BlockUploadStart,
            },
            6 => match p.command & 0x01 {
                0 => Self::BlockDownloadInitiate {
                    address,
                    crc: p.command & 0x04 != 0,
                    size: size_if(p.command, p.payload),
                },
                _ => Self::BlockDownloadEnd { unused: (p.command >> 2) & 0x07, crc: crc_of(d) },
            },
            _ => Self::Unsupported { address, command: p.command },
        })
    }
}

impl SdoResponse {
    /// The frame from `server` (identifier 0x580 + node).
    pub fn encode(&self, server: NodeId) -> Frame {
        let cob_id = FunctionCode::SdoResponse(server).cob_id();
        let crc_bit = |crc: bool| u8::from(crc) << 2;
        match *self {
            Self::DownloadDone { address } => encode(cob_id, 0x60, address, 0),
            Self::Uploaded { address, value, len } => {
                let len = len.clamp(1, 4);
                encode(cob_id, 0x43 | ((4 - len) << 2), address, mask(value, len))
            }
            Self::Abort { address, code } => encode(cob_id, 0x80, address, code),
            Self::UploadInitiated { address, size } => encode(cob_id, 0x41, address, size),
            Self::UploadSegment { toggle, data, len, last } => {
                frame_of(cob_id, segment_command(0, toggle, len, last), data)
            }
            Self::DownloadSegmentDone { toggle } => frame_of(cob_id, 0x20 | (u8::from(toggle) << 4), [0; 7]),
            Self::BlockDownloadInitiated { address, crc, block_size } => {
                encode(cob_id, 0xA0 | crc_bit(crc), address, u32::from(block_size))
            }
            Self::BlockDownloadEnded => frame_of(cob_id, 0xA1, [0; 7]),
            Self::BlockDownloadAck { ack_sequence, block_size } => {
                frame_of(cob_id, 0xA2, [ack_sequence, block_size, 0, 0, 0, 0, 0])
            }
            Self::BlockUploadInitiated { address, crc, size } => {
                encode(cob_id, 0xC0 | crc_bit(crc) | (u8::from(size.is_some()) << 1), address, size.unwrap_or(0))
            }
            Self::BlockUploadEnd { unused, crc } => {
                let [lo, hi] = crc.to_le_bytes();
                frame_of(cob_id, 0xC1 | (unused.min(7) << 2), [lo, hi, 0, 0, 0, 0, 0])
            }
            Self::BlockSegment(segment) => segment.encode(cob_id),
        }
    }

    /// The response in `frame`, by its command specifier (a block upload's segments have none:
    /// [`BlockSegment::decode`]).
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let p = parse(frame, "SDO response")?;
        let d = frame.data();
        let address = p.address;
        let invalid = |what| DecodeError::InvalidValue { id: frame.id(), what, value: u32::from(p.command) };
        match p.command >> 5 {
            0 => {
                let (toggle, data, len, last) = segment_of(d);
                Ok(Self::UploadSegment { toggle, data, len, last })
            }
            1 => Ok(Self::DownloadSegmentDone { toggle: p.command & 0x10 != 0 }),
            2 => match expedited_len(p.command) {
                Some(len) => Ok(Self::Uploaded { address, value: mask(p.payload, len), len }),
                None if p.command & 0x03 == 0x01 => Ok(Self::UploadInitiated { address, size: p.payload }),
                None => Err(invalid("SDO upload response (expedited with size, or segmented with size)")),
            },
            3 => Ok(Self::DownloadDone { address }),
            4 => Ok(Self::Abort { address, code: p.payload }),
            5 => match p.command & 0x03 {
                0 => Ok(Self::BlockDownloadInitiated { address, crc: p.command & 0x04 != 0, block_size: d[4] }),
                1 => Ok(Self::BlockDownloadEnded),
                2 => Ok(Self::BlockDownloadAck { ack_sequence: d[1], block_size: d[2] }),
                _ => Err(invalid("SDO block download response subcommand")),
            },
            6 => match p.command & 0x01 {
                0 => Ok(Self::BlockUploadInitiated {
                    address,
                    crc: p.command & 0x04 != 0,
                    size: size_if(p.command, p.payload),
                }),
                _ => Ok(Self::BlockUploadEnd { unused: (p.command >> 2) & 0x07, crc: crc_of(d) }),
            },
            _ => Err(invalid("SDO server command specifier")),
        }
    }

    /// The object it concerns; the services within a transfer name none (index 0).
    pub fn address(&self) -> ObjectAddress {
        match *self {
            Self::DownloadDone { address }
            | Self::Uploaded { address, .. }
            | Self::Abort { address, .. }
            | Self::UploadInitiated { address, .. }
            | Self::BlockDownloadInitiated { address, .. }
            | Self::BlockUploadInitiated { address, .. } => address,
            Self::UploadSegment { .. }
            | Self::DownloadSegmentDone { .. }
            | Self::BlockDownloadAck { .. }
            | Self::BlockDownloadEnded
            | Self::BlockUploadEnd { .. }
            | Self::BlockSegment(_) => ObjectAddress { index: 0, sub: 0 },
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
    fn only_command_specifier_7_is_unsupported() {
        let frame = Frame::standard(0x601, &[0xE0, 0x60, 0x60, 0, 10, 0, 0, 0]);
        assert_eq!(SdoRequest::decode(&frame), Ok(SdoRequest::Unsupported { address: MODES, command: 0xE0 }));
    }

    /// Each client service's command byte as CiA 301 §7.2.4.3 draws it, and back.
    #[test]
    fn segmented_and_block_requests_have_the_standards_command_bytes() {
        let name = ObjectAddress { index: 0x1008, sub: 0 };
        let data = *b"CMo-R w";
        for (request, expected) in [
            (SdoRequest::DownloadInitiate { address: name, size: Some(17) }, "601#2108100011000000"),
            (SdoRequest::DownloadSegment { toggle: true, data, len: 7, last: false }, "601#10434D6F2D522077"),
            (SdoRequest::DownloadSegment { toggle: false, data, len: 3, last: true }, "601#09434D6F2D522077"),
            (
                SdoRequest::BlockUploadInitiate {
                    address: name,
                    crc: true,
                    block_size: 127,
                    protocol_switch_threshold: 0,
                },
                "601#A40810007F000000",
            ),
            (SdoRequest::BlockUploadStart, "601#A300000000000000"),
            (SdoRequest::BlockUploadAck { ack_sequence: 3, block_size: 127 }, "601#A2037F0000000000"),
            (SdoRequest::BlockUploadEnd, "601#A100000000000000"),
            (SdoRequest::BlockDownloadInitiate { address: name, crc: true, size: Some(17) }, "601#C608100011000000"),
            (SdoRequest::BlockDownloadEnd { unused: 4, crc: 0xBEEF }, "601#D1EFBE0000000000"),
        ] {
            let frame = request.encode(NODE);
            assert_eq!(frame.to_string(), expected, "{request:?}");
            assert_eq!(SdoRequest::decode(&frame), Ok(request));
        }
    }

    #[test]
    fn segmented_and_block_responses_have_the_standards_command_bytes() {
        let name = ObjectAddress { index: 0x1008, sub: 0 };
        for (response, expected) in [
            (SdoResponse::DownloadSegmentDone { toggle: true }, "581#3000000000000000"),
            (SdoResponse::BlockDownloadInitiated { address: name, crc: true, block_size: 127 }, "581#A40810007F000000"),
            (SdoResponse::BlockDownloadAck { ack_sequence: 2, block_size: 64 }, "581#A202400000000000"),
            (SdoResponse::BlockDownloadEnded, "581#A100000000000000"),
            (SdoResponse::BlockUploadInitiated { address: name, crc: true, size: Some(17) }, "581#C608100011000000"),
            (SdoResponse::BlockUploadEnd { unused: 4, crc: 0x1234 }, "581#D134120000000000"),
        ] {
            let frame = response.encode(NODE);
            assert_eq!(frame.to_string(), expected, "{response:?}");
            assert_eq!(SdoResponse::decode(&frame), Ok(response));
        }
    }

    #[test]
    fn expedited_download_without_size_takes_the_entrys_width() {
        let frame = Frame::standard(0x601, &[0x22, 0x60, 0x60, 0, 9, 0, 0, 0]);
        assert_eq!(SdoRequest::decode(&frame), Ok(SdoRequest::Download { address: MODES, value: 9, len: 0 }));
    }
}
