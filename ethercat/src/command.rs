//! The datagram commands of ETG.1000.4 §5.4 and how each addresses SubDevices and counts.

/// A datagram's command (the first byte of its header).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// No operation: every SubDevice ignores it.
    Nop,
    /// Auto-increment physical read: the SubDevice whose position word reaches 0 reads.
    Aprd,
    /// Auto-increment physical write.
    Apwr,
    /// Auto-increment physical read-write.
    Aprw,
    /// Configured-address physical read: the SubDevice whose station address matches reads.
    Fprd,
    /// Configured-address physical write.
    Fpwr,
    /// Configured-address physical read-write.
    Fprw,
    /// Broadcast read: every SubDevice ORs its data in.
    Brd,
    /// Broadcast write.
    Bwr,
    /// Broadcast read-write.
    Brw,
    /// Logical read, through each SubDevice's FMMUs.
    Lrd,
    /// Logical write.
    Lwr,
    /// Logical read-write.
    Lrw,
    /// Auto-increment read, multiple write: the addressed SubDevice reads, every other writes.
    Armw,
    /// Configured-address read, multiple write (the distributed clock's system time).
    Frmw,
}

/// How a command picks the SubDevices that act on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Addressing {
    /// Nobody.
    None,
    /// By position: the position word counts up at each SubDevice.
    Position,
    /// By configured station address (or alias).
    Station,
    /// Every SubDevice.
    Broadcast,
    /// By logical address, through the FMMUs.
    Logical,
}

/// What an addressed SubDevice does with the data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Copy memory into the datagram.
    Read,
    /// Copy the datagram into memory.
    Write,
    /// Both: the read first, then the write (so the datagram leaves with the old contents).
    ReadWrite,
    /// Read where addressed, write everywhere else (ARMW, FRMW).
    ReadMultipleWrite,
}

impl Command {
    /// The command of a code; `None` for codes ETG.1000 does not define.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x00 => Self::Nop,
            0x01 => Self::Aprd,
            0x02 => Self::Apwr,
            0x03 => Self::Aprw,
            0x04 => Self::Fprd,
            0x05 => Self::Fpwr,
            0x06 => Self::Fprw,
            0x07 => Self::Brd,
            0x08 => Self::Bwr,
            0x09 => Self::Brw,
            0x0A => Self::Lrd,
            0x0B => Self::Lwr,
            0x0C => Self::Lrw,
            0x0D => Self::Armw,
            0x0E => Self::Frmw,
            _ => return None,
        })
    }

    /// The code on the wire.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// How it picks its SubDevices.
    pub fn addressing(self) -> Addressing {
        match self {
            Self::Nop => Addressing::None,
            Self::Aprd | Self::Apwr | Self::Aprw | Self::Armw => Addressing::Position,
            Self::Fprd | Self::Fpwr | Self::Fprw | Self::Frmw => Addressing::Station,
            Self::Brd | Self::Bwr | Self::Brw => Addressing::Broadcast,
            Self::Lrd | Self::Lwr | Self::Lrw => Addressing::Logical,
        }
    }

    /// What it does with the data.
    pub fn access(self) -> Option<Access> {
        match self {
            Self::Nop => None,
            Self::Aprd | Self::Fprd | Self::Brd | Self::Lrd => Some(Access::Read),
            Self::Apwr | Self::Fpwr | Self::Bwr | Self::Lwr => Some(Access::Write),
            Self::Aprw | Self::Fprw | Self::Brw | Self::Lrw => Some(Access::ReadWrite),
            Self::Armw | Self::Frmw => Some(Access::ReadMultipleWrite),
        }
    }
}

/// What a SubDevice adds to the working counter: 1 for a read, 1 for a write, 3 for both
/// (ETG.1000.4 §5.4.1: a read-write counts its read once and its write twice).
pub fn working_counter_increment(read: bool, written: bool) -> u16 {
    match (read, written) {
        (false, false) => 0,
        (true, false) | (false, true) => 1,
        (true, true) => 3,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_defined_code_reads_back_and_the_rest_are_refused() {
        for code in 0..=0x0E {
            assert_eq!(Command::from_code(code).map(Command::code), Some(code));
        }
        assert_eq!(Command::from_code(0x0F), None);
        assert_eq!(Command::from_code(0xFF), None);
    }

    #[test]
    fn the_working_counter_counts_a_read_once_a_write_once_and_both_three_times() {
        assert_eq!(working_counter_increment(false, false), 0);
        assert_eq!(working_counter_increment(true, false), 1);
        assert_eq!(working_counter_increment(false, true), 1);
        assert_eq!(working_counter_increment(true, true), 3);
    }

    #[test]
    fn commands_address_as_etg_1000_says() {
        assert_eq!(Command::Aprd.addressing(), Addressing::Position);
        assert_eq!(Command::Frmw.addressing(), Addressing::Station);
        assert_eq!(Command::Brd.addressing(), Addressing::Broadcast);
        assert_eq!(Command::Lrw.addressing(), Addressing::Logical);
        assert_eq!(Command::Lrw.access(), Some(Access::ReadWrite));
        assert_eq!(Command::Armw.access(), Some(Access::ReadMultipleWrite));
    }
}
