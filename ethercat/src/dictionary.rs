//! A SubDevice's CoE object dictionary: entries with their bytes, who may write them and when.

use std::collections::BTreeMap;

use crate::al::AlState;

/// SDO abort codes (CiA 301 §7.2.4.3.17, used by CoE unchanged).
pub mod abort {
    /// Toggle bit not alternated.
    pub const TOGGLE_BIT: u32 = 0x0503_0000;
    /// Command specifier not valid or unknown.
    pub const COMMAND_SPECIFIER_INVALID: u32 = 0x0504_0001;
    /// Out of memory (the value does not fit one mailbox).
    pub const OUT_OF_MEMORY: u32 = 0x0504_0005;
    /// Attempt to write a read-only object.
    pub const READ_ONLY: u32 = 0x0601_0002;
    /// Object does not exist.
    pub const NO_OBJECT: u32 = 0x0602_0000;
    /// Length of service parameter does not match.
    pub const LENGTH_MISMATCH: u32 = 0x0607_0010;
    /// Sub-index does not exist.
    pub const NO_SUB_INDEX: u32 = 0x0609_0011;
    /// Value range of parameter exceeded.
    pub const VALUE_RANGE: u32 = 0x0609_0030;
    /// Data cannot be transferred because of the present device state.
    pub const DEVICE_STATE: u32 = 0x0800_0022;
}

/// When the MainDevice may write an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Writable {
    /// Never: read-only.
    Never,
    /// Only in PREOP (PDO assignment and mapping, ETG.1000.6 §5.6.7.4).
    InPreOp,
    /// In any state with a mailbox.
    Always,
}

/// One sub-index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CoeEntry {
    /// Index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Name (for the ESI file and for messages).
    pub name: &'static str,
    /// CoE data type code.
    pub data_type: u16,
    /// Who may write it.
    pub writable: Writable,
    /// Whether a PDO may map it (into an RxPDO if the MainDevice writes it, else a TxPDO).
    pub pdo_mappable: bool,
    /// Its bytes, little-endian.
    pub value: Vec<u8>,
}

impl CoeEntry {
    /// An entry holding `value`.
    pub fn new(index: u16, sub: u8, name: &'static str, data_type: u8, writable: Writable, value: &[u8]) -> Self {
        Self { index, sub, name, data_type: u16::from(data_type), writable, pdo_mappable: false, value: value.to_vec() }
    }
}

/// The dictionary.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CoeDictionary {
    entries: Vec<CoeEntry>,
    /// Names of records and arrays (a variable's is its entry's).
    object_names: BTreeMap<u16, &'static str>,
}

impl CoeDictionary {
    /// Adds an entry (replacing one at the same address).
    pub fn insert(&mut self, entry: CoeEntry) {
        match self.entries.iter_mut().find(|e| e.index == entry.index && e.sub == entry.sub) {
            Some(existing) => *existing = entry,
            None => self.entries.push(entry),
        }
    }

    /// Every entry, in insertion order.
    pub fn entries(&self) -> &[CoeEntry] {
        &self.entries
    }

    /// The entry at an address, or the abort code saying which part is missing.
    pub fn entry(&self, index: u16, sub: u8) -> Result<&CoeEntry, u32> {
        let mut object_exists = false;
        for entry in &self.entries {
            if entry.index == index {
                object_exists = true;
                if entry.sub == sub {
                    return Ok(entry);
                }
            }
        }
        Err(if object_exists { abort::NO_SUB_INDEX } else { abort::NO_OBJECT })
    }

    /// An entry's bytes.
    pub fn upload(&self, index: u16, sub: u8) -> Result<&[u8], u32> {
        self.entry(index, sub).map(|e| e.value.as_slice())
    }

