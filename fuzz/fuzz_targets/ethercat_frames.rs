//! A MainDevice sending anything to the robot's EtherCAT segment: the bytes are a sequence of
//! Ethernet frames (a little-endian u16 length, then the frame), one per millisecond, passed
//! round the segment over the plant. A frame is answered in place at its own length or refused
//! with an error, never a panic, whatever the SubDevices were told before.
#![no_main]

use std::time::Duration;

use cmor_drive_emulator::{EmulatorConfig, EthercatHardware};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let mut hardware = EthercatHardware::new(EmulatorConfig::default()).expect("the default hardware");
    let mut rest = data;
    let mut now = Duration::ZERO;
    while let [low, high, tail @ ..] = rest {
        let len = usize::from(u16::from_le_bytes([*low, *high])).min(tail.len());
        let (frame, next) = tail.split_at(len);
        rest = next;
        now += Duration::from_millis(1);
        let mut answer = frame.to_vec();
        if hardware.process(&mut answer, now).is_ok() {
            assert_eq!(answer.len(), frame.len());
        } else {
            assert_eq!(answer, frame, "a refused frame is left as it was");
        }
    }
});
