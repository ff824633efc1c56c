//! The mailbox (ETG.1000.6 §5.6) and CoE's SDO service in it (ETG.1000.6 §5.6.2).
//!
//! ```text
//! mailbox header  length u16 (bytes after the header) | address u16 | channel/priority u8
//!                 | b0-3 type (3 = CoE), b4-6 counter u8
//! CoE header      u16: b0-8 number, b12-15 service (2 SDO request, 3 SDO response, 8 SDO
//!                 information: see `sdo_information`)
//! SDO             command u8 | index u16 | sub u8 | data[4] (| more data, normal transfer)
//! ```

use crate::al::AlState;
use crate::dictionary::{CoeDictionary, abort};
use crate::sdo_information;

/// Bytes of the mailbox header.
pub const HEADER_LEN: usize = 6;
/// Mailbox type of CoE.
pub const TYPE_COE: u8 = 3;
/// CoE service: SDO request.
pub const SERVICE_SDO_REQUEST: u8 = 2;
/// CoE service: SDO response.
pub const SERVICE_SDO_RESPONSE: u8 = 3;
/// CoE service: SDO information.
pub const SERVICE_SDO_INFORMATION: u8 = 8;

/// Why a mailbox request got no CoE answer.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MailboxError {
    /// Shorter than its headers.
    #[error("mailbox of {0} bytes is shorter than its headers")]
    TooShort(usize),
    /// A protocol this SubDevice does not serve.
    #[error("mailbox type {0} is not served (CoE only)")]
    UnsupportedType(u8),
    /// A CoE service this SubDevice does not serve.
    #[error("CoE service {0} is not served (SDO requests and SDO information only)")]
    UnsupportedService(u8),
}

fn response(counter: u8, sdo: &[u8]) -> Vec<u8> {
    // An abort travels as an SDO *request* (ETG.1000.6 §5.6.2.7: "Abort SDO Transfer
    // Request"), whichever side sends it; SOEM takes an abort in a response for data.
    let service = if sdo.first() == Some(&0x80) { SERVICE_SDO_REQUEST } else { SERVICE_SDO_RESPONSE };
    coe(counter, service, sdo)
}

/// A CoE mailbox message of `service` carrying `data`.
fn coe(counter: u8, service: u8, data: &[u8]) -> Vec<u8> {
    let length = (2 + data.len()) as u16;
    let mut out = Vec::with_capacity(HEADER_LEN + 2 + data.len());
    out.extend_from_slice(&length.to_le_bytes());
    out.extend_from_slice(&[0, 0, 0]);
    out.push(TYPE_COE | (counter << 4));
    out.extend_from_slice(&(u16::from(service) << 12).to_le_bytes());
    out.extend_from_slice(data);
    out
}

fn sdo_abort(index: u16, sub: u8, code: u32) -> Vec<u8> {
    let mut sdo = vec![0x80];
    sdo.extend_from_slice(&index.to_le_bytes());
    sdo.push(sub);
    sdo.extend_from_slice(&code.to_le_bytes());
    sdo
}

/// Serves one mailbox request written by the MainDevice and returns the mailbox answers
/// (headers included; none, one, or an SDO information answer's fragments), each at most
/// `capacity` bytes (the SubDevice→MainDevice mailbox's size).
pub fn serve(
    request: &[u8],
    dictionary: &mut CoeDictionary,
    state: AlState,
    capacity: usize,
) -> Result<Vec<Vec<u8>>, MailboxError> {
    if request.len() < HEADER_LEN + 2 {
        return Err(MailboxError::TooShort(request.len()));
    }
    let length = usize::from(u16::from_le_bytes([request[0], request[1]])).min(request.len() - HEADER_LEN);
    let kind = request[5] & 0x0F;
    let counter = (request[5] >> 4) & 0x07;
    if kind != TYPE_COE {
        return Err(MailboxError::UnsupportedType(kind));
    }
    let body = &request[HEADER_LEN..HEADER_LEN + length];
    if body.len() < 2 {
        return Err(MailboxError::TooShort(request.len()));
    }
    let service = (u16::from_le_bytes([body[0], body[1]]) >> 12) as u8;
    match service {
        SERVICE_SDO_REQUEST if body.len() >= 2 + 8 => Ok(serve_sdo(&body[2..], counter, dictionary, state, capacity)),
        SERVICE_SDO_REQUEST => Err(MailboxError::TooShort(request.len())),
        SERVICE_SDO_INFORMATION => {
            let room = capacity.saturating_sub(HEADER_LEN + 2);
            let answers = sdo_information::serve(&body[2..], dictionary, room);
            Ok(answers.iter().map(|answer| coe(counter, SERVICE_SDO_INFORMATION, answer)).collect())
        }
        _ => Err(MailboxError::UnsupportedService(service)),
    }
}

