//! Object dictionaries (CiA 301 §7.4) as tables: entries with their type, access and value,
//! built once per node kind. The emulated nodes serve SDO from them and the EDS files
//! ([`crate::eds`]) are generated from them, so the two cannot drift apart.

use crate::cia301::pdo::{MappedObject, PdoLayout};

/// CiA 301 §7.1 basic data types, with their EDS codes: signed and unsigned 8, 16, 32 bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum DataType {
    I8,
    I16,
    I32,
    U8,
    U16,
    U32,
    /// A text (CiA 301 VISIBLE_STRING), read by segmented upload.
    VisibleString,
}

impl DataType {
    /// The EDS `DataType` code.
    pub fn code(self) -> u16 {
        match self {
            Self::I8 => 0x0002,
            Self::I16 => 0x0003,
            Self::I32 => 0x0004,
            Self::U8 => 0x0005,
            Self::U16 => 0x0006,
            Self::U32 => 0x0007,
            Self::VisibleString => 0x0009,
        }
    }

    /// The type of a mapped object of `bits` (8, 16 or 32).
    pub fn of_width(bits: u8, signed: bool) -> Self {
        match (bits, signed) {
            (8, false) => Self::U8,
            (8, true) => Self::I8,
            (16, false) => Self::U16,
            (16, true) => Self::I16,
            (_, false) => Self::U32,
            (_, true) => Self::I32,
        }
    }

    /// Width in bytes; 0 for a text, whose length is its own.
    pub fn bytes(self) -> u8 {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 => 4,
            Self::VisibleString => 0,
        }
    }
}

/// SDO access (CiA 306 `AccessType`): constant, read-only, read-write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Access {
    Const,
    Ro,
    Rw,
    /// Read-write, written by an RPDO.
    Rww,
}

impl Access {
    /// The EDS `AccessType` text.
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
    /// This value, whatever the node.
    Value(u32),
    /// This base plus the node id (a COB-ID).
    NodeIdPlus(u32),
    /// Changes at run time (a measured value, a state).
    Live,
    /// A text (device name, versions).
    Text(&'static str),
}

impl DefaultValue {
    /// The value on node `node`; `None` for a live value.
    pub fn for_node(self, node: u8) -> Option<u32> {
        match self {
            Self::Value(v) => Some(v),
            Self::NodeIdPlus(base) => Some(base + u32::from(node)),
            Self::Live | Self::Text(_) => None,
        }
    }
}

/// One sub-index of the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Entry {
    /// The object's index.
    pub index: u16,
    /// Its sub-index.
    pub sub: u8,
    /// Its name in the EDS.
    pub name: &'static str,
    /// Physical unit of one count, e.g. "0.1 N"; "" for bit fields and plain numbers.
    pub unit: &'static str,
    /// Its type.
    pub data_type: DataType,
    /// Its access.
    pub access: Access,
    /// Whether a PDO may map it.
    pub pdo_mappable: bool,
    /// Its value at power-on.
    pub default: DefaultValue,
}

/// An object: one variable (sub 0 only) or a record/array with sub 0 = highest sub-index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Object {
    /// The object's index.
    pub index: u16,
    /// Its name in the EDS.
    pub name: &'static str,
    /// Its entries: one for a variable, sub-index 0 and the rest for a record or array.
    pub entries: Vec<Entry>,
}

impl Object {
    /// Whether it is a single variable (no sub-indices).
    pub fn is_variable(&self) -> bool {
        self.entries.len() == 1 && self.entries[0].sub == 0
    }
}

/// This project has no CiA vendor ID: 0 is "unassigned", honest for an emulator.
pub const VENDOR_ID: u32 = 0;

pub(crate) fn var(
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
        entries: vec![Entry { index, sub: 0, name, unit: "", data_type, access, pdo_mappable: mappable, default }],
    }
}

