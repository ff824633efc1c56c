//! The hardware the controller talks to, emulated: four CiA 402 wheel drives, one magnet
//! force-sensor node per wheel, the localisation pose source, and the plant behind them.
//!
//! [`Emulator`] is a sans-IO core: `tick(now)` advances the plant and the nodes' timers,
//! `handle(bus, frame, now)` takes a received frame, `poll_transmit()` yields frames to send.
//! It takes a typed configuration ([`EmulatorConfig`], or the `drive-emulator` program's
//! [`EmulatorFile`]), not a scenario, and knows nothing of the controller's internals or the
//! harness; the program that runs it on SocketCAN is `drive-emulator/cli`.

#![warn(missing_docs)]

pub mod drive;
mod emulator;
mod emulator_file;
pub mod force_sensor;
pub mod injection;
pub mod physics;
pub mod plant;
pub mod plant_model;
pub mod pose_sensor;
#[cfg(feature = "realtime")]
mod realtime_core;
mod sensor_node;
pub mod slip;

pub use emulator::{Emulator, EmulatorConfig, EmulatorConfigError, EmulatorStats, LatencyStats, Outgoing};
pub use emulator_file::EmulatorFile;
#[cfg(feature = "realtime")]
pub use realtime_core::EmulatorCore;
