//! CoE's SDO service, the server side (ETG.1000.6 §5.6.2, CiA 301's SDO protocol in a mailbox):
//! expedited transfers of up to 4 bytes, normal ones with the data in the one mailbox, and
//! segmented ones for what does not fit it, with the toggle bit checked.
//!
//! ```text
//! SDO   command u8 | index u16 | sub u8 | data[4] (| more data, normal transfer)
//!       initiate download 0x21/0x23 (b1 expedited, b0 size indicated, b2-3 unused bytes)
//!       initiate upload   0x40 → 0x41 (size, data) / 0x43 (expedited)
//!       download segment  b4 toggle, b1-3 unused of 7, b0 last → 0x20 | toggle
//!       upload segment    0x60 | toggle → b4 toggle, b1-3 unused of 7, b0 last, then data
//!       abort             0x80 | index | sub | code u32
//! segment = command u8 and its data, padded to 7 bytes; its length is the mailbox's
//! ```

use crate::al::AlState;
use crate::dictionary::{CoeDictionary, abort};

/// Bytes of the mailbox and CoE headers before the SDO.
const HEADERS_LEN: usize = crate::mailbox::HEADER_LEN + 2;

/// A segmented transfer under way.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Transfer {
    /// The value being uploaded and how much of it has gone.
    Upload { index: u16, sub: u8, value: Vec<u8>, sent: usize, toggle: bool },
    /// The value being downloaded, its announced size, and the toggle the next segment has.
    Download { index: u16, sub: u8, size: usize, data: Vec<u8>, toggle: bool },
}

/// The SDO server of one SubDevice: stateless but for a segmented transfer under way.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SdoServer {
    transfer: Option<Transfer>,
}

fn abort_answer(index: u16, sub: u8, code: u32) -> Vec<u8> {
    let mut sdo = vec![0x80];
    sdo.extend_from_slice(&index.to_le_bytes());
    sdo.push(sub);
    sdo.extend_from_slice(&code.to_le_bytes());
    sdo
}

fn header(command: u8, index: u16, sub: u8, data: [u8; 4]) -> Vec<u8> {
    let mut sdo = vec![command];
    sdo.extend_from_slice(&index.to_le_bytes());
    sdo.push(sub);
    sdo.extend_from_slice(&data);
    sdo
}

/// A segment: its command (toggle, last, the unused of a short one's 7 bytes) and data.
fn segment(base: u8, toggle: bool, data: &[u8], last: bool) -> Vec<u8> {
    let unused = 7usize.saturating_sub(data.len()) as u8;
    let mut sdo = vec![base | u8::from(toggle) << 4 | unused << 1 | u8::from(last)];
    sdo.extend_from_slice(data);
    sdo.resize(1 + data.len().max(7), 0);
    sdo
}

impl SdoServer {
    /// Forgets a transfer under way (the mailbox was reset).
    pub fn reset(&mut self) {
        self.transfer = None;
    }

    /// Answers one SDO request (`sdo`: from its command byte to the end of the mailbox data)
    /// in `state`, each answer at most `capacity` bytes with its headers; `None` to a client's
    /// abort, which is not answered.
    pub fn serve(
        &mut self,
        sdo: &[u8],
        dictionary: &mut CoeDictionary,
        state: AlState,
        capacity: usize,
    ) -> Option<Vec<u8>> {
        let command = sdo[0];
        let index = u16::from_le_bytes([sdo[1], sdo[2]]);
        let sub = sdo[3];
        let complete_access = command & 0x10 != 0;
        Some(match command >> 5 {
            0 => self.download_segment(sdo, dictionary, state),
            1 | 2 if complete_access => abort_answer(index, sub, abort::COMMAND_SPECIFIER_INVALID),
            1 => self.initiate_download(sdo, dictionary, state),
            2 => self.initiate_upload(index, sub, dictionary, capacity),
            3 => self.upload_segment(command, capacity),
            4 => {
                self.transfer = None;
                return None;
            }
            _ => abort_answer(index, sub, abort::COMMAND_SPECIFIER_INVALID),
        })
    }

    fn initiate_download(&mut self, sdo: &[u8], dictionary: &mut CoeDictionary, state: AlState) -> Vec<u8> {
        let (command, index, sub) = (sdo[0], u16::from_le_bytes([sdo[1], sdo[2]]), sdo[3]);
        self.transfer = None;
        let expedited = command & 0x02 != 0;
        let size_indicated = command & 0x01 != 0;
        let data = if expedited {
            let n = if size_indicated {
                4 - usize::from((command >> 2) & 0x03)
            } else {
                dictionary.upload(index, sub).map_or(4, |v| v.len().min(4))
            };
            &sdo[4..4 + n]
        } else {
            let size = u32::from_le_bytes([sdo[4], sdo[5], sdo[6], sdo[7]]) as usize;
            let here = &sdo[8..];
            if here.len() < size {
                // More than this mailbox carries: the rest comes in segments. Refused now if
                // the object cannot take it, as a real server does before the data flows.
                return match dictionary.entry(index, sub) {
                    Err(code) => abort_answer(index, sub, code),
                    Ok(entry) if entry.value.len() != size => abort_answer(index, sub, abort::LENGTH_MISMATCH),
                    Ok(_) => {
                        let data = here.to_vec();
                        self.transfer = Some(Transfer::Download { index, sub, size, data, toggle: false });
                        header(0x60, index, sub, [0; 4])
                    }
                };
            }
            &here[..size]
        };
        match dictionary.download(index, sub, data, state) {
            Ok(()) => header(0x60, index, sub, [0; 4]),
            Err(code) => abort_answer(index, sub, code),
        }
    }

