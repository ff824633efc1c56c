//! An SDO server (CiA 301 §7.2.4.3): expedited reads and writes of one entry; segmented and
//! block upload of long ones (texts); segmented and block download, the value written once
//! whole; every request it cannot serve answered with an abort code, never with silence.
//!
//! The transfer in progress lives in the server ([`SdoServer::transfer`]); one at a time, as
//! CiA 301 allows per SDO channel: a new initiate ends the one before.

use super::sdo::{ObjectAddress, SdoRequest, SdoResponse, abort};
use super::sdo_block::{BlockSegment, MAX_BLOCK_SIZE, SEGMENT_BYTES, crc, unused_in_last_segment};

/// The sub-block size a server asks for in block downloads.
const DOWNLOAD_BLOCK_SIZE: u8 = MAX_BLOCK_SIZE;

/// The longest value a download may bring (larger ones are refused at initiate).
const MAX_DOWNLOAD_BYTES: u32 = 4096;

/// What a server's transfer in progress is.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Transfer {
    SegmentedUpload {
        address: ObjectAddress,
        data: Vec<u8>,
        sent: usize,
        toggle: bool,
    },
    SegmentedDownload {
        address: ObjectAddress,
        data: Vec<u8>,
        size: Option<u32>,
        toggle: bool,
    },
    BlockUpload {
        address: ObjectAddress,
        data: Vec<u8>,
        /// Bytes the client has acknowledged.
        acknowledged: usize,
        /// Segments of the sub-block in flight.
        in_flight: u8,
        block_size: u8,
        client_crc: bool,
    },
    BlockDownload {
        address: ObjectAddress,
        data: Vec<u8>,
        size: Option<u32>,
        /// The sequence number the next segment must carry.
        next_sequence: u8,
        /// Whether the segment marked last has arrived (the end service is due).
        complete: bool,
        block_size: u8,
        client_crc: bool,
    },
}

/// A server's transfer in progress, if any (kept by the server, driven by [`SdoServer`]).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SdoTransfer(Option<Transfer>);

/// An SDO server: the node says how to read and write its entries, the trait serves the
/// protocol.
pub trait SdoServer {
    /// The entry's value and its length in bytes, or the abort code.
    fn read(&self, address: ObjectAddress) -> Result<(u32, u8), u32>;
    /// Write `len` bytes of `value` to the entry, or say why not with the abort code.
    fn write(&mut self, address: ObjectAddress, value: u32, len: u8) -> Result<(), u32>;
    /// A value longer than four bytes (a text); `None` if the entry is not one.
    fn read_long(&self, _address: ObjectAddress) -> Option<Vec<u8>> {
        None
    }
    /// Write a value longer than four bytes (a text), or say why not. By default no entry
    /// takes one: an entry that exists is too short for it.
    fn write_long(&mut self, address: ObjectAddress, _data: &[u8]) -> Result<(), u32> {
        self.read(address).map(|_| ()).and(Err(abort::LENGTH_TOO_HIGH))
    }
    /// Where the server keeps its transfer in progress.
    fn transfer(&mut self) -> &mut SdoTransfer;

    /// Whether a block download is receiving segments: the next frame to this server is one
    /// ([`serve_block_segment`](Self::serve_block_segment)), not a request.
    fn in_block_download(&mut self) -> bool {
        matches!(&self.transfer().0, Some(Transfer::BlockDownload { complete: false, .. }))
    }

    /// A value downloaded whole, written by its length.
    fn write_bytes(&mut self, address: ObjectAddress, data: &[u8]) -> Result<(), u32> {
        match data.len() {
            0 => Err(abort::LENGTH_TOO_LOW),
            n @ 1..=4 => {
                let mut value = [0u8; 4];
                value[..n].copy_from_slice(data);
                self.write(address, u32::from_le_bytes(value), n as u8)
            }
            _ => self.write_long(address, data),
        }
    }

