//! The recording's message types. Poses and log lines are Foxglove's well-known
//! `foxglove.PoseInFrame` and `foxglove.Log` (the Foxglove SDK's prost types); the rest are
//! generated at build time from `proto/cmor.proto`, their one definition.

use std::time::Duration;

pub use foxglove::schemas::{Log, PoseInFrame, log::Level as LogLevel};

// The generated code documents each message from the `.proto`'s comments, not every field.
#[allow(missing_docs, clippy::doc_markdown, clippy::doc_lazy_continuation)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/cmor.rs"));
}
pub use generated::*;

/// The FileDescriptorSet of `proto/cmor.proto`: the schema data of every `cmor.*` channel.
pub const CMOR_DESCRIPTORS: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/cmor.fds"));

/// The frame of the plane the robot drives on: x, y in the plane, z out of it.
pub const PLANE_FRAME: &str = "plane";

/// A run time as the timestamp Foxglove's own messages carry.
pub fn foxglove_timestamp(time: Duration) -> foxglove::schemas::Timestamp {
    foxglove::schemas::Timestamp::new(u32::try_from(time.as_secs()).unwrap_or(u32::MAX), time.subsec_nanos())
}

/// A planar pose in [`PLANE_FRAME`]: position in the plane, yaw about its normal.
pub fn planar_pose(time: Duration, x_m: f64, y_m: f64, heading_rad: f64) -> PoseInFrame {
    let (sin_half, cos_half) = (0.5 * heading_rad).sin_cos();
    PoseInFrame {
        timestamp: Some(foxglove_timestamp(time)),
        frame_id: PLANE_FRAME.to_string(),
        pose: Some(foxglove::schemas::Pose {
            position: Some(foxglove::schemas::Vector3 { x: x_m, y: y_m, z: 0.0 }),
            orientation: Some(foxglove::schemas::Quaternion { x: 0.0, y: 0.0, z: sin_half, w: cos_half }),
        }),
    }
}

/// A planar pose's position (x, y) and yaw; NaN where the message has none.
pub fn planar(pose: &PoseInFrame) -> (f64, f64, f64) {
    let pose = pose.pose.unwrap_or_default();
    let position = pose.position.unwrap_or(foxglove::schemas::Vector3 { x: f64::NAN, y: f64::NAN, z: f64::NAN });
    let heading_rad = pose.orientation.map_or(f64::NAN, |q| 2.0 * q.z.atan2(q.w));
    (position.x, position.y, heading_rad)
}

/// A log line at run time `at`.
pub fn log_line(at: Duration, level: LogLevel, message: String, name: String, file: String, line: u32) -> Log {
    Log { timestamp: Some(foxglove_timestamp(at)), level: level as i32, message, name, file, line }
}

impl From<cmor_protocol::robot::Wheel> for Wheel {
    fn from(wheel: cmor_protocol::robot::Wheel) -> Self {
        use cmor_protocol::robot::Wheel as W;
        match wheel {
            W::FrontLeft => Wheel::FrontLeft,
            W::FrontRight => Wheel::FrontRight,
            W::RearRight => Wheel::RearRight,
            W::RearLeft => Wheel::RearLeft,
        }
    }
}

impl From<Option<cmor_protocol::cia402::State>> for Cia402State {
    fn from(state: Option<cmor_protocol::cia402::State>) -> Self {
        use cmor_protocol::cia402::State as S;
        match state {
            None => Cia402State::Unknown,
            Some(S::NotReadyToSwitchOn) => Cia402State::NotReadyToSwitchOn,
            Some(S::SwitchOnDisabled) => Cia402State::SwitchOnDisabled,
            Some(S::ReadyToSwitchOn) => Cia402State::ReadyToSwitchOn,
            Some(S::SwitchedOn) => Cia402State::SwitchedOn,
            Some(S::OperationEnabled) => Cia402State::OperationEnabled,
            Some(S::QuickStopActive) => Cia402State::QuickStopActive,
            Some(S::FaultReactionActive) => Cia402State::FaultReactionActive,
            Some(S::Fault) => Cia402State::Fault,
        }
    }
}

impl Wheel {
    /// The wheel's name (`front_left`), as the protocol names it.
    pub fn label(self) -> &'static str {
        use cmor_protocol::robot::Wheel as W;
        match self {
            Wheel::Unknown => "unknown",
            Wheel::FrontLeft => W::FrontLeft.name(),
            Wheel::FrontRight => W::FrontRight.name(),
            Wheel::RearRight => W::RearRight.name(),
            Wheel::RearLeft => W::RearLeft.name(),
        }
    }
}

impl Phase {
    /// The phase as log lines and tables name it (`SafeStop`).
    pub fn label(self) -> &'static str {
        match self {
            Phase::Unknown => "Unknown",
            Phase::Configuring => "Configuring",
            Phase::Enabling => "Enabling",
            Phase::Tracking => "Tracking",
            Phase::SafeStop => "SafeStop",
        }
    }
}

impl SupervisorState {
    /// The state as a run's metrics name it (`safe_stop`).
    pub fn label(self) -> &'static str {
        match self {
            SupervisorState::Unknown => "unknown",
            SupervisorState::Boot => "boot",
            SupervisorState::Tracking => "tracking",
            SupervisorState::Degraded => "degraded",
            SupervisorState::SafeStop => "safe_stop",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message as _;

    #[test]
    fn planar_pose_round_trips_its_position_and_heading() {
        for heading in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            let pose = planar_pose(Duration::from_millis(1500), 1.0, 2.0, heading);
            let decoded = PoseInFrame::decode(pose.encode_to_vec().as_slice()).unwrap();
            let (x, y, h) = planar(&decoded);
            assert_eq!((x, y), (1.0, 2.0));
            assert!((h - heading).abs() < 1e-12);
        }
    }

    #[test]
    fn non_finite_numbers_survive_the_encoding() {
        let slip = Slip { p_hat: f64::NAN, p_true: f64::INFINITY, ..Slip::default() };
        let decoded = Slip::decode(slip.encode_to_vec().as_slice()).unwrap();
        assert!(decoded.p_hat.is_nan());
        assert_eq!(decoded.p_true, f64::INFINITY);
    }

    #[test]
    fn the_descriptors_name_every_cmor_message() {
        let set = prost_types::FileDescriptorSet::decode(CMOR_DESCRIPTORS).unwrap();
        let cmor = set.file.iter().find(|f| f.package() == "cmor").unwrap();
        let names: Vec<&str> = cmor.message_type.iter().map(|m| m.name()).collect();
        for name in [
            "CanFrame",
            "EthercatFrame",
            "TrackingError",
            "Slip",
            "Wheels",
            "DriveStates",
            "MagnetForces",
            "AdhesionMargin",
            "ControllerState",
            "CycleTiming",
        ] {
            assert!(names.contains(&name), "{name} in {names:?}");
        }
    }
}
