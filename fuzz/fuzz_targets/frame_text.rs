//! cansend's `ID#DATA` (fault timelines take frames in it): an error or a frame, and a frame
//! prints back to text that parses to the same frame.
#![no_main]

use cmor_protocol::Frame;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(frame) = text.parse::<Frame>() {
        assert_eq!(frame.to_string().parse::<Frame>().ok(), Some(frame), "{text}");
    }
});
