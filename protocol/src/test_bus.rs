//! The test bus: harness ↔ emulator only, never seen by the controller. Ground truth from the
//! plant goes out on it every SYNC; plant commands (slip injection) come in on it.
//!
//! Identifiers are this project's own (the bus carries no CANopen traffic).
//!
//! | id | direction | content |
//! |---|---|---|
//! | 0x100 | emulator → harness | true x, y (i32, 1 µm) |
//! | 0x101 | emulator → harness | true heading (i32, 1 µrad), true body speed (i32, 1 µm/s) |
//! | 0x102 | emulator → harness | true slip ratio right, left (i32, 1e-6; negative when braking) |
//! | 0x103 | emulator → harness | physical plant: holding margin (i32, 1e-6), least wheel normal load (i32, 1 mN) |
//! | 0x104 | emulator → harness | physical plant: true lateral speed (i32, 1 µm/s), yaw rate (i32, 1 µrad/s) |
//! | 0x110 | harness → emulator | set slip ratio: side (u8: 1 right, 2 left, 3 both), ratio (u32, 1e-6) |

use crate::error::DecodeError;
use crate::frame::{CanId, Frame};
use crate::robot::Side;

/// Identifier of [`TestMessage::TruePoseXy`].
pub const TRUE_POSE_XY_ID: u16 = 0x100;
/// Identifier of [`TestMessage::TrueHeadingSpeed`].
pub const TRUE_HEADING_SPEED_ID: u16 = 0x101;
/// Identifier of [`TestMessage::TrueSlip`].
pub const TRUE_SLIP_ID: u16 = 0x102;
/// Identifier of [`TestMessage::TrueAdhesion`].
pub const TRUE_ADHESION_ID: u16 = 0x103;
/// Identifier of [`TestMessage::TrueMotion`].
pub const TRUE_MOTION_ID: u16 = 0x104;
/// Identifier of [`TestMessage::SetSlip`].
pub const SET_SLIP_ID: u16 = 0x110;

/// Counts per unit of every test-bus value (1 µm, 1 µrad, 1 µm/s, 1e-6 of slip ratio).
const COUNTS_PER_UNIT: f64 = 1e6;

/// Which side a slip command acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlipTarget {
    /// One side.
    Side(Side),
    /// Both sides.
    Both,
}

impl SlipTarget {
    /// Whether `side` is targeted.
    pub fn includes(self, side: Side) -> bool {
        match self {
            Self::Both => true,
            Self::Side(s) => s == side,
        }
    }
}

/// Every message of the test bus; the fields are the quantities their names and units say.
/// The emulator sends the `True*` ground truth each cycle; `SetSlip` commands the kinematic
/// plant's slip.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(missing_docs)]
pub enum TestMessage {
    TruePoseXy {
        x_m: f64,
        y_m: f64,
    },
    TrueHeadingSpeed {
        heading_rad: f64,
        speed_m_s: f64,
    },
    /// Slip ratios s = 1 − 1/p of eq. 2–3, per side.
    TrueSlip {
        right_ratio: f64,
        left_ratio: f64,
    },
    /// What holds the robot on the wall (see the drive emulator's `AdhesionTruth`).
    TrueAdhesion {
        holding_margin: f64,
        min_normal_load_n: f64,
    },
    /// Side-slip and yaw rate of the body.
    TrueMotion {
        lateral_speed_m_s: f64,
        yaw_rate_rad_s: f64,
    },
    SetSlip {
        target: SlipTarget,
        ratio: f64,
    },
}

/// Normal loads travel in millinewtons.
const MILLI_PER_UNIT: f64 = 1e3;

fn milli_i32(value: f64) -> [u8; 4] {
    (crate::counts::to_counts(value, MILLI_PER_UNIT, i64::from(i32::MIN), i64::from(i32::MAX)) as i32).to_le_bytes()
}

fn micro_i32(value: f64) -> [u8; 4] {
    (crate::counts::to_counts(value, COUNTS_PER_UNIT, i64::from(i32::MIN), i64::from(i32::MAX)) as i32).to_le_bytes()
}

fn micro_u32(value: f64) -> [u8; 4] {
    (crate::counts::to_counts(value, COUNTS_PER_UNIT, 0, i64::from(u32::MAX)) as u32).to_le_bytes()
}

fn pair(a: [u8; 4], b: [u8; 4]) -> [u8; 8] {
    let mut data = [0; 8];
    data[..4].copy_from_slice(&a);
    data[4..].copy_from_slice(&b);
    data
}

fn word(data: &[u8], at: usize) -> [u8; 4] {
    [data[at], data[at + 1], data[at + 2], data[at + 3]]
}

