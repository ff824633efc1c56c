//! An EtherCAT frame as it crosses the wire (ETG.1000.4 §5.3): an Ethernet II header with
//! EtherType 0x88A4, the 2-byte EtherCAT header, and datagrams one after another.
//!
//! Layouts, little-endian:
//!
//! ```text
//! Ethernet   dst[6] src[6] ethertype u16 (big-endian, 0x88A4)
//! EtherCAT   u16: b0-10 length of the datagrams, b11 reserved, b12-15 type (1 = datagrams)
//! datagram   cmd u8 | idx u8 | address u32 (ADP u16, ADO u16; logical: u32)
//!            | u16: b0-10 data length, b11-13 reserved, b14 circulated, b15 more follow
//!            | irq u16 | data[len] | wkc u16
//! ```
//!
//! Frames are processed in place: a SubDevice reads and writes the datagrams' data and
//! working counters in the buffer it was given, as an ESC does on the fly.

use crate::EthercatError;

/// EtherCAT's EtherType.
pub const ETHERTYPE: u16 = 0x88A4;
/// Bytes before the EtherCAT header.
pub const ETHERNET_HEADER_LEN: usize = 14;
/// The EtherCAT header.
pub const ETHERCAT_HEADER_LEN: usize = 2;
/// A datagram's header, before its data.
pub const DATAGRAM_HEADER_LEN: usize = 10;
/// The working counter after a datagram's data.
pub const WKC_LEN: usize = 2;
/// EtherCAT header type of a frame carrying datagrams.
pub const TYPE_DATAGRAMS: u8 = 1;

/// A datagram's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatagramHeader {
    /// The command code (see [`crate::Command`]).
    pub command: u8,
    /// The MainDevice's index, echoed.
    pub index: u8,
    /// ADP in the low word, ADO in the high word; a logical address as a whole.
    pub address: u32,
    /// Data bytes.
    pub len: usize,
    /// Set by the first SubDevice that forwards a frame back round the ring: a frame that
    /// comes by again is dropped.
    pub circulated: bool,
    /// Another datagram follows.
    pub more: bool,
}

impl DatagramHeader {
    /// The position (auto-increment) or station address.
    pub fn adp(&self) -> u16 {
        self.address as u16
    }

    /// The register or memory offset.
    pub fn ado(&self) -> u16 {
        (self.address >> 16) as u16
    }
}

/// Where one datagram lies in a frame's buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatagramSpan {
    /// Its header.
    pub header: DatagramHeader,
    /// Offset of its header in the buffer.
    pub start: usize,
}

impl DatagramSpan {
    /// Offset of the address field.
    pub fn address_offset(&self) -> usize {
        self.start + 2
    }

    /// The data's range in the buffer.
    pub fn data(&self) -> std::ops::Range<usize> {
        let from = self.start + DATAGRAM_HEADER_LEN;
        from..from + self.header.len
    }

    /// Offset of the working counter.
    pub fn wkc_offset(&self) -> usize {
        self.data().end
    }
}

fn u16_at(buffer: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([buffer[at], buffer[at + 1]])
}

/// Checks an Ethernet frame carrying EtherCAT and finds its datagrams.
pub fn datagrams(frame: &[u8]) -> Result<Vec<DatagramSpan>, EthercatError> {
    if frame.len() < ETHERNET_HEADER_LEN + ETHERCAT_HEADER_LEN {
        return Err(EthercatError::Frame { offset: 0, reason: format!("{} bytes is too short", frame.len()) });
    }
    let ethertype = u16::from_be_bytes([frame[12], frame[13]]);
    if ethertype != ETHERTYPE {
        return Err(EthercatError::Frame { offset: 12, reason: format!("EtherType {ethertype:#06x}, not 0x88A4") });
    }
    let header = u16_at(frame, ETHERNET_HEADER_LEN);
    let length = usize::from(header & 0x07FF);
    let kind = (header >> 12) as u8;
    if kind != TYPE_DATAGRAMS {
        return Err(EthercatError::Frame {
            offset: ETHERNET_HEADER_LEN,
            reason: format!("EtherCAT header type {kind}, not 1 (datagrams)"),
        });
    }
    let body = ETHERNET_HEADER_LEN + ETHERCAT_HEADER_LEN;
    if body + length > frame.len() {
        return Err(EthercatError::Frame {
            offset: ETHERNET_HEADER_LEN,
            reason: format!("header says {length} bytes of datagrams, the frame holds {}", frame.len() - body),
        });
    }
    let end = body + length;
    let mut spans = Vec::new();
    let mut at = body;
    loop {
        if at + DATAGRAM_HEADER_LEN + WKC_LEN > end {
            return Err(EthercatError::Frame { offset: at, reason: "datagram header runs past the frame".into() });
        }
        let flags = u16_at(frame, at + 6);
        let header = DatagramHeader {
            command: frame[at],
            index: frame[at + 1],
            address: u32::from_le_bytes([frame[at + 2], frame[at + 3], frame[at + 4], frame[at + 5]]),
            len: usize::from(flags & 0x07FF),
            circulated: flags & 0x4000 != 0,
            more: flags & 0x8000 != 0,
        };
        let span = DatagramSpan { header, start: at };
        if span.wkc_offset() + WKC_LEN > end {
            return Err(EthercatError::Frame {
                offset: at,
                reason: format!("datagram of {} data bytes runs past the frame", header.len),
            });
        }
        spans.push(span);
        at = span.wkc_offset() + WKC_LEN;
        if !header.more {
            return Ok(spans);
        }
    }
}

