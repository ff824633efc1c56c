//! EtherCAT, the paper's own bus, from the SubDevice side: a sans-IO model of an EtherCAT
//! SubDevice controller (ESC) exact to ETG.1000 where a MainDevice can observe it, and the
//! CMo-R's SubDevices on a segment.
//!
//! A frame ([`frame`]) carries datagrams; each [`Command`] addresses SubDevices by position,
//! station address, broadcast or logical address and counts in the working counter. The
//! [`Esc`] holds the registers and process RAM, its SII EEPROM ([`sii`]), FMMUs ([`fmmu`]) and
//! SyncManagers ([`sync_manager`]); a [`SubDevice`] adds the AL state machine ([`al`]), the
//! CoE mailbox ([`mailbox`] with SDO, SDO information and [`emergency`] messages, [`dictionary`]) and its application; a [`Segment`] chains them,
//! with the faults of its timeline ([`segment_fault`]).
//! No I/O here: transports hand frames in and take them back.

#![warn(missing_docs)]

pub mod al;
mod command;
pub mod dictionary;
pub mod emergency;
mod esc;
pub mod esi;
pub mod fmmu;
pub mod frame;
pub mod mailbox;
#[cfg(target_os = "linux")]
pub mod raw_socket;
pub mod registers;
pub mod robot;
mod sdo;
mod sdo_information;
mod segment;
pub mod segment_fault;
pub mod sii;
mod sub_device;
pub mod sync0_stats;
pub mod sync_manager;

pub use command::{Access, Addressing, Command, working_counter_increment};
pub use esc::{ChainPosition, Esc, EscEvents};
pub use segment::{FORWARDING_DELAY_NS, Passage, Segment, wire_time_ns};
pub use sub_device::{Application, SubDevice, SubDeviceEvent};

/// What went wrong, and where.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EthercatError {
    /// A frame that is not a well-formed EtherCAT frame.
    #[error("EtherCAT frame, offset {offset}: {reason}")]
    Frame {
        /// Byte offset in the Ethernet frame.
        offset: usize,
        /// What is wrong there.
        reason: String,
    },
}