/// An SDO request's answer (none to a client's abort).
fn serve_sdo(sdo: &[u8], counter: u8, dictionary: &mut CoeDictionary, state: AlState, capacity: usize) -> Vec<Vec<u8>> {
    let command = sdo[0];
    let index = u16::from_le_bytes([sdo[1], sdo[2]]);
    let sub = sdo[3];
    let complete_access = command & 0x10 != 0;
    let answer = match command >> 5 {
        // Download (initiate): expedited or normal, the data inline.
        1 if complete_access => sdo_abort(index, sub, abort::COMMAND_SPECIFIER_INVALID),
        1 => {
            let expedited = command & 0x02 != 0;
            let size_indicated = command & 0x01 != 0;
            let data = if expedited {
                let n = if size_indicated { 4 - usize::from((command >> 2) & 0x03) } else { 4 };
                let n = if size_indicated { n } else { dictionary.upload(index, sub).map_or(4, |v| v.len().min(4)) };
                &sdo[4..4 + n]
            } else {
                let size = u32::from_le_bytes([sdo[4], sdo[5], sdo[6], sdo[7]]) as usize;
                match sdo.get(8..8 + size) {
                    Some(data) => data,
                    None => return vec![response(counter, &sdo_abort(index, sub, abort::LENGTH_MISMATCH))],
                }
            };
            match dictionary.download(index, sub, data, state) {
                Ok(()) => {
                    let mut ok = vec![0x60];
                    ok.extend_from_slice(&index.to_le_bytes());
                    ok.push(sub);
                    ok.extend_from_slice(&[0; 4]);
                    ok
                }
                Err(code) => sdo_abort(index, sub, code),
            }
        }
        // Upload (initiate): expedited up to 4 bytes, else normal with the data inline.
        2 if complete_access => sdo_abort(index, sub, abort::COMMAND_SPECIFIER_INVALID),
        2 => match dictionary.upload(index, sub) {
            Ok(value) if value.len() <= 4 => {
                let mut ok = vec![0x43 | ((4 - value.len() as u8) << 2)];
                ok.extend_from_slice(&index.to_le_bytes());
                ok.push(sub);
                let mut data = [0u8; 4];
                data[..value.len()].copy_from_slice(value);
                ok.extend_from_slice(&data);
                ok
            }
            Ok(value) if HEADER_LEN + 2 + 8 + value.len() <= capacity => {
                let mut ok = vec![0x41];
                ok.extend_from_slice(&index.to_le_bytes());
                ok.push(sub);
                ok.extend_from_slice(&(value.len() as u32).to_le_bytes());
                ok.extend_from_slice(value);
                ok
            }
            Ok(_) => sdo_abort(index, sub, abort::OUT_OF_MEMORY),
            Err(code) => sdo_abort(index, sub, code),
        },
        // A client's abort is not answered.
        4 => return Vec::new(),
        _ => sdo_abort(index, sub, abort::COMMAND_SPECIFIER_INVALID),
    };
    vec![response(counter, &answer)]
}

