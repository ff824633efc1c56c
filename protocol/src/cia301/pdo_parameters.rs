//! A device's PDO communication and mapping parameters (CiA 301 §7.5.2.35–38) as the device
//! keeps them: written by SDO while the PDO is being configured, with CiA 301's rules (COB-ID
//! and mapping change only while the PDO is invalid, mapping entries only while the count is
//! 0, the count only over mappable objects that fit eight bytes), and used to pack and unpack
//! the PDO itself.
//!
//! The configuration sequence a master follows, and these rules check: COB-ID with bit 31
//! (invalid), transmission type, mapping count 0, the entries, the count, COB-ID valid.

use super::sdo::{ObjectAddress, abort};
use crate::frame::{Frame, MAX_CLASSIC_DATA_LEN};

/// Bit 31 of a PDO's COB-ID: the PDO does not exist (is invalid).
pub const COB_ID_INVALID: u32 = 1 << 31;
/// Bit 30 of a TPDO's COB-ID: no RTR allowed.
pub const COB_ID_NO_RTR: u32 = 1 << 30;
/// The most entries a mapping holds here.
pub const MAX_ENTRIES: usize = 8;

/// Transmission type 254/255 (§7.2.2.1): sent on an event (a change, the event timer).
pub const EVENT_DRIVEN_MANUFACTURER: u8 = 254;
/// Transmission type 255: event-driven, device-profile events.
pub const EVENT_DRIVEN_PROFILE: u8 = 255;

/// Receive (RPDO, network → device) or transmit (TPDO).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// RPDO: its mapped objects are written by the PDO.
    Receive,
    /// TPDO: its mapped objects are read into it.
    Transmit,
}

/// A mapping entry (§7.5.2.36): index, sub-index and length in bits of one object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MappingEntry(pub u32);

impl MappingEntry {
    /// Its object.
    pub fn address(self) -> ObjectAddress {
        ObjectAddress { index: (self.0 >> 16) as u16, sub: (self.0 >> 8) as u8 }
    }

    /// Its width.
    pub fn bits(self) -> u8 {
        self.0 as u8
    }
}

/// One PDO's communication and mapping parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoParameters {
    direction: Direction,
    cob_id: u32,
    transmission: u8,
    inhibit_100us: u16,
    event_timer_ms: u16,
    count: u8,
    entries: [u32; MAX_ENTRIES],
}

impl PdoParameters {
    /// Parameters at power-on: this COB-ID (with bit 31 if the PDO starts invalid),
    /// transmission type and mapping.
    pub fn new(direction: Direction, cob_id: u32, transmission: u8, mapping: &[u32]) -> Self {
        let mut entries = [0; MAX_ENTRIES];
        let count = mapping.len().min(MAX_ENTRIES);
        entries[..count].copy_from_slice(&mapping[..count]);
        Self { direction, cob_id, transmission, inhibit_100us: 0, event_timer_ms: 0, count: count as u8, entries }
    }

    /// Whether the PDO exists (COB-ID bit 31 clear) and maps something.
    pub fn is_active(&self) -> bool {
        self.cob_id & COB_ID_INVALID == 0 && self.count > 0
    }

    /// Its CAN identifier.
    pub fn can_id(&self) -> u16 {
        (self.cob_id & 0x7FF) as u16
    }

    /// Its transmission type.
    pub fn transmission(&self) -> u8 {
        self.transmission
    }

    /// Its event timer (TPDO sub 5); 0 = none.
    pub fn event_timer_ms(&self) -> u16 {
        self.event_timer_ms
    }

