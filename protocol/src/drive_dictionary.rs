//! The object dictionary of this robot's wheel drives (CiA 301 §7.4, CiA 402 §6), as one table:
//! what the emulated drive serves by SDO, and what `docs/cmor-drive.eds` describes (CiA 306),
//! so the two cannot drift apart. PDO communication and mapping objects come from the PDO
//! layouts the codecs use.

use crate::cia301::heartbeat::{CONSUMER_TIME_INDEX, PRODUCER_TIME_INDEX};
use crate::cia301::pdo::PdoLayout;
use crate::cia402::objects;
use crate::robot::{DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2};

/// CiA 301 §7.1 basic data types, with their EDS codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    I8,
    I16,
    I32,
    U8,
    U16,
    U32,
}

impl DataType {
    pub fn code(self) -> u16 {
        match self {
            Self::I8 => 0x0002,
            Self::I16 => 0x0003,
            Self::I32 => 0x0004,
            Self::U8 => 0x0005,
            Self::U16 => 0x0006,
            Self::U32 => 0x0007,
        }
    }

    pub fn bytes(self) -> u8 {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 => 4,
        }
    }
}

/// SDO access (CiA 306 `AccessType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    Const,
    Ro,
    Rw,
    /// Read-write, written by an RPDO.
    Rww,
}

impl Access {
    pub fn eds_name(self) -> &'static str {
        match self {
            Self::Const => "const",
            Self::Ro => "ro",
            Self::Rw => "rw",
            Self::Rww => "rww",
        }
    }
}

/// How a value depends on the node: COB-IDs are `base + node id`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DefaultValue {
    Value(u32),
    NodeIdPlus(u32),
    /// Changes at run time (a measured value, a state).
    Live,
}

impl DefaultValue {
    pub fn for_node(self, node: u8) -> Option<u32> {
        match self {
            Self::Value(v) => Some(v),
            Self::NodeIdPlus(base) => Some(base + u32::from(node)),
            Self::Live => None,
        }
    }
}

/// One sub-index of the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Entry {
    pub index: u16,
    pub sub: u8,
    pub name: &'static str,
    pub data_type: DataType,
    pub access: Access,
    pub pdo_mappable: bool,
    pub default: DefaultValue,
}

/// An object: one variable (sub 0 only) or a record/array with sub 0 = highest sub-index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Object {
    pub index: u16,
    pub name: &'static str,
    pub entries: Vec<Entry>,
}

impl Object {
    pub fn is_variable(&self) -> bool {
        self.entries.len() == 1 && self.entries[0].sub == 0
    }
}

/// CiA 402 drive, no additional information (§6: device type = 0x0002_0192: profile 402,
/// functionality bits for a servo drive).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// This project has no CiA vendor ID: 0 is "unassigned", honest for an emulator.
pub const VENDOR_ID: u32 = 0;
pub const PRODUCT_CODE: u32 = 0x0402_0001;
pub const REVISION: u32 = 0x0001_0000;

fn var(
    index: u16,
    name: &'static str,
    data_type: DataType,
    access: Access,
    mappable: bool,
    default: DefaultValue,
) -> Object {
    Object {
        index,
        name,
        entries: vec![Entry { index, sub: 0, name, data_type, access, pdo_mappable: mappable, default }],
    }
}

fn record(index: u16, name: &'static str, subs: Vec<(&'static str, DataType, Access, DefaultValue)>) -> Object {
    let highest = subs.len() as u32;
    let mut entries = vec![Entry {
        index,
        sub: 0,
        name: "Highest sub-index supported",
        data_type: DataType::U8,
        access: Access::Const,
        pdo_mappable: false,
        default: DefaultValue::Value(highest),
    }];
    entries.extend(subs.into_iter().enumerate().map(|(i, (name, data_type, access, default))| Entry {
        index,
        sub: i as u8 + 1,
        name,
        data_type,
        access,
        pdo_mappable: false,
        default,
    }));
    Object { index, name, entries }
}

/// Communication (`cob_base` + node id, transmission type 1 = every SYNC, §7.2.2.1) and
/// mapping parameters of one PDO.
fn pdo_objects(
    comm_index: u16,
    cob_base: u32,
    transmission: u32,
    layout: &PdoLayout,
    label: &'static str,
) -> [Object; 2] {
    use Access::Const;
    let comm = record(
        comm_index,
        label,
        vec![
            ("COB-ID", DataType::U32, Const, DefaultValue::NodeIdPlus(cob_base)),
            ("Transmission type", DataType::U8, Const, DefaultValue::Value(transmission)),
        ],
    );
    let mapping_names: [&'static str; 4] = ["Mapped object 1", "Mapped object 2", "Mapped object 3", "Mapped object 4"];
    let mapping = record(
        comm_index + 0x200,
        match comm_index {
            0x1400 => "RPDO1 mapping parameter",
            0x1800 => "TPDO1 mapping parameter",
            _ => "TPDO2 mapping parameter",
        },
        layout
            .objects
            .iter()
            .zip(mapping_names)
            .map(|(object, name)| (name, DataType::U32, Const, DefaultValue::Value(object.mapping_entry())))
            .collect(),
    );
    [comm, mapping]
}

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
        record(
            0x1018,
            "Identity object",
            vec![
                ("Vendor-ID", U32, Const, Value(VENDOR_ID)),
                ("Product code", U32, Const, Value(PRODUCT_CODE)),
                ("Revision number", U32, Const, Value(REVISION)),
                ("Serial number", U32, Const, DefaultValue::NodeIdPlus(0)),
            ],
        ),
    ];
    // Synchronous RPDO (type 0..=240): the target applies at the next SYNC (§7.2.2.1).
    objects.extend(pdo_objects(0x1400, 0x200, 1, &DRIVE_RPDO1, "RPDO1 communication parameter"));
    objects.extend(pdo_objects(0x1800, 0x180, 1, &DRIVE_TPDO1, "TPDO1 communication parameter"));
    objects.extend(pdo_objects(0x1801, 0x280, 1, &DRIVE_TPDO2, "TPDO2 communication parameter"));
    objects.extend([
        var(objects::ERROR_CODE, "Error code", U16, Ro, false, Live),
        var(objects::CONTROLWORD, "Controlword", U16, Rww, true, Live),
        var(objects::STATUSWORD, "Statusword", U16, Ro, true, Live),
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
    drive_objects().into_iter().flat_map(|o| o.entries).find(|e| e.index == index && e.sub == sub)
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
