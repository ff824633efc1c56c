//! The recording's topics, their JSON schemas and their message types.
//!
//! Raw frames are shaped like ROS `can_msgs/Frame` (id, is_extended, is_rtr, is_error, dlc,
//! data) with the bus and the sending side added; poses are `foxglove.PoseInFrame` so that
//! Foxglove's 3D panel shows the robot, and log lines `foxglove.Log`. Every schema is JSON
//! Schema (`jsonschema` encoding) over `json` messages.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::digits::Text;
use crate::json::Name;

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
}

impl Topic {
    /// Every topic, in the order of the recording's channels.
    pub const ALL: [Topic; 15] = [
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
        }
    }

    /// The name of the topic's JSON schema.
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
        }
    }

    /// The topic's JSON schema.
    pub fn schema(self) -> &'static str {
        match self {
            Topic::RobotBus | Topic::TestBus => include_str!("../schemas/cmor.CanFrame.json"),
            Topic::ReferencePose | Topic::EstimatedPose | Topic::TruePose => {
                include_str!("../schemas/foxglove.PoseInFrame.json")
            }
            Topic::TrackingError => include_str!("../schemas/cmor.TrackingError.json"),
            Topic::Slip => include_str!("../schemas/cmor.Slip.json"),
            Topic::Wheels => include_str!("../schemas/cmor.Wheels.json"),
            Topic::DriveStates => include_str!("../schemas/cmor.DriveStates.json"),
            Topic::Adhesion => include_str!("../schemas/cmor.MagnetForces.json"),
            Topic::AdhesionMargin => include_str!("../schemas/cmor.AdhesionMargin.json"),
            Topic::ControllerState => include_str!("../schemas/cmor.ControllerState.json"),
            Topic::Timing => include_str!("../schemas/cmor.CycleTiming.json"),
            Topic::Log => include_str!("../schemas/foxglove.Log.json"),
            Topic::EthercatFrames => include_str!("../schemas/cmor.EthercatFrame.json"),
        }
    }

    /// The topic's position in [`Topic::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// `builtin_interfaces/Time` as Foxglove's schemas write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Timestamp {
    /// Whole seconds.
    pub sec: u64,
    /// Nanoseconds within the second.
    pub nsec: u32,
}

impl From<Duration> for Timestamp {
    fn from(time: Duration) -> Self {
        Self { sec: time.as_secs(), nsec: time.subsec_nanos() }
    }
}

impl Timestamp {
    /// As a duration since the run's start.
    pub fn as_duration(self) -> Duration {
        Duration::new(self.sec, self.nsec)
    }
}

/// One EtherCAT frame on the MainDevice's link (when: the message's log time): the whole
/// Ethernet frame, EtherType 0x88A4, as the MainDevice sent it or as it came back round the
/// segment.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EthercatFrameMessage {
    /// `request` (the MainDevice sent it) or `answer` (it came back).
    pub direction: String,
    /// The frame's bytes, Ethernet header included, FCS not.
    pub data: Vec<u8>,
}

/// One CAN frame as it crossed a bus (which bus: the topic; when: the message's log time).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanFrameMessage {
    /// The side that sent it: `controller`, `emulator` or `injected`.
    pub source: String,
    /// The identifier.
    pub id: u32,
    /// A 29-bit identifier.
    pub is_extended: bool,
    /// A remote frame.
    pub is_rtr: bool,
    /// An error frame.
    pub is_error: bool,
    /// The data length code.
    pub dlc: u8,
    /// The data bytes.
    pub data: Vec<u8>,
}

