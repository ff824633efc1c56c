//! SDO transfers (CiA 301 §7.2.4.3): expedited reads and writes of up to four bytes of an
//! object dictionary entry, used at start-up to configure each node, and segmented upload of
//! longer values (the device name and versions, 0x1008–0x100A). Segmented download and block
//! transfers are decoded as [`SdoRequest::Unsupported`], which a server answers with an abort
//! (0x05040001), never with silence.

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
    pub const UNSUPPORTED_ACCESS: u32 = 0x0601_0000;
    pub const READ_ONLY: u32 = 0x0601_0002;
    pub const OBJECT_DOES_NOT_EXIST: u32 = 0x0602_0000;
    pub const CANNOT_MAP: u32 = 0x0604_0041;
    pub const MAPPING_TOO_LONG: u32 = 0x0604_0042;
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
    /// Upload segment request of a segmented upload, with its toggle bit.
    UploadSegment {
        toggle: bool,
    },
    /// A transfer this server does not offer (segmented download, block transfer, an unknown
    /// command specifier); `command` is its first byte.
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

/// A segmented upload in progress: the value, how much of it is sent, the next toggle.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentedUpload {
    address: ObjectAddress,
    data: Vec<u8>,
    sent: usize,
    toggle: bool,
}

/// An SDO server (CiA 301 §7.2.4.3.3): expedited reads and writes of one entry, segmented
/// upload of long ones, answered with the value or an abort code.
pub trait SdoServer {
    /// The entry's value and its length in bytes, or the abort code.
    fn read(&self, address: ObjectAddress) -> Result<(u32, u8), u32>;
    /// Write `len` bytes of `value` to the entry, or say why not with the abort code.
    fn write(&mut self, address: ObjectAddress, value: u32, len: u8) -> Result<(), u32>;
    /// A value longer than four bytes (a text), for segmented upload; `None` if the entry is not
    /// one.
    fn read_long(&self, _address: ObjectAddress) -> Option<Vec<u8>> {
        None
    }
    /// Where the server keeps its segmented upload in progress.
    fn upload_in_progress(&mut self) -> &mut Option<SegmentedUpload>;

