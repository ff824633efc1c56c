//! One robot's network as the wire sees it: which node id has which role, and the units its
//! drives count in. [`RobotNetwork`] is the codec of [`RobotMessage`]: the same message is a
//! different frame on a robot whose drives are node 5 and count rpm behind a gear.
//!
//! The PDO layouts are this robot's (see [`crate::robot`]): the controller configures every
//! drive to them at start-up, so a frame of another layout is a length error or a read-back
//! mismatch, never a silently misread value.

use crate::cia301::pdo::PdoLayout;
use crate::cia301::{FunctionCode, NodeId};
use crate::cia402::{Controlword, Statusword};
use crate::error::{DecodeError, NetworkError};
use crate::frame::Frame;
use crate::robot::{
    DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2, DriveCommand, DrivePosition, DriveStatus, FORCE_COUNTS_PER_N, FORCE_TPDO1,
    GYRO_RATE_COUNTS_PER_RAD_S, GYRO_TPDO1, GyroSample, MagnetForces, POSE_AGE_COUNTS_PER_S, POSE_COUNTS_PER_M,
    POSE_COUNTS_PER_RAD, POSE_TPDO1, POSE_TPDO2, PoseHeading, PoseXy, RobotMessage, Wheel,
};
use crate::units::DriveUnits;

/// What a node is on the robot bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The NMT master, SYNC producer and SDO client.
    Controller,
    /// The CiA 402 drive of a wheel.
    Drive(Wheel),
    /// The magnet-force sensor of a wheel.
    ForceSensor(Wheel),
    /// The localisation.
    PoseSource,
    /// The yaw-rate gyro.
    Gyro,
}

/// The node ids of every role. In files:
///
/// ```toml
/// controller = 0x7F
/// drives = [1, 2, 3, 4]            # front-left, front-right, rear-right, rear-left
/// force_sensors = [0x11, 0x12, 0x13, 0x14]
/// pose_source = 0x21
/// gyro = 0x22                      # optional: the CMo-R of the paper has none
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeIds {
    /// The controller's own.
    pub controller: NodeId,
    /// The drives, in wheel order (paper eq. 1).
    pub drives: [NodeId; 4],
    /// The force sensors, in wheel order.
    pub force_sensors: [NodeId; 4],
    /// The pose source.
    pub pose_source: NodeId,
    /// The yaw-rate gyro, where the robot carries one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gyro: Option<NodeId>,
}

impl NodeIds {
    /// The emulated CMo-R: drives 0x01–0x04, force sensors 0x11–0x14, pose 0x21, controller 0x7F.
    pub const CMOR: Self = Self {
        controller: NodeId::from_const(0x7F),
        drives: [NodeId::from_const(1), NodeId::from_const(2), NodeId::from_const(3), NodeId::from_const(4)],
        force_sensors: [
            NodeId::from_const(0x11),
            NodeId::from_const(0x12),
            NodeId::from_const(0x13),
            NodeId::from_const(0x14),
        ],
        pose_source: NodeId::from_const(0x21),
        gyro: None,
    };

    /// The gyro's id when a robot carries one and its file does not say.
    pub const DEFAULT_GYRO: NodeId = NodeId::from_const(0x22);

    /// Every node and its role, the controller first.
    pub fn all(&self) -> impl Iterator<Item = (NodeId, Role)> + '_ {
        [(self.controller, Role::Controller), (self.pose_source, Role::PoseSource)]
            .into_iter()
            .chain(Wheel::ALL.into_iter().map(|w| (self.drives[w.index()], Role::Drive(w))))
            .chain(Wheel::ALL.into_iter().map(|w| (self.force_sensors[w.index()], Role::ForceSensor(w))))
            .chain(self.gyro.map(|node| (node, Role::Gyro)))
    }
}

impl Default for NodeIds {
    fn default() -> Self {
        Self::CMOR
    }
}

/// A robot's network: node ids by role and the drives' units; encodes and decodes every
/// [`RobotMessage`].
#[derive(Debug, Clone)]
pub struct RobotNetwork {
    ids: NodeIds,
    drive_units: DriveUnits,
    /// Role by node id, for decoding without a search.
    roles: [Option<Role>; 128],
}