    fn download_segment(&mut self, sdo: &[u8], dictionary: &mut CoeDictionary, state: AlState) -> Vec<u8> {
        let command = sdo[0];
        let toggle = command & 0x10 != 0;
        let Some(Transfer::Download { index, sub, size, mut data, toggle: expected }) = self.transfer.take() else {
            return abort_answer(0, 0, abort::COMMAND_SPECIFIER_INVALID);
        };
        if toggle != expected {
            return abort_answer(index, sub, abort::TOGGLE_BIT);
        }
        // The segment's data: the mailbox's, less the 7-byte minimum's unused bytes.
        let mut n = sdo.len() - 1;
        if n == 7 {
            n -= usize::from((command >> 1) & 0x07);
        }
        data.extend_from_slice(&sdo[1..1 + n]);
        let last = command & 0x01 != 0;
        if data.len() > size || last && data.len() != size {
            return abort_answer(index, sub, abort::LENGTH_MISMATCH);
        }
        if last {
            if let Err(code) = dictionary.download(index, sub, &data, state) {
                return abort_answer(index, sub, code);
            }
        } else {
            self.transfer = Some(Transfer::Download { index, sub, size, data, toggle: !toggle });
        }
        vec![0x20 | u8::from(toggle) << 4, 0, 0, 0, 0, 0, 0, 0]
    }

    fn initiate_upload(&mut self, index: u16, sub: u8, dictionary: &CoeDictionary, capacity: usize) -> Vec<u8> {
        self.transfer = None;
        let value = match dictionary.upload(index, sub) {
            Ok(value) => value,
            Err(code) => return abort_answer(index, sub, code),
        };
        if value.len() <= 4 {
            let mut data = [0u8; 4];
            data[..value.len()].copy_from_slice(value);
            return header(0x43 | ((4 - value.len() as u8) << 2), index, sub, data);
        }
        let size = (value.len() as u32).to_le_bytes();
        let mut answer = header(0x41, index, sub, size);
        if HEADERS_LEN + answer.len() + value.len() <= capacity {
            answer.extend_from_slice(value);
        } else {
            // Segmented: the size now, every byte in the segments (ethercrab reads none here).
            self.transfer = Some(Transfer::Upload { index, sub, value: value.to_vec(), sent: 0, toggle: false });
        }
        answer
    }

