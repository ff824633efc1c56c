//! Electronic data sheets (CiA 306 EDS, INI format) of this robot's nodes, generated from their
//! object dictionary tables ([`crate::drive_dictionary`], [`crate::sensor_dictionary`]), so
//! CANopen tools (the Python `canopen` package, CANopen configurators) see exactly what the
//! emulated nodes serve. `docs/cmor-drive.eds`, `docs/cmor-force-sensor.eds`,
//! `docs/cmor-pose-source.eds` and `docs/cmor-gyro.eds` are this output, checked in; a test fails when they differ
//! (`CMOR_BLESS=1 cargo test -p cmor-protocol eds` rewrites them).

use std::fmt::Write as _;

use crate::dictionary::{DefaultValue, Entry, Object};
use crate::drive_dictionary::drive_objects;
use crate::drive_profile::DriveProfile;
use crate::sensor_dictionary::{
    DEFAULT_FORCE_SYNCS_PER_SAMPLE, FORCE_SENSOR_PRODUCT_CODE, GYRO_PRODUCT_CODE, POSE_SOURCE_PRODUCT_CODE,
    REVISION as SENSOR_REVISION, force_sensor_objects, gyro_objects, pose_source_objects,
};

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
        DefaultValue::Text(text) => text.into(),
    }
}

fn write_entry(text: &mut String, section: &str, entry: &Entry) {
    let _ = writeln!(text, "[{section}]");
    if entry.unit.is_empty() {
        let _ = writeln!(text, "ParameterName={}", entry.name);
    } else {
        let _ = writeln!(text, "ParameterName={} [{}]", entry.name, entry.unit);
    }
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

/// What an EDS says about a device besides its objects.
struct Device<'a> {
    file_name: &'a str,
    description: &'a str,
    product_name: &'static str,
    product_number: u32,
    revision: u32,
    rx_pdos: u8,
    tx_pdos: u8,
    objects: Vec<Object>,
}

/// The EDS of a wheel drive of `profile` (any node id: node-dependent values use `$NODEID`).
pub fn drive_eds(profile: DriveProfile) -> String {
    let facts = profile.facts();
    let description = format!(
        "{} (CiA 402, cyclic synchronous velocity; drive profile `{}`), as emulated by cmor-hil",
        facts.device_name, facts.name
    );
    eds(&Device {
        file_name: facts.eds_file,
        description: &description,
        product_name: facts.device_name,
        product_number: facts.product_code,
        revision: facts.revision,
        rx_pdos: 1,
        tx_pdos: 2,
        objects: drive_objects(profile),
    })
}

/// The EDS of a wheel's force-sensor node, its TPDO at the default rate.
pub fn force_sensor_eds() -> String {
    eds(&Device {
        file_name: "cmor-force-sensor.eds",
        description: "CMo-R magnet-group force sensor (three groups per wheel), as emulated by cmor-hil",
        product_name: "CMo-R force sensor",
        product_number: FORCE_SENSOR_PRODUCT_CODE,
        revision: SENSOR_REVISION,
        rx_pdos: 0,
        tx_pdos: 1,
        objects: force_sensor_objects(DEFAULT_FORCE_SYNCS_PER_SAMPLE),
    })
}

/// The EDS of the pose source (the localisation's CANopen node).
pub fn pose_source_eds() -> String {
    eds(&Device {
        file_name: "cmor-pose-source.eds",
        description: "CMo-R pose source (planar pose fixes with their age), as emulated by cmor-hil",
        product_name: "CMo-R pose source",
        product_number: POSE_SOURCE_PRODUCT_CODE,
        revision: SENSOR_REVISION,
        rx_pdos: 0,
        tx_pdos: 2,
        objects: pose_source_objects(),
    })
}

/// The EDS of the yaw-rate gyro.
pub fn gyro_eds() -> String {
    eds(&Device {
        file_name: "cmor-gyro.eds",
        description: "CMo-R yaw-rate gyro (rate and integrated angle on every SYNC), as emulated by cmor-hil",
        product_name: "CMo-R gyro",
        product_number: GYRO_PRODUCT_CODE,
        revision: SENSOR_REVISION,
        rx_pdos: 0,
        tx_pdos: 1,
        objects: gyro_objects(),
    })
}

