//! Process data objects (CiA 301 §7.2.2): fixed layouts of mapped object dictionary entries,
//! packed little endian into one frame. The mapping parameters (objects 0x1600.., 0x1A00..)
//! are described by [`PdoLayout`], so the same table drives encoding, decoding and the
//! generated device descriptions.

use super::sdo::ObjectAddress;
use crate::error::DecodeError;
use crate::frame::{CanId, Frame, MAX_CLASSIC_DATA_LEN};

/// The most objects one PDO maps in this robot (byte-aligned objects of 8, 16 or 32 bits).
pub const MAX_MAPPED: usize = 8;

/// A mapped object: where it lives in the dictionary, its width and signedness, its unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MappedObject {
    /// Index and sub-index.
    pub address: ObjectAddress,
    /// Its name in the EDS.
    pub name: &'static str,
    /// Width on the wire.
    pub bits: u8,
    /// Two's complement.
    pub signed: bool,
    /// Physical unit of one count, e.g. "0.001 rad/s"; "" for bit fields.
    pub unit: &'static str,
}

impl MappedObject {
    /// The mapping entry value of CiA 301 §7.5.2.36: index, sub-index, length in bits.
    pub fn mapping_entry(&self) -> u32 {
        (u32::from(self.address.index) << 16) | (u32::from(self.address.sub) << 8) | u32::from(self.bits)
    }

    fn bytes(&self) -> usize {
        usize::from(self.bits / 8)
    }
}

/// One PDO's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoLayout {
    /// Its name, for messages and the DBC.
    pub name: &'static str,
    /// The mapped objects, in wire order.
    pub objects: &'static [MappedObject],
}

/// Values of a PDO's mapped objects in mapping order, widened to `i64`.
pub type PdoValues = [i64; MAX_MAPPED];

impl PdoLayout {
    /// Bytes on the wire.
    pub const fn len_bytes(&self) -> usize {
        let mut total = 0;
        let mut i = 0;
        while i < self.objects.len() {
            total += self.objects[i].bits as usize / 8;
            i += 1;
        }
        total
    }

    /// Pack `values` (in mapping order) into a frame with identifier `cob_id`. Values are
    /// truncated to the object's width, as a device writing its dictionary entry would.
    // Always inlined: the robot's layouts are constants, so the loop unrolls into fixed stores.
    #[inline(always)]
    pub fn pack(&self, cob_id: u16, values: &[i64]) -> Frame {
        let mut data = [0u8; MAX_CLASSIC_DATA_LEN];
        let mut at = 0;
        for (object, value) in self.objects.iter().zip(values) {
            let n = object.bytes();
            data[at..at + n].copy_from_slice(&value.to_le_bytes()[..n]);
            at += n;
        }
        Frame::standard(cob_id, &data[..at])
    }

    /// Unpack a frame into the mapped values; fails when its length is not the layout's.
    // Always inlined: the robot's layouts are constants, so the loop unrolls into fixed loads.
    #[inline(always)]
    pub fn unpack(&self, frame: &Frame) -> Result<PdoValues, DecodeError> {
        let data = frame.data();
        DecodeError::check_len(frame.id(), self.name, data, self.len_bytes())?;
        let mut values = [0i64; MAX_MAPPED];
        let mut at = 0;
        for (object, value) in self.objects.iter().zip(values.iter_mut()) {
            // Widths are 8, 16 or 32 bits (checked by `validate`); this runs for every PDO
            // of every cycle, so it reads each width directly.
            *value = match (object.bits, object.signed) {
                (8, false) => i64::from(data[at]),
                (8, true) => i64::from(data[at] as i8),
                (16, false) => i64::from(u16::from_le_bytes([data[at], data[at + 1]])),
                (16, true) => i64::from(i16::from_le_bytes([data[at], data[at + 1]])),
                (_, false) => i64::from(u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])),
                (_, true) => i64::from(i32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])),
            };
            at += object.bytes();
        }
        Ok(values)
    }

    /// Checks a layout at start-up or in tests: byte-aligned widths, at most 8 bytes.
    pub fn validate(&self) -> Result<(), String> {
        if self.objects.len() > MAX_MAPPED {
            return Err(format!("{}: {} objects mapped, at most {MAX_MAPPED}", self.name, self.objects.len()));
        }
        if let Some(bad) = self.objects.iter().find(|o| !matches!(o.bits, 8 | 16 | 32)) {
            return Err(format!("{}: {} is {} bits, only 8/16/32 are supported", self.name, bad.name, bad.bits));
        }
        if self.len_bytes() > MAX_CLASSIC_DATA_LEN {
            return Err(format!("{}: {} bytes do not fit a classic frame", self.name, self.len_bytes()));
        }
        Ok(())
    }
}

/// An identifier that is not standard cannot be a PDO of the predefined set.
pub fn standard_cob_id(id: CanId) -> Option<u16> {
    match id {
        CanId::Standard(raw) => Some(raw),
        CanId::Extended(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OBJECTS: &[MappedObject] = &[
        MappedObject {
            address: ObjectAddress { index: 0x6041, sub: 0 },
            name: "statusword",
            bits: 16,
            signed: false,
            unit: "",
        },
        MappedObject {
            address: ObjectAddress { index: 0x606C, sub: 0 },
            name: "velocity_actual",
            bits: 32,
            signed: true,
            unit: "0.001 rad/s",
        },
        MappedObject {
            address: ObjectAddress { index: 0x6061, sub: 0 },
            name: "mode_display",
            bits: 8,
            signed: true,
            unit: "",
        },
    ];
    const LAYOUT: PdoLayout = PdoLayout { name: "test TPDO", objects: OBJECTS };

    #[test]
    fn signed_and_unsigned_values_round_trip() {
        let frame = LAYOUT.pack(0x181, &[0xFFFF, -123_456, -1]);
        assert_eq!(frame.data().len(), 7);
        let values = LAYOUT.unpack(&frame).unwrap();
        assert_eq!(&values[..3], &[0xFFFF, -123_456, -1]);
    }

    #[test]
    fn wrong_length_is_an_error() {
        let frame = Frame::standard(0x181, &[0; 6]);
        assert!(matches!(LAYOUT.unpack(&frame), Err(DecodeError::Length { expected: 7, got: 6, .. })));
    }

    #[test]
    fn mapping_entry_matches_cia301_encoding() {
        assert_eq!(OBJECTS[1].mapping_entry(), 0x606C_0020);
        assert!(LAYOUT.validate().is_ok());
    }
}
