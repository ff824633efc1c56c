//! The object dictionary of a wheel drive (CiA 301 §7.4, CiA 402 §6), per drive profile, as one
//! table: what the emulated drive serves by SDO, and what its EDS under `docs/` describes
//! (CiA 306), so the two cannot drift apart. The PDO parameters are the profile's power-on
//! values, writable in pre-operational as on real drives.

use crate::cia301::heartbeat::{CONSUMER_TIME_INDEX, PRODUCER_TIME_INDEX};
use crate::cia402::objects;
pub use crate::dictionary::{Access, DataType, DefaultValue, Entry, Object};
use crate::dictionary::{PdoDefault, identity, pdo_objects, record, var};
use crate::drive_profile::DriveProfile;

/// CiA 402 drive, no additional information (§6: device type = 0x0002_0192: profile 402,
/// functionality bits for a servo drive).
pub const DEVICE_TYPE: u32 = 0x0002_0192;

/// A text the integrator may write (the drive keeps it until reset).
pub const AXIS_LABEL_INDEX: u16 = 0x2010;

/// 0x6502 bit 8: cyclic synchronous velocity, the only mode the emulated drives run.
pub const SUPPORTED_DRIVE_MODES: u32 = 1 << 8;

const CONTROLWORD: u32 = 0x6040_0010;
const STATUSWORD: u32 = 0x6041_0010;
const TARGET_VELOCITY: u32 = 0x60FF_0020;
const VELOCITY_ACTUAL: u32 = 0x606C_0020;
const POSITION_ACTUAL: u32 = 0x6064_0020;
const TORQUE_ACTUAL: u32 = 0x6077_0010;

/// A profile's RPDO1, TPDO1 and TPDO2 at power-on.
pub fn default_pdos(profile: DriveProfile) -> [PdoDefault<'static>; 3] {
    let pdo = |valid, transmission, mapping| PdoDefault { valid, transmission, mapping, configurable: true };
    match profile {
        // Synchronous (type 1): the target applies and the actual values are sampled at SYNC.
        DriveProfile::Cmor => [
            pdo(true, 1, &[CONTROLWORD, TARGET_VELOCITY]),
            pdo(true, 1, &[STATUSWORD, VELOCITY_ACTUAL]),
            pdo(true, 1, &[POSITION_ACTUAL, TORQUE_ACTUAL]),
        ],
        DriveProfile::VendorRpm => {
            [pdo(true, 255, &[CONTROLWORD]), pdo(true, 255, &[STATUSWORD]), pdo(false, 255, &[POSITION_ACTUAL])]
        }
        DriveProfile::VendorIncrements => [
            pdo(true, 255, &[CONTROLWORD, TARGET_VELOCITY]),
            pdo(true, 254, &[STATUSWORD, VELOCITY_ACTUAL]),
            pdo(true, 1, &[POSITION_ACTUAL, STATUSWORD]),
        ],
    }
}

