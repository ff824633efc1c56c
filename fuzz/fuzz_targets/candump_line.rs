//! A candump log line (what `harness` writes and can-utils read): an error with its reason or
//! the frame, and the line it formats back parses to the same.
#![no_main]

use cmor_recorder::candump::{format_line, parse_line};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(line) = std::str::from_utf8(data) else { return };
    if let Ok((at, interface, frame)) = parse_line(line) {
        if interface.chars().all(|c| c.is_ascii_graphic()) {
            let again = format_line(at, &interface, &frame);
            assert_eq!(parse_line(&again), Ok((at, interface, frame)), "{line}");
        }
    }
});
