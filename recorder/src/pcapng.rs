//! pcapng captures (the format Wireshark and tshark read): a section header, one interface
//! description per link (Ethernet for an EtherCAT link, SocketCAN for a CAN bus, named), an
//! enhanced packet block per frame with its time in microseconds. And the reader the replay
//! tests use.
//!
//! ```text
//! SHB  0x0A0D0D0A | len | byte-order magic 0x1A2B3C4D | version 1.0 | section length −1 | len
//! IDB  0x00000001 | len | link type | reserved | snap length 0 | [if_name option, end] | len
//! EPB  0x00000006 | len | interface | time high | time low | captured | original | data (padded to 4) | len
//! ```

use std::io::{self, Write};

use cmor_protocol::Frame;

const SHB: u32 = 0x0A0D_0D0A;
const IDB: u32 = 0x0000_0001;
const EPB: u32 = 0x0000_0006;
const BYTE_ORDER_MAGIC: u32 = 0x1A2B_3C4D;
/// The IDB option holding the interface's name.
const OPTION_IF_NAME: u16 = 2;

/// What a captured interface carries: the pcap link type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u16)]
pub enum LinkType {
    /// Ethernet frames (an EtherCAT link), FCS not included.
    Ethernet = 1,
    /// Linux SocketCAN `struct can_frame`s ([`socketcan_packet`]).
    CanSocketcan = 227,
}

/// One interface of a capture.
#[derive(Debug, Clone, Copy)]
pub struct Interface<'a> {
    /// What it carries.
    pub link_type: LinkType,
    /// Its name as Wireshark shows it (`vcan0`); none if empty.
    pub name: &'a str,
}

fn block(out: &mut impl Write, kind: u32, body: &[u8]) -> io::Result<()> {
    let len = (12 + body.len().next_multiple_of(4)) as u32;
    out.write_all(&kind.to_le_bytes())?;
    out.write_all(&len.to_le_bytes())?;
    out.write_all(body)?;
    out.write_all(&[0; 3][..body.len().next_multiple_of(4) - body.len()])?;
    out.write_all(&len.to_le_bytes())
}

/// A CAN frame as LINKTYPE_CAN_SOCKETCAN carries it: Linux's `struct can_frame`, its
/// identifier (with the extended-frame flag) in network byte order, then the length, three
/// bytes of padding and the eight data bytes.
pub fn socketcan_packet(frame: &Frame) -> [u8; 16] {
    const CAN_EFF_FLAG: u32 = 0x8000_0000;
    let id = frame.id();
    let word = if id.is_extended() { id.raw() | CAN_EFF_FLAG } else { id.raw() };
    let mut packet = [0; 16];
    packet[..4].copy_from_slice(&word.to_be_bytes());
    packet[4] = frame.dlc();
    packet[8..8 + frame.data().len()].copy_from_slice(frame.data());
    packet
}

/// Writes frames as they cross the links.
#[derive(Debug)]
pub struct PcapngWriter<W: Write> {
    out: W,
    interfaces: u32,
}

impl<W: Write> PcapngWriter<W> {
    /// Starts a capture of one unnamed Ethernet interface (an EtherCAT link).
    pub fn new(out: W) -> io::Result<Self> {
        Self::with_interfaces(out, &[Interface { link_type: LinkType::Ethernet, name: "" }])
    }

    /// Starts a capture of these interfaces, numbered from 0 in this order.
    pub fn with_interfaces(mut out: W, interfaces: &[Interface]) -> io::Result<Self> {
        let mut shb = Vec::new();
        shb.extend_from_slice(&BYTE_ORDER_MAGIC.to_le_bytes());
        shb.extend_from_slice(&1u16.to_le_bytes());
        shb.extend_from_slice(&0u16.to_le_bytes());
        shb.extend_from_slice(&(-1i64).to_le_bytes());
        block(&mut out, SHB, &shb)?;
        for interface in interfaces {
            let mut idb = Vec::new();
            idb.extend_from_slice(&(interface.link_type as u16).to_le_bytes());
            idb.extend_from_slice(&0u16.to_le_bytes());
            idb.extend_from_slice(&0u32.to_le_bytes());
            if !interface.name.is_empty() {
                let name = interface.name.as_bytes();
                idb.extend_from_slice(&OPTION_IF_NAME.to_le_bytes());
                idb.extend_from_slice(&(name.len() as u16).to_le_bytes());
                idb.extend_from_slice(name);
                idb.resize(idb.len().next_multiple_of(4), 0);
                // opt_endofopt
                idb.extend_from_slice(&[0; 4]);
            }
            block(&mut out, IDB, &idb)?;
        }
        Ok(Self { out, interfaces: interfaces.len() as u32 })
    }

