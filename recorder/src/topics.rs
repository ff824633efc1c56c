//! The recording's topics: name, schema and the message type of each. Every message is
//! protobuf (`protobuf` encoding, FileDescriptorSet schemas): raw frames are `cmor.CanFrame`,
//! shaped like ROS `can_msgs/Frame` with the bus and the sending side added; poses are
//! `foxglove.PoseInFrame` so that Foxglove's 3D panel shows the robot, and log lines
//! `foxglove.Log`, and the 3-D scene `foxglove.FrameTransforms` and `foxglove.SceneUpdate`; the
//! rest are this project's messages of `proto/cmor.proto`.

use std::borrow::Cow;

use foxglove::Encode as _;

use crate::messages::CMOR_DESCRIPTORS;

/// Every topic a run records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// Every frame of the robot bus (`/can/robot`).
    RobotBus,
    /// Every frame of the test bus (`/can/test`).
    TestBus,
    /// The reference pose.
    ReferencePose,
    /// The controller's estimated pose.
    EstimatedPose,
    /// The true pose, from the test bus.
    TruePose,
    /// Tracking errors, the law's and the true ones.
    TrackingError,
    /// The slip estimate against the true slip.
    Slip,
    /// Wheel commands and speeds.
    Wheels,
    /// The drives' CiA 402 states.
    DriveStates,
    /// The magnet groups' forces.
    Adhesion,
    /// The physical plant's truth about its hold on the plane; absent behind the kinematic plant.
    AdhesionMargin,
    /// The controller's phase and supervisor state.
    ControllerState,
    /// Each cycle's compute time and frames.
    Timing,
    /// The run's log lines.
    Log,
    /// Every EtherCAT frame of a run over EtherCAT, as sent and as it came back
    /// (`/ethercat/frames`).
    EthercatFrames,
    /// The 3-D scene's transforms: world → plane → robot (`/tf`).
    Transforms,
    /// The 3-D scene: the plane and the robot's body (`/scene`).
    Scene,
}

impl Topic {
    /// Every topic, in the order of the recording's channels.
    pub const ALL: [Topic; 17] = [
        Topic::RobotBus,
        Topic::TestBus,
        Topic::ReferencePose,
        Topic::EstimatedPose,
        Topic::TruePose,
        Topic::TrackingError,
        Topic::Slip,
        Topic::Wheels,
        Topic::DriveStates,
        Topic::Adhesion,
        Topic::AdhesionMargin,
        Topic::ControllerState,
        Topic::Timing,
        Topic::Log,
        Topic::EthercatFrames,
        Topic::Transforms,
        Topic::Scene,
    ];

    /// The topic's name in the file (`/can/robot`).
    pub fn name(self) -> &'static str {
        match self {
            Topic::RobotBus => "/can/robot",
            Topic::TestBus => "/can/test",
            Topic::ReferencePose => "/pose/reference",
            Topic::EstimatedPose => "/pose/estimate",
            Topic::TruePose => "/pose/truth",
            Topic::TrackingError => "/tracking/error",
            Topic::Slip => "/slip",
            Topic::Wheels => "/wheels",
            Topic::DriveStates => "/drives",
            Topic::Adhesion => "/adhesion",
            Topic::AdhesionMargin => "/adhesion/margin",
            Topic::ControllerState => "/controller/state",
            Topic::Timing => "/timing",
            Topic::Log => "/log",
            Topic::EthercatFrames => "/ethercat/frames",
            Topic::Transforms => "/tf",
            Topic::Scene => "/scene",
        }
    }

    /// The name of the topic's schema: the protobuf message its messages are.
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::RobotBus | Topic::TestBus => "cmor.CanFrame",
            Topic::ReferencePose | Topic::EstimatedPose | Topic::TruePose => "foxglove.PoseInFrame",
            Topic::TrackingError => "cmor.TrackingError",
            Topic::Slip => "cmor.Slip",
            Topic::Wheels => "cmor.Wheels",
            Topic::DriveStates => "cmor.DriveStates",
            Topic::Adhesion => "cmor.MagnetForces",
            Topic::AdhesionMargin => "cmor.AdhesionMargin",
            Topic::ControllerState => "cmor.ControllerState",
            Topic::Timing => "cmor.CycleTiming",
            Topic::Log => "foxglove.Log",
            Topic::EthercatFrames => "cmor.EthercatFrame",
            Topic::Transforms => "foxglove.FrameTransforms",
            Topic::Scene => "foxglove.SceneUpdate",
        }
    }

    /// The topic's schema data: a FileDescriptorSet holding [`Topic::schema_name`].
    pub fn schema(self) -> Cow<'static, [u8]> {
        use foxglove::schemas::{FrameTransforms, Log, PoseInFrame, SceneUpdate};
        let data = match self {
            Topic::ReferencePose | Topic::EstimatedPose | Topic::TruePose => PoseInFrame::get_schema(),
            Topic::Log => Log::get_schema(),
            Topic::Transforms => FrameTransforms::get_schema(),
            Topic::Scene => SceneUpdate::get_schema(),
            _ => return Cow::Borrowed(CMOR_DESCRIPTORS),
        };
        // The SDK's well-known types always have their schema.
        data.map_or(Cow::Borrowed(&[][..]), |schema| schema.data)
    }

    /// The topic's position in [`Topic::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message as _;

    #[test]
    fn every_schema_is_a_descriptor_set_holding_the_schema_name() {
        for topic in Topic::ALL {
            let set = prost_types::FileDescriptorSet::decode(&*topic.schema()).unwrap();
            let (package, message) = topic.schema_name().split_once('.').unwrap();
            let found = set
                .file
                .iter()
                .filter(|file| file.package() == package)
                .any(|file| file.message_type.iter().any(|m| m.name() == message));
            assert!(found, "{} has no {}", topic.name(), topic.schema_name());
        }
    }

    #[test]
    fn topic_index_matches_position_in_all() {
        for (i, topic) in Topic::ALL.iter().enumerate() {
            assert_eq!(topic.index(), i);
        }
    }
}