/// Every object of a wheel drive of `profile`, by index.
pub fn drive_objects(profile: DriveProfile) -> Vec<Object> {
    use Access::{Const, Ro, Rw, Rww};
    use DataType::{I8, I16, I32, U8, U16, U32, VisibleString};
    use DefaultValue::{Live, Text, Value};
    let facts = profile.facts();
    let mut objects = vec![
        var(0x1000, "Device type", U32, Const, false, Value(DEVICE_TYPE)),
        var(0x1001, "Error register", U8, Ro, false, Live),
        var(0x1008, "Manufacturer device name", VisibleString, Const, false, Text(facts.device_name)),
        var(0x1009, "Manufacturer hardware version", VisibleString, Const, false, Text(facts.hardware_version)),
        var(0x100A, "Manufacturer software version", VisibleString, Const, false, Text(facts.software_version)),
        record(CONSUMER_TIME_INDEX, "Consumer heartbeat time", vec![("Consumer heartbeat time 1", U32, Rw, Value(0))]),
        var(PRODUCER_TIME_INDEX, "Producer heartbeat time", U16, Rw, false, Value(0)),
        identity(facts.product_code, facts.revision),
        // Where an integrator names the axis (a long value, written by segmented or block
        // download), as many drives offer in their manufacturer range.
        var(AXIS_LABEL_INDEX, "Axis label", VisibleString, Rw, false, Text("unnamed axis")),
    ];
    let [rpdo1, tpdo1, tpdo2] = default_pdos(profile);
    objects.extend(pdo_objects(0x1400, 0x200, rpdo1));
    objects.extend(pdo_objects(0x1800, 0x180, tpdo1));
    objects.extend(pdo_objects(0x1801, 0x280, tpdo2));
    objects.extend([
        var(objects::ERROR_CODE, "Error code", U16, Ro, true, Live),
        var(objects::CONTROLWORD, "Controlword", U16, Rww, true, Live),
        var(objects::STATUSWORD, "Statusword", U16, Ro, true, Live),
        // Power-on value 0 (no action), as on drives whose factory setting relies on the master.
        var(objects::ABORT_CONNECTION_OPTION_CODE, "Abort connection option code", I16, Rw, false, Value(0)),
        var(objects::QUICK_STOP_OPTION_CODE, "Quick stop option code", I16, Rw, false, Value(2)),
        var(objects::SHUTDOWN_OPTION_CODE, "Shutdown option code", I16, Rw, false, Value(0)),
        var(objects::DISABLE_OPERATION_OPTION_CODE, "Disable operation option code", I16, Rw, false, Value(1)),
        var(objects::HALT_OPTION_CODE, "Halt option code", I16, Rw, false, Value(1)),
        var(objects::FAULT_REACTION_OPTION_CODE, "Fault reaction option code", I16, Rw, false, Value(2)),
        var(objects::MODES_OF_OPERATION, "Modes of operation", I8, Rw, false, Value(0)),
        var(objects::MODES_OF_OPERATION_DISPLAY, "Modes of operation display", I8, Ro, true, Live),
        var(objects::POSITION_ACTUAL, "Position actual value", I32, Ro, true, Live),
        var(objects::VELOCITY_ACTUAL, "Velocity actual value", I32, Ro, true, Live),
        var(objects::TORQUE_ACTUAL, "Torque actual value", I16, Ro, true, Live),
        var(objects::PROFILE_DECELERATION, "Profile deceleration", U32, Rw, false, Live),
        var(objects::TARGET_VELOCITY, "Target velocity", I32, Rww, true, Live),
    ]);
    if facts.has_quick_stop_deceleration {
        objects.push(var(objects::QUICK_STOP_DECELERATION, "Quick stop deceleration", U32, Rw, false, Live));
    }
    if facts.has_factor_group {
        let units = facts.units;
        objects.push(record(
            objects::POSITION_ENCODER_RESOLUTION,
            "Position encoder resolution",
            vec![
                ("Encoder increments", U32, Const, Value(units.encoder_counts_per_rev)),
                ("Motor revolutions", U32, Const, Value(1)),
            ],
        ));
        objects.push(record(
            objects::GEAR_RATIO,
            "Gear ratio",
            vec![
                ("Motor revolutions", U32, Const, Value(units.gear_ratio.round() as u32)),
                ("Shaft revolutions", U32, Const, Value(1)),
            ],
        ));
    }
    if facts.has_supported_drive_modes {
        objects.push(var(
            objects::SUPPORTED_DRIVE_MODES,
            "Supported drive modes",
            U32,
            Const,
            false,
            Value(SUPPORTED_DRIVE_MODES),
        ));
    }
    objects.sort_by_key(|o| o.index);
    objects
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2};

    #[test]
    fn every_object_the_controller_maps_is_a_mappable_entry_of_matching_width_in_every_profile() {
        for profile in DriveProfile::ALL {
            let objects = drive_objects(profile);
            for layout in [DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2] {
                for mapped in layout.objects {
                    let entry = crate::dictionary::find(&objects, mapped.address.index, mapped.address.sub)
                        .unwrap_or_else(|| panic!("{profile}: {} maps {:?}, not there", layout.name, mapped.address));
                    assert!(entry.pdo_mappable, "{}", entry.name);
                    assert_eq!(u32::from(entry.data_type.bytes()) * 8, u32::from(mapped.bits), "{}", entry.name);
                }
            }
        }
    }

    #[test]
    fn every_default_mapping_maps_objects_the_profile_has() {
        for profile in DriveProfile::ALL {
            let objects = drive_objects(profile);
            for pdo in default_pdos(profile) {
                for &entry in pdo.mapping {
                    let found = crate::dictionary::find(&objects, (entry >> 16) as u16, (entry >> 8) as u8);
                    assert!(found.is_some_and(|e| e.pdo_mappable), "{profile}: 0x{entry:08X}");
                }
            }
        }
    }

    #[test]
    fn mapping_records_list_the_profiles_entries() {
        let tpdo2 = drive_objects(DriveProfile::Cmor).into_iter().find(|o| o.index == 0x1A01).unwrap();
        assert_eq!(tpdo2.entries[0].default, DefaultValue::Value(2));
        assert_eq!(tpdo2.entries[1].default, DefaultValue::Value(0x6064_0020));
        assert_eq!(tpdo2.entries[2].default, DefaultValue::Value(0x6077_0010));
        assert_eq!(tpdo2.entries.len(), 9, "count and eight entries");
        let vendor = drive_objects(DriveProfile::VendorIncrements);
        assert!(vendor.iter().all(|o| o.index != 0x6085 && o.index != 0x6502));
    }
}