    /// One frame on interface 0 at `time_us` (microseconds; the interface's default resolution).
    pub fn frame(&mut self, time_us: u64, frame: &[u8]) -> io::Result<()> {
        self.frame_on(0, time_us, frame)
    }

    /// One frame on the `interface`-th interface; an interface the capture does not have is
    /// an error (`InvalidInput`), not a block Wireshark would refuse.
    pub fn frame_on(&mut self, interface: u32, time_us: u64, frame: &[u8]) -> io::Result<()> {
        if interface >= self.interfaces {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("interface {interface}: the capture has {}", self.interfaces),
            ));
        }
        let mut epb = Vec::with_capacity(20 + frame.len());
        epb.extend_from_slice(&interface.to_le_bytes());
        epb.extend_from_slice(&((time_us >> 32) as u32).to_le_bytes());
        epb.extend_from_slice(&(time_us as u32).to_le_bytes());
        epb.extend_from_slice(&(frame.len() as u32).to_le_bytes());
        epb.extend_from_slice(&(frame.len() as u32).to_le_bytes());
        epb.extend_from_slice(frame);
        block(&mut self.out, EPB, &epb)
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// The frames of a capture this module wrote, of every interface: (time in µs, bytes); an
/// error says where the file stops making sense.
pub fn read(bytes: &[u8]) -> Result<Vec<(u64, Vec<u8>)>, String> {
    let mut frames = Vec::new();
    let mut at = 0;
    let word = |at: usize| -> Result<u32, String> {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .ok_or(format!("offset {at}: cut short"))
    };
    while at < bytes.len() {
        let kind = word(at)?;
        let len = word(at + 4)? as usize;
        if len < 12 || at + len > bytes.len() {
            return Err(format!("offset {at}: block length {len} runs past the file"));
        }
        if at == 0 && (kind != SHB || word(8)? != BYTE_ORDER_MAGIC) {
            return Err("offset 0: not a little-endian pcapng file".into());
        }
        if kind == EPB {
            let high = u64::from(word(at + 12)?);
            let low = u64::from(word(at + 16)?);
            let captured = word(at + 20)? as usize;
            let data =
                bytes.get(at + 28..at + 28 + captured).ok_or(format!("offset {at}: packet runs past its block"))?;
            frames.push((high << 32 | low, data.to_vec()));
        }
        at += len;
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_written_read_back_with_their_times() {
        let mut writer = PcapngWriter::new(Vec::new()).unwrap();
        writer.frame(5, &[1, 2, 3]).unwrap();
        writer.frame(1 << 33, &[4; 60]).unwrap();
        let bytes = writer.finish().unwrap();
        assert_eq!(bytes.len() % 4, 0);
        assert_eq!(read(&bytes).unwrap(), vec![(5, vec![1, 2, 3]), (1 << 33, vec![4; 60])]);
    }

    #[test]
    fn named_interfaces_keep_their_frames_apart_and_an_unknown_one_is_refused() {
        let interfaces = [
            Interface { link_type: LinkType::CanSocketcan, name: "vcan0" },
            Interface { link_type: LinkType::CanSocketcan, name: "vcan1" },
        ];
        let mut writer = PcapngWriter::with_interfaces(Vec::new(), &interfaces).unwrap();
        writer.frame_on(1, 7, &[9; 16]).unwrap();
        assert_eq!(writer.frame_on(2, 8, &[1]).unwrap_err().kind(), io::ErrorKind::InvalidInput);
        let bytes = writer.finish().unwrap();
        assert_eq!(read(&bytes).unwrap(), vec![(7, vec![9; 16])]);
        assert!(bytes.windows(5).any(|w| w == b"vcan1"));
    }

    #[test]
    fn a_socketcan_packet_has_the_id_in_network_order_with_its_flag() {
        use cmor_protocol::CanId;
        let frame = Frame::new(CanId::extended(0x18FF_1234).unwrap(), &[1, 2, 3]).unwrap();
        let packet = socketcan_packet(&frame);
        assert_eq!(packet[..4], [0x98, 0xFF, 0x12, 0x34]);
        assert_eq!(packet[4], 3);
        assert_eq!(packet[8..11], [1, 2, 3]);
        let standard = socketcan_packet(&Frame::new(CanId::standard(0x181).unwrap(), &[]).unwrap());
        assert_eq!(standard[..5], [0, 0, 0x01, 0x81, 0]);
    }

    #[test]
    fn a_cut_file_says_where() {
        let mut writer = PcapngWriter::new(Vec::new()).unwrap();
        writer.frame(5, &[1, 2, 3]).unwrap();
        let bytes = writer.finish().unwrap();
        let error = read(&bytes[..bytes.len() - 6]).unwrap_err();
        assert!(error.contains("offset"), "{error}");
    }
}
