//! The CoE emergency (ETG.1000.6 §5.6.2.8, CiA 301's EMCY carried in the mailbox): a message a
//! SubDevice puts in its mailbox unasked when an error occurs, and again (error code 0) when it
//! clears.
//!
//! ```text
//! mailbox header  length = 10 | address 0 | priority 0 | type 3 (CoE), counter
//! CoE header      u16: number 0, b12-15 service 1 (emergency)
//! emergency       error code u16 | error register u8 (0x1001) | data [5] (manufacturer's)
//! ```
//!
//! A MainDevice meets it where it expects an SDO answer or when it polls the mailbox: SOEM
//! files it as an emergency error of that SubDevice (pysoem calls its emergency callbacks);
//! ethercrab 0.7.1 asserts it never gets one and panics. So a SubDevice sends them only when
//! its segment is told to ([`crate::Segment::with_coe_emergencies`]).

use crate::mailbox::{self, HEADER_LEN, SERVICE_EMERGENCY, TYPE_COE};

/// Bytes after the CoE header.
const BODY_LEN: usize = 8;

/// One emergency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emergency {
    /// The error code (CiA 301 table 21; CiA 402's above it); 0: the error cleared.
    pub error_code: u16,
    /// Object 0x1001 as it is now.
    pub error_register: u8,
    /// Manufacturer-specific bytes.
    pub data: [u8; 5],
}

impl Emergency {
    /// The mailbox message (headers included) with mailbox `counter` (1–7).
    pub fn mailbox_message(&self, counter: u8) -> Vec<u8> {
        let mut body = [0u8; BODY_LEN];
        body[..2].copy_from_slice(&self.error_code.to_le_bytes());
        body[2] = self.error_register;
        body[3..].copy_from_slice(&self.data);
        mailbox::coe(counter, SERVICE_EMERGENCY, &body)
    }

    /// The emergency a mailbox message carries, if it is one.
    pub fn from_mailbox_message(message: &[u8]) -> Option<Self> {
        let body = message.get(HEADER_LEN + 2..HEADER_LEN + 2 + BODY_LEN)?;
        let service = u16::from_le_bytes([message[HEADER_LEN], message[HEADER_LEN + 1]]) >> 12;
        if message[5] & 0x0F != TYPE_COE || service != u16::from(SERVICE_EMERGENCY) {
            return None;
        }
        let mut data = [0; 5];
        data.copy_from_slice(&body[3..]);
        Some(Self { error_code: u16::from_le_bytes([body[0], body[1]]), error_register: body[2], data })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_emergency_is_a_ten_byte_coe_message_of_service_one() {
        let emergency = Emergency { error_code: 0x2310, error_register: 0x01, data: [1, 2, 3, 4, 5] };
        let message = emergency.mailbox_message(3);
        assert_eq!(message, [10, 0, 0, 0, 0, 0x33, 0x00, 0x10, 0x10, 0x23, 0x01, 1, 2, 3, 4, 5]);
        assert_eq!(Emergency::from_mailbox_message(&message), Some(emergency));
    }

    #[test]
    fn an_sdo_response_is_not_an_emergency() {
        let response = mailbox::sdo_request(1, &[0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]);
        assert_eq!(Emergency::from_mailbox_message(&response), None);
        assert_eq!(Emergency::from_mailbox_message(&[0; 9]), None);
    }
}
