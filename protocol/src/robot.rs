//! This robot's CANopen network: node ids, object dictionary entries and PDO map, with the
//! physical unit of every mapped value. It is the one source for the wire: the emulator, the
//! controller and the harness all encode and decode through [`RobotMessage`].
//!
//! | node | id | RPDO1 (0x200+n) | TPDO1 (0x180+n) | TPDO2 (0x280+n) |
//! |---|---|---|---|---|
//! | wheel drives FL, FR, RR, RL | 0x01–0x04 | controlword, target velocity | statusword, velocity actual | position actual, torque actual |
//! | force sensors, one per wheel | 0x11–0x14 | – | three magnet-group forces, status | – |
//! | pose source (localisation) | 0x21 | – | x, y | heading, age, sequence |
//! | controller (NMT master, SYNC producer) | 0x7F | – | – | – |
//!
//! Wheel numbering follows the paper's eq. 1: 1 front-left, 2 front-right, 3 rear-right,
//! 4 rear-left; wheels 1 and 4 form the left pair, 2 and 3 the right pair.

use crate::cia301::emcy::EmcyFrame;
use crate::cia301::heartbeat::HeartbeatFrame;
use crate::cia301::nmt::NmtFrame;
use crate::cia301::pdo::{MappedObject, PdoLayout};
use crate::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse};
use crate::cia301::sync::SyncFrame;
use crate::cia301::{FunctionCode, NodeId};
use crate::cia402::{Controlword, Statusword, objects as cia402_objects};
use crate::error::DecodeError;
use crate::frame::Frame;

/// The controller's own node id (heartbeat producer, SDO client, NMT master).
pub const CONTROLLER_NODE: NodeId = NodeId::from_const(0x7F);
/// The localisation pose source.
pub const POSE_SOURCE_NODE: NodeId = NodeId::from_const(0x21);

/// Wheel speed on the wire (0x60FF, 0x606C): one count is 0.001 rad/s at the wheel.
pub const VELOCITY_COUNTS_PER_RAD_S: f64 = 1e3;
/// Wheel position on the wire (0x6064): one count is 1 µrad; the value wraps at i32.
pub const POSITION_COUNTS_PER_RAD: f64 = 1e6;
/// Magnet-group force: one count is 0.1 N.
pub const FORCE_COUNTS_PER_N: f64 = 10.0;
/// Pose position: one count is 1 µm.
pub const POSE_COUNTS_PER_M: f64 = 1e6;
/// Pose heading: one count is 1 µrad.
pub const POSE_COUNTS_PER_RAD: f64 = 1e6;
/// Pose age: one count is 0.1 ms.
pub const POSE_AGE_COUNTS_PER_S: f64 = 1e4;

/// Manufacturer-specific objects of the force-sensor nodes.
pub const MAGNET_FORCE_INDEX: u16 = 0x2100;
/// Manufacturer-specific object of the force-sensor nodes: their status.
pub const FORCE_SENSOR_STATUS_INDEX: u16 = 0x2101;
/// Manufacturer-specific object of the pose source.
pub const POSE_INDEX: u16 = 0x2200;

/// Magnet groups per wheel module (paper §2.2).
pub const MAGNET_GROUPS: usize = 3;

/// One of the four wheels, in the paper's eq. 1 order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[allow(missing_docs)]
pub enum Wheel {
    FrontLeft,
    FrontRight,
    RearRight,
    RearLeft,
}

/// A side of the skid-steered robot: the wheel pairs of eq. 1, right and left.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum Side {
    Right,
    Left,
}

impl Wheel {
    /// In the paper's order (eq. 1): wheel 1..4.
    pub const ALL: [Self; 4] = [Self::FrontLeft, Self::FrontRight, Self::RearRight, Self::RearLeft];

    /// 0..4 in the paper's order.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Its side.
    pub fn side(self) -> Side {
        match self {
            Self::FrontLeft | Self::RearLeft => Side::Left,
            Self::FrontRight | Self::RearRight => Side::Right,
        }
    }

    /// Its drive's node id.
    pub fn drive_node(self) -> NodeId {
        NodeId::from_const(self as u8 + 1)
    }