    fn upload_segment(&mut self, command: u8, capacity: usize) -> Vec<u8> {
        let toggle = command & 0x10 != 0;
        let Some(Transfer::Upload { index, sub, value, sent, toggle: expected }) = self.transfer.take() else {
            return abort_answer(0, 0, abort::COMMAND_SPECIFIER_INVALID);
        };
        if toggle != expected {
            return abort_answer(index, sub, abort::TOGGLE_BIT);
        }
        let room = capacity.saturating_sub(HEADERS_LEN + 1).max(7);
        let n = room.min(value.len() - sent);
        let last = sent + n == value.len();
        let answer = segment(0x00, toggle, &value[sent..sent + n], last);
        if !last {
            self.transfer = Some(Transfer::Upload { index, sub, value, sent: sent + n, toggle: !toggle });
        }
        answer
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::{CoeEntry, Writable};

    fn dictionary() -> CoeDictionary {
        let mut d = CoeDictionary::default();
        d.insert(CoeEntry::new(0x1000, 0, "Device type", 7, Writable::Never, &0x0002_0192u32.to_le_bytes()));
        d.insert(CoeEntry::new(0x1008, 0, "Device name", 9, Writable::Never, b"CMo-R wheel drive"));
        d.insert(CoeEntry::new(0x2000, 0, "Long", 10, Writable::Always, &[0; 20]));
        d
    }

    fn upload(index: u16, sub: u8) -> [u8; 8] {
        let [lo, hi] = index.to_le_bytes();
        [0x40, lo, hi, sub, 0, 0, 0, 0]
    }

    #[test]
    fn an_expedited_upload_answers_with_the_exact_size() {
        let answer = SdoServer::default().serve(&upload(0x1000, 0), &mut dictionary(), AlState::PreOp, 128).unwrap();
        assert_eq!(answer, [0x43, 0x00, 0x10, 0, 0x92, 0x01, 0x02, 0x00]);
    }

    #[test]
    fn a_value_that_fits_the_mailbox_comes_back_in_one_normal_upload() {
        let answer = SdoServer::default().serve(&upload(0x1008, 0), &mut dictionary(), AlState::PreOp, 128).unwrap();
        assert_eq!(&answer[..8], &[0x41, 0x08, 0x10, 0, 17, 0, 0, 0]);
        assert_eq!(&answer[8..], b"CMo-R wheel drive");
    }

    #[test]
    fn a_value_longer_than_the_mailbox_comes_in_toggled_segments_the_last_marked() {
        let mut server = SdoServer::default();
        let mut d = dictionary();
        // A 20-byte mailbox: 11 bytes of data a segment.
        let answer = server.serve(&upload(0x1008, 0), &mut d, AlState::PreOp, 20).unwrap();
        assert_eq!(answer, [0x41, 0x08, 0x10, 0, 17, 0, 0, 0], "the size, no data");
        let first = server.serve(&[0x60, 0, 0, 0, 0, 0, 0, 0], &mut d, AlState::PreOp, 20).unwrap();
        assert_eq!(first[0], 0x00, "toggle 0, not last");
        assert_eq!(&first[1..], b"CMo-R wheel");
        let second = server.serve(&[0x70, 0, 0, 0, 0, 0, 0, 0], &mut d, AlState::PreOp, 20).unwrap();
        assert_eq!(second[0], 0x10 | 1 << 1 | 0x01, "toggle 1, 1 byte of 7 unused, last");
        assert_eq!(&second[1..7], b" drive");
        assert_eq!(second.len(), 8, "padded to 7 bytes");
        let over = server.serve(&[0x60, 0, 0, 0, 0, 0, 0, 0], &mut d, AlState::PreOp, 20).unwrap();
        assert_eq!(over[0], 0x80, "no transfer under way");
    }

    #[test]
    fn a_segment_with_the_wrong_toggle_aborts_the_transfer() {
        let mut server = SdoServer::default();
        let mut d = dictionary();
        server.serve(&upload(0x1008, 0), &mut d, AlState::PreOp, 20);
        let answer = server.serve(&[0x70, 0, 0, 0, 0, 0, 0, 0], &mut d, AlState::PreOp, 20).unwrap();
        assert_eq!(&answer[..4], &[0x80, 0x08, 0x10, 0]);
        assert_eq!(u32::from_le_bytes(answer[4..8].try_into().unwrap()), abort::TOGGLE_BIT);
    }

    #[test]
    fn a_segmented_download_writes_once_the_last_segment_completes_the_size() {
        let mut server = SdoServer::default();
        let mut d = dictionary();
        // Initiate: 20 bytes announced, 6 in this mailbox.
        let mut initiate = vec![0x21, 0x00, 0x20, 0, 20, 0, 0, 0];
        initiate.extend_from_slice(&[1, 2, 3, 4, 5, 6]);
        assert_eq!(server.serve(&initiate, &mut d, AlState::PreOp, 128).unwrap()[0], 0x60);
        let mut first = vec![0x00];
        first.extend_from_slice(&[7, 8, 9, 10, 11, 12, 13, 14, 15, 16]);
        assert_eq!(server.serve(&first, &mut d, AlState::PreOp, 128).unwrap()[0], 0x20);
        assert_eq!(d.upload(0x2000, 0).unwrap(), &[0; 20], "nothing written before the last");
        // The last: 4 bytes of 7 used.
        let last = [0x10 | 3 << 1 | 0x01, 17, 18, 19, 20, 0, 0, 0];
        assert_eq!(server.serve(&last, &mut d, AlState::PreOp, 128).unwrap()[0], 0x30);
        assert_eq!(d.upload(0x2000, 0).unwrap(), (1..=20).collect::<Vec<u8>>());
    }

    #[test]
    fn a_segmented_download_of_the_wrong_size_or_to_a_missing_object_is_refused_at_once() {
        let mut server = SdoServer::default();
        let mut d = dictionary();
        let wrong_size = [0x21, 0x00, 0x20, 0, 30, 0, 0, 0];
        let answer = server.serve(&wrong_size, &mut d, AlState::PreOp, 128).unwrap();
        assert_eq!(u32::from_le_bytes(answer[4..8].try_into().unwrap()), abort::LENGTH_MISMATCH);
        let missing = [0x21, 0x00, 0x30, 0, 30, 0, 0, 0];
        let answer = server.serve(&missing, &mut d, AlState::PreOp, 128).unwrap();
        assert_eq!(u32::from_le_bytes(answer[4..8].try_into().unwrap()), abort::NO_OBJECT);
        let stray = server.serve(&[0x00, 1, 2, 3, 4, 5, 6, 7], &mut d, AlState::PreOp, 128).unwrap();
        assert_eq!(stray[0], 0x80, "a segment without a transfer");
    }

    #[test]
    fn an_expedited_download_writes_and_a_bad_one_aborts_with_its_code() {
        let mut server = SdoServer::default();
        let mut d = dictionary();
        let answer = server.serve(&[0x23, 0x00, 0x10, 0, 0, 0, 0, 0], &mut d, AlState::PreOp, 128).unwrap();
        assert_eq!(answer[0], 0x80);
        assert_eq!(u32::from_le_bytes(answer[4..8].try_into().unwrap()), abort::READ_ONLY);
        assert_eq!(server.serve(&[0x80, 0, 0, 0, 0, 0, 0, 0], &mut d, AlState::PreOp, 128), None, "an abort");
    }
}
