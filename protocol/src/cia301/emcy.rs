//! Emergency messages (CiA 301 §7.2.7): error code, error register, manufacturer bytes.

use super::{FunctionCode, NodeId};
use crate::error::DecodeError;
use crate::frame::Frame;

/// Emergency error codes used here (CiA 301 table 26, CiA 402 annex).
pub mod codes {
    /// "Error reset or no error": sent when a fault clears.
    pub const NO_ERROR: u16 = 0x0000;
    /// Generic error.
    pub const GENERIC: u16 = 0x1000;
    /// Continuous over-current on the motor side.
    pub const OVER_CURRENT: u16 = 0x2310;
    /// Heartbeat or node guarding event (communication error).
    pub const HEARTBEAT_LOST: u16 = 0x8130;
    /// Following error, velocity (CiA 402).
    pub const VELOCITY_FOLLOWING_ERROR: u16 = 0x8400;
}

/// An EMCY frame: 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmcyFrame {
    /// The node that signals.
    pub node: NodeId,
    /// The error code (CiA 301 table 21, profile codes above it; [`codes`]).
    pub error_code: u16,
    /// Object 0x1001.
    pub error_register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

impl EmcyFrame {
    /// The frame on identifier 0x80 + node.
    pub fn encode(&self) -> Frame {
        let mut data = [0u8; 8];
        data[..2].copy_from_slice(&self.error_code.to_le_bytes());
        data[2] = self.error_register;
        data[3..].copy_from_slice(&self.manufacturer);
        Frame::standard(FunctionCode::Emcy(self.node).cob_id(), &data)
    }

    /// The EMCY of `node` in `frame`.
    pub fn decode(node: NodeId, frame: &Frame) -> Result<Self, DecodeError> {
        DecodeError::check_len(frame.id(), "EMCY", frame.data(), 8)?;
        let data = frame.data();
        let mut manufacturer = [0; 5];
        manufacturer.copy_from_slice(&data[3..8]);
        Ok(Self { node, error_code: u16::from_le_bytes([data[0], data[1]]), error_register: data[2], manufacturer })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn over_current_emcy_round_trips() {
        let node = NodeId::new(3).unwrap();
        let emcy =
            EmcyFrame { node, error_code: codes::OVER_CURRENT, error_register: 0x03, manufacturer: [1, 2, 3, 4, 5] };
        let frame = emcy.encode();
        assert_eq!(frame.to_string(), "083#1023030102030405");
        assert_eq!(EmcyFrame::decode(node, &frame), Ok(emcy));
    }
}
