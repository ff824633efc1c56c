//! The client's side of an SDO transfer of a long value (more than four bytes): segmented
//! upload and download, and block upload and download with their CRC (CiA 301 §7.2.4.3),
//! sans-IO — each answer in, the frames to send out.
//!
//! Block transfers fall back the way servers let them: a server may answer a block upload
//! with a plain one (the protocol switch), and a server without block download refuses it
//! (abort 0x05040001), after which the value goes by segmented download.

use cmor_protocol::Frame;
use cmor_protocol::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse, abort};
use cmor_protocol::cia301::sdo_block::{BlockSegment, MAX_BLOCK_SIZE, SEGMENT_BYTES, crc, unused_in_last_segment};
use cmor_protocol::cia301::{FunctionCode, NodeId};
use serde::{Deserialize, Serialize};

/// How the controller moves values longer than four bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LongSdoTransfer {
    /// Seven bytes a frame, each confirmed (every CANopen server has it).
    #[default]
    Segmented,
    /// Sub-blocks of up to 127 frames with one confirmation each and a CRC over the value;
    /// servers without it are served by segmented transfer.
    Block,
}

/// A frame the client sends: a request, or a segment of a block download's sub-block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Outgoing {
    Request(SdoRequest),
    Segment(BlockSegment),
}

impl Outgoing {
    pub(crate) fn encode(self, server: NodeId) -> Frame {
        match self {
            Self::Request(request) => request.encode(server),
            Self::Segment(segment) => segment.encode(FunctionCode::SdoRequest(server).cob_id()),
        }
    }
}

/// Where a transfer is after an answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Progress {
    /// Send these (possibly none) and wait for the next answer.
    Continue(Vec<Outgoing>),
    /// Done: the value uploaded (empty for a download), and a last frame to send, if any.
    Done(Vec<u8>, Option<Outgoing>),
    /// The server refused (its abort code), or the client ends the transfer with this code
    /// (sent in the outgoing abort).
    Failed { code: u32, abort: Option<Outgoing> },
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum State {
    /// Initiate sent.
    Initiated,
    /// Segmented upload: the toggle of the segment asked for.
    UploadingSegments { toggle: bool },
    /// Block upload: the sequence number due, and whether the last segment has come.
    UploadingBlocks { next_sequence: u8, complete: bool, server_crc: bool },
    /// Segmented download: bytes sent, the toggle of the segment in flight.
    DownloadingSegments { sent: usize, toggle: bool },
    /// Block download: bytes sent in sub-blocks so far (from `acknowledged`).
    DownloadingBlocks { acknowledged: usize, server_crc: bool },
    /// Block download's end sent.
    Ending,
}

/// One long value's transfer to or from one server.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct LongTransfer {
    address: ObjectAddress,
    protocol: LongSdoTransfer,
    /// What is downloaded, or `None` for an upload.
    download: Option<Vec<u8>>,
    /// An upload's bytes so far, and the most it takes.
    received: Vec<u8>,
    max_bytes: usize,
    /// The size the server indicated for an upload.
    indicated: Option<u32>,
    state: State,
}

/// The sub-block size asked for in block uploads.
const UPLOAD_BLOCK_SIZE: u8 = MAX_BLOCK_SIZE;

impl LongTransfer {
    /// Read `address`, at most `max_bytes` of it.
    pub(crate) fn upload(address: ObjectAddress, protocol: LongSdoTransfer, max_bytes: usize) -> Self {
        Self {
            address,
            protocol,
            download: None,
            received: Vec::new(),
            max_bytes,
            indicated: None,
            state: State::Initiated,
        }
    }

    /// Write `data` to `address`.
    pub(crate) fn download(address: ObjectAddress, protocol: LongSdoTransfer, data: Vec<u8>) -> Self {
        Self {
            address,
            protocol,
            download: Some(data),
            received: Vec::new(),
            max_bytes: 0,
            indicated: None,
            state: State::Initiated,
        }
    }

