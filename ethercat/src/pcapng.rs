//! A pcapng capture of the link (the format Wireshark and tshark read, with their EtherCAT
//! dissector): a section header, one Ethernet interface, an enhanced packet block per frame
//! with its time in microseconds. And the reader the replay tests use.
//!
//! ```text
//! SHB  0x0A0D0D0A | len | byte-order magic 0x1A2B3C4D | version 1.0 | section length −1 | len
//! IDB  0x00000001 | len | link type 1 (Ethernet) | reserved | snap length 0 | len
//! EPB  0x00000006 | len | interface 0 | time high | time low | captured | original | data (padded to 4) | len
//! ```

use std::io::{self, Write};

const SHB: u32 = 0x0A0D_0D0A;
const IDB: u32 = 0x0000_0001;
const EPB: u32 = 0x0000_0006;
const BYTE_ORDER_MAGIC: u32 = 0x1A2B_3C4D;
const LINKTYPE_ETHERNET: u16 = 1;

fn block(out: &mut impl Write, kind: u32, body: &[u8]) -> io::Result<()> {
    let len = (12 + body.len().next_multiple_of(4)) as u32;
    out.write_all(&kind.to_le_bytes())?;
    out.write_all(&len.to_le_bytes())?;
    out.write_all(body)?;
    out.write_all(&[0; 3][..body.len().next_multiple_of(4) - body.len()])?;
    out.write_all(&len.to_le_bytes())
}

/// Writes frames as they cross the link.
#[derive(Debug)]
pub struct PcapngWriter<W: Write> {
    out: W,
}

impl<W: Write> PcapngWriter<W> {
    /// Starts a capture: the section header and the Ethernet interface.
    pub fn new(mut out: W) -> io::Result<Self> {
        let mut shb = Vec::new();
        shb.extend_from_slice(&BYTE_ORDER_MAGIC.to_le_bytes());
        shb.extend_from_slice(&1u16.to_le_bytes());
        shb.extend_from_slice(&0u16.to_le_bytes());
        shb.extend_from_slice(&(-1i64).to_le_bytes());
        block(&mut out, SHB, &shb)?;
        let mut idb = Vec::new();
        idb.extend_from_slice(&LINKTYPE_ETHERNET.to_le_bytes());
        idb.extend_from_slice(&0u16.to_le_bytes());
        idb.extend_from_slice(&0u32.to_le_bytes());
        block(&mut out, IDB, &idb)?;
        Ok(Self { out })
    }

    /// One frame at `time_us` (microseconds; the interface's default resolution).
    pub fn frame(&mut self, time_us: u64, frame: &[u8]) -> io::Result<()> {
        let mut epb = Vec::with_capacity(20 + frame.len());
        epb.extend_from_slice(&0u32.to_le_bytes());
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

/// The frames of a capture this module wrote: (time in µs, bytes); an error says where the
/// file stops making sense.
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
    fn a_cut_file_says_where() {
        let mut writer = PcapngWriter::new(Vec::new()).unwrap();
        writer.frame(5, &[1, 2, 3]).unwrap();
        let bytes = writer.finish().unwrap();
        let error = read(&bytes[..bytes.len() - 6]).unwrap_err();
        assert!(error.contains("offset"), "{error}");
    }
}
