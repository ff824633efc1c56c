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
//! [[network.drives.parameters]]
//! index = 0x2010
//! text = "wheel"
//! [[network.drives.parameters]]
//! index = 0x6083
//! value = 5000
//! bytes = 4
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// `[[network.drives.parameters]]`: further values written into every drive at start-up,
    /// in order, after the objects the controller itself configures (a vendor's limits, a
    /// label): what a DCF would hold for them.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub parameters: Vec<DriveParameter>,
}

/// One value written into every drive at start-up: a number of 1, 2 or 4 bytes (`value`,
/// `bytes`), or a text (`text`; longer than four bytes it goes by segmented or block download,
/// as `[network] long_sdo_transfer` says).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveParameter {
    /// The object's index.
    pub index: u16,
    /// Its sub-index.
    #[serde(default)]
    pub sub: u8,
    /// A number's value (two's complement for a signed one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<u32>,
    /// A number's width in bytes: 1, 2 or 4.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bytes: Option<u8>,
    /// A text (VISIBLE_STRING) instead of a number.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub text: Option<String>,
}

/// The longest text a parameter may be.
pub const MAX_PARAMETER_TEXT_BYTES: usize = 1024;

impl DriveParameter {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        match (&self.value, self.bytes, &self.text) {
            (Some(value), Some(bytes @ (1 | 2 | 4)), None) => {
                if bytes < 4 && u64::from(*value) >= 1 << (8 * u32::from(bytes)) {
                    return Err(ConfigError::new(key, format!("{value} does not fit in {bytes} bytes")));
                }
                Ok(())
            }
            (Some(_), Some(bytes), None) => {
                Err(ConfigError::new(key, format!("bytes = {bytes}: a number has 1, 2 or 4")))
            }
            (Some(_), None, None) => Err(ConfigError::new(key, "a value needs its width: bytes = 1, 2 or 4")),
            (None, None, Some(text)) if !text.is_empty() && text.len() <= MAX_PARAMETER_TEXT_BYTES => Ok(()),
            (None, None, Some(text)) => {
                Err(ConfigError::new(key, format!("a text of {} bytes: 1 to {MAX_PARAMETER_TEXT_BYTES}", text.len())))
            }
            _ => Err(ConfigError::new(key, "give either value and bytes, or text")),
        }
    }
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
            parameters: Vec::new(),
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
        for (i, parameter) in self.parameters.iter().enumerate() {
            parameter.validate(&format!("network.drives.parameters[{i}]"))?;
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

    #[test]
    fn a_parameter_is_a_number_with_its_width_or_a_text() {
        let parse = |text: &str| toml::from_str::<DriveDescription>(text).unwrap();
        let good = parse(
            "[[parameters]]\nindex = 0x2010\ntext = \"wheel\"\n[[parameters]]\nindex = 0x6083\nvalue = 5000\nbytes = 4\n",
        );
        good.validate().unwrap();
        assert_eq!(
            good.parameters[1],
            DriveParameter { index: 0x6083, sub: 0, value: Some(5000), bytes: Some(4), text: None }
        );
        for (text, reason) in [
            ("index = 0x6083\nvalue = 5000\n", "bytes"),
            ("index = 0x6083\nvalue = 300\nbytes = 1\n", "does not fit"),
            ("index = 0x2010\ntext = \"\"\n", "1 to"),
            ("index = 0x2010\ntext = \"a\"\nvalue = 1\nbytes = 1\n", "either"),
        ] {
            let error = parse(&format!("[[parameters]]\n{text}")).validate().unwrap_err();
            assert_eq!(error.key, "network.drives.parameters[0]");
            assert!(error.reason.contains(reason), "{text}: {}", error.reason);
        }
        assert!(toml::from_str::<DriveDescription>("[[parameters]]\nindex = 1\nvalu = 2\n").is_err(), "unknown key");
    }
}
