//! The hardware the controller talks to, emulated: four CiA 402 wheel drives, one magnet
//! force-sensor node per wheel, the localisation pose source, the yaw-rate gyro where the
//! robot has one, and the plant behind them.
//!
//! [`Emulator`] is a sans-IO core: `tick(now)` advances the plant and the nodes' timers,
//! `handle(bus, frame, now)` takes a received frame, `poll_transmit()` yields frames to send.
//! It takes a typed configuration ([`EmulatorConfig`], or the `drive-emulator` program's
//! [`EmulatorFile`]), not a scenario, and knows nothing of the controller's internals or the
//! harness; the program that runs it on SocketCAN is `drive-emulator/cli`.

#![warn(missing_docs)]

mod drive;
mod drive_pdos;
mod emulator;
mod emulator_file;
mod ethercat_hardware;
mod force_sensor;
mod gyro;
mod injection;
mod physics;
mod plant;
mod plant_model;
mod pose_sensor;
#[cfg(feature = "realtime")]
mod realtime_core;
mod sensor_node;
mod slip;

pub use cmor_ethercat::segment_fault::{SegmentFault, SegmentFaultKind};
pub use drive::{DriveSettings, EmulatedDrive};
pub use emulator::{Emulator, EmulatorConfig, EmulatorConfigError, EmulatorStats, LatencyStats, Outgoing};
pub use emulator_file::{EmulatedNetwork, EmulatorFile};
pub use ethercat_hardware::{EthercatHardware, EthercatSettings};
pub use force_sensor::ForceSensorConfig;
pub use gyro::GyroConfig;
pub use injection::{NodeFault, NodeFaultKind};
pub use physics::adhesion::{AdhesionChange, AdhesionConfig};
pub use physics::body::{BodyConfig, GRAVITY_M_S2};
pub use physics::friction::{FrictionChange, FrictionConfig, Surface, SurfacePatch};
pub use physics::motor::MotorConfig;
pub use physics::schedule::WheelSet;
pub use physics::{AdhesionTruth, PayloadChange, PhysicalPlant, PhysicalPlantConfig};
pub use plant::{BodyVelocity, KinematicPlant, PlanePose, PlantGeometry, WheelDynamics, WheelState};
pub use plant_model::{Plant, PlantModel, WheelReading};
pub use pose_sensor::PoseSensorConfig;
#[cfg(feature = "realtime")]
pub use realtime_core::EmulatorCore;
pub use slip::{MAX_SLIP_RATIO, SlipChange, SlipSchedule, SlipScheduleError, SlipSide, slip_parameter};