impl Default for RobotNetwork {
    fn default() -> Self {
        Self::new(NodeIds::CMOR, DriveUnits::CMOR).expect("the CMo-R's node ids are distinct")
    }
}

impl RobotNetwork {
    /// The network of these nodes; two roles on one id are refused.
    pub fn new(ids: NodeIds, drive_units: DriveUnits) -> Result<Self, NetworkError> {
        let mut roles = [None; 128];
        for (node, role) in ids.all() {
            let slot = &mut roles[usize::from(node.get())];
            if let Some(first) = *slot {
                return Err(NetworkError::SharedNodeId { node: node.get(), first, second: role });
            }
            *slot = Some(role);
        }
        Ok(Self { ids, drive_units, roles })
    }

    /// Its node ids.
    pub fn ids(&self) -> &NodeIds {
        &self.ids
    }

    /// The drives' units.
    pub fn drive_units(&self) -> &DriveUnits {
        &self.drive_units
    }

    /// The controller's node id.
    pub fn controller(&self) -> NodeId {
        self.ids.controller
    }

    /// The drive of `wheel`.
    pub fn drive(&self, wheel: Wheel) -> NodeId {
        self.ids.drives[wheel.index()]
    }

    /// The force sensor of `wheel`.
    pub fn force_sensor(&self, wheel: Wheel) -> NodeId {
        self.ids.force_sensors[wheel.index()]
    }

    /// The pose source.
    pub fn pose_source(&self) -> NodeId {
        self.ids.pose_source
    }

    /// The gyro, if the robot has one.
    pub fn gyro(&self) -> Option<NodeId> {
        self.ids.gyro
    }

    /// What `node` is here.
    #[inline]
    pub fn role(&self, node: NodeId) -> Option<Role> {
        self.roles[usize::from(node.get())]
    }

    /// The wheel whose drive is `node`.
    pub fn wheel_of_drive(&self, node: NodeId) -> Option<Wheel> {
        match self.role(node) {
            Some(Role::Drive(wheel)) => Some(wheel),
            _ => None,
        }
    }

    /// The frame that carries `message`.
    pub fn encode(&self, message: &RobotMessage) -> Frame {
        let units = &self.drive_units;
        match *message {
            RobotMessage::Nmt(nmt) => nmt.encode(),
            RobotMessage::Sync(sync) => sync.encode(),
            RobotMessage::Emcy(emcy) => emcy.encode(),
            RobotMessage::Heartbeat(heartbeat) => heartbeat.encode(),
            RobotMessage::SdoRequest { server, request } => request.encode(server),
            RobotMessage::SdoResponse { server, response } => response.encode(server),
            RobotMessage::DriveCommand(c) => DRIVE_RPDO1.pack(
                FunctionCode::Rpdo(1, self.drive(c.wheel)).cob_id(),
                &[i64::from(c.controlword.0), i64::from(units.velocity_counts(c.target_velocity_rad_s))],
            ),
            RobotMessage::DriveStatus(s) => DRIVE_TPDO1.pack(
                FunctionCode::Tpdo(1, self.drive(s.wheel)).cob_id(),
                &[i64::from(s.statusword.0), i64::from(units.velocity_counts(s.velocity_actual_rad_s))],
            ),
            RobotMessage::DrivePosition(p) => DRIVE_TPDO2.pack(
                FunctionCode::Tpdo(2, self.drive(p.wheel)).cob_id(),
                &[i64::from(p.position_counts), i64::from(p.torque_actual_permille)],
            ),
            RobotMessage::MagnetForces(m) => {
                let force = |f: f64| to_counts(f, FORCE_COUNTS_PER_N).clamp(0, i64::from(u16::MAX));
                FORCE_TPDO1.pack(
                    FunctionCode::Tpdo(1, self.force_sensor(m.wheel)).cob_id(),
                    &[
                        force(m.group_forces_n[0]),
                        force(m.group_forces_n[1]),
                        force(m.group_forces_n[2]),
                        i64::from(m.status),
                    ],
                )
            }
            RobotMessage::PoseXy(p) => POSE_TPDO1.pack(
                FunctionCode::Tpdo(1, self.ids.pose_source).cob_id(),
                &[to_counts(p.x_m, POSE_COUNTS_PER_M), to_counts(p.y_m, POSE_COUNTS_PER_M)],
            ),
            RobotMessage::PoseHeading(h) => POSE_TPDO2.pack(
                FunctionCode::Tpdo(2, self.ids.pose_source).cob_id(),
                &[
                    to_counts(crate::counts::wrapped_angle_rad(h.heading_rad), POSE_COUNTS_PER_RAD),
                    to_counts(h.age_s, POSE_AGE_COUNTS_PER_S).clamp(0, i64::from(u16::MAX)),
                    i64::from(h.sequence),
                ],
            ),
            RobotMessage::GyroSample(g) => GYRO_TPDO1.pack(
                // A network without a gyro has no id for it: the frame goes as the default
                // gyro's, which such a network decodes as an unknown id.
                FunctionCode::Tpdo(1, self.ids.gyro.unwrap_or(NodeIds::DEFAULT_GYRO)).cob_id(),
                &[to_counts(g.yaw_rate_rad_s, GYRO_RATE_COUNTS_PER_RAD_S), i64::from(g.yaw_angle_counts)],
            ),
        }
    }

