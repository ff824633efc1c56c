//! Network management (CiA 301 §7.2.8.3.1): the master's node-control commands and the NMT
//! state machine every slave runs.

use super::NodeId;
use crate::error::DecodeError;
use crate::frame::{CanId, Frame};

/// NMT node-control command specifiers (CiA 301 §7.2.8.3.1.1), named as the standard names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum NmtCommand {
    StartRemoteNode,
    StopRemoteNode,
    EnterPreOperational,
    ResetNode,
    ResetCommunication,
}

impl NmtCommand {
    fn specifier(self) -> u8 {
        match self {
            Self::StartRemoteNode => 0x01,
            Self::StopRemoteNode => 0x02,
            Self::EnterPreOperational => 0x80,
            Self::ResetNode => 0x81,
            Self::ResetCommunication => 0x82,
        }
    }

    fn from_specifier(id: CanId, cs: u8) -> Result<Self, DecodeError> {
        Ok(match cs {
            0x01 => Self::StartRemoteNode,
            0x02 => Self::StopRemoteNode,
            0x80 => Self::EnterPreOperational,
            0x81 => Self::ResetNode,
            0x82 => Self::ResetCommunication,
            other => {
                return Err(DecodeError::InvalidValue { id, what: "NMT command specifier", value: u32::from(other) });
            }
        })
    }
}

/// Which nodes an NMT command addresses: one, or all (node id 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtTarget {
    /// Every node (node id 0 on the wire).
    All,
    /// One node.
    Node(NodeId),
}

impl NmtTarget {
    /// Whether `node` is addressed.
    pub fn includes(self, node: NodeId) -> bool {
        match self {
            Self::All => true,
            Self::Node(target) => target == node,
        }
    }
}

/// An NMT command frame (identifier 0x000, two bytes: specifier, node id).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NmtFrame {
    /// What to do.
    pub command: NmtCommand,
    /// To whom.
    pub target: NmtTarget,
}

impl NmtFrame {
    /// The frame on identifier 0x000.
    pub fn encode(&self) -> Frame {
        let node = match self.target {
            NmtTarget::All => 0,
            NmtTarget::Node(node) => node.get(),
        };
        Frame::standard(0x000, &[self.command.specifier(), node])
    }

    /// The command in `frame`.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let id = frame.id();
        DecodeError::check_len(id, "NMT command", frame.data(), 2)?;
        let data = frame.data();
        let command = NmtCommand::from_specifier(id, data[0])?;
        let target = match data[1] {
            0 => NmtTarget::All,
            n => NmtTarget::Node(NodeId::new(n).ok_or(DecodeError::InvalidValue {
                id,
                what: "NMT node id",
                value: u32::from(n),
            })?),
        };
        Ok(Self { command, target })
    }
}

/// NMT states as reported in the heartbeat (CiA 301 §7.2.8.3.2.1, table 52), named as the
/// standard names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum NmtState {
    /// Sent once as the boot-up message.
    Initialising,
    Stopped,
    Operational,
    PreOperational,
}

impl NmtState {
    /// The state's code in a heartbeat.
    pub fn heartbeat_code(self) -> u8 {
        match self {
            Self::Initialising => 0x00,
            Self::Stopped => 0x04,
            Self::Operational => 0x05,
            Self::PreOperational => 0x7F,
        }
    }

    pub(crate) fn from_heartbeat_code(id: CanId, code: u8) -> Result<Self, DecodeError> {
        // Bit 7 is the toggle bit of node guarding, not used with heartbeats.
        Ok(match code & 0x7F {
            0x00 => Self::Initialising,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            other => {
                return Err(DecodeError::InvalidValue { id, what: "NMT state", value: u32::from(other) });
            }
        })
    }

    /// The state after a command (CiA 301 §7.3.2.2.1, figure 48). Reset commands end in
    /// `Initialising`: the node then sends its boot-up message and enters pre-operational.
    pub fn after(self, command: NmtCommand) -> Self {
        match command {
            NmtCommand::StartRemoteNode => Self::Operational,
            NmtCommand::StopRemoteNode => Self::Stopped,
            NmtCommand::EnterPreOperational => Self::PreOperational,
            NmtCommand::ResetNode | NmtCommand::ResetCommunication => Self::Initialising,
        }
    }

    /// Whether PDOs are exchanged in this state (only in operational, CiA 301 table 51).
    pub fn pdo_allowed(self) -> bool {
        self == Self::Operational
    }

    /// Whether SDOs are served in this state (pre-operational and operational).
    pub fn sdo_allowed(self) -> bool {
        matches!(self, Self::Operational | Self::PreOperational)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_all_encodes_as_01_00() {
        let frame = NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::All };
        assert_eq!(frame.encode().to_string(), "000#0100");
    }

    #[test]
    fn every_command_round_trips() {
        let node = NodeId::new(3).unwrap();
        for command in [
            NmtCommand::StartRemoteNode,
            NmtCommand::StopRemoteNode,
            NmtCommand::EnterPreOperational,
            NmtCommand::ResetNode,
            NmtCommand::ResetCommunication,
        ] {
            let nmt = NmtFrame { command, target: NmtTarget::Node(node) };
            assert_eq!(NmtFrame::decode(&nmt.encode()), Ok(nmt));
        }
    }

    #[test]
    fn unknown_specifier_is_an_error() {
        let frame = Frame::standard(0, &[0x55, 0]);
        assert!(matches!(NmtFrame::decode(&frame), Err(DecodeError::InvalidValue { .. })));
        let short = Frame::standard(0, &[0x01]);
        assert!(matches!(NmtFrame::decode(&short), Err(DecodeError::Length { .. })));
    }

    #[test]
    fn state_machine_follows_commands() {
        let state = NmtState::PreOperational.after(NmtCommand::StartRemoteNode);
        assert_eq!(state, NmtState::Operational);
        assert!(state.pdo_allowed());
        let state = state.after(NmtCommand::StopRemoteNode);
        assert_eq!(state, NmtState::Stopped);
        assert!(!state.pdo_allowed() && !state.sdo_allowed());
        assert_eq!(state.after(NmtCommand::ResetNode), NmtState::Initialising);
    }
}
