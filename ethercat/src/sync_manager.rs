//! A SyncManager (ETG.1000.4 §6.7): guards a physical memory area between the MainDevice and
//! the SubDevice's application, as a mailbox (one buffer, full/empty) or a buffered area.
//!
//! Register layout at 0x0800 + 8·n: start u16, length u16, control u8 (b0-1 mode: 00 buffered,
//! 10 mailbox; b2-3 direction: 00 read by the MainDevice, 01 written by it; b6 watchdog), status
//! u8 (b3 mailbox full), activate u8 (b0 enable, b1 repeat), PDI control u8.

/// How a SyncManager buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SyncManagerMode {
    /// Three buffers, the latest data (process data).
    Buffered,
    /// One buffer, full or empty (a mailbox).
    Mailbox,
    /// A reserved mode code.
    Reserved,
}

/// Which side writes the area.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SyncManagerDirection {
    /// The MainDevice reads it (the SubDevice's inputs, its mailbox answers).
    MainDeviceReads,
    /// The MainDevice writes it (outputs, mailbox requests).
    MainDeviceWrites,
    /// A reserved direction code.
    Reserved,
}

/// One SyncManager's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncManager {
    /// First physical byte.
    pub start: u16,
    /// Bytes.
    pub len: u16,
    /// The control byte as written.
    pub control: u8,
    /// Enabled by the MainDevice.
    pub enabled: bool,
}

impl SyncManager {
    /// Parses the 8 register bytes.
    pub fn from_registers(bytes: &[u8]) -> Self {
        Self {
            start: u16::from_le_bytes([bytes[0], bytes[1]]),
            len: u16::from_le_bytes([bytes[2], bytes[3]]),
            control: bytes[4],
            enabled: bytes[6] & 1 != 0,
        }
    }

    /// Its mode.
    pub fn mode(&self) -> SyncManagerMode {
        match self.control & 0x03 {
            0b00 => SyncManagerMode::Buffered,
            0b10 => SyncManagerMode::Mailbox,
            _ => SyncManagerMode::Reserved,
        }
    }

    /// Its direction.
    pub fn direction(&self) -> SyncManagerDirection {
        match (self.control >> 2) & 0x03 {
            0b00 => SyncManagerDirection::MainDeviceReads,
            0b01 => SyncManagerDirection::MainDeviceWrites,
            _ => SyncManagerDirection::Reserved,
        }
    }

    /// The physical bytes it guards, as far as they lie within `memory_len` bytes of ESC memory
    /// (a MainDevice may configure a SyncManager that runs past the end: its bytes beyond do
    /// not exist).
    pub fn area(&self, memory_len: usize) -> std::ops::Range<usize> {
        let start = usize::from(self.start).min(memory_len);
        start..(start + usize::from(self.len)).min(memory_len)
    }

    /// Whether a physical range `[from, to)` touches its last byte: the access that completes a
    /// buffer (ETG.1000.4 §6.7.2).
    pub fn completes(&self, from: u16, to: u16) -> bool {
        self.enabled && self.len > 0 && {
            // In u32: a buffer configured past 0xFFFF has its last byte there, not wrapped round.
            let last = u32::from(self.start) + u32::from(self.len) - 1;
            u32::from(from) <= last && last < u32::from(to)
        }
    }

    /// Whether a physical range `[from, to)` overlaps its area.
    pub fn overlaps(&self, from: u16, to: u16) -> bool {
        self.len > 0 && from < self.start.wrapping_add(self.len) && self.start < to
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mailbox_written_by_the_main_device_parses_as_such() {
        let sm = SyncManager::from_registers(&[0x00, 0x10, 0x80, 0x00, 0x26, 0x00, 0x01, 0x00]);
        assert_eq!((sm.start, sm.len, sm.enabled), (0x1000, 128, true));
        assert_eq!(sm.mode(), SyncManagerMode::Mailbox);
        assert_eq!(sm.direction(), SyncManagerDirection::MainDeviceWrites);
        let inputs = SyncManager::from_registers(&[0x80, 0x11, 12, 0, 0x20, 0, 1, 0]);
        assert_eq!(
            (inputs.mode(), inputs.direction()),
            (SyncManagerMode::Buffered, SyncManagerDirection::MainDeviceReads)
        );
    }

    #[test]
    fn only_an_access_to_the_last_byte_completes_the_buffer() {
        let sm = SyncManager { start: 0x1000, len: 128, control: 0x26, enabled: true };
        assert!(sm.completes(0x1000, 0x1080));
        assert!(sm.completes(0x107F, 0x1080));
        assert!(!sm.completes(0x1000, 0x107F));
        assert!(!SyncManager { enabled: false, ..sm }.completes(0x1000, 0x1080));
    }
}
