//! What every configuration file of the CMo-R programs goes through — the controller's
//! `controller.toml`, the emulator's `emulator.toml`, a scenario: read from disk without
//! trusting it ([`text::read`]), every number range-checked by the unit its key carries
//! ([`numeric_ranges::check_numbers`]), a key's line found for messages ([`text::line_of_key`]),
//! and one error for a value a configuration may not have ([`ConfigError`]).
//!
//! It knows TOML text and keys, not what any configuration means.

#![warn(missing_docs)]

mod config_error;
mod file_error;
pub mod numeric_ranges;
pub mod text;

pub use config_error::ConfigError;
pub use file_error::{FileError, parse};
