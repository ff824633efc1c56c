//! A fieldbus memory management unit (ETG.1000.4 §6.6): maps a range of the logical address
//! space bit-exactly onto physical memory, for reading, writing or both.
//!
//! Register layout at 0x0600 + 16·n: logical start u32, length u16 (bytes), logical start bit
//! u8, logical end bit u8, physical start u16, physical start bit u8, type u8 (b0 read, b1
//! write), activate u8 (b0), 3 reserved bytes.

/// One FMMU's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fmmu {
    /// First logical byte.
    pub logical_start: u32,
    /// Bytes spanned in the logical space.
    pub len: u16,
    /// First bit of the first logical byte.
    pub logical_start_bit: u8,
    /// Last bit of the last logical byte.
    pub logical_end_bit: u8,
    /// First physical byte.
    pub physical_start: u16,
    /// First bit of it.
    pub physical_start_bit: u8,
    /// Maps for logical reads (physical → frame).
    pub read: bool,
    /// Maps for logical writes (frame → physical).
    pub write: bool,
    /// In use.
    pub active: bool,
}

impl Fmmu {
    /// Parses the 16 register bytes.
    pub fn from_registers(bytes: &[u8]) -> Self {
        Self {
            logical_start: u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]),
            len: u16::from_le_bytes([bytes[4], bytes[5]]),
            logical_start_bit: bytes[6] & 7,
            logical_end_bit: bytes[7] & 7,
            physical_start: u16::from_le_bytes([bytes[8], bytes[9]]),
            physical_start_bit: bytes[10] & 7,
            read: bytes[11] & 1 != 0,
            write: bytes[11] & 2 != 0,
            active: bytes[12] & 1 != 0,
        }
    }

    /// The logical bits it maps: `[first, end)` in bits from logical address 0.
    fn logical_bits(&self) -> (u64, u64) {
        let first = u64::from(self.logical_start) * 8 + u64::from(self.logical_start_bit);
        let last_byte = u64::from(self.logical_start) + u64::from(self.len.max(1)) - 1;
        let end = last_byte * 8 + u64::from(self.logical_end_bit) + 1;
        (first, end.max(first))
    }

    /// Calls `each(logical_bit, physical_bit)` for every bit this FMMU maps inside the
    /// datagram's logical range `[address, address + len)`; returns whether any did.
    pub fn overlap(&self, address: u32, len: usize, mut each: impl FnMut(u64, u64)) -> bool {
        if !self.active || self.len == 0 {
            return false;
        }
        let (first, end) = self.logical_bits();
        let from = (u64::from(address) * 8).max(first);
        let to = ((u64::from(address) + len as u64) * 8).min(end);
        if from >= to {
            return false;
        }
        let physical_first = u64::from(self.physical_start) * 8 + u64::from(self.physical_start_bit);
        for bit in from..to {
            each(bit, physical_first + (bit - first));
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmmu(logical: u32, len: u16, start_bit: u8, end_bit: u8, physical: u16, physical_bit: u8) -> Fmmu {
        Fmmu {
            logical_start: logical,
            len,
            logical_start_bit: start_bit,
            logical_end_bit: end_bit,
            physical_start: physical,
            physical_start_bit: physical_bit,
            read: true,
            write: false,
            active: true,
        }
    }

    #[test]
    fn registers_parse_as_the_layout_says() {
        let bytes = [0x10, 0, 0, 0, 6, 0, 0, 7, 0x00, 0x11, 0, 0x01, 0x01, 0, 0, 0];
        let parsed = Fmmu::from_registers(&bytes);
        assert_eq!(parsed, fmmu(0x10, 6, 0, 7, 0x1100, 0));
    }

    #[test]
    fn a_byte_mapping_maps_only_the_overlap_of_the_datagram() {
        let map = fmmu(0x10, 4, 0, 7, 0x1100, 0);
        let mut bits = Vec::new();
        assert!(map.overlap(0x12, 8, |l, p| bits.push((l, p))));
        assert_eq!(bits.len(), 16, "bytes 0x12 and 0x13");
        assert_eq!(bits[0], (0x12 * 8, 0x1102 * 8));
        assert!(!map.overlap(0x14, 4, |_, _| ()));
        assert!(!map.overlap(0x0C, 4, |_, _| ()));
    }

    #[test]
    fn a_bit_mapping_maps_exactly_its_bits_to_the_physical_bit() {
        // Logical bits 3..=5 of byte 0x20 onto physical 0x1000 bit 1.
        let map = fmmu(0x20, 1, 3, 5, 0x1000, 1);
        let mut bits = Vec::new();
        map.overlap(0x20, 1, |l, p| bits.push((l - 0x20 * 8, p - 0x1000 * 8)));
        assert_eq!(bits, [(3, 1), (4, 2), (5, 3)]);
    }

    #[test]
    fn an_inactive_fmmu_maps_nothing() {
        let map = Fmmu { active: false, ..fmmu(0, 4, 0, 7, 0x1000, 0) };
        assert!(!map.overlap(0, 4, |_, _| ()));
    }
}