/// The JSON of a [`CanFrameMessage`], written by hand: every frame of every run is encoded,
/// and serde's generic path costs several times this. `source` must need no JSON escaping;
/// `data` is a classic frame's, at most 8 bytes.
pub fn encode_can_frame(out: &mut Vec<u8>, source: &str, id: u32, is_extended: bool, data: &[u8]) {
    assert!(data.len() <= 8, "a classic CAN frame has at most 8 data bytes, not {}", data.len());
    out.extend_from_slice(b"{\"source\":\"");
    out.extend_from_slice(source.as_bytes());
    // The rest is at most 150 bytes: built in place, copied once.
    let mut text = Text::<160>::new();
    text.put(b"\",\"id\":");
    text.put_decimal(u64::from(id));
    text.put(if is_extended { b",\"is_extended\":true" } else { b",\"is_extended\":false" });
    text.put(b",\"is_rtr\":false,\"is_error\":false,\"dlc\":");
    text.put_decimal(data.len() as u64);
    text.put(b",\"data\":");
    text.put_byte_array(data);
    text.put_byte(b'}');
    out.extend_from_slice(text.as_bytes());
}

/// `foxglove.Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    #[serde(deserialize_with = "null_as_nan")]
    pub x: f64,
    /// y.
    #[serde(deserialize_with = "null_as_nan")]
    pub y: f64,
    /// z.
    #[serde(deserialize_with = "null_as_nan")]
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    #[serde(deserialize_with = "null_as_nan")]
    pub x: f64,
    /// y.
    #[serde(deserialize_with = "null_as_nan")]
    pub y: f64,
    /// z.
    #[serde(deserialize_with = "null_as_nan")]
    pub z: f64,
    /// w.
    #[serde(deserialize_with = "null_as_nan")]
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose3 {
    /// Position in the frame.
    pub position: Vector3,
    /// Orientation in the frame.
    pub orientation: Quaternion,
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    /// When.
    pub timestamp: Timestamp,
    /// The frame it is in ([`PLANE_FRAME`]).
    pub frame_id: Name,
    /// The pose.
    pub pose: Pose3,
}

/// The frame of the plane the robot drives on: x, y in the plane, z out of it.
pub const PLANE_FRAME: &str = "plane";

impl PoseInFrame {
    /// A planar pose: position in the plane, yaw about its normal.
    pub fn planar(time: Duration, x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        let (sin_half, cos_half) = (0.5 * heading_rad).sin_cos();
        Self {
            timestamp: time.into(),
            frame_id: Name::Borrowed(PLANE_FRAME),
            pose: Pose3 {
                position: Vector3 { x: x_m, y: y_m, z: 0.0 },
                orientation: Quaternion { x: 0.0, y: 0.0, z: sin_half, w: cos_half },
            },
        }
    }

    /// The yaw of a planar pose.
    pub fn heading_rad(&self) -> f64 {
        let q = self.pose.orientation;
        2.0 * q.z.atan2(q.w)
    }
}

/// The tracking errors of one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingErrorMessage {
    /// When.
    pub timestamp: Timestamp,
    /// The error the law acted on (estimate against reference), in the robot's frame (eq. 11).
    #[serde(deserialize_with = "null_as_nan")]
    pub law_x_e_m: f64,
    /// (See `law_x_e_m`.)
    #[serde(deserialize_with = "null_as_nan")]
    pub law_y_e_m: f64,
    /// (See `law_x_e_m`.)
    #[serde(deserialize_with = "null_as_nan")]
    pub law_theta_e_rad: f64,
    /// True pose against reference, in the plane's frame.
    #[serde(deserialize_with = "null_as_nan")]
    pub true_x_error_m: f64,
    /// (See `true_x_error_m`.)
    #[serde(deserialize_with = "null_as_nan")]
    pub true_y_error_m: f64,
    /// (See `true_x_error_m`.)
    #[serde(deserialize_with = "null_as_nan")]
    pub true_position_error_m: f64,
    /// (See `true_x_error_m`.)
    #[serde(deserialize_with = "null_as_nan")]
    pub true_heading_error_rad: f64,
}