    /// One segment of a block download's sub-block: the acknowledge at the sub-block's end.
    fn serve_block_segment(&mut self, segment: BlockSegment) -> Option<SdoResponse> {
        let Some(Transfer::BlockDownload { data, next_sequence, complete, block_size, .. }) = &mut self.transfer().0
        else {
            return None;
        };
        let block_size = *block_size;
        // A segment out of order is dropped; the acknowledge tells the client where to resume.
        if segment.sequence == *next_sequence {
            data.extend_from_slice(&segment.data);
            *next_sequence += 1;
            *complete = segment.last;
        }
        // A client that never ends (or a rogue node) does not grow the server without bound.
        if data.len() > MAX_DOWNLOAD_BYTES as usize + SEGMENT_BYTES {
            let Some(Transfer::BlockDownload { address, .. }) = self.transfer().0.take() else { return None };
            return Some(SdoResponse::Abort { address, code: abort::LENGTH_TOO_HIGH });
        }
        if segment.last || segment.sequence >= block_size {
            let ack_sequence = *next_sequence - 1;
            *next_sequence = 1;
            return Some(SdoResponse::BlockDownloadAck { ack_sequence, block_size });
        }
        None
    }

    /// The answers to a client's request, in order: none to a client's abort (CiA 301
    /// §7.2.4.3.17), a sub-block of segments to a block upload's start or acknowledge, one
    /// response to everything else.
    fn serve(&mut self, request: SdoRequest) -> Vec<SdoResponse> {
        let answer = |response| vec![response];
        let refuse = |address, code| vec![SdoResponse::Abort { address, code }];
        let no_transfer = ObjectAddress { index: 0, sub: 0 };
        match request {
            SdoRequest::Download { address, value, len } => {
                self.transfer().0 = None;
                // Expedited without a size: the entry's own width.
                let len = if len == 0 { self.read(address).map_or(4, |(_, width)| width) } else { len };
                match self.write(address, value, len) {
                    Ok(()) => answer(SdoResponse::DownloadDone { address }),
                    Err(code) => refuse(address, code),
                }
            }
            SdoRequest::Upload { address } => {
                self.transfer().0 = None;
                if let Some(data) = self.read_long(address) {
                    let size = data.len() as u32;
                    self.transfer().0 = Some(Transfer::SegmentedUpload { address, data, sent: 0, toggle: false });
                    return answer(SdoResponse::UploadInitiated { address, size });
                }
                match self.read(address) {
                    Ok((value, len)) => answer(SdoResponse::Uploaded { address, value, len }),
                    Err(code) => refuse(address, code),
                }
            }
            SdoRequest::UploadSegment { toggle } => {
                let Some(Transfer::SegmentedUpload { address, data, sent, toggle: expected }) = &mut self.transfer().0
                else {
                    return refuse(no_transfer, abort::COMMAND_SPECIFIER_INVALID);
                };
                let address = *address;
                if toggle != *expected {
                    self.transfer().0 = None;
                    return refuse(address, abort::TOGGLE_BIT_NOT_ALTERNATED);
                }
                let rest = &data[*sent..];
                let n = rest.len().min(SEGMENT_BYTES);
                let mut bytes = [0u8; SEGMENT_BYTES];
                bytes[..n].copy_from_slice(&rest[..n]);
                *sent += n;
                *expected = !*expected;
                let last = *sent >= data.len();
                if last {
                    self.transfer().0 = None;
                }
                answer(SdoResponse::UploadSegment { toggle, data: bytes, len: n as u8, last })
            }
            SdoRequest::DownloadInitiate { address, size } => {
                self.transfer().0 = None;
                if let Err(code) = self.read(address) {
                    // An entry that is long (a text) reads as such; others must exist.
                    if self.read_long(address).is_none() {
                        return refuse(address, code);
                    }
                }
                if size.is_some_and(|size| size > MAX_DOWNLOAD_BYTES) {
                    return refuse(address, abort::LENGTH_TOO_HIGH);
                }
                self.transfer().0 =
                    Some(Transfer::SegmentedDownload { address, data: Vec::new(), size, toggle: false });
                answer(SdoResponse::DownloadDone { address })
            }
            SdoRequest::DownloadSegment { toggle, data: bytes, len, last } => {
                let Some(Transfer::SegmentedDownload { address, data, size, toggle: expected }) =
                    &mut self.transfer().0
                else {
                    return refuse(no_transfer, abort::COMMAND_SPECIFIER_INVALID);
                };
                let address = *address;
                if toggle != *expected {
                    self.transfer().0 = None;
                    return refuse(address, abort::TOGGLE_BIT_NOT_ALTERNATED);
                }
                data.extend_from_slice(&bytes[..usize::from(len.min(7))]);
                *expected = !*expected;
                if data.len() as u32 > MAX_DOWNLOAD_BYTES {
                    self.transfer().0 = None;
                    return refuse(address, abort::LENGTH_TOO_HIGH);
                }
                if !last {
                    return answer(SdoResponse::DownloadSegmentDone { toggle });
                }
                let (data, size) = (std::mem::take(data), *size);
                self.transfer().0 = None;
                if let Some(code) = size_mismatch(size, data.len()) {
                    return refuse(address, code);
                }
                match self.write_bytes(address, &data) {
                    Ok(()) => answer(SdoResponse::DownloadSegmentDone { toggle }),
                    Err(code) => refuse(address, code),
                }
            }
            SdoRequest::BlockUploadInitiate { address, crc: client_crc, block_size, protocol_switch_threshold } => {
                self.transfer().0 = None;
                if !(1..=MAX_BLOCK_SIZE).contains(&block_size) {
                    return refuse(address, abort::INVALID_BLOCK_SIZE);
                }
                let data = match self.read_long(address) {
                    Some(data) => data,
                    None => match self.read(address) {
                        Ok((value, len)) => value.to_le_bytes()[..usize::from(len.clamp(1, 4))].to_vec(),
                        Err(code) => return refuse(address, code),
                    },
                };
                // A value no longer than the client's threshold goes by the plain upload.
                if data.len() <= usize::from(protocol_switch_threshold) {
                    return self.serve(SdoRequest::Upload { address });
                }
                let size = Some(data.len() as u32);
                self.transfer().0 = Some(Transfer::BlockUpload {
                    address,
                    data,
                    acknowledged: 0,
                    in_flight: 0,
                    block_size,
                    client_crc,
                });
                answer(SdoResponse::BlockUploadInitiated { address, crc: true, size })
            }
            SdoRequest::BlockUploadStart => match &mut self.transfer().0 {
                Some(Transfer::BlockUpload { data, acknowledged, in_flight, block_size, .. }) if *in_flight == 0 => {
                    let segments = BlockSegment::sub_block(data, *acknowledged, *block_size);
                    *in_flight = segments.len() as u8;
                    segments.into_iter().map(SdoResponse::BlockSegment).collect()
                }
                _ => refuse(no_transfer, abort::COMMAND_SPECIFIER_INVALID),
            },
            SdoRequest::BlockUploadAck { ack_sequence, block_size: next_size } => {
                let Some(Transfer::BlockUpload { address, data, acknowledged, in_flight, block_size, client_crc }) =
                    &mut self.transfer().0
                else {
                    return refuse(no_transfer, abort::COMMAND_SPECIFIER_INVALID);
                };
                let address = *address;
                if ack_sequence > *in_flight {
                    self.transfer().0 = None;
                    return refuse(address, abort::INVALID_SEQUENCE_NUMBER);
                }
                if !(1..=MAX_BLOCK_SIZE).contains(&next_size) {
                    self.transfer().0 = None;
                    return refuse(address, abort::INVALID_BLOCK_SIZE);
                }
                *acknowledged = (*acknowledged + usize::from(ack_sequence) * SEGMENT_BYTES).min(data.len());
                *block_size = next_size;
                if *acknowledged >= data.len() {
                    *in_flight = 0;
                    let crc = if *client_crc { crc(data) } else { 0 };
                    return answer(SdoResponse::BlockUploadEnd { unused: unused_in_last_segment(data.len()), crc });
                }
                // The rest from the first segment not acknowledged (a resend where some were lost).
                let segments = BlockSegment::sub_block(data, *acknowledged, next_size);
                *in_flight = segments.len() as u8;
                segments.into_iter().map(SdoResponse::BlockSegment).collect()
            }
            SdoRequest::BlockUploadEnd => {
                self.transfer().0 = None;
                Vec::new()
            }
            SdoRequest::BlockDownloadInitiate { address, crc: client_crc, size } => {
                self.transfer().0 = None;
                if let Err(code) = self.read(address)
                    && self.read_long(address).is_none()
                {
                    return refuse(address, code);
                }
                if size.is_some_and(|size| size > MAX_DOWNLOAD_BYTES) {
                    return refuse(address, abort::LENGTH_TOO_HIGH);
                }
                self.transfer().0 = Some(Transfer::BlockDownload {
                    address,
                    data: Vec::new(),
                    size,
                    next_sequence: 1,
                    complete: false,
                    block_size: DOWNLOAD_BLOCK_SIZE,
                    client_crc,
                });
                answer(SdoResponse::BlockDownloadInitiated { address, crc: true, block_size: DOWNLOAD_BLOCK_SIZE })
            }
            SdoRequest::BlockDownloadEnd { unused, crc: client_sum } => {
                let Some(Transfer::BlockDownload { address, data, size, complete: true, client_crc, .. }) =
                    self.transfer().0.take()
                else {
                    return refuse(no_transfer, abort::COMMAND_SPECIFIER_INVALID);
                };
                let mut data = data;
                data.truncate(data.len().saturating_sub(usize::from(unused)));
                if client_crc && crc(&data) != client_sum {
                    return refuse(address, abort::CRC_ERROR);
                }
                if let Some(code) = size_mismatch(size, data.len()) {
                    return refuse(address, code);
                }
                match self.write_bytes(address, &data) {
                    Ok(()) => answer(SdoResponse::BlockDownloadEnded),
                    Err(code) => refuse(address, code),
                }
            }
            SdoRequest::Abort { .. } => {
                self.transfer().0 = None;
                Vec::new()
            }
            SdoRequest::Unsupported { address, .. } => refuse(address, abort::COMMAND_SPECIFIER_INVALID),
        }
    }
}

