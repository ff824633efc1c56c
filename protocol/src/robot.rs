//! This robot's messages and PDO map, with the physical unit of every mapped value. Which node
//! id has which role, and what the drives count in, is [`crate::network::RobotNetwork`]'s: the
//! codec of [`RobotMessage`]. The CMo-R's default ids:
//!
//! | node | id | RPDO1 (0x200+n) | TPDO1 (0x180+n) | TPDO2 (0x280+n) |
//! |---|---|---|---|---|
//! | wheel drives FL, FR, RR, RL | 0x01–0x04 | controlword, target velocity | statusword, velocity actual | position actual, torque actual |
//! | force sensors, one per wheel | 0x11–0x14 | – | three magnet-group forces, status | – |
//! | pose source (localisation) | 0x21 | – | x, y | heading, age, sequence |
//! | yaw-rate gyro (optional) | 0x22 | – | yaw rate, integrated yaw angle | – |
//! | controller (NMT master, SYNC producer) | 0x7F | – | – | – |
//!
//! Wheel numbering follows the paper's eq. 1: 1 front-left, 2 front-right, 3 rear-right,
//! 4 rear-left; wheels 1 and 4 form the left pair, 2 and 3 the right pair.

use crate::cia301::NodeId;
use crate::cia301::emcy::EmcyFrame;
use crate::cia301::heartbeat::HeartbeatFrame;
use crate::cia301::nmt::NmtFrame;
use crate::cia301::pdo::{MappedObject, PdoLayout};
use crate::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse};
use crate::cia301::sync::SyncFrame;
use crate::cia402::{Controlword, Statusword, objects as cia402_objects};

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
/// Manufacturer-specific object of the gyro.
pub const GYRO_INDEX: u16 = 0x2300;
/// Gyro yaw rate: one count is 1 µrad/s.
pub const GYRO_RATE_COUNTS_PER_RAD_S: f64 = 1e6;
/// Gyro integrated yaw angle: one count is 1 µrad (wraps at the i32's range, ±2147 rad).
pub const GYRO_ANGLE_COUNTS_PER_RAD: f64 = 1e6;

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

    /// Its name (`front_left`).
    pub fn name(self) -> &'static str {
        match self {
            Self::FrontLeft => "front_left",
            Self::FrontRight => "front_right",
            Self::RearRight => "rear_right",
            Self::RearLeft => "rear_left",
        }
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

/// Gyro TPDO1, on SYNC: the yaw rate (the mean over the SYNC period) and the integrated yaw
/// angle (the delta-angle output of a MEMS gyro: differences of it are the turn between two
/// samples, whatever samples are lost).
pub const GYRO_TPDO1: PdoLayout = PdoLayout {
    name: "gyro TPDO1",
    objects: &[
        object(GYRO_INDEX, 1, "yaw_rate", 32, true, "1 urad/s"),
        object(GYRO_INDEX, 2, "yaw_angle", 32, true, "1 urad"),
    ],
};

/// Every PDO layout of the robot bus, for validation and generated descriptions.
pub const ALL_PDO_LAYOUTS: [PdoLayout; 7] =
    [DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2, FORCE_TPDO1, POSE_TPDO1, POSE_TPDO2, GYRO_TPDO1];

/// Controller → drive, every cycle (RPDO1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveCommand {
    /// The wheel it is for.
    pub wheel: Wheel,
    /// The controlword.
    pub controlword: Controlword,
    /// Target wheel speed; on the wire in the drive's velocity counts.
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
    /// Wheel angle in the drive's position counts ([`crate::units::DriveUnits`]); wraps, so
    /// consumers take `wrapping_sub` differences.
    pub position_counts: i32,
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

/// Gyro → controller on SYNC (TPDO1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroSample {
    /// Yaw rate about the plane's normal, bias included; on the wire in µrad/s.
    pub yaw_rate_rad_s: f64,
    /// The integrated yaw angle in µrad counts; wraps, so consumers take `wrapping_sub`
    /// differences.
    pub yaw_angle_counts: i32,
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
    GyroSample(GyroSample),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layout_is_valid() {
        for layout in ALL_PDO_LAYOUTS {
            layout.validate().unwrap();
        }
    }

    #[test]
    fn wheels_pair_into_sides_as_in_eq_1() {
        assert_eq!(Wheel::FrontRight.side(), Side::Right);
        assert_eq!(Wheel::RearLeft.side(), Side::Left);
    }
}
