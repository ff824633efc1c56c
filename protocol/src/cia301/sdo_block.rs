//! The SDO block transfer's pieces that are not services (CiA 301 §7.2.4.3.9–16): the
//! sub-block's segments, which carry a sequence number where other SDO frames carry a command
//! specifier, and the CRC over the whole value.
//!
//! A segment is only recognisable by context: a frame to a server in a block download, or from
//! a server in a block upload. Whoever holds that context reads the frame with
//! [`BlockSegment::decode`]; everyone else (a bus recording, say) decodes it as whatever its
//! first byte reads as.

use crate::error::DecodeError;
use crate::frame::Frame;

/// The most segments a sub-block may have (a sequence number is 1–127).
pub const MAX_BLOCK_SIZE: u8 = 127;

/// Bytes of data a segment carries.
pub const SEGMENT_BYTES: usize = 7;

/// One segment of a sub-block: `sequence` 1–127 within the sub-block, `last` on the value's
/// final segment (which may carry fewer than seven bytes of data: the end service says how
/// many).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockSegment {
    /// Its number within the sub-block, 1–127.
    pub sequence: u8,
    /// Whether the value ends in it.
    pub last: bool,
    /// Seven bytes, the last segment's unused ones zero.
    pub data: [u8; SEGMENT_BYTES],
}

impl BlockSegment {
    /// The frame on `cob_id` (0x600 + node from a client, 0x580 + node from a server).
    pub fn encode(&self, cob_id: u16) -> Frame {
        let mut bytes = [0u8; 8];
        bytes[0] = u8::from(self.last) << 7 | (self.sequence & 0x7F);
        bytes[1..].copy_from_slice(&self.data);
        Frame::standard(cob_id, &bytes)
    }

    /// A frame read as a segment; sequence number 0 is none.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        DecodeError::check_len(frame.id(), "SDO block segment", frame.data(), 8)?;
        let d = frame.data();
        let sequence = d[0] & 0x7F;
        if sequence == 0 {
            return Err(DecodeError::InvalidValue {
                id: frame.id(),
                what: "SDO block segment sequence number",
                value: 0,
            });
        }
        let mut data = [0u8; SEGMENT_BYTES];
        data.copy_from_slice(&d[1..]);
        Ok(Self { sequence, last: d[0] & 0x80 != 0, data })
    }

    /// The segments of `value` from byte `from`, at most `block_size` of them, numbered from 1:
    /// one sub-block.
    pub fn sub_block(value: &[u8], from: usize, block_size: u8) -> Vec<Self> {
        let rest = value.get(from..).unwrap_or_default();
        let count = rest.len().div_ceil(SEGMENT_BYTES).max(1).min(usize::from(block_size.max(1)));
        (0..count)
            .map(|i| {
                let chunk = rest.get(i * SEGMENT_BYTES..).unwrap_or_default();
                let n = chunk.len().min(SEGMENT_BYTES);
                let mut data = [0u8; SEGMENT_BYTES];
                data[..n].copy_from_slice(&chunk[..n]);
                Self { sequence: i as u8 + 1, last: from + (i + 1) * SEGMENT_BYTES >= value.len(), data }
            })
            .collect()
    }
}

/// The block transfer's CRC (CiA 301 §7.2.4.3.16: polynomial x¹⁶ + x¹² + x⁵ + 1, start 0, as
/// XMODEM's).
pub fn crc(value: &[u8]) -> u16 {
    const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_XMODEM);
    CRC.checksum(value)
}

/// Bytes of the last segment that carry no data, for the end service.
pub fn unused_in_last_segment(len: usize) -> u8 {
    ((SEGMENT_BYTES - len % SEGMENT_BYTES) % SEGMENT_BYTES) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_ccitt_xmodem() {
        // The standard check value of CRC-16/XMODEM, and python's binascii.crc_hqx(b"123456789", 0).
        assert_eq!(crc(b"123456789"), 0x31C3);
        assert_eq!(crc(b""), 0);
    }

    #[test]
    fn a_value_splits_into_numbered_segments_the_last_one_marked() {
        let value = b"CMo-R wheel drive"; // 17 bytes: 7 + 7 + 3
        let segments = BlockSegment::sub_block(value, 0, 127);
        assert_eq!(segments.len(), 3);
        assert_eq!(segments.iter().map(|s| s.sequence).collect::<Vec<_>>(), [1, 2, 3]);
        assert_eq!(segments.iter().map(|s| s.last).collect::<Vec<_>>(), [false, false, true]);
        assert_eq!(&segments[2].data, b"ive\0\0\0\0");
        assert_eq!(unused_in_last_segment(value.len()), 4);
        assert_eq!(unused_in_last_segment(14), 0);
        // A sub-block of two, then the rest from byte 14.
        assert_eq!(BlockSegment::sub_block(value, 0, 2).len(), 2);
        let rest = BlockSegment::sub_block(value, 14, 2);
        assert_eq!((rest.len(), rest[0].sequence, rest[0].last), (1, 1, true));
    }

    #[test]
    fn a_segment_round_trips_and_sequence_zero_is_refused() {
        let segment = BlockSegment { sequence: 3, last: true, data: *b"ive\0\0\0\0" };
        let frame = segment.encode(0x581);
        assert_eq!(frame.to_string(), "581#8369766500000000");
        assert_eq!(BlockSegment::decode(&frame), Ok(segment));
        assert!(BlockSegment::decode(&Frame::standard(0x581, &[0x80, 0, 0, 0, 0, 0, 0, 0])).is_err());
    }
}