fn eds(device: &Device<'_>) -> String {
    let objects = &device.objects;
    let mut text = String::new();
    let _ = write!(
        text,
        "[FileInfo]\nFileName={}\nFileVersion=1\nFileRevision=0\nEDSVersion=4.0\nDescription={}\n\
         CreatedBy=cmor-protocol (generated from its dictionary tables)\n\n",
        device.file_name, device.description
    );
    let _ = write!(
        text,
        "[DeviceInfo]\nVendorName=cmor-hil\nVendorNumber=0x0\nProductName={}\nProductNumber=0x{:X}\n\
         RevisionNumber=0x{:X}\nOrderCode=\n\
         BaudRate_10=0\nBaudRate_20=0\nBaudRate_50=0\nBaudRate_125=1\nBaudRate_250=1\nBaudRate_500=1\n\
         BaudRate_800=0\nBaudRate_1000=1\nSimpleBootUpMaster=0\nSimpleBootUpSlave=1\nGranularity=8\n\
         DynamicChannelsSupported=0\nGroupMessaging=0\nNrOfRXPDO={}\nNrOfTXPDO={}\nLSS_Supported=0\n\n",
        device.product_name, device.product_number, device.revision, device.rx_pdos, device.tx_pdos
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
    for index in &manufacturer {
        if let Some(object) = objects.iter().find(|o| o.index == *index) {
            write_object(&mut text, object);
        }
    }
    text
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    /// Each checked-in EDS with its generator and its objects.
    fn devices() -> Vec<(&'static str, String, Vec<Object>)> {
        let mut devices: Vec<_> = DriveProfile::ALL
            .into_iter()
            .map(|profile| (profile.facts().eds_file, drive_eds(profile), drive_objects(profile)))
            .collect();
        devices.extend([
            ("cmor-force-sensor.eds", force_sensor_eds(), force_sensor_objects(DEFAULT_FORCE_SYNCS_PER_SAMPLE)),
            ("cmor-pose-source.eds", pose_source_eds(), pose_source_objects()),
            ("cmor-gyro.eds", gyro_eds(), gyro_objects()),
        ]);
        devices
    }

    #[test]
    fn checked_in_eds_files_are_what_the_dictionaries_generate() {
        for (file, generated, _) in devices() {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs").join(file);
            if std::env::var_os("CMOR_BLESS").is_some() {
                std::fs::write(&path, &generated).unwrap();
            }
            let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
            assert!(checked_in == generated, "docs/{file} is stale: CMOR_BLESS=1 cargo test -p cmor-protocol eds");
        }
    }

    #[test]
    fn every_object_is_listed_once_and_described() {
        for (file, text, objects) in devices() {
            for object in objects {
                let header = format!("[{:04X}]", object.index);
                assert_eq!(text.matches(&header).count(), 1, "{file} {header}");
                // Object lists read `<n>=0x<index>`; a default value of the same number does not count.
                let listed = text
                    .lines()
                    .filter(|line| {
                        line.split_once('=').is_some_and(|(key, value)| {
                            key.bytes().all(|b| b.is_ascii_digit()) && value == format!("0x{:04X}", object.index)
                        })
                    })
                    .count();
                assert_eq!(listed, 1, "{file} {header} listed once");
            }
        }
        assert!(drive_eds(DriveProfile::Cmor).contains("[1800sub1]\nParameterName=COB-ID\nObjectType=0x7\nDataType=0x0007\nAccessType=rw\nDefaultValue=$NODEID+0x180\n"));
        assert!(drive_eds(DriveProfile::VendorRpm).contains("[1801sub1]\nParameterName=COB-ID\nObjectType=0x7\nDataType=0x0007\nAccessType=rw\nDefaultValue=$NODEID+0x80000280\n"));
        assert!(force_sensor_eds().contains("[2100sub1]\nParameterName=magnet_group_1_force [0.1 N]\n"));
        assert!(pose_source_eds().contains("[1801sub2]\nParameterName=Transmission type\nObjectType=0x7\nDataType=0x0005\nAccessType=const\nDefaultValue=0xFE\n"));
    }
}
