//! Any classic CAN frame (11-bit identifier from the first two bytes, up to 8 data bytes)
//! through both buses' decoders (the robot bus's with the CMo-R's units and with rpm behind a
//! gear): an error or a message, never a panic; a message encodes to a frame that decodes to
//! the same message.
#![no_main]

use cmor_protocol::drive_profile::DriveProfile;
use cmor_protocol::network::{NodeIds, RobotNetwork};
use cmor_protocol::test_bus::TestMessage;
use cmor_protocol::{CanId, Frame};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let [high, low, payload @ ..] = data else { return };
    let id = u16::from_le_bytes([*high, *low]) & 0x7FF;
    let Ok(frame) = Frame::new(CanId::Standard(id), &payload[..payload.len().min(8)]) else { return };
    let rpm = DriveProfile::VendorRpm.facts().units.drive_units().expect("valid units");
    for network in [RobotNetwork::default(), RobotNetwork::new(NodeIds::CMOR, rpm).expect("distinct ids")] {
        if let Ok(message) = network.decode(&frame) {
            let again = network.decode(&network.encode(&message)).expect("an encoded message decodes");
            assert_eq!(network.encode(&again), network.encode(&message), "{frame}");
        }
    }
    if let Ok(message) = TestMessage::decode(&frame) {
        let again = TestMessage::decode(&message.encode()).expect("an encoded message decodes");
        assert_eq!(again.encode(), message.encode(), "{frame}");
    }
});
