//! Any text as a scenario file: its variants or an error that names the file (and where it can,
//! the line and key), never a panic; every variant it gives builds the emulator and the
//! controller it describes.
#![no_main]

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match cmor_scenario::parse(text, Path::new("fuzz.toml")) {
        Ok(variants) => {
            for variant in variants.iter().take(4) {
                cmor_controller::Controller::new(variant.scenario.controller_config())
                    .expect("a valid variant's controller");
                let config = variant.scenario.emulator_config().expect("a valid variant's emulator configuration");
                cmor_drive_emulator::Emulator::new(config).expect("a valid variant's emulator");
            }
        }
        Err(error) => assert!(error.to_string().starts_with("fuzz.toml"), "{error}"),
    }
});