    /// Its force sensor's node id.
    pub fn force_sensor_node(self) -> NodeId {
        NodeId::from_const(self as u8 + 0x11)
    }

    /// Its name (`front_left`).
    pub fn name(self) -> &'static str {
        match self {
            Self::FrontLeft => "front_left",
            Self::FrontRight => "front_right",
            Self::RearRight => "rear_right",
            Self::RearLeft => "rear_left",
        }
    }

    /// The wheel whose drive is `node`.
    pub fn of_drive(node: NodeId) -> Option<Self> {
        Self::ALL.into_iter().find(|w| w.drive_node() == node)
    }

    fn of_force_sensor(node: NodeId) -> Option<Self> {
        Self::ALL.into_iter().find(|w| w.force_sensor_node() == node)
    }
}

const fn object(index: u16, sub: u8, name: &'static str, bits: u8, signed: bool, unit: &'static str) -> MappedObject {
    MappedObject { address: ObjectAddress { index, sub }, name, bits, signed, unit }
}

/// Drive RPDO1: controlword, target velocity (CSV).
pub const DRIVE_RPDO1: PdoLayout = PdoLayout {
    name: "drive RPDO1",
    objects: &[
        object(cia402_objects::CONTROLWORD, 0, "controlword", 16, false, ""),
        object(cia402_objects::TARGET_VELOCITY, 0, "target_velocity", 32, true, "0.001 rad/s"),
    ],
};
/// Drive TPDO1: statusword, velocity actual.
pub const DRIVE_TPDO1: PdoLayout = PdoLayout {
    name: "drive TPDO1",
    objects: &[
        object(cia402_objects::STATUSWORD, 0, "statusword", 16, false, ""),
        object(cia402_objects::VELOCITY_ACTUAL, 0, "velocity_actual", 32, true, "0.001 rad/s"),
    ],
};
/// Drive TPDO2: position actual, torque actual.
pub const DRIVE_TPDO2: PdoLayout = PdoLayout {
    name: "drive TPDO2",
    objects: &[
        object(cia402_objects::POSITION_ACTUAL, 0, "position_actual", 32, true, "1 urad"),
        object(cia402_objects::TORQUE_ACTUAL, 0, "torque_actual", 16, true, "0.1 % rated"),
    ],
};
/// Force sensor TPDO1: the three magnet groups' forces and a status byte.
pub const FORCE_TPDO1: PdoLayout = PdoLayout {
    name: "force sensor TPDO1",
    objects: &[
        object(MAGNET_FORCE_INDEX, 1, "magnet_group_1_force", 16, false, "0.1 N"),
        object(MAGNET_FORCE_INDEX, 2, "magnet_group_2_force", 16, false, "0.1 N"),
        object(MAGNET_FORCE_INDEX, 3, "magnet_group_3_force", 16, false, "0.1 N"),
        object(FORCE_SENSOR_STATUS_INDEX, 0, "status", 8, false, ""),
    ],
};
/// Pose TPDO1: position in the plane's frame.
pub const POSE_TPDO1: PdoLayout = PdoLayout {
    name: "pose TPDO1",
    objects: &[object(POSE_INDEX, 1, "x", 32, true, "1 um"), object(POSE_INDEX, 2, "y", 32, true, "1 um")],
};
/// Pose TPDO2: heading, age of the fix, sequence number pairing it with TPDO1.
pub const POSE_TPDO2: PdoLayout = PdoLayout {
    name: "pose TPDO2",
    objects: &[
        object(POSE_INDEX, 3, "heading", 32, true, "1 urad"),
        object(POSE_INDEX, 4, "age", 16, false, "0.1 ms"),
        object(POSE_INDEX, 5, "sequence", 8, false, ""),
    ],
};

/// Every PDO layout of the robot bus, for validation and generated descriptions.
pub const ALL_PDO_LAYOUTS: [PdoLayout; 6] =
    [DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2, FORCE_TPDO1, POSE_TPDO1, POSE_TPDO2];

/// Physical value → wire count, rounded and saturated to i32 (the widest count type here).
fn to_counts(value: f64, counts_per_unit: f64) -> i64 {
    crate::counts::to_counts(value, counts_per_unit, i64::from(i32::MIN), i64::from(i32::MAX))
}