    /// The answer to a client's request; `None` to a client's abort, which is not answered
    /// (CiA 301 §7.2.4.3.17).
    fn serve(&mut self, request: SdoRequest) -> Option<SdoResponse> {
        Some(match request {
            SdoRequest::Download { address, value, len } => {
                // Expedited without a size: the entry's own width.
                let len = if len == 0 { self.read(address).map_or(4, |(_, width)| width) } else { len };
                match self.write(address, value, len) {
                    Ok(()) => SdoResponse::DownloadDone { address },
                    Err(code) => SdoResponse::Abort { address, code },
                }
            }
            SdoRequest::Upload { address } => {
                *self.upload_in_progress() = None;
                if let Some(data) = self.read_long(address) {
                    let size = data.len() as u32;
                    *self.upload_in_progress() = Some(SegmentedUpload { address, data, sent: 0, toggle: false });
                    return Some(SdoResponse::UploadInitiated { address, size });
                }
                match self.read(address) {
                    Ok((value, len)) => SdoResponse::Uploaded { address, value, len },
                    Err(code) => SdoResponse::Abort { address, code },
                }
            }
            SdoRequest::UploadSegment { toggle } => {
                let Some(upload) = self.upload_in_progress().as_mut() else {
                    return Some(SdoResponse::Abort {
                        address: ObjectAddress { index: 0, sub: 0 },
                        code: abort::COMMAND_SPECIFIER_INVALID,
                    });
                };
                if toggle != upload.toggle {
                    let address = upload.address;
                    *self.upload_in_progress() = None;
                    return Some(SdoResponse::Abort { address, code: abort::TOGGLE_BIT_NOT_ALTERNATED });
                }
                let rest = &upload.data[upload.sent..];
                let n = rest.len().min(7);
                let mut data = [0u8; 7];
                data[..n].copy_from_slice(&rest[..n]);
                upload.sent += n;
                upload.toggle = !upload.toggle;
                let last = upload.sent >= upload.data.len();
                if last {
                    *self.upload_in_progress() = None;
                }
                SdoResponse::UploadSegment { toggle, data, len: n as u8, last }
            }
            SdoRequest::Abort { .. } => {
                *self.upload_in_progress() = None;
                return None;
            }
            SdoRequest::Unsupported { address, .. } => {
                SdoResponse::Abort { address, code: abort::COMMAND_SPECIFIER_INVALID }
            }
        })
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
            Self::UploadSegment { toggle } => {
                Frame::standard(cob_id, &[0x60 | (u8::from(toggle) << 4), 0, 0, 0, 0, 0, 0, 0])
            }
            Self::Unsupported { address, command } => encode(cob_id, command, address, 0),
        }
    }

    /// The request in `frame`. Requests for transfers this robot's servers do not offer
    /// decode as [`SdoRequest::Unsupported`], for the server to refuse.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let p = parse(frame, "SDO request")?;
        match p.command >> 5 {
            1 => match p.command & 0x03 {
                0x03 => {
                    let len = 4 - ((p.command >> 2) & 0x03);
                    Ok(Self::Download { address: p.address, value: mask(p.payload, len), len })
                }
                // Expedited without a size: the server takes the entry's width.
                0x02 => Ok(Self::Download { address: p.address, value: p.payload, len: 0 }),
                _ => Ok(Self::Unsupported { address: p.address, command: p.command }),
            },
            2 => Ok(Self::Upload { address: p.address }),
            3 => Ok(Self::UploadSegment { toggle: p.command & 0x10 != 0 }),
            4 => Ok(Self::Abort { address: p.address, code: p.payload }),
            _ => Ok(Self::Unsupported { address: p.address, command: p.command }),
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
            Self::UploadInitiated { address, size } => encode(cob_id, 0x41, address, size),
            Self::UploadSegment { toggle, data, len, last } => {
                let len = len.min(7);
                let mut bytes = [0u8; 8];
                bytes[0] = (u8::from(toggle) << 4) | ((7 - len) << 1) | u8::from(last);
                bytes[1..].copy_from_slice(&data);
                Frame::standard(cob_id, &bytes)
            }
        }
    }

    /// The response in `frame`.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let p = parse(frame, "SDO response")?;
        let invalid = |what| DecodeError::InvalidValue { id: frame.id(), what, value: u32::from(p.command) };
        match p.command >> 5 {
            3 => Ok(Self::DownloadDone { address: p.address }),
            2 => match expedited_len(p.command) {
                Some(len) => Ok(Self::Uploaded { address: p.address, value: mask(p.payload, len), len }),
                None if p.command & 0x03 == 0x01 => Ok(Self::UploadInitiated { address: p.address, size: p.payload }),
                None => Err(invalid("SDO upload response (expedited with size, or segmented with size)")),
            },
            0 => {
                let d = frame.data();
                let mut data = [0u8; 7];
                data.copy_from_slice(&d[1..8]);
                Ok(Self::UploadSegment {
                    toggle: d[0] & 0x10 != 0,
                    data,
                    len: 7 - ((d[0] >> 1) & 0x07),
                    last: d[0] & 0x01 != 0,
                })
            }
            4 => Ok(Self::Abort { address: p.address, code: p.payload }),
            _ => Err(invalid("SDO server command specifier")),
        }
    }

    /// The object it concerns (a segment names none: index 0).
    pub fn address(&self) -> ObjectAddress {
        match *self {
            Self::DownloadDone { address }
            | Self::Uploaded { address, .. }
            | Self::Abort { address, .. }
            | Self::UploadInitiated { address, .. } => address,
            Self::UploadSegment { .. } => ObjectAddress { index: 0, sub: 0 },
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
    fn segmented_download_block_and_unknown_requests_are_unsupported_not_misread() {
        for command in [0x21, 0xC0, 0xA0, 0xE0] {
            let frame = Frame::standard(0x601, &[command, 0x60, 0x60, 0, 10, 0, 0, 0]);
            assert_eq!(SdoRequest::decode(&frame), Ok(SdoRequest::Unsupported { address: MODES, command }));
        }
    }

    #[test]
    fn expedited_download_without_size_takes_the_entrys_width() {
        let frame = Frame::standard(0x601, &[0x22, 0x60, 0x60, 0, 9, 0, 0, 0]);
        assert_eq!(SdoRequest::decode(&frame), Ok(SdoRequest::Download { address: MODES, value: 9, len: 0 }));
    }

    struct Named(Option<SegmentedUpload>);

    impl SdoServer for Named {
        fn read(&self, _: ObjectAddress) -> Result<(u32, u8), u32> {
            Err(abort::OBJECT_DOES_NOT_EXIST)
        }
        fn write(&mut self, _: ObjectAddress, _: u32, _: u8) -> Result<(), u32> {
            Err(abort::READ_ONLY)
        }
        fn read_long(&self, address: ObjectAddress) -> Option<Vec<u8>> {
            (address.index == 0x1008).then(|| b"CMo-R wheel drive".to_vec())
        }
        fn upload_in_progress(&mut self) -> &mut Option<SegmentedUpload> {
            &mut self.0
        }
    }

    #[test]
    fn a_long_value_uploads_in_toggled_segments_of_seven_bytes() {
        let mut server = Named(None);
        let address = ObjectAddress { index: 0x1008, sub: 0 };
        let initiated = server.serve(SdoRequest::Upload { address }).unwrap();
        assert_eq!(initiated, SdoResponse::UploadInitiated { address, size: 17 });
        assert_eq!(SdoResponse::decode(&initiated.encode(NODE)), Ok(initiated));
        let mut text = Vec::new();
        for (i, toggle) in [false, true, false].into_iter().enumerate() {
            let request = SdoRequest::decode(&SdoRequest::UploadSegment { toggle }.encode(NODE)).unwrap();
            let response = server.serve(request).unwrap();
            assert_eq!(SdoResponse::decode(&response.encode(NODE)), Ok(response));
            let SdoResponse::UploadSegment { data, len, last, .. } = response else { panic!("{response:?}") };
            text.extend_from_slice(&data[..usize::from(len)]);
            assert_eq!(last, i == 2);
        }
        assert_eq!(text, b"CMo-R wheel drive");
        // A repeated toggle aborts.
        server.serve(SdoRequest::Upload { address });
        assert!(matches!(
            server.serve(SdoRequest::UploadSegment { toggle: true }),
            Some(SdoResponse::Abort { code: abort::TOGGLE_BIT_NOT_ALTERNATED, .. })
        ));
    }
}