/// The abort for a value whose length is not the size its initiate indicated.
fn size_mismatch(size: Option<u32>, len: usize) -> Option<u32> {
    match size.map(|size| (size as usize).cmp(&len)) {
        Some(std::cmp::Ordering::Less) => Some(abort::LENGTH_TOO_HIGH),
        Some(std::cmp::Ordering::Greater) => Some(abort::LENGTH_TOO_LOW),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cia301::NodeId;

    const NODE: NodeId = NodeId::from_const(1);
    const NAME: ObjectAddress = ObjectAddress { index: 0x1008, sub: 0 };
    const LABEL: ObjectAddress = ObjectAddress { index: 0x2010, sub: 0 };
    const NUMBER: ObjectAddress = ObjectAddress { index: 0x6085, sub: 0 };

    /// A name to read, a label to write, a number.
    #[derive(Default)]
    struct Node {
        transfer: SdoTransfer,
        label: Vec<u8>,
        number: u32,
    }

    impl SdoServer for Node {
        fn read(&self, address: ObjectAddress) -> Result<(u32, u8), u32> {
            match address {
                NUMBER => Ok((self.number, 4)),
                _ => Err(abort::OBJECT_DOES_NOT_EXIST),
            }
        }
        fn write(&mut self, address: ObjectAddress, value: u32, len: u8) -> Result<(), u32> {
            match (address, len) {
                (NUMBER, 4) => {
                    self.number = value;
                    Ok(())
                }
                (NUMBER, _) => Err(abort::LENGTH_MISMATCH),
                _ => Err(abort::OBJECT_DOES_NOT_EXIST),
            }
        }
        fn read_long(&self, address: ObjectAddress) -> Option<Vec<u8>> {
            match address {
                NAME => Some(b"CMo-R wheel drive".to_vec()),
                LABEL => Some(self.label.clone()),
                _ => None,
            }
        }
        fn write_long(&mut self, address: ObjectAddress, data: &[u8]) -> Result<(), u32> {
            match address {
                LABEL => {
                    self.label = data.to_vec();
                    Ok(())
                }
                NUMBER => Err(abort::LENGTH_TOO_HIGH),
                _ => Err(abort::READ_ONLY),
            }
        }
        fn transfer(&mut self) -> &mut SdoTransfer {
            &mut self.transfer
        }
    }

    /// Every answer goes over the wire and back, as a client would see it.
    fn one(server: &mut Node, request: SdoRequest) -> SdoResponse {
        let request = SdoRequest::decode(&request.encode(NODE)).unwrap();
        let mut answers = server.serve(request);
        assert_eq!(answers.len(), 1, "{answers:?}");
        let answer = answers.pop().unwrap();
        assert_eq!(SdoResponse::decode(&answer.encode(NODE)), Ok(answer));
        answer
    }

    #[test]
    fn a_long_value_uploads_in_toggled_segments_of_seven_bytes() {
        let mut server = Node::default();
        assert_eq!(
            one(&mut server, SdoRequest::Upload { address: NAME }),
            SdoResponse::UploadInitiated { address: NAME, size: 17 }
        );
        let mut text = Vec::new();
        for (i, toggle) in [false, true, false].into_iter().enumerate() {
            let SdoResponse::UploadSegment { data, len, last, .. } =
                one(&mut server, SdoRequest::UploadSegment { toggle })
            else {
                panic!()
            };
            text.extend_from_slice(&data[..usize::from(len)]);
            assert_eq!(last, i == 2);
        }
        assert_eq!(text, b"CMo-R wheel drive");
        // A repeated toggle aborts.
        one(&mut server, SdoRequest::Upload { address: NAME });
        assert!(matches!(
            one(&mut server, SdoRequest::UploadSegment { toggle: true }),
            SdoResponse::Abort { code: abort::TOGGLE_BIT_NOT_ALTERNATED, .. }
        ));
    }

    #[test]
    fn a_segmented_download_is_written_whole_at_its_last_segment() {
        let mut server = Node::default();
        let label = b"front-left wheel";
        let initiate = SdoRequest::DownloadInitiate { address: LABEL, size: Some(label.len() as u32) };
        assert_eq!(one(&mut server, initiate), SdoResponse::DownloadDone { address: LABEL });
        let chunks: Vec<&[u8]> = label.chunks(7).collect();
        for (i, chunk) in chunks.iter().enumerate() {
            let mut data = [0u8; 7];
            data[..chunk.len()].copy_from_slice(chunk);
            let toggle = i % 2 == 1;
            let last = i == chunks.len() - 1;
            let request = SdoRequest::DownloadSegment { toggle, data, len: chunk.len() as u8, last };
            assert_eq!(one(&mut server, request), SdoResponse::DownloadSegmentDone { toggle });
            assert_eq!(server.label.is_empty(), !last, "written only when whole");
        }
        assert_eq!(server.label, label);
        // A size that does not match what came is refused, and nothing is written.
        one(&mut server, SdoRequest::DownloadInitiate { address: LABEL, size: Some(20) });
        let request = SdoRequest::DownloadSegment { toggle: false, data: *b"rear-ri", len: 7, last: true };
        assert_eq!(one(&mut server, request), SdoResponse::Abort { address: LABEL, code: abort::LENGTH_TOO_LOW });
        assert_eq!(server.label, label);
        // A number downloaded by segments is written as a number; too long a value is refused.
        one(&mut server, SdoRequest::DownloadInitiate { address: NUMBER, size: Some(4) });
        let request = SdoRequest::DownloadSegment { toggle: false, data: [1, 2, 0, 0, 0, 0, 0], len: 4, last: true };
        one(&mut server, request);
        assert_eq!(server.number, 0x0201);
        one(&mut server, SdoRequest::DownloadInitiate { address: NUMBER, size: None });
        let request = SdoRequest::DownloadSegment { toggle: false, data: [1; 7], len: 7, last: true };
        assert_eq!(one(&mut server, request), SdoResponse::Abort { address: NUMBER, code: abort::LENGTH_TOO_HIGH });
    }

    #[test]
    fn a_block_upload_sends_sub_blocks_resends_what_was_not_acknowledged_and_ends_with_the_crc() {
        let mut server = Node::default();
        let initiate =
            SdoRequest::BlockUploadInitiate { address: NAME, crc: true, block_size: 2, protocol_switch_threshold: 0 };
        assert_eq!(
            one(&mut server, initiate),
            SdoResponse::BlockUploadInitiated { address: NAME, crc: true, size: Some(17) }
        );
        let segments = server.serve(SdoRequest::BlockUploadStart);
        assert_eq!(segments.len(), 2);
        // Only the first arrived: the second is sent again, with the third.
        let again = server.serve(SdoRequest::BlockUploadAck { ack_sequence: 1, block_size: 2 });
        assert_eq!(again[0], segments[1].clone_renumbered(1));
        let SdoResponse::BlockSegment(third) = again[1] else { panic!() };
        assert!(third.last);
        let end = server.serve(SdoRequest::BlockUploadAck { ack_sequence: 2, block_size: 127 });
        assert_eq!(end, [SdoResponse::BlockUploadEnd { unused: 4, crc: crc(b"CMo-R wheel drive") }]);
        assert!(server.serve(SdoRequest::BlockUploadEnd).is_empty());
        // At or under the client's threshold the server switches to the plain upload.
        let initiate = SdoRequest::BlockUploadInitiate {
            address: NUMBER,
            crc: true,
            block_size: 127,
            protocol_switch_threshold: 4,
        };
        assert!(matches!(one(&mut server, initiate), SdoResponse::Uploaded { len: 4, .. }));
    }

    impl SdoResponse {
        fn clone_renumbered(&self, sequence: u8) -> Self {
            let Self::BlockSegment(segment) = *self else { panic!() };
            Self::BlockSegment(BlockSegment { sequence, ..segment })
        }
    }

    #[test]
    fn a_block_download_is_acknowledged_per_sub_block_and_checked_by_its_crc() {
        let mut server = Node::default();
        let label = b"front-left wheel, CMo-R";
        let initiate = SdoRequest::BlockDownloadInitiate { address: LABEL, crc: true, size: Some(label.len() as u32) };
        let SdoResponse::BlockDownloadInitiated { block_size, crc: true, .. } = one(&mut server, initiate) else {
            panic!()
        };
        assert!(server.in_block_download());
        let segments = BlockSegment::sub_block(label, 0, block_size);
        let mut acks = Vec::new();
        for segment in &segments {
            let segment = BlockSegment::decode(&segment.encode(0x601)).unwrap();
            acks.extend(server.serve_block_segment(segment));
        }
        assert_eq!(acks, [SdoResponse::BlockDownloadAck { ack_sequence: 4, block_size }]);
        assert!(!server.in_block_download());
        let end = SdoRequest::BlockDownloadEnd { unused: unused_in_last_segment(label.len()), crc: crc(label) };
        assert_eq!(one(&mut server, end), SdoResponse::BlockDownloadEnded);
        assert_eq!(server.label, label);
        // A wrong CRC: refused, nothing written.
        one(&mut server, SdoRequest::BlockDownloadInitiate { address: LABEL, crc: true, size: None });
        for segment in BlockSegment::sub_block(b"rear-right", 0, block_size) {
            server.serve_block_segment(segment);
        }
        let end = SdoRequest::BlockDownloadEnd { unused: 4, crc: 0xBAD0 };
        assert_eq!(one(&mut server, end), SdoResponse::Abort { address: LABEL, code: abort::CRC_ERROR });
        assert_eq!(server.label, label);
    }

    #[test]
    fn a_block_download_that_never_ends_is_aborted_at_the_size_limit() {
        let mut server = Node::default();
        one(&mut server, SdoRequest::BlockDownloadInitiate { address: LABEL, crc: true, size: None });
        let mut answers = Vec::new();
        let mut sequence = 0;
        while server.in_block_download() && answers.len() < 1000 {
            sequence = sequence % 127 + 1;
            answers.extend(server.serve_block_segment(BlockSegment { sequence, last: false, data: [b'x'; 7] }));
        }
        assert!(!server.in_block_download(), "still taking segments after {} acknowledges", answers.len());
        assert_eq!(answers.last(), Some(&SdoResponse::Abort { address: LABEL, code: abort::LENGTH_TOO_HIGH }));
        assert!(server.label.is_empty(), "nothing written");
    }

    #[test]
    fn services_outside_their_transfer_are_refused() {
        let mut server = Node::default();
        for request in [
            SdoRequest::UploadSegment { toggle: false },
            SdoRequest::DownloadSegment { toggle: false, data: [0; 7], len: 7, last: true },
            SdoRequest::BlockUploadStart,
            SdoRequest::BlockUploadAck { ack_sequence: 1, block_size: 1 },
            SdoRequest::BlockDownloadEnd { unused: 0, crc: 0 },
        ] {
            assert!(
                matches!(one(&mut server, request), SdoResponse::Abort { code: abort::COMMAND_SPECIFIER_INVALID, .. }),
                "{request:?}"
            );
        }
        assert!(server.serve(SdoRequest::Abort { address: NAME, code: 0 }).is_empty());
    }
}
