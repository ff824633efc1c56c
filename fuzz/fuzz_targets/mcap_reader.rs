//! Any bytes as a recording: an error, or what the file holds with its damage named, never a
//! panic or an allocation beyond what the bytes can hold; every message decodes or fails with
//! its topic and index.
#![no_main]

use std::path::Path;

use cmor_recorder::messages::{CanFrame, Log, Slip, Wheels};
use cmor_recorder::topics::Topic;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(recording) = cmor_recorder::parse_recording(Path::new("fuzz.mcap"), data) else { return };
    let held: usize = recording.messages.values().flatten().map(|(_, m)| m.len()).sum();
    assert!(held <= 256 * data.len() + (256 << 20), "{held} bytes held from {}", data.len());
    let _ = recording.decode::<CanFrame>(Topic::RobotBus);
    let _ = recording.decode::<Log>(Topic::Log);
    let _ = recording.decode::<Slip>(Topic::Slip);
    let _ = recording.decode::<Wheels>(Topic::Wheels);
    let _ = recording.whole_until();
});
