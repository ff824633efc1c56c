//! CiA 301: the CANopen application layer (communication objects and their identifiers).
//!
//! The predefined connection set (CiA 301 §7.3.3, table 43) assigns each node id `n` (1–127)
//! its communication object identifiers; [`FunctionCode`] splits an identifier into those parts.

pub mod emcy;
pub mod heartbeat;
pub mod nmt;
pub mod pdo;
pub mod pdo_parameters;
pub mod sdo;
pub mod sdo_block;
pub mod sdo_server;
pub mod sync;

use crate::error::DecodeError;
use crate::frame::CanId;

/// A CANopen node id: 1–127 (CiA 301 §7.3.3). In files, a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub struct NodeId(u8);

impl TryFrom<u8> for NodeId {
    type Error = String;

    fn try_from(id: u8) -> Result<Self, Self::Error> {
        Self::new(id).ok_or_else(|| format!("node id {id} is outside 1..=127"))
    }
}

impl From<NodeId> for u8 {
    fn from(node: NodeId) -> Self {
        node.0
    }
}

impl NodeId {
    /// A node id; `None` outside 1–127.
    pub const fn new(id: u8) -> Option<Self> {
        if id >= 1 && id <= 127 { Some(Self(id)) } else { None }
    }

    /// A node id from a constant the caller knows is valid.
    ///
    /// # Panics
    /// Outside 1–127, at compile time when used in a `const`.
    pub const fn from_const(id: u8) -> Self {
        match Self::new(id) {
            Some(node) => node,
            None => panic!("CANopen node ids are 1..=127"),
        }
    }

    /// The id, 1–127.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl std::fmt::Display for NodeId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:02X}", self.0)
    }
}

/// The communication object an identifier of the predefined connection set names, with the
/// node it concerns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum FunctionCode {
    Nmt,
    Sync,
    Emcy(NodeId),
    /// Transmit PDO 1–4 of a node (node → network).
    Tpdo(u8, NodeId),
    /// Receive PDO 1–4 of a node (network → node).
    Rpdo(u8, NodeId),
    SdoResponse(NodeId),
    SdoRequest(NodeId),
    Heartbeat(NodeId),
}

impl FunctionCode {
    /// Classify an identifier; fails on extended ids and ids outside the predefined set.
    pub fn of(id: CanId) -> Result<Self, DecodeError> {
        let CanId::Standard(raw) = id else {
            return Err(DecodeError::ExtendedId { id });
        };
        if raw == 0x000 {
            return Ok(Self::Nmt);
        }
        if raw == sync::SYNC_COB_ID {
            return Ok(Self::Sync);
        }
        let node = NodeId::new((raw & 0x7F) as u8).ok_or(DecodeError::UnknownId { id })?;
        Ok(match raw & 0x780 {
            0x080 => Self::Emcy(node),
            0x180 => Self::Tpdo(1, node),
            0x200 => Self::Rpdo(1, node),
            0x280 => Self::Tpdo(2, node),
            0x300 => Self::Rpdo(2, node),
            0x380 => Self::Tpdo(3, node),
            0x400 => Self::Rpdo(3, node),
            0x480 => Self::Tpdo(4, node),
            0x500 => Self::Rpdo(4, node),
            0x580 => Self::SdoResponse(node),
            0x600 => Self::SdoRequest(node),
            0x700 => Self::Heartbeat(node),
            _ => return Err(DecodeError::UnknownId { id }),
        })
    }

    /// The identifier of this object in the predefined connection set.
    pub fn cob_id(self) -> u16 {
        let n = |node: NodeId| u16::from(node.get());
        match self {
            Self::Nmt => 0x000,
            Self::Sync => sync::SYNC_COB_ID,
            Self::Emcy(node) => 0x080 + n(node),
            Self::Tpdo(k, node) => 0x080 + 0x100 * u16::from(k) + n(node),
            Self::Rpdo(k, node) => 0x100 + 0x100 * u16::from(k) + n(node),
            Self::SdoResponse(node) => 0x580 + n(node),
            Self::SdoRequest(node) => 0x600 + n(node),
            Self::Heartbeat(node) => 0x700 + n(node),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predefined_connection_set_round_trips_for_every_node() {
        for raw_node in 1..=127u8 {
            let node = NodeId::new(raw_node).unwrap();
            for code in [
                FunctionCode::Emcy(node),
                FunctionCode::Tpdo(1, node),
                FunctionCode::Tpdo(4, node),
                FunctionCode::Rpdo(1, node),
                FunctionCode::Rpdo(4, node),
                FunctionCode::SdoResponse(node),
                FunctionCode::SdoRequest(node),
                FunctionCode::Heartbeat(node),
            ] {
                assert_eq!(FunctionCode::of(CanId::Standard(code.cob_id())), Ok(code));
            }
        }
    }

    #[test]
    fn default_cob_ids_match_cia301_table() {
        let node = NodeId::new(5).unwrap();
        assert_eq!(FunctionCode::Tpdo(1, node).cob_id(), 0x185);
        assert_eq!(FunctionCode::Rpdo(1, node).cob_id(), 0x205);
        assert_eq!(FunctionCode::Tpdo(2, node).cob_id(), 0x285);
        assert_eq!(FunctionCode::SdoRequest(node).cob_id(), 0x605);
        assert_eq!(FunctionCode::Heartbeat(node).cob_id(), 0x705);
    }

    #[test]
    fn node_id_zero_in_a_node_range_is_unknown() {
        assert!(FunctionCode::of(CanId::Standard(0x180)).is_err());
        assert!(FunctionCode::of(CanId::Extended(0x181)).is_err());
    }
}
