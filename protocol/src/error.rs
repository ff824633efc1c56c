//! Why a received frame could not be decoded.

use thiserror::Error;

use crate::frame::CanId;

/// A frame that is not what its identifier promises. Decoders return this for every bad input;
/// none of them panics on received data. `id` is the frame's identifier, `what` the field or
/// message at fault.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[allow(missing_docs)]
pub enum DecodeError {
    #[error("frame {id}: expected {expected} data bytes for {what}, got {got}")]
    Length { id: CanId, what: &'static str, expected: usize, got: usize },
    #[error("frame {id}: {what} has invalid value 0x{value:X}")]
    InvalidValue { id: CanId, what: &'static str, value: u32 },
    #[error("frame {id}: identifier belongs to no known node or message of this bus")]
    UnknownId { id: CanId },
    #[error("frame {id}: extended identifiers are not used by CANopen here")]
    ExtendedId { id: CanId },
}

impl DecodeError {
    pub(crate) fn check_len(id: CanId, what: &'static str, data: &[u8], expected: usize) -> Result<(), Self> {
        if data.len() == expected { Ok(()) } else { Err(Self::Length { id, what, expected, got: data.len() }) }
    }
}

/// A network description that cannot be a CANopen network.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[allow(missing_docs)]
pub enum NetworkError {
    #[error("node 0x{node:02X} is given two roles: {first:?} and {second:?}")]
    SharedNodeId { node: u8, first: crate::network::Role, second: crate::network::Role },
}