    /// The initiate request.
    pub(crate) fn start(&mut self) -> Outgoing {
        self.state = State::Initiated;
        self.received.clear();
        let address = self.address;
        Outgoing::Request(match (&self.download, self.protocol) {
            (None, LongSdoTransfer::Segmented) => SdoRequest::Upload { address },
            (None, LongSdoTransfer::Block) => SdoRequest::BlockUploadInitiate {
                address,
                crc: true,
                block_size: UPLOAD_BLOCK_SIZE,
                protocol_switch_threshold: 0,
            },
            (Some(data), LongSdoTransfer::Segmented) => {
                SdoRequest::DownloadInitiate { address, size: Some(data.len() as u32) }
            }
            (Some(data), LongSdoTransfer::Block) => {
                SdoRequest::BlockDownloadInitiate { address, crc: true, size: Some(data.len() as u32) }
            }
        })
    }

    /// Whether the next frame from the server is a block upload's segment.
    pub(crate) fn takes_segments(&self) -> bool {
        matches!(self.state, State::UploadingBlocks { complete: false, .. })
    }

    fn fail(&self, code: u32) -> Progress {
        let abort = Outgoing::Request(SdoRequest::Abort { address: self.address, code });
        Progress::Failed { code, abort: Some(abort) }
    }

    /// The next segment of a segmented download from byte `sent`.
    fn download_segment(data: &[u8], sent: usize, toggle: bool) -> (Outgoing, usize) {
        let rest = &data[sent.min(data.len())..];
        let n = rest.len().min(SEGMENT_BYTES);
        let mut bytes = [0u8; SEGMENT_BYTES];
        bytes[..n].copy_from_slice(&rest[..n]);
        let last = n == rest.len();
        (Outgoing::Request(SdoRequest::DownloadSegment { toggle, data: bytes, len: n as u8, last }), sent + n)
    }

    /// An uploaded value, checked against the size indicated.
    fn uploaded(&mut self, last: Option<Outgoing>) -> Progress {
        if let Some(size) = self.indicated
            && size as usize != self.received.len()
        {
            let code =
                if (size as usize) < self.received.len() { abort::LENGTH_TOO_HIGH } else { abort::LENGTH_TOO_LOW };
            return self.fail(code);
        }
        Progress::Done(std::mem::take(&mut self.received), last)
    }

