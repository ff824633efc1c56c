//! The program that runs on the CMo-R: a CANopen master for four CiA 402 wheel drives, the
//! magnet force sensors and the pose source, a pose estimator, and the paper's tracking laws
//! with the slip estimate (plus a singularity-free default and a PID baseline).
//!
//! [`Controller`] is a sans-IO state machine: `tick(now)`, `handle(frame, now)`,
//! `poll_transmit()`. Beneath it, `core.rs` holds what is the same on every fieldbus (the
//! estimator, the law, the reference, the supervisor, the CiA 402 enable sequence) behind one
//! cyclic interface; `controller.rs` and `master.rs` are the CANopen adapter over it.
//! It reads no clock and opens no socket (the `controller` program in `controller/cli` does),
//! and knows nothing of scenarios, the emulator or the harness: it is what goes on the robot.

#![warn(missing_docs)]

mod config;
mod config_file;
mod controller;
mod core;
#[cfg(feature = "ethercat")]
mod cycle_phase;
mod drive_description;
mod estimator;
#[cfg(feature = "ethercat")]
mod ethercat;
mod laws;
mod master;
mod pose;
mod sdo_client;
mod slip_filter;
mod stop_reason;
mod supervisor;
mod trajectory;
mod wheel_command;

pub use config::{
    ControllerConfig, EthercatTiming, LawConfig, LawKind, NetworkConfig, PaperGains, PidGains, RobotLimits, RobotModel,
    ShiftedGains,
};
pub use config_file::{ControllerFile, EdsFiles};
pub use controller::{Controller, monitored_nodes};
pub use core::{ControllerCounters, Phase, Telemetry};
#[cfg(feature = "ethercat")]
pub use cycle_phase::CyclePhase;
pub use drive_description::{DriveDescription, DriveParameter, ExpectedIdentity};
#[cfg(feature = "ethercat")]
pub use ethercat::{
    EthercatController, EthercatCounters, EthercatError, EthercatInputs, MAX_SHORT_CYCLES, OpGroup, PreOpGroup,
};
pub use master::{CheckKind, ConfigurationFailure};
pub use pose::{BodyTwist, Pose, TrackingError, wrap_angle};
pub use sdo_client::LongSdoTransfer;
pub use slip_filter::{SlipEstimate, SlipFilter, SlipFilterNoise, SlipFixOutcome};
pub use stop_reason::{ReportedState, StopReason};
pub use supervisor::{ForeignFramePolicy, ForeignMasterPolicy, ForeignService, SupervisorConfig, SupervisorState};
pub use trajectory::{ReferenceState, TrajectoryConfig, TrajectoryShape};
pub use wheel_command::{Saturation, WheelSetpoints};
