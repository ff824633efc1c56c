//! The wheel drive's electronic data sheet (CiA 306 EDS, INI format) generated from its object
//! dictionary table ([`crate::drive_dictionary`]), so CANopen tools (the Python `canopen`
//! package, CANopen configurators) see exactly what the emulated drive serves.
//! `docs/cmor-drive.eds` is this output, checked in; a test fails when the two differ
//! (`CMOR_BLESS=1 cargo test -p cmor-protocol eds` rewrites it).

use std::fmt::Write as _;

use crate::drive_dictionary::{DefaultValue, Entry, Object, drive_objects};

/// CiA 306 §4.6.3: 7 = VAR, 8 = ARRAY, 9 = RECORD.
const OBJECT_TYPE_VAR: u8 = 0x7;
const OBJECT_TYPE_RECORD: u8 = 0x9;

/// The mandatory objects of CiA 301 §7.4.
const MANDATORY: [u16; 3] = [0x1000, 0x1001, 0x1018];

fn default_value(default: DefaultValue) -> String {
    match default {
        DefaultValue::Value(v) => format!("0x{v:X}"),
        // CiA 306 §4.6.3: node-dependent values are written relative to $NODEID.
        DefaultValue::NodeIdPlus(0) => "$NODEID+0x0".into(),
        DefaultValue::NodeIdPlus(base) => format!("$NODEID+0x{base:X}"),
        DefaultValue::Live => "0".into(),
    }
}

fn write_entry(text: &mut String, section: &str, entry: &Entry) {
    let _ = writeln!(text, "[{section}]");
    let _ = writeln!(text, "ParameterName={}", entry.name);
    let _ = writeln!(text, "ObjectType=0x{OBJECT_TYPE_VAR:X}");
    let _ = writeln!(text, "DataType=0x{:04X}", entry.data_type.code());
    let _ = writeln!(text, "AccessType={}", entry.access.eds_name());
    let _ = writeln!(text, "DefaultValue={}", default_value(entry.default));
    let _ = writeln!(text, "PDOMapping={}", u8::from(entry.pdo_mappable));
    text.push('\n');
}

fn write_object(text: &mut String, object: &Object) {
    if object.is_variable() {
        write_entry(text, &format!("{:04X}", object.index), &object.entries[0]);
        return;
    }
    let _ = writeln!(text, "[{:04X}]", object.index);
    let _ = writeln!(text, "ParameterName={}", object.name);
    let _ = writeln!(text, "ObjectType=0x{OBJECT_TYPE_RECORD:X}");
    let _ = writeln!(text, "SubNumber={}", object.entries.len());
    text.push('\n');
    for entry in &object.entries {
        write_entry(text, &format!("{:04X}sub{}", object.index, entry.sub), entry);
    }
}

fn object_list(text: &mut String, section: &str, indices: &[u16]) {
    let _ = writeln!(text, "[{section}]");
    let _ = writeln!(text, "SupportedObjects={}", indices.len());
    for (i, index) in indices.iter().enumerate() {
        let _ = writeln!(text, "{}=0x{index:04X}", i + 1);
    }
    text.push('\n');
}

/// The EDS of a wheel drive (any node id: node-dependent values use `$NODEID`).
pub fn drive_eds() -> String {
    let objects = drive_objects();
    let mut text = String::new();
    text.push_str(
        "[FileInfo]\nFileName=cmor-drive.eds\nFileVersion=1\nFileRevision=0\nEDSVersion=4.0\n\
         Description=CMo-R wheel drive (CiA 402, cyclic synchronous velocity), as emulated by cmor-hil\n\
         CreatedBy=cmor-protocol (generated from drive_dictionary.rs)\n\n",
    );
    text.push_str(
        "[DeviceInfo]\nVendorName=cmor-hil\nVendorNumber=0x0\nProductName=CMo-R wheel drive\n\
         ProductNumber=0x4020001\nRevisionNumber=0x10000\nOrderCode=\n\
         BaudRate_10=0\nBaudRate_20=0\nBaudRate_50=0\nBaudRate_125=1\nBaudRate_250=1\nBaudRate_500=1\n\
         BaudRate_800=0\nBaudRate_1000=1\nSimpleBootUpMaster=0\nSimpleBootUpSlave=1\nGranularity=8\n\
         DynamicChannelsSupported=0\nGroupMessaging=0\nNrOfRXPDO=1\nNrOfTXPDO=2\nLSS_Supported=0\n\n",
    );
    text.push_str(
        "[DummyUsage]\nDummy0001=0\nDummy0002=0\nDummy0003=0\nDummy0004=0\nDummy0005=0\nDummy0006=0\nDummy0007=0\n\n",
    );
    let indices: Vec<u16> = objects.iter().map(|o| o.index).collect();
    let optional: Vec<u16> = indices.iter().copied().filter(|i| !MANDATORY.contains(i) && *i < 0x2000).collect();
    let manufacturer: Vec<u16> = indices.iter().copied().filter(|i| (0x2000..0x6000).contains(i)).collect();
    let profile: Vec<u16> = indices.iter().copied().filter(|i| *i >= 0x6000).collect();
    object_list(&mut text, "MandatoryObjects", &MANDATORY);
    for index in MANDATORY {
        if let Some(object) = objects.iter().find(|o| o.index == index) {
            write_object(&mut text, object);
        }
    }
    // Device-profile objects (0x6000..) are "optional" in CiA 306's sense.
    let optional_all: Vec<u16> = optional.iter().chain(&profile).copied().collect();
    object_list(&mut text, "OptionalObjects", &optional_all);
    for index in &optional_all {
        if let Some(object) = objects.iter().find(|o| o.index == *index) {
            write_object(&mut text, object);
        }
    }
    object_list(&mut text, "ManufacturerObjects", &manufacturer);
    text
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    const CHECKED_IN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/cmor-drive.eds");

    #[test]
    fn checked_in_eds_is_what_the_dictionary_generates() {
        let generated = drive_eds();
        if std::env::var_os("CMOR_BLESS").is_some() {
            std::fs::write(CHECKED_IN, &generated).unwrap();
        }
        let checked_in = std::fs::read_to_string(Path::new(CHECKED_IN)).unwrap_or_default();
        assert!(checked_in == generated, "docs/cmor-drive.eds is stale: CMOR_BLESS=1 cargo test -p cmor-protocol eds");
    }

    #[test]
    fn every_object_is_listed_once_and_described() {
        let text = drive_eds();
        for object in drive_objects() {
            let header = format!("[{:04X}]", object.index);
            assert_eq!(text.matches(&header).count(), 1, "{header}");
            assert_eq!(text.matches(&format!("=0x{:04X}\n", object.index)).count(), 1, "{header} listed once");
        }
        assert!(text.contains("[1800sub1]\nParameterName=COB-ID\nObjectType=0x7\nDataType=0x0007\nAccessType=const\nDefaultValue=$NODEID+0x180\n"));
    }
}
