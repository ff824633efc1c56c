//! A drive's units on the wire: how many counts of its velocity (0x60FF, 0x606C), position
//! (0x6064) and acceleration (0x6084, 0x6085) objects make one SI unit **at the wheel**.
//!
//! Drives count at the motor, in their own units, behind a gear: rpm, encoder increments per
//! second, increments. Every set-point and every reading crosses [`DriveUnits`] once, here, so
//! that a drive in rpm behind a 30:1 gear and one in 0.001 rad/s at the wheel carry the same
//! wheel speed as different counts.

use std::f64::consts::TAU;

/// The unit of a drive's velocity objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocityUnit {
    /// 0.001 rad/s at the wheel (the emulated CMo-R drive).
    WheelMilliRadPerS,
    /// Motor revolutions per minute.
    MotorRpm,
    /// Motor encoder increments per second.
    MotorIncrementsPerS,
}

/// The unit of a drive's position objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionUnit {
    /// 1 µrad at the wheel.
    WheelMicroRad,
    /// Motor encoder increments.
    MotorIncrements,
}

/// The unit of a drive's acceleration objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccelerationUnit {
    /// 0.001 rad/s² at the wheel.
    WheelMilliRadPerS2,
    /// Motor rpm per second.
    MotorRpmPerS,
    /// Motor encoder increments per second².
    MotorIncrementsPerS2,
}

/// What a drive counts in, as a datasheet says it: the units, the gear and the encoder. In
/// files:
///
/// ```toml
/// gear_ratio = 30.0
/// encoder_counts_per_rev = 4096
/// velocity = "motor_rpm"            # wheel_milli_rad_per_s | motor_rpm | motor_increments_per_s
/// position = "motor_increments"     # wheel_micro_rad | motor_increments
/// acceleration = "motor_rpm_per_s"  # wheel_milli_rad_per_s2 | motor_rpm_per_s | motor_increments_per_s2
/// ```
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitSystem {
    /// Motor revolutions per wheel revolution (1 for a direct drive).
    pub gear_ratio: f64,
    /// Encoder increments per motor revolution (for the increment units).
    #[serde(default)]
    pub encoder_counts_per_rev: u32,
    /// Velocity objects.
    pub velocity: VelocityUnit,
    /// Position objects.
    pub position: PositionUnit,
    /// Acceleration objects.
    pub acceleration: AccelerationUnit,
}

impl UnitSystem {
    /// The emulated CMo-R drive: 0.001 rad/s, 1 µrad, 0.001 rad/s², all at the wheel.
    pub const CMOR: Self = Self {
        gear_ratio: 1.0,
        encoder_counts_per_rev: 0,
        velocity: VelocityUnit::WheelMilliRadPerS,
        position: PositionUnit::WheelMicroRad,
        acceleration: AccelerationUnit::WheelMilliRadPerS2,
    };

    /// The conversion factors; the error says which figure cannot be used.
    pub fn drive_units(&self) -> Result<DriveUnits, String> {
        if !(self.gear_ratio.is_finite() && self.gear_ratio > 0.0) {
            return Err(format!("gear_ratio {} must be a positive number", self.gear_ratio));
        }
        let uses_encoder = self.velocity == VelocityUnit::MotorIncrementsPerS
            || self.position == PositionUnit::MotorIncrements
            || self.acceleration == AccelerationUnit::MotorIncrementsPerS2;
        if uses_encoder && self.encoder_counts_per_rev == 0 {
            return Err("an increment unit needs encoder_counts_per_rev > 0".into());
        }
        let gear = self.gear_ratio;
        let counts = f64::from(self.encoder_counts_per_rev);
        // One wheel radian is gear/2π motor revolutions.
        let motor_rev_per_wheel_rad = gear / TAU;
        Ok(DriveUnits {
            velocity_counts_per_rad_s: match self.velocity {
                VelocityUnit::WheelMilliRadPerS => 1e3,
                VelocityUnit::MotorRpm => motor_rev_per_wheel_rad * 60.0,
                VelocityUnit::MotorIncrementsPerS => motor_rev_per_wheel_rad * counts,
            },
            position_counts_per_rad: match self.position {
                PositionUnit::WheelMicroRad => 1e6,
                PositionUnit::MotorIncrements => motor_rev_per_wheel_rad * counts,
            },
            acceleration_counts_per_rad_s2: match self.acceleration {
                AccelerationUnit::WheelMilliRadPerS2 => 1e3,
                AccelerationUnit::MotorRpmPerS => motor_rev_per_wheel_rad * 60.0,
                AccelerationUnit::MotorIncrementsPerS2 => motor_rev_per_wheel_rad * counts,
            },
        })
    }
}