/// Controller → drive, every cycle (RPDO1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveCommand {
    /// The wheel it is for.
    pub wheel: Wheel,
    /// The controlword.
    pub controlword: Controlword,
    /// Target wheel speed; on the wire in 0.001 rad/s.
    pub target_velocity_rad_s: f64,
}

/// Drive → controller on SYNC (TPDO1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveStatus {
    /// The wheel it is from.
    pub wheel: Wheel,
    /// The statusword.
    pub statusword: Statusword,
    /// Velocity actual (0x606C).
    pub velocity_actual_rad_s: f64,
}

/// Drive → controller on SYNC (TPDO2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DrivePosition {
    /// The wheel it is from.
    pub wheel: Wheel,
    /// Wheel angle in µrad; wraps, so consumers take `wrapping_sub` differences.
    pub position_actual_urad: i32,
    /// Torque actual (0x6077), ‰ of rated torque.
    pub torque_actual_permille: i16,
}

/// Force sensor → controller on SYNC (TPDO1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnetForces {
    /// The wheel it is on.
    pub wheel: Wheel,
    /// Each magnet group's pull.
    pub group_forces_n: [f64; MAGNET_GROUPS],
    /// 0 = ok; other values are sensor-specific fault codes.
    pub status: u8,
}

/// Pose source → controller, position part of a fix (TPDO1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseXy {
    /// Position along the plane's x.
    pub x_m: f64,
    /// Position along the plane's y.
    pub y_m: f64,
}

/// Pose source → controller, heading part of a fix (TPDO2), sent after [`PoseXy`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseHeading {
    /// Heading from the plane's x axis.
    pub heading_rad: f64,
    /// How old the fix is when sent: sensor latency, on the wire in 0.1 ms (max 6.5535 s).
    pub age_s: f64,
    /// Which fix it is, modulo 256: pairs the heading with its position.
    pub sequence: u8,
}

/// Every message of the robot bus, by what its identifier names (`server`: the node an SDO
/// goes to or comes from).
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(missing_docs)]
pub enum RobotMessage {
    Nmt(NmtFrame),
    Sync(SyncFrame),
    Emcy(EmcyFrame),
    Heartbeat(HeartbeatFrame),
    SdoRequest { server: NodeId, request: SdoRequest },
    SdoResponse { server: NodeId, response: SdoResponse },
    DriveCommand(DriveCommand),
    DriveStatus(DriveStatus),
    DrivePosition(DrivePosition),
    MagnetForces(MagnetForces),
    PoseXy(PoseXy),
    PoseHeading(PoseHeading),
}

impl RobotMessage {
    /// The frame that carries it.
    pub fn encode(&self) -> Frame {
        match *self {
            Self::Nmt(nmt) => nmt.encode(),
            Self::Sync(sync) => sync.encode(),
            Self::Emcy(emcy) => emcy.encode(),
            Self::Heartbeat(heartbeat) => heartbeat.encode(),
            Self::SdoRequest { server, request } => request.encode(server),
            Self::SdoResponse { server, response } => response.encode(server),
            Self::DriveCommand(c) => DRIVE_RPDO1.pack(
                FunctionCode::Rpdo(1, c.wheel.drive_node()).cob_id(),
                &[i64::from(c.controlword.0), to_counts(c.target_velocity_rad_s, VELOCITY_COUNTS_PER_RAD_S)],
            ),
            Self::DriveStatus(s) => DRIVE_TPDO1.pack(
                FunctionCode::Tpdo(1, s.wheel.drive_node()).cob_id(),
                &[i64::from(s.statusword.0), to_counts(s.velocity_actual_rad_s, VELOCITY_COUNTS_PER_RAD_S)],
            ),
            Self::DrivePosition(p) => DRIVE_TPDO2.pack(
                FunctionCode::Tpdo(2, p.wheel.drive_node()).cob_id(),
                &[i64::from(p.position_actual_urad), i64::from(p.torque_actual_permille)],
            ),
            Self::MagnetForces(m) => {
                let force = |f: f64| to_counts(f, FORCE_COUNTS_PER_N).clamp(0, i64::from(u16::MAX));
                FORCE_TPDO1.pack(
                    FunctionCode::Tpdo(1, m.wheel.force_sensor_node()).cob_id(),
                    &[
                        force(m.group_forces_n[0]),
                        force(m.group_forces_n[1]),
                        force(m.group_forces_n[2]),
                        i64::from(m.status),
                    ],
                )
            }
            Self::PoseXy(p) => POSE_TPDO1.pack(
                FunctionCode::Tpdo(1, POSE_SOURCE_NODE).cob_id(),
                &[to_counts(p.x_m, POSE_COUNTS_PER_M), to_counts(p.y_m, POSE_COUNTS_PER_M)],
            ),
            Self::PoseHeading(h) => POSE_TPDO2.pack(
                FunctionCode::Tpdo(2, POSE_SOURCE_NODE).cob_id(),
                &[
                    to_counts(h.heading_rad, POSE_COUNTS_PER_RAD),
                    to_counts(h.age_s, POSE_AGE_COUNTS_PER_S).clamp(0, i64::from(u16::MAX)),
                    i64::from(h.sequence),
                ],
            ),
        }
    }

