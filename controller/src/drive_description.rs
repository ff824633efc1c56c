//! `[network.drives]`: what the controller is told about the robot's drives, so that it can
//! configure real ones — who they should be (identity), what they count in (units behind a
//! gear), how their PDOs are to be sent. The default describes the emulated CMo-R drive.
//!
//! ```toml
//! [network.drives]
//! tpdo_transmission_type = 1
//! [network.drives.identity]
//! vendor_id = 0
//! product_code = 0x04020030
//! [network.drives.units]
//! gear_ratio = 30.0
//! encoder_counts_per_rev = 4096
//! velocity = "motor_rpm"
//! position = "motor_increments"
//! acceleration = "motor_rpm_per_s"
//! ```

use cmor_config_file::ConfigError;
use cmor_protocol::drive_profile::DriveProfile;
use cmor_protocol::units::UnitSystem;
use serde::{Deserialize, Serialize};

/// Who a drive must say it is (0x1018); each given field is checked at start-up, a mismatch
/// refuses to start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpectedIdentity {
    /// 0x1018:1.
    #[serde(default)]
    pub vendor_id: Option<u32>,
    /// 0x1018:2.
    #[serde(default)]
    pub product_code: Option<u32>,
    /// 0x1018:3.
    #[serde(default)]
    pub revision: Option<u32>,
}

impl ExpectedIdentity {
    /// The identity of the emulated drive of `profile`.
    pub fn of(profile: DriveProfile) -> Self {
        let facts = profile.facts();
        Self {
            vendor_id: Some(cmor_protocol::dictionary::VENDOR_ID),
            product_code: Some(facts.product_code),
            revision: Some(facts.revision),
        }
    }
}

/// The robot's four drives, as the controller is to configure them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveDescription {
    /// Who they must be.
    pub identity: ExpectedIdentity,
    /// What their velocity, position and acceleration objects count.
    pub units: UnitSystem,
    /// RPDO1's transmission type: 0–240 applies the target at the next SYNC, 254/255 at once.
    pub rpdo_transmission_type: u8,
    /// TPDO1's and TPDO2's: every n-th SYNC (1–240), or event-driven (254/255).
    pub tpdo_transmission_type: u8,
    /// The TPDOs' event timer (for event-driven types); 0 = none.
    pub tpdo_event_timer_ms: u16,
}

impl Default for DriveDescription {
    fn default() -> Self {
        Self::of(DriveProfile::Cmor)
    }
}

impl DriveDescription {
    /// The description that matches the emulated drive of `profile`.
    pub fn of(profile: DriveProfile) -> Self {
        Self {
            identity: ExpectedIdentity::of(profile),
            units: profile.facts().units,
            rpdo_transmission_type: 1,
            tpdo_transmission_type: 1,
            tpdo_event_timer_ms: 0,
        }
    }

    /// Usable units and transmission types; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.units.drive_units().map_err(|reason| ConfigError::new("network.drives.units", reason))?;
        let rpdo = self.rpdo_transmission_type;
        if !(rpdo <= 240 || rpdo >= 254) {
            return Err(ConfigError::new(
                "network.drives.rpdo_transmission_type",
                format!("{rpdo} is reserved (0–240, 254, 255)"),
            ));
        }
        let tpdo = self.tpdo_transmission_type;
        if !((1..=240).contains(&tpdo) || tpdo >= 254) {
            return Err(ConfigError::new(
                "network.drives.tpdo_transmission_type",
                format!("{tpdo} is not one a TPDO of this controller's can use (1–240, 254, 255)"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vendor_description_parses_with_hex_identity_and_named_units() {
        let text = "[identity]\nproduct_code = 0x04020030\n[units]\ngear_ratio = 30.0\nencoder_counts_per_rev = \
                    4096\nvelocity = \"motor_rpm\"\nposition = \"motor_increments\"\nacceleration = \
                    \"motor_rpm_per_s\"\n";
        let description: DriveDescription = toml::from_str(text).unwrap();
        assert_eq!(
            description.identity,
            ExpectedIdentity { vendor_id: None, product_code: Some(0x0402_0030), revision: None }
        );
        assert_eq!(description.units, DriveProfile::VendorRpm.facts().units);
        description.validate().unwrap();
    }

    #[test]
    fn unknown_units_and_reserved_transmission_types_are_refused() {
        assert!(toml::from_str::<DriveDescription>("[units]\ngear_ratio = 1.0\nvelocity = \"rps\"\nposition = \"wheel_micro_rad\"\nacceleration = \"wheel_milli_rad_per_s2\"\n").is_err());
        let description = DriveDescription { tpdo_transmission_type: 0, ..DriveDescription::default() };
        assert_eq!(description.validate().unwrap_err().key, "network.drives.tpdo_transmission_type");
    }
}
