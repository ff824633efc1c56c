//! Sans-IO CANopen for the CMo-R hardware-in-the-loop harness: no sockets, no clock, no
//! threads. Every encoder returns a [`Frame`]; every decoder returns a value or a
//! [`DecodeError`] and never panics on received data.
//!
//! - [`frame`]: the CAN frame.
//! - [`cia301`]: NMT, SYNC, heartbeat, EMCY, SDO (expedited), PDO layouts.
//! - [`cia402`]: the drive state machine, controlword and statusword.
//! - [`robot`]: this robot's messages, object dictionary and PDO map.
//! - [`network`]: node ids by role and the drives' [`units`]: the codec of the messages.
//! - [`test_bus`]: the harness ↔ emulator bus (ground truth, plant commands).
//!
//! It is the one source for the wire, and only that: how frames cross is `cmor-bus`'s, what a
//! node does with them the cores'.

#![warn(missing_docs)]

pub mod cia301;
pub mod cia402;
pub mod counts;
pub mod dbc;
pub mod dcf;
pub mod dictionary;
pub mod drive_dictionary;
pub mod drive_profile;
pub mod eds;
pub mod eds_names;
pub mod error;
pub mod frame;
pub mod network;
pub mod robot;
pub mod sensor_dictionary;
pub mod test_bus;
pub mod units;

pub use error::{DecodeError, NetworkError};
pub use frame::{CanId, Frame, FrameError};

#[cfg(test)]
mod tests {
    use super::*;

    /// Every standard identifier with every length and pseudo-random payloads: decoding
    /// returns a value or an error, and never panics.
    #[test]
    fn decoding_arbitrary_frames_never_panics() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let network = network::RobotNetwork::default();
        let mut decoded = 0;
        for id in 0..=0x7FFu16 {
            for len in 0..=8usize {
                let bytes = next().to_le_bytes();
                let frame = Frame::new(CanId::Standard(id), &bytes[..len]).unwrap();
                decoded += usize::from(network.decode(&frame).is_ok());
                let _ = test_bus::TestMessage::decode(&frame);
            }
        }
        assert!(decoded > 0);
    }
}
