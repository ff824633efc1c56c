//! Recordings of HIL runs in formats other tools open: MCAP files of protobuf messages
//! (Foxglove, the official `mcap` readers), candump-format logs (can-utils, cantools,
//! SavvyCAN) and pcapng captures (Wireshark).
//!
//! The message types in [`messages`] are the recording's wire format, defined once in
//! `proto/cmor.proto` or by Foxglove: the harness fills them, the report and replay read them
//! back. It writes and reads files; it does not run, measure or judge anything.

#![warn(missing_docs)]

pub mod candump;
mod digits;
mod error;
pub mod mcap_file;
pub mod messages;
pub mod pcapng;
pub mod reader;
pub mod topics;

pub use error::RecordError;
pub use mcap_file::{ChunkCompression, McapRecording, RecordingMetadata};
pub use reader::{Damage, Recording, RecordingInfo, parse_recording, read_recording, stream_recording};