    /// A response of the server.
    pub(crate) fn on_response(&mut self, response: SdoResponse) -> Progress {
        let address = self.address;
        let next = |outgoing: Vec<Outgoing>| Progress::Continue(outgoing);
        match (&self.state, response) {
            // A block download the server does not offer: the same value by segments.
            (State::Initiated, SdoResponse::Abort { code: abort::COMMAND_SPECIFIER_INVALID, .. })
                if self.protocol == LongSdoTransfer::Block =>
            {
                tracing::info!(object = %address, "no block transfer at this server: segmented instead");
                self.protocol = LongSdoTransfer::Segmented;
                next(vec![self.start()])
            }
            (_, SdoResponse::Abort { code, .. }) => Progress::Failed { code, abort: None },
            // Uploads: plain (also the block upload's protocol switch) …
            (State::Initiated, SdoResponse::Uploaded { value, len, .. }) if self.download.is_none() => {
                self.received = value.to_le_bytes()[..usize::from(len.clamp(1, 4))].to_vec();
                self.uploaded(None)
            }
            (State::Initiated, SdoResponse::UploadInitiated { size, .. }) if self.download.is_none() => {
                if size as usize > self.max_bytes {
                    return self.fail(abort::UNSUPPORTED_ACCESS);
                }
                self.indicated = Some(size);
                self.state = State::UploadingSegments { toggle: false };
                next(vec![Outgoing::Request(SdoRequest::UploadSegment { toggle: false })])
            }
            (
                &State::UploadingSegments { toggle: expected },
                SdoResponse::UploadSegment { toggle, data, len, last },
            ) => {
                if toggle != expected {
                    return self.fail(abort::TOGGLE_BIT_NOT_ALTERNATED);
                }
                self.received.extend_from_slice(&data[..usize::from(len.min(7))]);
                if self.received.len() > self.max_bytes {
                    return self.fail(abort::UNSUPPORTED_ACCESS);
                }
                if last {
                    return self.uploaded(None);
                }
                self.state = State::UploadingSegments { toggle: !toggle };
                next(vec![Outgoing::Request(SdoRequest::UploadSegment { toggle: !toggle })])
            }
            // … and by blocks.
            (State::Initiated, SdoResponse::BlockUploadInitiated { size, crc: server_crc, .. })
                if self.download.is_none() =>
            {
                if size.is_some_and(|size| size as usize > self.max_bytes) {
                    return self.fail(abort::UNSUPPORTED_ACCESS);
                }
                self.indicated = size;
                self.state = State::UploadingBlocks { next_sequence: 1, complete: false, server_crc };
                next(vec![Outgoing::Request(SdoRequest::BlockUploadStart)])
            }
            (
                &State::UploadingBlocks { complete: true, server_crc, .. },
                SdoResponse::BlockUploadEnd { unused, crc: sum },
            ) => {
                let keep = self.received.len().saturating_sub(usize::from(unused));
                self.received.truncate(keep);
                if server_crc && crc(&self.received) != sum {
                    return self.fail(abort::CRC_ERROR);
                }
                self.uploaded(Some(Outgoing::Request(SdoRequest::BlockUploadEnd)))
            }
            // Downloads by segments …
            (State::Initiated, SdoResponse::DownloadDone { .. }) if self.protocol == LongSdoTransfer::Segmented => {
                let Some(data) = &self.download else { return next(Vec::new()) };
                let (segment, sent) = Self::download_segment(data, 0, false);
                self.state = State::DownloadingSegments { sent, toggle: false };
                next(vec![segment])
            }
            (&State::DownloadingSegments { sent, toggle: expected }, SdoResponse::DownloadSegmentDone { toggle }) => {
                let Some(data) = &self.download else { return next(Vec::new()) };
                if toggle != expected {
                    return self.fail(abort::TOGGLE_BIT_NOT_ALTERNATED);
                }
                if sent >= data.len() {
                    return Progress::Done(Vec::new(), None);
                }
                let (segment, sent) = Self::download_segment(data, sent, !toggle);
                self.state = State::DownloadingSegments { sent, toggle: !toggle };
                next(vec![segment])
            }
            // … and by blocks.
            (State::Initiated, SdoResponse::BlockDownloadInitiated { crc: server_crc, block_size, .. }) => {
                let Some(data) = &self.download else { return next(Vec::new()) };
                if !(1..=MAX_BLOCK_SIZE).contains(&block_size) {
                    return self.fail(abort::INVALID_BLOCK_SIZE);
                }
                let segments = BlockSegment::sub_block(data, 0, block_size);
                self.state = State::DownloadingBlocks { acknowledged: 0, server_crc };
                next(segments.into_iter().map(Outgoing::Segment).collect())
            }
            (
                &State::DownloadingBlocks { acknowledged, server_crc },
                SdoResponse::BlockDownloadAck { ack_sequence, block_size },
            ) => {
                let Some(data) = &self.download else { return next(Vec::new()) };
                if !(1..=MAX_BLOCK_SIZE).contains(&block_size) {
                    return self.fail(abort::INVALID_BLOCK_SIZE);
                }
                let acknowledged = (acknowledged + usize::from(ack_sequence) * SEGMENT_BYTES).min(data.len());
                if acknowledged >= data.len() {
                    let sum = if server_crc { crc(data) } else { 0 };
                    let end = SdoRequest::BlockDownloadEnd { unused: unused_in_last_segment(data.len()), crc: sum };
                    self.state = State::Ending;
                    return next(vec![Outgoing::Request(end)]);
                }
                // From the first segment not acknowledged (a resend where some were lost).
                let segments = BlockSegment::sub_block(data, acknowledged, block_size);
                self.state = State::DownloadingBlocks { acknowledged, server_crc };
                next(segments.into_iter().map(Outgoing::Segment).collect())
            }
            (State::Ending, SdoResponse::BlockDownloadEnded) => Progress::Done(Vec::new(), None),
            // Anything else (a late answer to an earlier try): not this transfer's.
            _ => next(Vec::new()),
        }
    }