    /// Decode any frame of the robot bus. Frames of nodes or PDOs this network does not have
    /// are [`DecodeError::UnknownId`]; frames of the wrong length or with invalid fields are
    /// errors too. Never panics.
    #[inline]
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let id = frame.id();
        let unknown = DecodeError::UnknownId { id };
        Ok(match FunctionCode::of(id)? {
            FunctionCode::Nmt => Self::Nmt(NmtFrame::decode(frame)?),
            FunctionCode::Sync => Self::Sync(SyncFrame::decode(frame)?),
            FunctionCode::Emcy(node) => Self::Emcy(EmcyFrame::decode(node, frame)?),
            FunctionCode::Heartbeat(node) => Self::Heartbeat(HeartbeatFrame::decode(node, frame)?),
            FunctionCode::SdoRequest(server) => Self::SdoRequest { server, request: SdoRequest::decode(frame)? },
            FunctionCode::SdoResponse(server) => Self::SdoResponse { server, response: SdoResponse::decode(frame)? },
            FunctionCode::Rpdo(1, node) => {
                let wheel = Wheel::of_drive(node).ok_or(unknown)?;
                let v = DRIVE_RPDO1.unpack(frame)?;
                Self::DriveCommand(DriveCommand {
                    wheel,
                    controlword: Controlword(v[0] as u16),
                    target_velocity_rad_s: v[1] as f64 / VELOCITY_COUNTS_PER_RAD_S,
                })
            }
            FunctionCode::Tpdo(1, node) if node == POSE_SOURCE_NODE => {
                let v = POSE_TPDO1.unpack(frame)?;
                Self::PoseXy(PoseXy { x_m: v[0] as f64 / POSE_COUNTS_PER_M, y_m: v[1] as f64 / POSE_COUNTS_PER_M })
            }
            FunctionCode::Tpdo(2, node) if node == POSE_SOURCE_NODE => {
                let v = POSE_TPDO2.unpack(frame)?;
                Self::PoseHeading(PoseHeading {
                    heading_rad: v[0] as f64 / POSE_COUNTS_PER_RAD,
                    age_s: v[1] as f64 / POSE_AGE_COUNTS_PER_S,
                    sequence: v[2] as u8,
                })
            }
            FunctionCode::Tpdo(1, node) => {
                if let Some(wheel) = Wheel::of_drive(node) {
                    let v = DRIVE_TPDO1.unpack(frame)?;
                    Self::DriveStatus(DriveStatus {
                        wheel,
                        statusword: Statusword(v[0] as u16),
                        velocity_actual_rad_s: v[1] as f64 / VELOCITY_COUNTS_PER_RAD_S,
                    })
                } else if let Some(wheel) = Wheel::of_force_sensor(node) {
                    let v = FORCE_TPDO1.unpack(frame)?;
                    Self::MagnetForces(MagnetForces {
                        wheel,
                        group_forces_n: [
                            v[0] as f64 / FORCE_COUNTS_PER_N,
                            v[1] as f64 / FORCE_COUNTS_PER_N,
                            v[2] as f64 / FORCE_COUNTS_PER_N,
                        ],
                        status: v[3] as u8,
                    })
                } else {
                    return Err(unknown);
                }
            }
            FunctionCode::Tpdo(2, node) => {
                let wheel = Wheel::of_drive(node).ok_or(unknown)?;
                let v = DRIVE_TPDO2.unpack(frame)?;
                Self::DrivePosition(DrivePosition {
                    wheel,
                    position_actual_urad: v[0] as i32,
                    torque_actual_permille: v[1] as i16,
                })
            }
            FunctionCode::Tpdo(..) | FunctionCode::Rpdo(..) => return Err(unknown),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cia301::nmt::{NmtCommand, NmtState, NmtTarget};
    use crate::cia402::State;
    use crate::frame::CanId;

    #[test]
    fn every_layout_is_valid() {
        for layout in ALL_PDO_LAYOUTS {
            layout.validate().unwrap();
        }
    }

    #[test]
    fn every_message_kind_round_trips_through_a_frame() {
        let messages = [
            RobotMessage::Nmt(NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::All }),
            RobotMessage::Sync(SyncFrame { counter: None }),
            RobotMessage::Heartbeat(HeartbeatFrame {
                node: Wheel::RearLeft.drive_node(),
                state: NmtState::Operational,
            }),
            RobotMessage::DriveCommand(DriveCommand {
                wheel: Wheel::FrontRight,
                controlword: Controlword(0x000F),
                target_velocity_rad_s: -12.345,
            }),
            RobotMessage::DriveStatus(DriveStatus {
                wheel: Wheel::RearRight,
                statusword: Statusword::new(State::OperationEnabled, 0),
                velocity_actual_rad_s: 7.5,
            }),
            RobotMessage::DrivePosition(DrivePosition {
                wheel: Wheel::RearLeft,
                position_actual_urad: -5,
                torque_actual_permille: 300,
            }),
            RobotMessage::MagnetForces(MagnetForces {
                wheel: Wheel::FrontLeft,
                group_forces_n: [800.0, 812.5, 799.9],
                status: 0,
            }),
            RobotMessage::PoseXy(PoseXy { x_m: 1.234567, y_m: -0.5 }),
            RobotMessage::PoseHeading(PoseHeading { heading_rad: 3.1, age_s: 0.05, sequence: 9 }),
        ];
        for message in messages {
            assert_eq!(RobotMessage::decode(&message.encode()), Ok(message));
        }
    }

    #[test]
    fn wheel_nodes_follow_the_papers_numbering() {
        let ids: Vec<u8> = Wheel::ALL.iter().map(|w| w.drive_node().get()).collect();
        assert_eq!(ids, [1, 2, 3, 4]);
        assert_eq!(Wheel::FrontRight.side(), Side::Right);
        assert_eq!(Wheel::RearLeft.side(), Side::Left);
    }

    #[test]
    fn pdo_of_an_unknown_node_is_unknown_id() {
        let frame = Frame::new(CanId::Standard(0x199), &[0; 6]).unwrap();
        assert_eq!(RobotMessage::decode(&frame), Err(DecodeError::UnknownId { id: CanId::Standard(0x199) }));
    }

    #[test]
    fn truncated_drive_status_is_a_length_error() {
        let frame = Frame::new(CanId::Standard(0x181), &[0x27, 0x00, 0x01]).unwrap();
        assert!(matches!(RobotMessage::decode(&frame), Err(DecodeError::Length { expected: 6, got: 3, .. })));
    }

    #[test]
    fn velocity_beyond_the_count_range_saturates() {
        let command = RobotMessage::DriveCommand(DriveCommand {
            wheel: Wheel::FrontLeft,
            controlword: Controlword(0x000F),
            target_velocity_rad_s: 1e12,
        });
        let RobotMessage::DriveCommand(decoded) = RobotMessage::decode(&command.encode()).unwrap() else { panic!() };
        assert!((decoded.target_velocity_rad_s - i32::MAX as f64 / 1e3).abs() < 1e-6);
    }
}