/// Builds a CoE SDO request (for tests and tools).
pub fn sdo_request(counter: u8, sdo: &[u8]) -> Vec<u8> {
    coe(counter, SERVICE_SDO_REQUEST, sdo)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::{CoeEntry, Writable};

    fn dictionary() -> CoeDictionary {
        let mut d = CoeDictionary::default();
        d.insert(CoeEntry::new(0x1000, 0, "Device type", 7, Writable::Never, &0x0002_0192u32.to_le_bytes()));
        d.insert(CoeEntry::new(0x1008, 0, "Device name", 9, Writable::Never, b"CMo-R wheel drive"));
        d.insert(CoeEntry::new(0x6060, 0, "Modes", 2, Writable::Always, &[0]));
        d
    }

    fn upload(index: u16, sub: u8) -> [u8; 8] {
        let [lo, hi] = index.to_le_bytes();
        [0x40, lo, hi, sub, 0, 0, 0, 0]
    }

    #[test]
    fn an_expedited_upload_answers_with_the_exact_size() {
        let answer =
            serve(&sdo_request(1, &upload(0x1000, 0)), &mut dictionary(), AlState::PreOp, 128).unwrap().remove(0);
        assert_eq!(answer[5], TYPE_COE | (1 << 4), "counter echoed");
        assert_eq!(u16::from_le_bytes([answer[6], answer[7]]) >> 12, 3);
        assert_eq!(&answer[8..16], &[0x43, 0x00, 0x10, 0, 0x92, 0x01, 0x02, 0x00]);
    }

    #[test]
    fn a_long_value_comes_back_in_one_normal_upload() {
        let answer =
            serve(&sdo_request(2, &upload(0x1008, 0)), &mut dictionary(), AlState::PreOp, 128).unwrap().remove(0);
        assert_eq!(answer[8], 0x41);
        assert_eq!(u32::from_le_bytes([answer[12], answer[13], answer[14], answer[15]]), 17);
        assert_eq!(&answer[16..], b"CMo-R wheel drive");
        assert_eq!(usize::from(u16::from_le_bytes([answer[0], answer[1]])), answer.len() - HEADER_LEN);
    }

    #[test]
    fn an_expedited_download_writes_and_a_bad_one_aborts_with_its_code() {
        let mut d = dictionary();
        let answer =
            serve(&sdo_request(3, &[0x2F, 0x60, 0x60, 0, 9, 0, 0, 0]), &mut d, AlState::PreOp, 128).unwrap().remove(0);
        assert_eq!(answer[8], 0x60);
        assert_eq!(d.value_u32(0x6060, 0), 9);
        let answer =
            serve(&sdo_request(4, &[0x23, 0x00, 0x10, 0, 0, 0, 0, 0]), &mut d, AlState::PreOp, 128).unwrap().remove(0);
        assert_eq!(answer[8], 0x80);
        assert_eq!(u16::from_le_bytes([answer[6], answer[7]]) >> 12, 2, "an abort is an SDO request");
        assert_eq!(u32::from_le_bytes([answer[12], answer[13], answer[14], answer[15]]), abort::READ_ONLY);
    }

    #[test]
    fn an_sdo_information_request_is_answered_in_the_same_service_with_the_counter() {
        let mut request = coe(5, SERVICE_SDO_INFORMATION, &[0x01, 0, 0, 0, 1, 0]);
        request.resize(128, 0);
        let answers = serve(&request, &mut dictionary(), AlState::PreOp, 128).unwrap();
        assert_eq!(answers.len(), 1);
        let answer = &answers[0];
        assert_eq!(answer[5], TYPE_COE | (5 << 4));
        assert_eq!(u16::from_le_bytes([answer[6], answer[7]]) >> 12, u16::from(SERVICE_SDO_INFORMATION));
        // OD list response, complete, list type 1: the three objects.
        assert_eq!(&answer[8..], &[0x02, 0, 0, 0, 1, 0, 0x00, 0x10, 0x08, 0x10, 0x60, 0x60]);
        assert_eq!(usize::from(u16::from_le_bytes([answer[0], answer[1]])), answer.len() - HEADER_LEN);
    }

    #[test]
    fn other_protocols_are_refused_by_name() {
        let mut request = sdo_request(1, &upload(0x1000, 0));
        request[5] = 0x04; // FoE
        assert_eq!(serve(&request, &mut dictionary(), AlState::PreOp, 128), Err(MailboxError::UnsupportedType(4)));
    }
}
