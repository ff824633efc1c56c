//! The object dictionary of this robot's wheel drives (CiA 301 §7.4, CiA 402 §6), as one table:
//! what the emulated drive serves by SDO, and what `docs/cmor-drive.eds` describes (CiA 306),
//! so the two cannot drift apart. PDO communication and mapping objects come from the PDO
//! layouts the codecs use.

use crate::cia301::heartbeat::{CONSUMER_TIME_INDEX, PRODUCER_TIME_INDEX};
use crate::cia402::objects;
pub use crate::dictionary::{Access, DataType, DefaultValue, Entry, Object};
use crate::dictionary::{identity, pdo_objects, record, var};
use crate::robot::{DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2};

/// CiA 402 drive, no additional information (§6: device type = 0x0002_0192: profile 402,
/// functionality bits for a servo drive).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// The drive's product code (0x1018:2).
pub const PRODUCT_CODE: u32 = 0x0402_0001;
/// Its revision number (0x1018:3).
pub const REVISION: u32 = 0x0001_0000;

/// Every object of a wheel drive, by index.
pub fn drive_objects() -> Vec<Object> {
    use Access::{Const, Ro, Rw, Rww};
    use DataType::{I8, I16, I32, U8, U16, U32};
    use DefaultValue::{Live, Value};
    let mut objects = vec![
        var(0x1000, "Device type", U32, Const, false, Value(DEVICE_TYPE)),
        var(0x1001, "Error register", U8, Ro, false, Live),
        record(CONSUMER_TIME_INDEX, "Consumer heartbeat time", vec![("Consumer heartbeat time 1", U32, Rw, Value(0))]),
        var(PRODUCER_TIME_INDEX, "Producer heartbeat time", U16, Rw, false, Value(0)),
        identity(PRODUCT_CODE, REVISION),
    ];
    // Synchronous RPDO (type 0..=240): the target applies at the next SYNC (§7.2.2.1).
    objects.extend(pdo_objects(0x1400, 0x200, 1, &DRIVE_RPDO1));
    objects.extend(pdo_objects(0x1800, 0x180, 1, &DRIVE_TPDO1));
    objects.extend(pdo_objects(0x1801, 0x280, 1, &DRIVE_TPDO2));
    objects.extend([
        var(objects::ERROR_CODE, "Error code", U16, Ro, false, Live),
        var(objects::CONTROLWORD, "Controlword", U16, Rww, true, Live),
        var(objects::STATUSWORD, "Statusword", U16, Ro, true, Live),
        // Power-on value 0 (no action), as on drives whose factory setting relies on the master.
        var(objects::ABORT_CONNECTION_OPTION_CODE, "Abort connection option code", I16, Rw, false, Value(0)),
        var(objects::QUICK_STOP_OPTION_CODE, "Quick stop option code", I16, Rw, false, Value(2)),
        var(objects::MODES_OF_OPERATION, "Modes of operation", I8, Rw, false, Value(0)),
        var(objects::MODES_OF_OPERATION_DISPLAY, "Modes of operation display", I8, Ro, false, Live),
        var(objects::POSITION_ACTUAL, "Position actual value", I32, Ro, true, Live),
        var(objects::VELOCITY_ACTUAL, "Velocity actual value", I32, Ro, true, Live),
        var(objects::TORQUE_ACTUAL, "Torque actual value", I16, Ro, true, Live),
        var(objects::QUICK_STOP_DECELERATION, "Quick stop deceleration", U32, Rw, false, Live),
        var(objects::TARGET_VELOCITY, "Target velocity", I32, Rww, true, Live),
    ]);
    objects.sort_by_key(|o| o.index);
    objects
}

/// The entry at an address, if the drive has it.
pub fn drive_entry(index: u16, sub: u8) -> Option<Entry> {
    crate::dictionary::find(&drive_objects(), index, sub)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pdo_mapped_object_is_a_mappable_entry_of_matching_width() {
        for layout in [DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2] {
            for mapped in layout.objects {
                let entry = drive_entry(mapped.address.index, mapped.address.sub)
                    .unwrap_or_else(|| panic!("{} maps {:?}, not in the dictionary", layout.name, mapped.address));
                assert!(entry.pdo_mappable, "{}", entry.name);
                assert_eq!(u32::from(entry.data_type.bytes()) * 8, u32::from(mapped.bits), "{}", entry.name);
            }
        }
    }

    #[test]
    fn mapping_records_list_the_layouts_entries() {
        let tpdo2 = drive_objects().into_iter().find(|o| o.index == 0x1A01).unwrap();
        assert_eq!(tpdo2.entries[0].default, DefaultValue::Value(2));
        assert_eq!(tpdo2.entries[1].default, DefaultValue::Value(0x6064_0020));
        assert_eq!(tpdo2.entries[2].default, DefaultValue::Value(0x6077_0010));
    }
}