pub(crate) fn record(
    index: u16,
    name: &'static str,
    subs: Vec<(&'static str, DataType, Access, DefaultValue)>,
) -> Object {
    let mut entries = vec![highest_sub_index(index, subs.len() as u32)];
    entries.extend(subs.into_iter().enumerate().map(|(i, (name, data_type, access, default))| {
        parameter(index, i as u8 + 1, name, data_type, access, default)
    }));
    Object { index, name, entries }
}

/// A sub-index that configures the device: no unit, not mappable.
fn parameter(
    index: u16,
    sub: u8,
    name: &'static str,
    data_type: DataType,
    access: Access,
    default: DefaultValue,
) -> Entry {
    Entry { index, sub, name, unit: "", data_type, access, pdo_mappable: false, default }
}

/// A PDO as a device starts: whether it exists, its transmission type (1..=240 every n-th
/// SYNC, 254/255 event-driven, CiA 301 §7.2.2.1), its mapping (§7.5.2.36 entries) and whether
/// a master may change them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoDefault<'a> {
    /// COB-ID bit 31 clear at power-on.
    pub valid: bool,
    /// Transmission type at power-on.
    pub transmission: u8,
    /// Mapping entries at power-on.
    pub mapping: &'a [u32],
    /// Whether SDO may write them (a configurable PDO) or not (a fixed one).
    pub configurable: bool,
}

/// Communication and mapping parameters of a fixed PDO that maps `layout`.
pub(crate) fn fixed_pdo_objects(comm_index: u16, cob_base: u32, transmission: u32, layout: &PdoLayout) -> [Object; 2] {
    let mapping: Vec<u32> = layout.objects.iter().map(MappedObject::mapping_entry).collect();
    pdo_objects(
        comm_index,
        cob_base,
        PdoDefault { valid: true, transmission: transmission as u8, mapping: &mapping, configurable: false },
    )
}

/// Communication (COB-ID `cob_base` + node id, transmission type; a TPDO's inhibit time and
/// event timer) and mapping parameters (count and eight entries, or the fixed mapping) of one
/// PDO.
pub(crate) fn pdo_objects(comm_index: u16, cob_base: u32, default: PdoDefault<'_>) -> [Object; 2] {
    use DefaultValue::Value;
    let access = if default.configurable { Access::Rw } else { Access::Const };
    let tpdo = comm_index >= 0x1800;
    let number = usize::from(comm_index - if tpdo { 0x1800 } else { 0x1400 }).min(3);
    let entry = parameter;
    let cob_id = cob_base | if default.valid { 0 } else { crate::cia301::pdo_parameters::COB_ID_INVALID };
    let mut comm_entries = vec![
        entry(comm_index, 1, "COB-ID", DataType::U32, access, DefaultValue::NodeIdPlus(cob_id)),
        entry(comm_index, 2, "Transmission type", DataType::U8, access, Value(u32::from(default.transmission))),
    ];
    if tpdo && default.configurable {
        comm_entries.push(entry(comm_index, 3, "Inhibit time", DataType::U16, access, Value(0)));
        comm_entries.push(entry(comm_index, 5, "Event timer", DataType::U16, access, Value(0)));
    }
    let highest = comm_entries.last().map_or(0, |e| e.sub);
    comm_entries.insert(0, highest_sub_index(comm_index, u32::from(highest)));
    let comm = Object {
        index: comm_index,
        name: if tpdo { TPDO_COMMUNICATION[number] } else { RPDO_COMMUNICATION[number] },
        entries: comm_entries,
    };
    const MAPPED: [&str; 8] = [
        "Mapped object 1",
        "Mapped object 2",
        "Mapped object 3",
        "Mapped object 4",
        "Mapped object 5",
        "Mapped object 6",
        "Mapped object 7",
        "Mapped object 8",
    ];
    let subs = if default.configurable { MAPPED.len() } else { default.mapping.len() };
    let mapping_index = comm_index + 0x200;
    let mut mapping_entries = vec![Entry {
        name: "Number of mapped objects",
        access,
        default: Value(default.mapping.len() as u32),
        ..highest_sub_index(mapping_index, 0)
    }];
    mapping_entries.extend((0..subs).map(|i| {
        let value = default.mapping.get(i).copied().unwrap_or(0);
        entry(mapping_index, i as u8 + 1, MAPPED[i], DataType::U32, access, Value(value))
    }));
    let name = if tpdo { TPDO_MAPPING[number] } else { RPDO_MAPPING[number] };
    [comm, Object { index: mapping_index, name, entries: mapping_entries }]
}

