//! Any text as the robot's `controller --config`: a configuration the controller accepts or an
//! error that names the file, never a panic.
#![no_main]

use std::path::Path;

use cmor_controller::ControllerFile;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match ControllerFile::from_text(text, Path::new("fuzz.toml")) {
        Ok(config) => {
            cmor_controller::Controller::new(config).expect("a checked configuration makes a controller");
        }
        Err(error) => assert!(error.to_string().starts_with("fuzz.toml"), "{error}"),
    }
});