    /// The mapped objects, in wire order.
    pub fn mapping(&self) -> impl Iterator<Item = MappingEntry> + '_ {
        self.entries[..usize::from(self.count)].iter().map(|&e| MappingEntry(e))
    }

    /// Bytes on the wire.
    pub fn len_bytes(&self) -> usize {
        self.mapping().map(|e| usize::from(e.bits() / 8)).sum()
    }

    /// SDO read of the communication parameter's `sub`: (value, length) or the abort code.
    pub fn read_communication(&self, sub: u8) -> Result<(u32, u8), u32> {
        match (self.direction, sub) {
            (Direction::Receive, 0) => Ok((2, 1)),
            (Direction::Transmit, 0) => Ok((5, 1)),
            (_, 1) => Ok((self.cob_id, 4)),
            (_, 2) => Ok((u32::from(self.transmission), 1)),
            (Direction::Transmit, 3) => Ok((u32::from(self.inhibit_100us), 2)),
            (Direction::Transmit, 5) => Ok((u32::from(self.event_timer_ms), 2)),
            _ => Err(abort::SUB_INDEX_DOES_NOT_EXIST),
        }
    }

    /// SDO write of the communication parameter's `sub`, with CiA 301 §7.5.2.35's rules.
    pub fn write_communication(&mut self, sub: u8, value: u32, len: u8) -> Result<(), u32> {
        let width = self.read_communication(sub)?.1;
        if sub == 0 {
            return Err(abort::READ_ONLY);
        }
        if len != width {
            return Err(abort::LENGTH_MISMATCH);
        }
        match sub {
            1 => {
                // Bits 0–29 (the identifier) change only while the PDO is invalid, and an
                // extended identifier (bit 29) is not supported on this classic-CAN device.
                let valid_now = self.cob_id & COB_ID_INVALID == 0;
                if value & (1 << 29) != 0 || value & 0x1FFF_F800 != 0 {
                    return Err(abort::VALUE_OUT_OF_RANGE);
                }
                if valid_now && value & 0x3FFF_FFFF != self.cob_id & 0x3FFF_FFFF {
                    return Err(abort::VALUE_OUT_OF_RANGE);
                }
                self.cob_id = value;
            }
            2 => {
                let supported = match self.direction {
                    Direction::Receive => value <= 240 || value >= 254,
                    Direction::Transmit => (1..=240).contains(&value) || value >= 254,
                };
                if !supported || value > 255 {
                    return Err(abort::VALUE_OUT_OF_RANGE);
                }
                self.transmission = value as u8;
            }
            3 => {
                if self.cob_id & COB_ID_INVALID == 0 {
                    return Err(abort::WRONG_DEVICE_STATE);
                }
                self.inhibit_100us = value as u16;
            }
            _ => self.event_timer_ms = value as u16,
        }
        Ok(())
    }

    /// SDO read of the mapping parameter's `sub` (0: the count; 1..=8: the entries).
    pub fn read_mapping(&self, sub: u8) -> Result<(u32, u8), u32> {
        match sub {
            0 => Ok((u32::from(self.count), 1)),
            1..=8 => Ok((self.entries[usize::from(sub - 1)], 4)),
            _ => Err(abort::SUB_INDEX_DOES_NOT_EXIST),
        }
    }

    /// SDO write of the mapping parameter's `sub`, with CiA 301 §7.5.2.36's rules: only while
    /// the PDO is invalid; entries only while the count is 0; a count only over entries
    /// `mappable` accepts (the object exists, may be mapped this way, has this width) that fit
    /// one frame.
    pub fn write_mapping(
        &mut self,
        sub: u8,
        value: u32,
        len: u8,
        mappable: impl Fn(MappingEntry) -> bool,
    ) -> Result<(), u32> {
        self.read_mapping(sub)?;
        if self.cob_id & COB_ID_INVALID == 0 {
            return Err(abort::WRONG_DEVICE_STATE);
        }
        if sub == 0 {
            if len != 1 {
                return Err(abort::LENGTH_MISMATCH);
            }
            let count = value as usize;
            if count > MAX_ENTRIES {
                return Err(abort::VALUE_OUT_OF_RANGE);
            }
            let entries = &self.entries[..count];
            if entries.iter().any(|&e| !mappable(MappingEntry(e))) {
                return Err(abort::CANNOT_MAP);
            }
            let bits: u32 = entries.iter().map(|&e| u32::from(MappingEntry(e).bits())).sum();
            if bits > 8 * MAX_CLASSIC_DATA_LEN as u32 {
                return Err(abort::MAPPING_TOO_LONG);
            }
            self.count = count as u8;
            return Ok(());
        }
        if len != 4 {
            return Err(abort::LENGTH_MISMATCH);
        }
        if self.count != 0 {
            return Err(abort::WRONG_DEVICE_STATE);
        }
        let entry = MappingEntry(value);
        if !matches!(entry.bits(), 8 | 16 | 32) || !mappable(entry) {
            return Err(abort::CANNOT_MAP);
        }
        self.entries[usize::from(sub - 1)] = value;
        Ok(())
    }

    /// The PDO of `value`s (each object's raw value, by address), as its mapping lays them out.
    #[inline]
    pub fn pack(&self, value: impl Fn(ObjectAddress) -> u32) -> Frame {
        let mut data = [0u8; MAX_CLASSIC_DATA_LEN];
        let mut at = 0;
        for &raw in &self.entries[..usize::from(self.count).min(MAX_ENTRIES)] {
            let entry = MappingEntry(raw);
            let bytes = value(entry.address()).to_le_bytes();
            // Widths are 1, 2 or 4 bytes (`write_mapping` checks): each copied as a constant
            // width, since a copy of a run-time length is a `memcpy` call per object, on every
            // TPDO of every cycle.
            match entry.bits() {
                8 => data[at] = bytes[0],
                16 => data[at..at + 2].copy_from_slice(&bytes[..2]),
                _ => data[at..at + 4].copy_from_slice(&bytes),
            }
            at += usize::from(entry.bits() / 8);
        }
        Frame::standard(self.can_id(), &data[..at])
    }

    /// The objects a received PDO writes, `(address, raw value, bytes)` in mapping order; `None`
    /// when its length is not the mapping's (CiA 301: such a PDO is not processed).
    pub fn unpack<'a>(&'a self, frame: &'a Frame) -> Option<impl Iterator<Item = (ObjectAddress, u32, u8)> + 'a> {
        let data = frame.data();
        if data.len() < self.len_bytes() {
            return None;
        }
        let mut at = 0;
        Some(self.mapping().map(move |entry| {
            let n = usize::from(entry.bits() / 8);
            let value = match n {
                1 => u32::from(data[at]),
                2 => u32::from(u16::from_le_bytes([data[at], data[at + 1]])),
                _ => u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]),
            };
            at += n;
            (entry.address(), value, n as u8)
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STATUSWORD: u32 = 0x6041_0010;
    const VELOCITY: u32 = 0x606C_0020;

    fn tpdo1() -> PdoParameters {
        PdoParameters::new(Direction::Transmit, 0x181, 255, &[STATUSWORD])
    }

    fn any(_: MappingEntry) -> bool {
        true
    }

    /// The CiA 301 sequence: invalidate, type, count 0, entries, count, valid.
    fn remap(pdo: &mut PdoParameters, entries: &[u32]) -> Result<(), u32> {
        pdo.write_communication(1, 0x181 | COB_ID_INVALID, 4)?;
        pdo.write_communication(2, 1, 1)?;
        pdo.write_mapping(0, 0, 1, any)?;
        for (i, &entry) in entries.iter().enumerate() {
            pdo.write_mapping(i as u8 + 1, entry, 4, any)?;
        }
        pdo.write_mapping(0, entries.len() as u32, 1, any)?;
        pdo.write_communication(1, 0x181, 4)
    }

    #[test]
    fn the_configuration_sequence_remaps_and_the_new_mapping_packs() {
        let mut pdo = tpdo1();
        assert_eq!(pdo.len_bytes(), 2);
        remap(&mut pdo, &[STATUSWORD, VELOCITY]).unwrap();
        assert!(pdo.is_active());
        assert_eq!(pdo.transmission(), 1);
        let frame = pdo.pack(|a| if a.index == 0x6041 { 0x0627 } else { (-2i32) as u32 });
        assert_eq!(frame.to_string(), "181#2706FEFFFFFF");
    }

    #[test]
    fn a_valid_pdo_refuses_a_new_mapping_and_a_new_identifier() {
        let mut pdo = tpdo1();
        assert_eq!(pdo.write_mapping(0, 0, 1, any), Err(abort::WRONG_DEVICE_STATE));
        assert_eq!(pdo.write_communication(1, 0x182, 4), Err(abort::VALUE_OUT_OF_RANGE));
        pdo.write_communication(1, 0x181 | COB_ID_INVALID, 4).unwrap();
        assert_eq!(pdo.write_mapping(1, VELOCITY, 4, any), Err(abort::WRONG_DEVICE_STATE), "count is not 0");
    }

    #[test]
    fn unmappable_or_too_long_mappings_are_refused() {
        let mut pdo = tpdo1();
        pdo.write_communication(1, 0x181 | COB_ID_INVALID, 4).unwrap();
        pdo.write_mapping(0, 0, 1, any).unwrap();
        assert_eq!(pdo.write_mapping(1, 0x6040_0010, 4, |e| e.address().index != 0x6040), Err(abort::CANNOT_MAP));
        for sub in 1..=3 {
            pdo.write_mapping(sub, VELOCITY, 4, any).unwrap();
        }
        assert_eq!(pdo.write_mapping(0, 3, 1, any), Err(abort::MAPPING_TOO_LONG));
        assert_eq!(pdo.write_communication(2, 0, 1), Err(abort::VALUE_OUT_OF_RANGE), "acyclic TPDO");
    }

    #[test]
    fn a_short_rpdo_is_not_processed() {
        let rpdo = PdoParameters::new(Direction::Receive, 0x201, 1, &[0x6040_0010, 0x60FF_0020]);
        assert!(rpdo.unpack(&Frame::standard(0x201, &[0x0F, 0])).is_none());
        let frame = Frame::standard(0x201, &[0x0F, 0, 0xE8, 3, 0, 0]);
        let written: Vec<_> = rpdo.unpack(&frame).unwrap().map(|(a, v, _)| (a.index, v)).collect();
        assert_eq!(written, [(0x6040, 0x0F), (0x60FF, 1000)]);
    }
}