    /// Decode any frame of the robot bus. Frames of nodes or PDOs this network does not have
    /// are [`DecodeError::UnknownId`]; frames of the wrong length or with invalid fields are
    /// errors too. Never panics.
    #[inline]
    pub fn decode(&self, frame: &Frame) -> Result<RobotMessage, DecodeError> {
        let id = frame.id();
        let unknown = DecodeError::UnknownId { id };
        let units = &self.drive_units;
        Ok(match FunctionCode::of(id)? {
            FunctionCode::Nmt => RobotMessage::Nmt(crate::cia301::nmt::NmtFrame::decode(frame)?),
            FunctionCode::Sync => RobotMessage::Sync(crate::cia301::sync::SyncFrame::decode(frame)?),
            FunctionCode::Emcy(node) => RobotMessage::Emcy(crate::cia301::emcy::EmcyFrame::decode(node, frame)?),
            FunctionCode::Heartbeat(node) => {
                RobotMessage::Heartbeat(crate::cia301::heartbeat::HeartbeatFrame::decode(node, frame)?)
            }
            FunctionCode::SdoRequest(server) => {
                RobotMessage::SdoRequest { server, request: crate::cia301::sdo::SdoRequest::decode(frame)? }
            }
            FunctionCode::SdoResponse(server) => {
                RobotMessage::SdoResponse { server, response: crate::cia301::sdo::SdoResponse::decode(frame)? }
            }
            FunctionCode::Rpdo(number, node) => match (number, self.role(node)) {
                (1, Some(Role::Drive(wheel))) => {
                    let v = unpack(&DRIVE_RPDO1, frame)?;
                    RobotMessage::DriveCommand(DriveCommand {
                        wheel,
                        controlword: Controlword(v[0] as u16),
                        target_velocity_rad_s: units.velocity_rad_s(v[1]),
                    })
                }
                _ => return Err(unknown),
            },
            FunctionCode::Tpdo(number, node) => match (number, self.role(node)) {
                (1, Some(Role::Drive(wheel))) => {
                    let v = unpack(&DRIVE_TPDO1, frame)?;
                    RobotMessage::DriveStatus(DriveStatus {
                        wheel,
                        statusword: Statusword(v[0] as u16),
                        velocity_actual_rad_s: units.velocity_rad_s(v[1]),
                    })
                }
                (2, Some(Role::Drive(wheel))) => {
                    let v = unpack(&DRIVE_TPDO2, frame)?;
                    RobotMessage::DrivePosition(DrivePosition {
                        wheel,
                        position_counts: v[0] as i32,
                        torque_actual_permille: v[1] as i16,
                    })
                }
                (1, Some(Role::ForceSensor(wheel))) => {
                    let v = unpack(&FORCE_TPDO1, frame)?;
                    RobotMessage::MagnetForces(MagnetForces {
                        wheel,
                        group_forces_n: [
                            v[0] as f64 / FORCE_COUNTS_PER_N,
                            v[1] as f64 / FORCE_COUNTS_PER_N,
                            v[2] as f64 / FORCE_COUNTS_PER_N,
                        ],
                        status: v[3] as u8,
                    })
                }
                (1, Some(Role::PoseSource)) => {
                    let v = unpack(&POSE_TPDO1, frame)?;
                    RobotMessage::PoseXy(PoseXy {
                        x_m: v[0] as f64 / POSE_COUNTS_PER_M,
                        y_m: v[1] as f64 / POSE_COUNTS_PER_M,
                    })
                }
                (2, Some(Role::PoseSource)) => {
                    let v = unpack(&POSE_TPDO2, frame)?;
                    RobotMessage::PoseHeading(PoseHeading {
                        heading_rad: v[0] as f64 / POSE_COUNTS_PER_RAD,
                        age_s: v[1] as f64 / POSE_AGE_COUNTS_PER_S,
                        sequence: v[2] as u8,
                    })
                }
                (1, Some(Role::Gyro)) => {
                    let v = unpack(&GYRO_TPDO1, frame)?;
                    RobotMessage::GyroSample(GyroSample {
                        yaw_rate_rad_s: v[0] as f64 / GYRO_RATE_COUNTS_PER_RAD_S,
                        yaw_angle_counts: v[1] as i32,
                    })
                }
                _ => return Err(unknown),
            },
        })
    }
}