    /// A block upload's segment; the acknowledge goes out at the sub-block's end.
    pub(crate) fn on_segment(&mut self, segment: BlockSegment) -> Progress {
        let State::UploadingBlocks { next_sequence, complete, .. } = &mut self.state else {
            return Progress::Continue(Vec::new());
        };
        // Out of order: dropped, and the acknowledge asks for the rest again.
        if segment.sequence == *next_sequence && !*complete {
            self.received.extend_from_slice(&segment.data);
            *next_sequence += 1;
            *complete = segment.last;
        }
        if segment.last || segment.sequence >= UPLOAD_BLOCK_SIZE {
            let ack_sequence = *next_sequence - 1;
            *next_sequence = 1;
            if self.received.len() > self.max_bytes + SEGMENT_BYTES {
                return self.fail(abort::UNSUPPORTED_ACCESS);
            }
            let ack = SdoRequest::BlockUploadAck { ack_sequence, block_size: UPLOAD_BLOCK_SIZE };
            return Progress::Continue(vec![Outgoing::Request(ack)]);
        }
        Progress::Continue(Vec::new())
    }
}

#[cfg(test)]
mod tests {
    //! The client against the project's SDO server (itself checked against python-canopen's
    //! client in tests/vcan.rs), every frame over the wire and back.
    use super::*;
    use cmor_protocol::cia301::sdo_server::{SdoServer, SdoTransfer};

    const NODE: NodeId = NodeId::from_const(5);
    const LABEL: ObjectAddress = ObjectAddress { index: 0x2010, sub: 0 };

    #[derive(Default)]
    struct Server {
        transfer: SdoTransfer,
        label: Vec<u8>,
        block: bool,
    }

    impl SdoServer for Server {
        fn read(&self, _: ObjectAddress) -> Result<(u32, u8), u32> {
            Err(abort::OBJECT_DOES_NOT_EXIST)
        }
        fn write(&mut self, _: ObjectAddress, _: u32, _: u8) -> Result<(), u32> {
            Err(abort::OBJECT_DOES_NOT_EXIST)
        }
        fn read_long(&self, address: ObjectAddress) -> Option<Vec<u8>> {
            (address == LABEL).then(|| self.label.clone())
        }
        fn write_long(&mut self, _: ObjectAddress, data: &[u8]) -> Result<(), u32> {
            self.label = data.to_vec();
            Ok(())
        }
        fn transfer(&mut self) -> &mut SdoTransfer {
            &mut self.transfer
        }
    }

    impl Server {
        /// A server without block transfer refuses its requests, as python-canopen's does
        /// block download.
        fn answer(&mut self, frame: &Frame) -> Vec<Frame> {
            let responses = if self.in_block_download() {
                self.serve_block_segment(BlockSegment::decode(frame).unwrap()).into_iter().collect()
            } else {
                let request = SdoRequest::decode(frame).unwrap();
                let block = matches!(
                    request,
                    SdoRequest::BlockDownloadInitiate { .. } | SdoRequest::BlockUploadInitiate { .. }
                );
                if block && !self.block {
                    vec![SdoResponse::Abort { address: LABEL, code: abort::COMMAND_SPECIFIER_INVALID }]
                } else {
                    self.serve(request)
                }
            };
            responses.iter().map(|r| r.encode(NODE)).collect()
        }
    }

    /// Runs a transfer to its end; the frames the client sent, and its outcome.
    fn run(transfer: &mut LongTransfer, server: &mut Server) -> (usize, Progress) {
        let mut to_server = vec![transfer.start().encode(NODE)];
        let mut sent = 0;
        loop {
            sent += to_server.len();
            let from_server: Vec<Frame> = to_server.iter().flat_map(|f| server.answer(f)).collect();
            to_server.clear();
            for frame in from_server {
                let progress = if transfer.takes_segments() {
                    transfer.on_segment(BlockSegment::decode(&frame).unwrap())
                } else {
                    transfer.on_response(SdoResponse::decode(&frame).unwrap())
                };
                match progress {
                    Progress::Continue(out) => to_server.extend(out.into_iter().map(|o| o.encode(NODE))),
                    done => {
                        if let Progress::Done(_, Some(last)) | Progress::Failed { abort: Some(last), .. } = &done {
                            server.answer(&last.encode(NODE));
                        }
                        return (sent, done);
                    }
                }
            }
            assert!(!to_server.is_empty(), "stalled");
        }
    }