impl TestMessage {
    /// The frame that carries it.
    pub fn encode(&self) -> Frame {
        match *self {
            Self::TruePoseXy { x_m, y_m } => Frame::standard(TRUE_POSE_XY_ID, &pair(micro_i32(x_m), micro_i32(y_m))),
            Self::TrueHeadingSpeed { heading_rad, speed_m_s } => Frame::standard(
                TRUE_HEADING_SPEED_ID,
                &pair(micro_i32(crate::counts::wrapped_angle_rad(heading_rad)), micro_i32(speed_m_s)),
            ),
            Self::TrueSlip { right_ratio, left_ratio } => {
                Frame::standard(TRUE_SLIP_ID, &pair(micro_i32(right_ratio), micro_i32(left_ratio)))
            }
            Self::TrueAdhesion { holding_margin, min_normal_load_n } => {
                Frame::standard(TRUE_ADHESION_ID, &pair(micro_i32(holding_margin), milli_i32(min_normal_load_n)))
            }
            Self::TrueMotion { lateral_speed_m_s, yaw_rate_rad_s } => {
                Frame::standard(TRUE_MOTION_ID, &pair(micro_i32(lateral_speed_m_s), micro_i32(yaw_rate_rad_s)))
            }
            Self::SetSlip { target, ratio } => {
                let code = match target {
                    SlipTarget::Side(Side::Right) => 1,
                    SlipTarget::Side(Side::Left) => 2,
                    SlipTarget::Both => 3,
                };
                let r = micro_u32(ratio);
                Frame::standard(SET_SLIP_ID, &[code, r[0], r[1], r[2], r[3]])
            }
        }
    }

    /// The message in `frame`.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let id = frame.id();
        let CanId::Standard(raw) = id else {
            return Err(DecodeError::UnknownId { id });
        };
        let data = frame.data();
        let i = |at| i32::from_le_bytes(word(data, at)) as f64 / COUNTS_PER_UNIT;
        let u = |at| u32::from_le_bytes(word(data, at)) as f64 / COUNTS_PER_UNIT;
        match raw {
            TRUE_POSE_XY_ID => {
                DecodeError::check_len(id, "true pose", data, 8)?;
                Ok(Self::TruePoseXy { x_m: i(0), y_m: i(4) })
            }
            TRUE_HEADING_SPEED_ID => {
                DecodeError::check_len(id, "true heading and speed", data, 8)?;
                Ok(Self::TrueHeadingSpeed { heading_rad: i(0), speed_m_s: i(4) })
            }
            TRUE_SLIP_ID => {
                DecodeError::check_len(id, "true slip", data, 8)?;
                Ok(Self::TrueSlip { right_ratio: i(0), left_ratio: i(4) })
            }
            TRUE_ADHESION_ID => {
                DecodeError::check_len(id, "true adhesion", data, 8)?;
                let milli = i32::from_le_bytes(word(data, 4)) as f64 / MILLI_PER_UNIT;
                Ok(Self::TrueAdhesion { holding_margin: i(0), min_normal_load_n: milli })
            }
            TRUE_MOTION_ID => {
                DecodeError::check_len(id, "true motion", data, 8)?;
                Ok(Self::TrueMotion { lateral_speed_m_s: i(0), yaw_rate_rad_s: i(4) })
            }
            SET_SLIP_ID => {
                DecodeError::check_len(id, "set slip", data, 5)?;
                let target = match data[0] {
                    1 => SlipTarget::Side(Side::Right),
                    2 => SlipTarget::Side(Side::Left),
                    3 => SlipTarget::Both,
                    other => {
                        return Err(DecodeError::InvalidValue { id, what: "slip side", value: u32::from(other) });
                    }
                };
                let ratio = u(1);
                if ratio >= 1.0 {
                    return Err(DecodeError::InvalidValue {
                        id,
                        what: "slip ratio (< 1)",
                        value: (ratio * COUNTS_PER_UNIT) as u32,
                    });
                }
                Ok(Self::SetSlip { target, ratio })
            }
            _ => Err(DecodeError::UnknownId { id }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_test_message_round_trips() {
        for message in [
            TestMessage::TruePoseXy { x_m: -1.5, y_m: 2.000001 },
            TestMessage::TrueHeadingSpeed { heading_rad: -3.0, speed_m_s: 0.75 },
            TestMessage::TrueSlip { right_ratio: 0.1, left_ratio: -0.5 },
            TestMessage::TrueAdhesion { holding_margin: -0.25, min_normal_load_n: 1234.567 },
            TestMessage::TrueMotion { lateral_speed_m_s: -0.003, yaw_rate_rad_s: 0.4 },
            TestMessage::SetSlip { target: SlipTarget::Side(Side::Left), ratio: 0.25 },
        ] {
            assert_eq!(TestMessage::decode(&message.encode()), Ok(message));
        }
    }

    #[test]
    fn the_true_heading_of_many_turns_goes_on_the_wire_wrapped() {
        let heading_rad = -400.0 * std::f64::consts::TAU - 1.0;
        let frame = TestMessage::TrueHeadingSpeed { heading_rad, speed_m_s: 1.0 }.encode();
        let Ok(TestMessage::TrueHeadingSpeed { heading_rad: decoded, .. }) = TestMessage::decode(&frame) else {
            panic!("decodes")
        };
        assert!((decoded + 1.0).abs() < 1e-5, "{decoded}");
    }

    #[test]
    fn slip_ratio_of_one_is_rejected() {
        let frame = Frame::standard(SET_SLIP_ID, &[3, 0x40, 0x42, 0x0F, 0x00]);
        assert!(matches!(TestMessage::decode(&frame), Err(DecodeError::InvalidValue { .. })));
    }
}
