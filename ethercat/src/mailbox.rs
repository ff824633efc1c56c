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
use crate::dictionary::CoeDictionary;
use crate::sdo::SdoServer;
use crate::sdo_information;

/// Bytes of the mailbox header.
pub const HEADER_LEN: usize = 6;
/// Mailbox type of CoE.
pub const TYPE_COE: u8 = 3;
/// CoE service: emergency (see `emergency`).
pub const SERVICE_EMERGENCY: u8 = 1;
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
pub(crate) fn coe(counter: u8, service: u8, data: &[u8]) -> Vec<u8> {
    let length = (2 + data.len()) as u16;
    let mut out = Vec::with_capacity(HEADER_LEN + 2 + data.len());
    out.extend_from_slice(&length.to_le_bytes());
    out.extend_from_slice(&[0, 0, 0]);
    out.push(TYPE_COE | (counter << 4));
    out.extend_from_slice(&(u16::from(service) << 12).to_le_bytes());
    out.extend_from_slice(data);
    out
}

/// A SubDevice's mailbox server: CoE's SDO (with a segmented transfer under way, if any) and
/// SDO information.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CoeMailbox {
    sdo: SdoServer,
}

impl CoeMailbox {
    /// Forgets a transfer under way (the mailbox was reset, on INIT).
    pub fn reset(&mut self) {
        self.sdo.reset();
    }

    /// Serves one mailbox request written by the MainDevice and returns the mailbox answers
    /// (headers included; none, one, or an SDO information answer's fragments), each at most
    /// `capacity` bytes (the SubDevice→MainDevice mailbox's size).
    pub fn serve(
        &mut self,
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
            SERVICE_SDO_REQUEST if body.len() >= 2 + 8 => {
                let answer = self.sdo.serve(&body[2..], dictionary, state, capacity);
                Ok(answer.map(|sdo| response(counter, &sdo)).into_iter().collect())
            }
            SERVICE_SDO_REQUEST => Err(MailboxError::TooShort(request.len())),
            SERVICE_SDO_INFORMATION => {
                let room = capacity.saturating_sub(HEADER_LEN + 2);
                let answers = sdo_information::serve(&body[2..], dictionary, room);
                Ok(answers.iter().map(|answer| coe(counter, SERVICE_SDO_INFORMATION, answer)).collect())
            }
            _ => Err(MailboxError::UnsupportedService(service)),
        }
    }
}

/// Builds a CoE SDO request (for tests and tools).
pub fn sdo_request(counter: u8, sdo: &[u8]) -> Vec<u8> {
    coe(counter, SERVICE_SDO_REQUEST, sdo)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::abort;

    fn dictionary() -> CoeDictionary {
        crate::robot::drive_dictionary(1)
    }

    fn serve(request: &[u8]) -> Vec<Vec<u8>> {
        CoeMailbox::default().serve(request, &mut dictionary(), AlState::PreOp, 128).unwrap()
    }

    #[test]
    fn an_sdo_answer_is_an_sdo_response_with_the_request_s_counter_and_its_length() {
        let answer = &serve(&sdo_request(1, &[0x40, 0x08, 0x10, 0, 0, 0, 0, 0]))[0];
        assert_eq!(answer[5], TYPE_COE | (1 << 4), "counter echoed");
        assert_eq!(u16::from_le_bytes([answer[6], answer[7]]) >> 12, u16::from(SERVICE_SDO_RESPONSE));
        assert_eq!(&answer[16..], b"CMo-R wheel drive");
        assert_eq!(usize::from(u16::from_le_bytes([answer[0], answer[1]])), answer.len() - HEADER_LEN);
    }

    #[test]
    fn an_abort_travels_as_an_sdo_request() {
        let answer = &serve(&sdo_request(4, &[0x23, 0x00, 0x10, 0, 0, 0, 0, 0]))[0];
        assert_eq!(answer[8], 0x80);
        assert_eq!(u16::from_le_bytes([answer[6], answer[7]]) >> 12, u16::from(SERVICE_SDO_REQUEST));
        assert_eq!(u32::from_le_bytes([answer[12], answer[13], answer[14], answer[15]]), abort::READ_ONLY);
        assert!(serve(&sdo_request(5, &[0x80, 0, 0, 0, 0, 0, 0, 0])).is_empty(), "a client's abort: no answer");
    }

    #[test]
    fn an_sdo_information_request_is_answered_in_the_same_service_with_the_counter() {
        let mut request = coe(5, SERVICE_SDO_INFORMATION, &[0x01, 0, 0, 0, 1, 0]);
        request.resize(128, 0);
        let answers = serve(&request);
        assert_eq!(answers.len(), 1);
        let answer = &answers[0];
        assert_eq!(answer[5], TYPE_COE | (5 << 4));
        assert_eq!(u16::from_le_bytes([answer[6], answer[7]]) >> 12, u16::from(SERVICE_SDO_INFORMATION));
        // OD list response, complete, list type 1: the drive's objects from 0x1000, 0x1001.
        assert_eq!(&answer[8..18], &[0x02, 0, 0, 0, 1, 0, 0x00, 0x10, 0x01, 0x10]);
        assert_eq!(answer.len(), 14 + 2 * dictionary().objects().len());
        assert_eq!(usize::from(u16::from_le_bytes([answer[0], answer[1]])), answer.len() - HEADER_LEN);
    }

    #[test]
    fn other_protocols_and_services_are_refused_by_name() {
        let mut request = sdo_request(1, &[0x40, 0x00, 0x10, 0, 0, 0, 0, 0]);
        request[5] = 0x04; // FoE
        let mut mailbox = CoeMailbox::default();
        let refused = mailbox.serve(&request, &mut dictionary(), AlState::PreOp, 128);
        assert_eq!(refused, Err(MailboxError::UnsupportedType(4)));
        let emergency = coe(1, 1, &[0; 8]);
        let refused = mailbox.serve(&emergency, &mut dictionary(), AlState::PreOp, 128);
        assert_eq!(refused, Err(MailboxError::UnsupportedService(1)));
    }
}