    const TEXT: &[u8] = b"front-left wheel of the CMo-R, on the wall by magnets";

    #[test]
    fn a_long_value_goes_both_ways_by_segments_and_by_blocks() {
        for protocol in [LongSdoTransfer::Segmented, LongSdoTransfer::Block] {
            let mut server = Server { block: true, ..Server::default() };
            let (frames, done) = run(&mut LongTransfer::download(LABEL, protocol, TEXT.to_vec()), &mut server);
            assert_eq!(done, Progress::Done(Vec::new(), None), "{protocol:?}");
            assert_eq!(server.label, TEXT);
            // Eight segments of seven bytes: one initiate and an answer each by segments; by
            // blocks initiate, one sub-block, end.
            let expected_frames = if protocol == LongSdoTransfer::Segmented { 9 } else { 10 };
            assert_eq!(frames, expected_frames, "{protocol:?}");
            let (_, read) = run(&mut LongTransfer::upload(LABEL, protocol, 256), &mut server);
            let Progress::Done(value, _) = read else { panic!("{read:?}") };
            assert_eq!(value, TEXT, "{protocol:?}");
        }
    }

    #[test]
    fn a_server_without_blocks_is_served_by_segments() {
        let mut server = Server::default();
        let (_, done) = run(&mut LongTransfer::download(LABEL, LongSdoTransfer::Block, TEXT.to_vec()), &mut server);
        assert_eq!(done, Progress::Done(Vec::new(), None));
        assert_eq!(server.label, TEXT);
        let (_, read) = run(&mut LongTransfer::upload(LABEL, LongSdoTransfer::Block, 256), &mut server);
        assert_eq!(read, Progress::Done(TEXT.to_vec(), None));
    }

    #[test]
    fn a_lost_segment_is_sent_again_and_a_bad_crc_fails_the_upload() {
        let mut server = Server { block: true, label: TEXT.to_vec(), ..Server::default() };
        let mut transfer = LongTransfer::upload(LABEL, LongSdoTransfer::Block, 256);
        server.answer(&transfer.start().encode(NODE));
        // (The initiate's answer, taken by hand.)
        transfer.state = State::UploadingBlocks { next_sequence: 1, complete: false, server_crc: true };
        let segments = server.answer(&SdoRequest::BlockUploadStart.encode(NODE));
        assert_eq!(segments.len(), 8);
        // Segment 3 is lost: the acknowledge says 2, the server resends from the third.
        let mut acks = Vec::new();
        for (i, frame) in segments.iter().enumerate() {
            if i != 2
                && let Progress::Continue(out) = transfer.on_segment(BlockSegment::decode(frame).unwrap())
            {
                acks.extend(out);
            }
        }
        assert_eq!(acks, [Outgoing::Request(SdoRequest::BlockUploadAck { ack_sequence: 2, block_size: 127 })]);
        for frame in server.answer(&acks[0].encode(NODE)) {
            let _ = transfer.on_segment(BlockSegment::decode(&frame).unwrap());
        }
        // The end with a CRC that is not the data's.
        let progress = transfer
            .on_response(SdoResponse::BlockUploadEnd { unused: unused_in_last_segment(TEXT.len()), crc: 0xBAD0 });
        assert!(matches!(progress, Progress::Failed { code: abort::CRC_ERROR, abort: Some(_) }), "{progress:?}");
    }

    #[test]
    fn a_value_longer_than_asked_for_is_refused() {
        let mut server = Server { label: TEXT.to_vec(), ..Server::default() };
        let (_, read) = run(&mut LongTransfer::upload(LABEL, LongSdoTransfer::Segmented, 16), &mut server);
        assert!(matches!(read, Progress::Failed { code: abort::UNSUPPORTED_ACCESS, .. }), "{read:?}");
    }
}
