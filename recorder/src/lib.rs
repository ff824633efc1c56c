//! Recordings of HIL runs in formats other tools open: MCAP files (Foxglove, the official
//! `mcap` readers) and candump-format logs (can-utils, cantools, SavvyCAN).
//!
//! The message types in [`topics`] are the recording's wire format: the harness fills them,
//! the report and replay read them back. It writes and reads files; it does not run, measure
//! or judge anything.

#![warn(missing_docs)]

pub mod candump;
mod digits;
mod error;
pub mod json;
pub mod mcap_file;
pub mod pcapng;
pub mod reader;
pub mod topics;

pub use error::RecordError;
pub use mcap_file::{McapRecording, RecordingMetadata};
pub use reader::{Damage, Recording, RecordingInfo, parse_recording, read_recording, stream_recording};