/// Adds `increment` to a datagram's working counter in place.
pub fn add_to_working_counter(frame: &mut [u8], span: &DatagramSpan, increment: u16) {
    let at = span.wkc_offset();
    let wkc = u16_at(frame, at).wrapping_add(increment);
    frame[at..at + 2].copy_from_slice(&wkc.to_le_bytes());
}

/// Writes a datagram's ADP in place (the auto-increment position counts up at every SubDevice).
pub fn set_adp(frame: &mut [u8], span: &DatagramSpan, adp: u16) {
    let at = span.address_offset();
    frame[at..at + 2].copy_from_slice(&adp.to_le_bytes());
}

/// Builds a frame from datagrams (for MainDevice-side tests and tools): broadcast destination,
/// the given source, each datagram `(command, index, address, data)` with a working counter of 0.
pub fn build(source: [u8; 6], datagrams: &[(u8, u8, u32, &[u8])]) -> Vec<u8> {
    let mut frame = vec![0xFF; 6];
    frame.extend_from_slice(&source);
    frame.extend_from_slice(&ETHERTYPE.to_be_bytes());
    let length: usize = datagrams.iter().map(|(_, _, _, data)| DATAGRAM_HEADER_LEN + data.len() + WKC_LEN).sum();
    frame.extend_from_slice(&((length as u16 & 0x07FF) | (u16::from(TYPE_DATAGRAMS) << 12)).to_le_bytes());
    for (i, (command, index, address, data)) in datagrams.iter().enumerate() {
        frame.push(*command);
        frame.push(*index);
        frame.extend_from_slice(&address.to_le_bytes());
        let more = if i + 1 < datagrams.len() { 0x8000 } else { 0 };
        frame.extend_from_slice(&((data.len() as u16 & 0x07FF) | more).to_le_bytes());
        frame.extend_from_slice(&[0, 0]);
        frame.extend_from_slice(data);
        frame.extend_from_slice(&[0, 0]);
    }
    // Ethernet's minimum payload of 46 bytes: a MainDevice pads, and the length field says
    // where the datagrams end.
    while frame.len() < 60 {
        frame.push(0);
    }
    frame
}

/// A datagram's working counter.
pub fn working_counter(frame: &[u8], span: &DatagramSpan) -> u16 {
    u16_at(frame, span.wkc_offset())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_built_frame_of_two_datagrams_parses_back_with_padding_ignored() {
        let frame = build([0x10; 6], &[(0x07, 1, 0x0000_0000, &[0, 0]), (0x04, 2, 0x0130_1001, &[0; 6])]);
        assert_eq!(frame.len(), 60);
        let spans = datagrams(&frame).unwrap();
        assert_eq!(spans.len(), 2);
        assert_eq!((spans[0].header.command, spans[0].header.len, spans[0].header.more), (0x07, 2, true));
        assert_eq!((spans[1].header.adp(), spans[1].header.ado(), spans[1].header.len), (0x1001, 0x0130, 6));
        assert!(!spans[1].header.more);
    }

    #[test]
    fn a_frame_of_another_ethertype_is_refused_with_where() {
        let mut frame = build([0x10; 6], &[(0x07, 1, 0, &[0, 0])]);
        frame[12] = 0x08;
        frame[13] = 0x00;
        let error = datagrams(&frame).unwrap_err().to_string();
        assert!(error.contains("offset 12") && error.contains("0x0800"), "{error}");
    }

    #[test]
    fn a_datagram_longer_than_its_frame_is_refused() {
        let mut frame = build([0x10; 6], &[(0x07, 1, 0, &[0, 0])]);
        // Claim 100 data bytes.
        frame[16 + 6] = 100;
        let error = datagrams(&frame).unwrap_err().to_string();
        assert!(error.contains("runs past the frame"), "{error}");
    }

    #[test]
    fn the_working_counter_and_position_change_in_place() {
        let mut frame = build([0x10; 6], &[(0x01, 1, 0xFFFF, &[0, 0])]);
        let span = datagrams(&frame).unwrap()[0];
        add_to_working_counter(&mut frame, &span, 3);
        set_adp(&mut frame, &span, 0);
        let span = datagrams(&frame).unwrap()[0];
        assert_eq!((working_counter(&frame, &span), span.header.adp()), (3, 0));
    }
}