const TPDO_COMMUNICATION: [&str; 4] = [
    "TPDO1 communication parameter",
    "TPDO2 communication parameter",
    "TPDO3 communication parameter",
    "TPDO4 communication parameter",
];
const RPDO_COMMUNICATION: [&str; 4] = [
    "RPDO1 communication parameter",
    "RPDO2 communication parameter",
    "RPDO3 communication parameter",
    "RPDO4 communication parameter",
];
const TPDO_MAPPING: [&str; 4] =
    ["TPDO1 mapping parameter", "TPDO2 mapping parameter", "TPDO3 mapping parameter", "TPDO4 mapping parameter"];
const RPDO_MAPPING: [&str; 4] =
    ["RPDO1 mapping parameter", "RPDO2 mapping parameter", "RPDO3 mapping parameter", "RPDO4 mapping parameter"];

/// Sub 0 of a record: the highest sub-index it has (CiA 301 §7.4.3).
fn highest_sub_index(index: u16, highest: u32) -> Entry {
    Entry {
        index,
        sub: 0,
        name: "Highest sub-index supported",
        unit: "",
        data_type: DataType::U8,
        access: Access::Const,
        pdo_mappable: false,
        default: DefaultValue::Value(highest),
    }
}

/// The identity object 0x1018 (CiA 301 §7.5.2.20); the serial number is the node id.
pub(crate) fn identity(product_code: u32, revision: u32) -> Object {
    use Access::Const;
    use DataType::U32;
    use DefaultValue::Value;
    record(
        0x1018,
        "Identity object",
        vec![
            ("Vendor-ID", U32, Const, Value(VENDOR_ID)),
            ("Product code", U32, Const, Value(product_code)),
            ("Revision number", U32, Const, Value(revision)),
            ("Serial number", U32, Const, DefaultValue::NodeIdPlus(0)),
        ],
    )
}

/// The manufacturer objects a device's TPDOs map, as the dictionary describes them: read-only,
/// mappable, live; grouped into one variable (sub 0) or one record (subs 1..) per index.
pub(crate) fn mapped_objects(layouts: &[PdoLayout], names: &[(u16, &'static str)]) -> Vec<Object> {
    let mapped: Vec<&MappedObject> =
        layouts.iter().flat_map(|l| l.objects).filter(|o| o.address.index >= 0x2000).collect();
    let mut indices: Vec<u16> = mapped.iter().map(|o| o.address.index).collect();
    indices.dedup();
    indices
        .into_iter()
        .map(|index| {
            let name = names.iter().find(|(i, _)| *i == index).map_or("Manufacturer object", |(_, n)| n);
            let subs: Vec<&MappedObject> = mapped.iter().copied().filter(|o| o.address.index == index).collect();
            let entry = |o: &MappedObject| Entry {
                index,
                sub: o.address.sub,
                name: o.name,
                unit: o.unit,
                data_type: DataType::of_width(o.bits, o.signed),
                access: Access::Ro,
                pdo_mappable: true,
                default: DefaultValue::Live,
            };
            if subs.len() == 1 && subs[0].address.sub == 0 {
                Object { index, name, entries: vec![entry(subs[0])] }
            } else {
                let highest = subs.iter().map(|o| o.address.sub).max().unwrap_or(0);
                let mut entries = vec![highest_sub_index(index, u32::from(highest))];
                entries.extend(subs.into_iter().map(entry));
                Object { index, name, entries }
            }
        })
        .collect()
}

/// The entry at an address among `objects`.
pub fn find(objects: &[Object], index: u16, sub: u8) -> Option<Entry> {
    objects.iter().filter(|o| o.index == index).flat_map(|o| &o.entries).find(|e| e.sub == sub).copied()
}
