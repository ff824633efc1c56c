//! Device configuration files (CiA 306 DCF): a device's EDS with the values a master configured
//! into it (`ParameterValue=` in each configured entry's section) and its commissioning
//! (`[DeviceComissioning]`: node id, name, bitrate). The record of what a drive was told, in the
//! format CANopen tools load.

use std::fmt::Write as _;

use crate::cia301::NodeId;
use crate::cia301::sdo::ObjectAddress;

/// A value configured into an entry: a number, or a text (VISIBLE_STRING).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParameterValue {
    /// An integer of up to four bytes.
    Number(u32),
    /// A text.
    Text(String),
}

impl std::fmt::Display for ParameterValue {
    /// As a DCF's `ParameterValue=` writes it: a number in hex, a text as it is.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Number(value) => write!(f, "0x{value:X}"),
            Self::Text(text) => f.write_str(text),
        }
    }
}

/// Why a DCF could not be made from an EDS.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DcfError {
    /// A configured object has no section in the EDS (the EDS is not this device's).
    #[error("the EDS has no section for 0x{index:04X}:{sub:02X}, which was configured")]
    MissingObject {
        /// The object's index.
        index: u16,
        /// Its sub-index.
        sub: u8,
    },
}

/// Whether a section header names an entry: `[1400sub1]` a sub-index, in hex (tools write the
/// digits and `sub` in either case); `[1017]` a variable (`as_variable`, for sub-index 0 of an
/// object without sub-index sections).
fn is_section_of(header: &str, address: ObjectAddress, as_variable: bool) -> bool {
    let name = header.trim().trim_start_matches('[').trim_end_matches(']').to_ascii_lowercase();
    let index = format!("{:04x}", address.index);
    match name.split_once("sub") {
        Some((object, sub)) => object == index && u8::from_str_radix(sub, 16).ok() == Some(address.sub),
        None => as_variable && name == index && address.sub == 0,
    }
}

/// The DCF of node `node` (`name`, on a bus of `bitrate_kbps`) from its EDS text and the values
/// written to it, each `(object, value)`. A value replaces any `ParameterValue` the EDS had.
pub fn dcf(
    eds: &str,
    node: NodeId,
    name: &str,
    bitrate_kbps: u32,
    values: &[(ObjectAddress, ParameterValue)],
) -> Result<String, DcfError> {
    let mut sections: Vec<(String, Vec<String>)> = vec![(String::new(), Vec::new())];
    for line in eds.lines() {
        if line.trim_start().starts_with('[') {
            sections.push((line.trim().to_string(), Vec::new()));
        } else if let Some((_, lines)) = sections.last_mut() {
            lines.push(line.to_string());
        }
    }
    for (address, value) in values {
        let address = *address;
        // A record's sub-index 0 has a section of its own; a variable is the object's section.
        let position = sections
            .iter()
            .position(|(header, _)| is_section_of(header, address, false))
            .or_else(|| sections.iter().position(|(header, _)| is_section_of(header, address, true)))
            .ok_or(DcfError::MissingObject { index: address.index, sub: address.sub })?;
        let lines = &mut sections[position].1;
        lines.retain(|line| !line.trim_start().to_ascii_lowercase().starts_with("parametervalue"));
        // After the keys, before the blank line that ends the section.
        let at = lines.iter().rposition(|line| !line.trim().is_empty()).map_or(0, |i| i + 1);
        lines.insert(at, format!("ParameterValue={value}"));
    }
    let mut text = String::new();
    for (header, lines) in sections.iter().filter(|(header, _)| !header.eq_ignore_ascii_case("[DeviceComissioning]")) {
        if !header.is_empty() {
            let _ = writeln!(text, "{header}");
        }
        for line in lines {
            let _ = writeln!(text, "{line}");
        }
    }
    if !text.ends_with("\n\n") {
        text.push('\n');
    }
    let _ = write!(
        text,
        "[DeviceComissioning]\nNodeID=0x{:02X}\nNodeName={name}\nBaudrate={bitrate_kbps}\nNetNumber=0\nCANopenManager=0\n",
        node.get()
    );
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive_profile::DriveProfile;
    use crate::eds::drive_eds;

    const NODE: NodeId = NodeId::from_const(5);

    #[test]
    fn configured_values_land_in_their_sections_and_the_node_is_commissioned() {
        let values = [
            (ObjectAddress { index: 0x1017, sub: 0 }, ParameterValue::Number(50)),
            (ObjectAddress { index: 0x1800, sub: 1 }, ParameterValue::Number(0x185)),
            (ObjectAddress { index: 0x1A00, sub: 0 }, ParameterValue::Number(2)),
            (ObjectAddress { index: 0x1A00, sub: 2 }, ParameterValue::Number(0x606C_0020)),
            (ObjectAddress { index: 0x2010, sub: 0 }, ParameterValue::Text("front-left wheel".into())),
        ];
        let text = dcf(&drive_eds(DriveProfile::VendorRpm), NODE, "front_left", 1000, &values).unwrap();
        let section = |name: &str| {
            let start = text.find(&format!("[{name}]\n")).unwrap();
            text[start..].split("\n\n").next().unwrap().to_string()
        };
        assert!(section("1017").ends_with("ParameterValue=0x32"), "{}", section("1017"));
        assert!(section("1800sub1").ends_with("ParameterValue=0x185"));
        assert!(section("1A00sub2").ends_with("ParameterValue=0x606C0020"));
        assert!(section("1A00sub0").ends_with("ParameterValue=0x2"), "a record's sub 0 in its own section");
        assert!(section("2010").ends_with("ParameterValue=front-left wheel"), "a text as it is");
        assert!(!section("1A00").contains("ParameterValue"));
        assert!(text.ends_with(
            "[DeviceComissioning]\nNodeID=0x05\nNodeName=front_left\nBaudrate=1000\nNetNumber=0\nCANopenManager=0\n"
        ));
    }

    #[test]
    fn an_object_the_eds_does_not_have_is_an_error() {
        let values = [(ObjectAddress { index: 0x6085, sub: 0 }, ParameterValue::Number(1))];
        assert_eq!(
            dcf(&drive_eds(DriveProfile::VendorIncrements), NODE, "x", 1000, &values),
            Err(DcfError::MissingObject { index: 0x6085, sub: 0 })
        );
    }

    #[test]
    fn section_names_match_in_either_case() {
        let address = ObjectAddress { index: 0x1A00, sub: 10 };
        assert!(is_section_of("[1a00SubA]", address, false));
        assert!(is_section_of("[1A00sub10]", ObjectAddress { sub: 0x10, ..address }, false));
        assert!(!is_section_of("[1A00]", address, true));
        assert!(is_section_of("[1017]", ObjectAddress { index: 0x1017, sub: 0 }, true));
    }
}