    /// Writes an entry from the MainDevice in `state`: the length must match the entry's.
    pub fn download(&mut self, index: u16, sub: u8, data: &[u8], state: AlState) -> Result<(), u32> {
        let entry = self.entry(index, sub)?;
        match entry.writable {
            Writable::Never => return Err(abort::READ_ONLY),
            Writable::InPreOp if state != AlState::PreOp => return Err(abort::DEVICE_STATE),
            _ => {}
        }
        if data.len() != entry.value.len() {
            return Err(abort::LENGTH_MISMATCH);
        }
        let entry = self.entries.iter_mut().find(|e| e.index == index && e.sub == sub).expect("found above");
        entry.value.copy_from_slice(data);
        Ok(())
    }

    /// An entry's value as an unsigned number (up to 4 bytes), 0 where it is missing.
    pub fn value_u32(&self, index: u16, sub: u8) -> u32 {
        self.upload(index, sub).map_or(0, |bytes| {
            let mut word = [0u8; 4];
            let n = bytes.len().min(4);
            word[..n].copy_from_slice(&bytes[..n]);
            u32::from_le_bytes(word)
        })
    }

    /// Names the object at `index` (a record or an array; a variable is named by its entry).
    pub fn name_object(&mut self, index: u16, name: &'static str) {
        self.object_names.insert(index, name);
    }

    /// The object's name: the one given, else its sub-index 0's.
    pub fn object_name(&self, index: u16) -> &'static str {
        self.object_names.get(&index).copied().or_else(|| self.entry(index, 0).ok().map(|e| e.name)).unwrap_or("")
    }

    /// The dictionary's objects, by index, each with its entries by sub-index.
    pub fn objects(&self) -> BTreeMap<u16, Vec<&CoeEntry>> {
        let mut objects: BTreeMap<u16, Vec<&CoeEntry>> = BTreeMap::new();
        for entry in &self.entries {
            objects.entry(entry.index).or_default().push(entry);
        }
        for entries in objects.values_mut() {
            entries.sort_by_key(|e| e.sub);
        }
        objects
    }

    /// An entry's value as a signed number of its width (1, 2 or 4 bytes), 0 where it is missing.
    pub fn value_i32(&self, index: u16, sub: u8) -> i32 {
        let raw = self.value_u32(index, sub);
        match self.upload(index, sub).map_or(4, <[u8]>::len) {
            1 => raw as u8 as i8 as i32,
            2 => raw as u16 as i16 as i32,
            _ => raw as i32,
        }
    }

    /// Sets an entry's bytes from the application side (a measured value), whoever may write it.
    pub fn set(&mut self, index: u16, sub: u8, data: &[u8]) {
        if let Some(entry) = self.entries.iter_mut().find(|e| e.index == index && e.sub == sub)
            && entry.value.len() == data.len()
        {
            entry.value.copy_from_slice(data);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dictionary() -> CoeDictionary {
        let mut d = CoeDictionary::default();
        d.insert(CoeEntry::new(0x1000, 0, "Device type", 7, Writable::Never, &0x192u32.to_le_bytes()));
        d.insert(CoeEntry::new(0x1C12, 0, "count", 5, Writable::InPreOp, &[1]));
        d
    }

    #[test]
    fn a_missing_object_and_a_missing_sub_index_abort_differently() {
        let d = dictionary();
        assert_eq!(d.upload(0x2000, 0), Err(abort::NO_OBJECT));
        assert_eq!(d.upload(0x1000, 1), Err(abort::NO_SUB_INDEX));
        assert_eq!(d.value_u32(0x1000, 0), 0x192);
    }

    #[test]
    fn writes_follow_the_entry_s_access_the_state_and_its_length() {
        let mut d = dictionary();
        assert_eq!(d.download(0x1000, 0, &[0; 4], AlState::PreOp), Err(abort::READ_ONLY));
        assert_eq!(d.download(0x1C12, 0, &[0], AlState::SafeOp), Err(abort::DEVICE_STATE));
        assert_eq!(d.download(0x1C12, 0, &[0, 0], AlState::PreOp), Err(abort::LENGTH_MISMATCH));
        assert_eq!(d.download(0x1C12, 0, &[0], AlState::PreOp), Ok(()));
        assert_eq!(d.value_u32(0x1C12, 0), 0);
    }
}