/// The slip estimate against the truth, one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlipMessage {
    /// When.
    pub timestamp: Timestamp,
    /// The controller's estimate p̂ of the slip parameter.
    #[serde(deserialize_with = "null_as_nan")]
    pub p_hat: f64,
    /// The true slip parameter, mean of the two sides: infinite while a wheel spins on a robot
    /// that does not move (JSON has no infinity; it is written as `null`).
    #[serde(deserialize_with = "null_as_nan")]
    pub p_true: f64,
    /// The right side's true slip ratio.
    #[serde(deserialize_with = "null_as_nan")]
    pub true_slip_ratio_right: f64,
    /// The left side's true slip ratio.
    #[serde(deserialize_with = "null_as_nan")]
    pub true_slip_ratio_left: f64,
}

/// JSON writes non-finite numbers as `null` (the schemas say `["number", "null"]`); they
/// read back as NaN, which plots leave out. Every number of every message reads so: a NaN in
/// one must not make a recording unreadable.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NAN))
}

/// [`null_as_nan`] for each element of an array (serde reads arrays of a fixed length only).
fn nulls_as_nan<'de, D: serde::Deserializer<'de>, const N: usize>(deserializer: D) -> Result<[f64; N], D::Error> {
    let values = Vec::<Option<f64>>::deserialize(deserializer)?;
    let found = values.len();
    let values: [Option<f64>; N] =
        values.try_into().map_err(|_| serde::de::Error::invalid_length(found, &"an array of N numbers"))?;
    Ok(values.map(|value| value.unwrap_or(f64::NAN)))
}

/// Wheels in the paper's eq. 1 order: front-left, front-right, rear-right, rear-left.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelsMessage {
    /// When.
    pub timestamp: Timestamp,
    /// The right side's wheel set-point.
    #[serde(deserialize_with = "null_as_nan")]
    pub commanded_right_rad_s: f64,
    /// The left side's wheel set-point.
    #[serde(deserialize_with = "null_as_nan")]
    pub commanded_left_rad_s: f64,
    /// Velocity actual from each drive's TPDO (FL, FR, RR, RL).
    #[serde(deserialize_with = "nulls_as_nan")]
    pub actual_rad_s: [f64; 4],
    /// The set-points were cut to the wheel speed limit.
    pub speed_limited: bool,
    /// The set-points were cut to the acceleration limit.
    pub acceleration_limited: bool,
}

/// CiA 402 state of each drive from its statusword, on every change (FL, FR, RR, RL).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveStatesMessage {
    /// When.
    pub timestamp: Timestamp,
    /// Each drive's state's name.
    pub states: Vec<String>,
    /// Each drive's statusword.
    pub statuswords: [u16; 4],
}

/// One force-sensor node's three magnet-group forces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MagnetForcesMessage {
    /// When.
    pub timestamp: Timestamp,
    /// The wheel's name.
    pub wheel: String,
    /// The three groups' pull.
    #[serde(deserialize_with = "nulls_as_nan")]
    pub group_forces_n: [f64; 3],
    /// Their sum.
    #[serde(deserialize_with = "null_as_nan")]
    pub total_n: f64,
}

/// The physical plant's hold on the plane, from the test bus's ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdhesionMarginMessage {
    /// When.
    pub timestamp: Timestamp,
    /// `1 − needed/available` in-plane friction to hold against gravity; < 0: it slides.
    #[serde(deserialize_with = "null_as_nan")]
    pub holding_margin: f64,
    /// The least loaded wheel; 0 when one has lifted off.
    #[serde(deserialize_with = "null_as_nan")]
    pub min_normal_load_n: f64,
    /// Side-slip velocity of the body, to its left.
    #[serde(deserialize_with = "null_as_nan")]
    pub lateral_speed_m_s: f64,
    /// The body's true yaw rate.
    #[serde(deserialize_with = "null_as_nan")]
    pub yaw_rate_rad_s: f64,
}

