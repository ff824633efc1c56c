//! The names an EDS (CiA 306) gives a device's entries, for messages: what an integrator reads
//! in the vendor's file, not what CiA 301/402 call the object in general.
//!
//! An EDS is an INI file: `[1018]` an object, `[1018sub2]` one of its entries, each with its
//! `ParameterName=`. A record's entry is named with its object's name before it
//! ("Identity object: Product code"); a variable by its own.

use std::collections::BTreeMap;

use crate::cia301::sdo::ObjectAddress;

/// Every entry's name in one EDS.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ObjectNames(BTreeMap<ObjectAddress, String>);

/// What a section header `[...]` names: an object, or one of its sub-indices.
fn section_address(header: &str) -> Option<(u16, Option<u8>)> {
    let name = header.trim().strip_prefix('[')?.strip_suffix(']')?.to_ascii_lowercase();
    match name.split_once("sub") {
        Some((index, sub)) => Some((u16::from_str_radix(index, 16).ok()?, Some(u8::from_str_radix(sub, 16).ok()?))),
        None if name.len() == 4 => Some((u16::from_str_radix(&name, 16).ok()?, None)),
        None => None,
    }
}

impl ObjectNames {
    /// The names in an EDS's text. Sections that are not entries (`[FileInfo]`,
    /// `[MandatoryObjects]`, …) and lines that are not `key=value` are passed over: a name is
    /// for a message, and a file that lacks one still names the rest.
    pub fn from_eds(text: &str) -> Self {
        let mut objects: BTreeMap<u16, String> = BTreeMap::new();
        let mut entries: Vec<(u16, u8, String)> = Vec::new();
        let mut section = None;
        for line in text.lines() {
            let line = line.trim();
            if line.starts_with('[') {
                section = section_address(line);
                continue;
            }
            let Some((key, value)) = line.split_once('=') else { continue };
            if !key.trim().eq_ignore_ascii_case("ParameterName") {
                continue;
            }
            let value = value.trim().to_string();
            match section {
                Some((index, None)) => {
                    objects.insert(index, value);
                }
                Some((index, Some(sub))) => entries.push((index, sub, value)),
                None => {}
            }
        }
        let mut names = BTreeMap::new();
        for (index, sub, name) in entries {
            let full = match objects.get(&index) {
                Some(object) => format!("{object}: {name}"),
                None => name,
            };
            names.insert(ObjectAddress { index, sub }, full);
        }
        // An object without sub-index sections is a variable: its name is sub-index 0's.
        for (index, name) in objects {
            names.entry(ObjectAddress { index, sub: 0 }).or_insert(name);
        }
        Self(names)
    }

    /// The entry's name, if the EDS has it.
    pub fn get(&self, address: ObjectAddress) -> Option<&str> {
        self.0.get(&address).map(String::as_str)
    }

    /// How many entries are named.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive_profile::DriveProfile;
    use crate::eds::drive_eds;

    #[test]
    fn variables_and_record_entries_are_named_as_the_eds_names_them() {
        let names = ObjectNames::from_eds(&drive_eds(DriveProfile::VendorRpm));
        let name = |index, sub| names.get(ObjectAddress { index, sub });
        assert_eq!(name(0x2010, 0), Some("Axis label"));
        assert_eq!(name(0x1008, 0), Some("Manufacturer device name"));
        assert_eq!(name(0x1018, 2), Some("Identity object: Product code"));
        assert_eq!(name(0x6085, 0), Some("Quick stop deceleration"));
        assert_eq!(name(0x7000, 0), None, "not in the file");
        assert!(names.len() > 60);
    }

    #[test]
    fn a_broken_file_still_names_what_it_can() {
        let names = ObjectNames::from_eds(
            "[FileInfo]\nParameterName=x\n[zz]\nParameterName=y\ngarbage\n[2000]\nParameterName = Speed limit \n[2001sub1]\nParameterName=Orphan\n",
        );
        assert_eq!(names.get(ObjectAddress { index: 0x2000, sub: 0 }), Some("Speed limit"));
        assert_eq!(names.get(ObjectAddress { index: 0x2001, sub: 1 }), Some("Orphan"));
        assert_eq!(names.len(), 2);
    }
}