#[inline(always)]
fn unpack(layout: &PdoLayout, frame: &Frame) -> Result<crate::cia301::pdo::PdoValues, DecodeError> {
    layout.unpack(frame)
}

/// Physical value → wire count, rounded and saturated to i32 (the widest count type here).
fn to_counts(value: f64, counts_per_unit: f64) -> i64 {
    crate::counts::to_counts(value, counts_per_unit, i64::from(i32::MIN), i64::from(i32::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cia301::heartbeat::HeartbeatFrame;
    use crate::cia301::nmt::{NmtCommand, NmtFrame, NmtState, NmtTarget};
    use crate::cia301::sync::SyncFrame;
    use crate::cia402::State;
    use crate::frame::CanId;
    use crate::units::{UnitSystem, VelocityUnit};

    fn every_message_kind() -> Vec<RobotMessage> {
        vec![
            RobotMessage::Nmt(NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::All }),
            RobotMessage::Sync(SyncFrame { counter: None }),
            RobotMessage::Heartbeat(HeartbeatFrame { node: NodeId::from_const(4), state: NmtState::Operational }),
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
                position_counts: -5,
                torque_actual_permille: 300,
            }),
            RobotMessage::MagnetForces(MagnetForces {
                wheel: Wheel::FrontLeft,
                group_forces_n: [800.0, 812.5, 799.9],
                status: 0,
            }),
            RobotMessage::PoseXy(PoseXy { x_m: 1.234567, y_m: -0.5 }),
            RobotMessage::PoseHeading(PoseHeading { heading_rad: 3.1, age_s: 0.05, sequence: 9 }),
        ]
    }

    #[test]
    fn a_heading_of_many_turns_goes_on_the_wire_wrapped_not_saturated() {
        let network = RobotNetwork::default();
        // 342 turns and a bit: an hour on the paper's circle, past the 2147 rad an i32 of µrad holds.
        let heading_rad = 342.0 * std::f64::consts::TAU + 0.25;
        let message = RobotMessage::PoseHeading(PoseHeading { heading_rad, age_s: 0.0, sequence: 1 });
        let Ok(RobotMessage::PoseHeading(decoded)) = network.decode(&network.encode(&message)) else {
            panic!("a pose heading decodes as one")
        };
        assert!((decoded.heading_rad - 0.25).abs() < 1e-6, "{}", decoded.heading_rad);
    }

    #[test]
    fn every_message_kind_round_trips_through_a_frame() {
        let network = RobotNetwork::default();
        for message in every_message_kind() {
            assert_eq!(network.decode(&network.encode(&message)), Ok(message));
        }
    }

    #[test]
    fn the_cmor_nodes_follow_the_papers_numbering() {
        let network = RobotNetwork::default();
        let ids: Vec<u8> = Wheel::ALL.iter().map(|w| network.drive(*w).get()).collect();
        assert_eq!(ids, [1, 2, 3, 4]);
        assert_eq!(network.role(NodeId::from_const(0x13)), Some(Role::ForceSensor(Wheel::RearRight)));
    }

    #[test]
    fn other_node_ids_and_units_change_the_frame_not_the_message() {
        let ids = NodeIds { drives: [5, 6, 7, 8].map(NodeId::from_const), ..NodeIds::CMOR };
        let units = UnitSystem { gear_ratio: 30.0, velocity: VelocityUnit::MotorRpm, ..UnitSystem::CMOR };
        let network = RobotNetwork::new(ids, units.drive_units().unwrap()).unwrap();
        let command = RobotMessage::DriveCommand(DriveCommand {
            wheel: Wheel::FrontLeft,
            controlword: Controlword(0x000F),
            target_velocity_rad_s: std::f64::consts::TAU,
        });
        // 1 wheel turn/s behind 30:1 is 1800 motor rpm = 0x708, to node 5.
        assert_eq!(network.encode(&command).to_string(), "205#0F0008070000");
        // The CMo-R's node 1 is nobody here.
        let cmor = RobotNetwork::default().encode(&command);
        assert_eq!(network.decode(&cmor), Err(DecodeError::UnknownId { id: CanId::Standard(0x201) }));
    }

    #[test]
    fn a_gyro_sample_round_trips_where_the_robot_has_a_gyro_and_is_unknown_where_not() {
        let ids = NodeIds { gyro: Some(NodeIds::DEFAULT_GYRO), ..NodeIds::CMOR };
        let network = RobotNetwork::new(ids, DriveUnits::CMOR).unwrap();
        let sample = RobotMessage::GyroSample(GyroSample { yaw_rate_rad_s: -0.654321, yaw_angle_counts: i32::MIN + 3 });
        let frame = network.encode(&sample);
        assert_eq!(frame.to_string(), "1A2#0F04F6FF03000080");
        assert_eq!(network.decode(&frame), Ok(sample));
        let without = RobotNetwork::default();
        assert_eq!(without.decode(&frame), Err(DecodeError::UnknownId { id: CanId::Standard(0x1A2) }));
    }

    #[test]
    fn two_roles_on_one_node_id_are_refused() {
        let ids = NodeIds { pose_source: NodeId::from_const(2), ..NodeIds::CMOR };
        let error = RobotNetwork::new(ids, DriveUnits::CMOR).unwrap_err();
        assert!(error.to_string().contains("node 0x02"), "{error}");
    }

    #[test]
    fn pdo_of_an_unknown_node_is_unknown_id() {
        let frame = Frame::new(CanId::Standard(0x199), &[0; 6]).unwrap();
        assert_eq!(RobotNetwork::default().decode(&frame), Err(DecodeError::UnknownId { id: CanId::Standard(0x199) }));
    }

    #[test]
    fn truncated_drive_status_is_a_length_error() {
        let frame = Frame::new(CanId::Standard(0x181), &[0x27, 0x00, 0x01]).unwrap();
        assert!(matches!(RobotNetwork::default().decode(&frame), Err(DecodeError::Length { expected: 6, got: 3, .. })));
    }

    #[test]
    fn velocity_beyond_the_count_range_saturates() {
        let network = RobotNetwork::default();
        let command = RobotMessage::DriveCommand(DriveCommand {
            wheel: Wheel::FrontLeft,
            controlword: Controlword(0x000F),
            target_velocity_rad_s: 1e12,
        });
        let RobotMessage::DriveCommand(decoded) = network.decode(&network.encode(&command)).unwrap() else { panic!() };
        assert!((decoded.target_velocity_rad_s - i32::MAX as f64 / 1e3).abs() < 1e-6);
    }
}