/// Counts per SI unit at the wheel of a drive's velocity, position and acceleration objects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveUnits {
    /// 0x60FF, 0x606C counts per wheel rad/s.
    pub velocity_counts_per_rad_s: f64,
    /// 0x6064 counts per wheel rad.
    pub position_counts_per_rad: f64,
    /// 0x6084, 0x6085 counts per wheel rad/s².
    pub acceleration_counts_per_rad_s2: f64,
}

impl DriveUnits {
    /// The emulated CMo-R drive's.
    pub const CMOR: Self =
        Self { velocity_counts_per_rad_s: 1e3, position_counts_per_rad: 1e6, acceleration_counts_per_rad_s2: 1e3 };

    /// A wheel speed as the i32 count of a velocity object, rounded and saturated.
    #[inline]
    pub fn velocity_counts(&self, rad_s: f64) -> i32 {
        crate::counts::to_counts(rad_s, self.velocity_counts_per_rad_s, i64::from(i32::MIN), i64::from(i32::MAX)) as i32
    }

    /// A velocity object's count as a wheel speed.
    #[inline]
    pub fn velocity_rad_s(&self, counts: i64) -> f64 {
        counts as f64 / self.velocity_counts_per_rad_s
    }

    /// A wheel angle as the position counter reads it: modular, as an encoder counter wraps.
    #[inline]
    pub fn position_counts(&self, rad: f64) -> i32 {
        crate::counts::round_to_i64(rad * self.position_counts_per_rad) as i32
    }

    /// A difference of two position counts (taken with `wrapping_sub`) as wheel radians.
    #[inline]
    pub fn position_rad(&self, counts: i32) -> f64 {
        f64::from(counts) / self.position_counts_per_rad
    }

    /// A wheel acceleration as the u32 count of 0x6084/0x6085, rounded and saturated.
    pub fn acceleration_counts(&self, rad_s2: f64) -> u32 {
        crate::counts::to_counts(rad_s2, self.acceleration_counts_per_rad_s2, 0, i64::from(u32::MAX)) as u32
    }

    /// An acceleration object's count as a wheel acceleration.
    pub fn acceleration_rad_s2(&self, counts: u32) -> f64 {
        f64::from(counts) / self.acceleration_counts_per_rad_s2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cmor_system_is_the_cmor_units() {
        assert_eq!(UnitSystem::CMOR.drive_units(), Ok(DriveUnits::CMOR));
    }

    #[test]
    fn rpm_behind_a_gear_counts_motor_turns() {
        let units = UnitSystem { gear_ratio: 30.0, velocity: VelocityUnit::MotorRpm, ..UnitSystem::CMOR }
            .drive_units()
            .unwrap();
        // One wheel turn per second is 30 motor turns per second: 1800 rpm.
        assert_eq!(units.velocity_counts(TAU), 1800);
        assert!((units.velocity_rad_s(1800) - TAU).abs() < 1e-12);
    }

    #[test]
    fn increments_count_the_encoder_behind_the_gear() {
        let units = UnitSystem {
            gear_ratio: 20.0,
            encoder_counts_per_rev: 4096,
            velocity: VelocityUnit::MotorIncrementsPerS,
            position: PositionUnit::MotorIncrements,
            acceleration: AccelerationUnit::MotorIncrementsPerS2,
        }
        .drive_units()
        .unwrap();
        assert_eq!(units.position_counts(TAU), 20 * 4096);
        assert_eq!(units.velocity_counts(-TAU / 2.0), -10 * 4096);
        assert_eq!(units.acceleration_counts(TAU), 20 * 4096);
    }

    #[test]
    fn an_increment_unit_without_an_encoder_is_refused() {
        let system = UnitSystem { position: PositionUnit::MotorIncrements, ..UnitSystem::CMOR };
        assert!(system.drive_units().unwrap_err().contains("encoder_counts_per_rev"));
        assert!(UnitSystem { gear_ratio: f64::NAN, ..UnitSystem::CMOR }.drive_units().is_err());
    }
}
