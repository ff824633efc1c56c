//! The kinds of CiA 402 drive the bench emulates. Real drives differ in the ways that break a
//! controller set up for another one: the units they count in, the PDO mapping and
//! transmission types they start with, and which optional objects they have. Each profile's
//! dictionary ([`crate::drive_dictionary`]) and EDS are generated from what is said here.

use crate::units::{AccelerationUnit, PositionUnit, UnitSystem, VelocityUnit};

/// A drive model; in files by its name (`vendor-rpm`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriveProfile {
    /// The CMo-R's drive as the bench always emulated it: SI-based units at the wheel, the
    /// controller's PDO map as its default.
    #[default]
    Cmor,
    /// A vendor-style drive counting motor rpm behind a 30:1 gear and 4096-increment encoder
    /// positions, which it states in CiA 402's factor group (0x6091, 0x608F); its default PDOs
    /// are event-driven (type 255), RPDO1 the controlword only, TPDO1 the statusword only,
    /// TPDO2 off.
    VendorRpm,
    /// A vendor-style drive counting encoder increments (4096 per motor turn) behind a 20:1
    /// gear; no quick-stop deceleration object (0x6085) and no supported-modes object
    /// (0x6502); its TPDO2 maps position and statusword, the same length as the CMo-R's
    /// position and torque.
    VendorIncrements,
}

/// What a profile is, besides its dictionary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileFacts {
    /// Its name in files (`vendor-rpm`).
    pub name: &'static str,
    /// 0x1008.
    pub device_name: &'static str,
    /// 0x1009.
    pub hardware_version: &'static str,
    /// 0x100A.
    pub software_version: &'static str,
    /// 0x1018:2.
    pub product_code: u32,
    /// 0x1018:3.
    pub revision: u32,
    /// What its velocity, position and acceleration objects count.
    pub units: UnitSystem,
    /// Whether it has 0x6085 (else only 0x6084, the profile deceleration).
    pub has_quick_stop_deceleration: bool,
    /// Whether it has 0x6502.
    pub has_supported_drive_modes: bool,
    /// Whether it has the factor group's gear ratio (0x6091) and encoder resolution (0x608F).
    pub has_factor_group: bool,
    /// Its EDS file name under `docs/`.
    pub eds_file: &'static str,
}

impl DriveProfile {
    /// Every profile.
    pub const ALL: [Self; 3] = [Self::Cmor, Self::VendorRpm, Self::VendorIncrements];

    /// The profile named `name` in a file.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.facts().name == name)
    }

    /// What it is.
    pub fn facts(self) -> ProfileFacts {
        match self {
            Self::Cmor => ProfileFacts {
                name: "cmor",
                device_name: "CMo-R wheel drive",
                hardware_version: "emulated",
                software_version: env!("CARGO_PKG_VERSION"),
                product_code: 0x0402_0001,
                revision: 0x0001_0000,
                units: UnitSystem::CMOR,
                has_quick_stop_deceleration: true,
                has_supported_drive_modes: true,
                has_factor_group: false,
                eds_file: "cmor-drive.eds",
            },
            Self::VendorRpm => ProfileFacts {
                name: "vendor-rpm",
                device_name: "VR-30 servo drive (emulated)",
                hardware_version: "B",
                software_version: "4.2.1",
                product_code: 0x0402_0030,
                revision: 0x0004_0002,
                units: UnitSystem {
                    gear_ratio: 30.0,
                    encoder_counts_per_rev: 4096,
                    velocity: VelocityUnit::MotorRpm,
                    position: PositionUnit::MotorIncrements,
                    acceleration: AccelerationUnit::MotorRpmPerS,
                },
                has_quick_stop_deceleration: true,
                has_supported_drive_modes: true,
                has_factor_group: true,
                eds_file: "vendor-rpm-drive.eds",
            },
            Self::VendorIncrements => ProfileFacts {
                name: "vendor-increments",
                device_name: "VI-20 servo drive (emulated)",
                hardware_version: "2",
                software_version: "1.07",
                product_code: 0x0402_0020,
                revision: 0x0001_0007,
                units: UnitSystem {
                    gear_ratio: 20.0,
                    encoder_counts_per_rev: 4096,
                    velocity: VelocityUnit::MotorIncrementsPerS,
                    position: PositionUnit::MotorIncrements,
                    acceleration: AccelerationUnit::MotorIncrementsPerS2,
                },
                has_quick_stop_deceleration: false,
                has_supported_drive_modes: false,
                has_factor_group: false,
                eds_file: "vendor-increments-drive.eds",
            },
        }
    }
}

impl std::fmt::Display for DriveProfile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.facts().name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_profile_is_found_by_its_name_and_has_usable_units() {
        for profile in DriveProfile::ALL {
            assert_eq!(DriveProfile::from_name(profile.facts().name), Some(profile));
            profile.facts().units.drive_units().unwrap();
        }
        assert_eq!(DriveProfile::from_name("cmor-x"), None);
    }
}