/// The controller's phase and command, one cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerStateMessage {
    /// When.
    pub timestamp: Timestamp,
    /// Start-up, tracking or safe stop.
    pub phase: Name,
    /// Why it stopped, in a safe stop.
    pub stop_reason: Option<String>,
    /// How far along the reference, while tracking.
    pub trajectory_time_s: Option<f64>,
    /// The law's forward speed command.
    #[serde(deserialize_with = "null_as_nan")]
    pub command_speed_m_s: f64,
    /// The law's yaw-rate command.
    #[serde(deserialize_with = "null_as_nan")]
    pub command_yaw_rate_rad_s: f64,
    /// The paper law's singular-set guard acted this cycle.
    pub guarded: bool,
    /// The safety supervisor's state: boot, tracking, degraded, safe_stop.
    pub supervisor: Name,
}

/// One cycle's cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CycleTimingMessage {
    /// When.
    pub timestamp: Timestamp,
    /// Wall-clock time the cycle took to compute (both cores and the bus, in lockstep).
    #[serde(deserialize_with = "null_as_nan")]
    pub compute_us: f64,
    /// Robot-bus frames in the cycle.
    pub robot_frames: u32,
    /// Test-bus frames in the cycle.
    pub test_frames: u32,
}

/// `foxglove.Log` levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "u8", try_from = "u8")]
pub enum LogLevel {
    /// Detail.
    Debug = 1,
    /// Information.
    Info = 2,
    /// Something to look at.
    Warning = 3,
    /// Something went wrong.
    Error = 4,
    /// The run cannot go on.
    Fatal = 5,
}

impl From<LogLevel> for u8 {
    fn from(level: LogLevel) -> u8 {
        level as u8
    }
}

impl TryFrom<u8> for LogLevel {
    type Error = String;
    fn try_from(value: u8) -> Result<Self, String> {
        Ok(match value {
            1 => LogLevel::Debug,
            2 => LogLevel::Info,
            3 => LogLevel::Warning,
            4 => LogLevel::Error,
            5 => LogLevel::Fatal,
            other => return Err(format!("log level {other} is not 1–5")),
        })
    }
}

/// `foxglove.Log`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogMessage {
    /// When.
    pub timestamp: Timestamp,
    /// How bad.
    pub level: LogLevel,
    /// The text.
    pub message: String,
    /// Who logged it (the run, a core).
    pub name: String,
    /// The source file, where known.
    pub file: String,
    /// The source line, where known.
    pub line: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_with_the_schema_name_as_title() {
        for topic in Topic::ALL {
            let schema: serde_json::Value =
                serde_json::from_str(topic.schema()).unwrap_or_else(|e| panic!("{}: {e}", topic.name()));
            assert_eq!(schema["title"], topic.schema_name(), "{}", topic.name());
            assert_eq!(schema["type"], "object");
        }
    }

    #[test]
    fn hand_encoded_frame_is_the_serde_message() {
        for (id, extended, data) in
            [(0x181, false, vec![0, 17, 255, 9]), (0x1234_5678, true, vec![]), (0, false, vec![1; 8])]
        {
            let mut out = Vec::new();
            encode_can_frame(&mut out, "emulator", id, extended, &data);
            let message: CanFrameMessage = serde_json::from_slice(&out).unwrap();
            let expected = CanFrameMessage {
                source: "emulator".into(),
                id,
                is_extended: extended,
                is_rtr: false,
                is_error: false,
                dlc: data.len() as u8,
                data,
            };
            assert_eq!(message, expected);
            assert_eq!(out, serde_json::to_vec(&expected).unwrap());
        }
    }

    #[test]
    fn planar_pose_round_trips_its_heading() {
        for heading in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            let pose = PoseInFrame::planar(Duration::ZERO, 1.0, 2.0, heading);
            assert!((pose.heading_rad() - heading).abs() < 1e-12);
        }
    }

    #[test]
    fn topic_index_matches_position_in_all() {
        for (i, topic) in Topic::ALL.iter().enumerate() {
            assert_eq!(topic.index(), i);
        }
    }
}
