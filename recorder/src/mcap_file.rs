//! One MCAP file per run: a channel per [`Topic`] with its protobuf schema, LZ4- or
//! zstd-compressed chunks with their CRCs and message indexes, the run's metadata, and a summary section
//! (schemas, channels, statistics, chunk and metadata indexes) that indexed readers seek by,
//! with the data-section and summary CRCs.
//!
//! The records are written here rather than through the `mcap` crate's writer, which streams
//! every field of every message into the compressor as its own small write. Measured on the
//! lockstep bench (`cargo bench -p cmor-harness --bench lockstep_speed`, 1 ms cycles, ~25
//! protobuf messages a cycle): the crate's writer took 31 µs per cycle with zstd on a worker
//! thread and 20 µs with zstd inline, against 2.2 µs for the simulation alone. Here a chunk's
//! records are built in memory, and a second thread compresses each chunk in one call and
//! appends it and its message indexes to the file: after a crash, every chunk before the last
//! one written is on disk whole, and readers (the `mcap` crate's with `IgnoreEndMagic`, the
//! Python `NonSeekingReader`) stream the file up to it. Record layouts follow the MCAP
//! specification (<https://mcap.dev/spec>); the tests read the files back with the `mcap`
//! crate, and the harness's tests with the official Python reader and the Foxglove app's
//! (`@mcap/core`), CRCs validated.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

use crate::RecordError;
use crate::topics::Topic;

/// Uncompressed bytes after which the open chunk is closed and handed to the compressor.
pub const DEFAULT_CHUNK_BYTES: usize = 1 << 20;

/// MCAP metadata records: name → key/value map.
pub type RecordingMetadata = BTreeMap<String, BTreeMap<String, String>>;

/// The magic an MCAP file starts and ends with.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// zstd's level for [`ChunkCompression::Zstd`]: its fastest positive one.
const ZSTD_LEVEL: i32 = 1;

/// How a recording's chunks are compressed: both are MCAP's well-known compressions, which
/// Foxglove and the official readers open.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// LZ4 frames: about twice zstd's speed, a file about a fifth larger. The default, for
    /// recording a loop that runs hundreds of times faster than real time.
    #[default]
    Lz4,
    /// zstd, level 1: the smaller file.
    Zstd,
}

impl ChunkCompression {
    /// The name a chunk record carries.
    fn name(self) -> &'static str {
        match self {
            ChunkCompression::Lz4 => "lz4",
            ChunkCompression::Zstd => "zstd",
        }
    }
}

/// The compressor of the file side.
enum Compressor {
    Lz4,
    Zstd(Box<zstd::bulk::Compressor<'static>>),
}

impl Compressor {
    fn new(compression: ChunkCompression) -> std::io::Result<Self> {
        Ok(match compression {
            ChunkCompression::Lz4 => Compressor::Lz4,
            ChunkCompression::Zstd => Compressor::Zstd(Box::new(zstd::bulk::Compressor::new(ZSTD_LEVEL)?)),
        })
    }

    fn compression(&self) -> ChunkCompression {
        match self {
            Compressor::Lz4 => ChunkCompression::Lz4,
            Compressor::Zstd(_) => ChunkCompression::Zstd,
        }
    }

    /// `records` compressed into `out` (emptied first), in one call.
    fn compress(&mut self, records: &[u8], out: Vec<u8>) -> std::io::Result<Vec<u8>> {
        let mut out = out;
        out.clear();
        match self {
            Compressor::Lz4 => {
                let mut encoder = lz4_flex::frame::FrameEncoder::new(out);
                encoder.write_all(records)?;
                encoder.finish().map_err(std::io::Error::other)
            }
            Compressor::Zstd(compressor) => {
                out.reserve(zstd::zstd_safe::compress_bound(records.len()));
                compressor.compress_to_buffer(records, &mut out)?;
                Ok(out)
            }
        }
    }
}
/// Record opcodes (MCAP specification, "Records").
pub(crate) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// What a finished recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordingSummary {
    /// Messages written.
    pub messages: u64,
    /// Bytes of the file.
    pub bytes: u64,
}

/// Little-endian MCAP primitives appended to a byte buffer.
trait PutMcap {
    fn put_u8(&mut self, value: u8);
    fn put_u16(&mut self, value: u16);
    fn put_u32(&mut self, value: u32);
    fn put_u64(&mut self, value: u64);
    fn put_str(&mut self, value: &str);
    fn put_map(&mut self, map: &BTreeMap<String, String>);
    /// A record: opcode, then the body `fill` writes, prefixed by its length.
    fn put_record(&mut self, opcode: u8, fill: impl FnOnce(&mut Vec<u8>));
}

impl PutMcap for Vec<u8> {
    fn put_u8(&mut self, value: u8) {
        self.push(value);
    }
    fn put_u16(&mut self, value: u16) {
        self.extend_from_slice(&value.to_le_bytes());
    }
    fn put_u32(&mut self, value: u32) {
        self.extend_from_slice(&value.to_le_bytes());
    }
    fn put_u64(&mut self, value: u64) {
        self.extend_from_slice(&value.to_le_bytes());
    }
    fn put_str(&mut self, value: &str) {
        self.put_u32(value.len() as u32);
        self.extend_from_slice(value.as_bytes());
    }
    fn put_map(&mut self, map: &BTreeMap<String, String>) {
        let length: usize = map.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
        self.put_u32(length as u32);
        for (key, value) in map {
            self.put_str(key);
            self.put_str(value);
        }
    }
    fn put_record(&mut self, opcode: u8, fill: impl FnOnce(&mut Vec<u8>)) {
        self.push(opcode);
        let length_at = self.len();
        self.put_u64(0);
        fill(self);
        let length = (self.len() - length_at - 8) as u64;
        self[length_at..length_at + 8].copy_from_slice(&length.to_le_bytes());
    }
}

/// A closed chunk on its way to the compressor thread.
struct OpenChunk {
    records: Vec<u8>,
    start_ns: u64,
    end_ns: u64,
    /// Each topic's messages in the chunk: (log time, offset in `records`), the entries of
    /// its message index.
    index: [Vec<(u64, u64)>; Topic::ALL.len()],
}

impl OpenChunk {
    fn new(records: Vec<u8>) -> Self {
        Self { records, start_ns: u64::MAX, end_ns: 0, index: std::array::from_fn(|_| Vec::new()) }
    }
}

enum ToFile {
    Chunk(Box<OpenChunk>),
    /// Write the data end, the summary and the footer, then stop.
    Finish {
        summary_records: SummaryRecords,
    },
}

/// What the summary repeats or counts, gathered by the writing side.
struct SummaryRecords {
    schemas_and_channels: Vec<u8>,
    schema_count: u16,
    channel_count: u32,
    message_count: u64,
    /// By topic, in [`Topic::ALL`] order.
    channel_message_counts: [u64; Topic::ALL.len()],
    message_bounds_ns: Option<(u64, u64)>,
}

/// The compressor thread's file.
struct FileSide {
    path: PathBuf,
    file: File,
    offset: u64,
    /// Of every byte written so far: the data section's CRC when the data end is written.
    crc: crc32fast::Hasher,
    chunk_indexes: Vec<u8>,
    chunk_count: u32,
    metadata_indexes: Vec<u8>,
    metadata_count: u32,
    compressor: Compressor,
    compressed: Vec<u8>,
    scratch: Vec<u8>,
    /// Compressed chunks' record buffers go back to the writing side to be filled again:
    /// a fresh megabyte per chunk costs a page fault per 4 kB on both sides.
    recycle: mpsc::Sender<Vec<u8>>,
}

impl FileSide {
    fn write(&mut self, bytes: &[u8]) -> Result<(), RecordError> {
        self.file.write_all(bytes).map_err(|source| RecordError::Io { path: self.path.clone(), source })?;
        self.crc.update(bytes);
        self.offset += bytes.len() as u64;
        Ok(())
    }

    fn chunk(&mut self, chunk: OpenChunk) -> Result<(), RecordError> {
        let io = |source| RecordError::Io { path: self.path.clone(), source };
        let compressed = self.compressor.compress(&chunk.records, std::mem::take(&mut self.compressed)).map_err(io)?;
        let compression = self.compressor.compression().name();
        let crc = crc32fast::hash(&chunk.records);
        let start = self.offset;
        self.scratch.clear();
        self.scratch.put_record(op::CHUNK, |b| {
            b.put_u64(chunk.start_ns);
            b.put_u64(chunk.end_ns);
            b.put_u64(chunk.records.len() as u64);
            b.put_u32(crc);
            b.put_str(compression);
            b.put_u64(compressed.len() as u64);
            b.extend_from_slice(&compressed);
        });
        let length = self.scratch.len() as u64;
        // The chunk's message indexes follow it, one per channel with messages in it.
        let mut index_offsets: Vec<(u16, u64)> = Vec::new();
        for topic in Topic::ALL {
            let entries = &chunk.index[topic.index()];
            if entries.is_empty() {
                continue;
            }
            index_offsets.push((channel_id(topic), start + self.scratch.len() as u64));
            self.scratch.put_record(op::MESSAGE_INDEX, |b| {
                b.put_u16(channel_id(topic));
                b.put_u32((entries.len() * 16) as u32);
                for &(time_ns, offset) in entries {
                    b.put_u64(time_ns);
                    b.put_u64(offset);
                }
            });
        }
        let index_length = self.scratch.len() as u64 - length;
        let record = std::mem::take(&mut self.scratch);
        let written = self.write(&record);
        self.scratch = record;
        written?;
        self.chunk_count += 1;
        self.chunk_indexes.put_record(op::CHUNK_INDEX, |b| {
            b.put_u64(chunk.start_ns);
            b.put_u64(chunk.end_ns);
            b.put_u64(start);
            b.put_u64(length);
            b.put_u32((index_offsets.len() * 10) as u32);
            for (channel, offset) in &index_offsets {
                b.put_u16(*channel);
                b.put_u64(*offset);
            }
            b.put_u64(index_length);
            b.put_str(compression);
            b.put_u64(compressed.len() as u64);
            b.put_u64(chunk.records.len() as u64);
        });
        self.compressed = compressed;
        // The writing side may have finished already; then the buffer is simply dropped.
        let _ = self.recycle.send(chunk.records);
        Ok(())
    }

    fn finish(&mut self, records: SummaryRecords) -> Result<u64, RecordError> {
        let mut tail = Vec::new();
        let data_crc = self.crc.clone().finalize();
        tail.put_record(op::DATA_END, |b| b.put_u32(data_crc));
        let summary_bytes_start = tail.len();
        let summary_start = self.offset + tail.len() as u64;
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |tail: &mut Vec<u8>, opcode: u8, bytes: &[u8]| {
            if !bytes.is_empty() {
                groups.push((opcode, self.offset + tail.len() as u64, bytes.len() as u64));
                tail.extend_from_slice(bytes);
            }
        };
        // The schema and channel records alternate; one group each is what readers expect.
        let (schemas, channels) = split_schemas_and_channels(&records.schemas_and_channels);
        group(&mut tail, op::SCHEMA, &schemas);
        group(&mut tail, op::CHANNEL, &channels);
        let mut statistics = Vec::new();
        statistics.put_record(op::STATISTICS, |b| {
            b.put_u64(records.message_count);
            b.put_u16(records.schema_count);
            b.put_u32(records.channel_count);
            b.put_u32(0); // attachments
            b.put_u32(self.metadata_count);
            b.put_u32(self.chunk_count);
            let (start, end) = records.message_bounds_ns.unwrap_or((0, 0));
            b.put_u64(start);
            b.put_u64(end);
            let counted: Vec<(Topic, u64)> =
                Topic::ALL.into_iter().zip(records.channel_message_counts).filter(|(_, count)| *count > 0).collect();
            b.put_u32((counted.len() * 10) as u32);
            for (topic, count) in counted {
                b.put_u16(channel_id(topic));
                b.put_u64(count);
            }
        });
        group(&mut tail, op::STATISTICS, &statistics);
        let chunk_indexes = std::mem::take(&mut self.chunk_indexes);
        group(&mut tail, op::CHUNK_INDEX, &chunk_indexes);
        let metadata_indexes = std::mem::take(&mut self.metadata_indexes);
        group(&mut tail, op::METADATA_INDEX, &metadata_indexes);
        let summary_offset_start = self.offset + tail.len() as u64;
        for (opcode, start, length) in groups {
            tail.put_record(op::SUMMARY_OFFSET, |b| {
                b.put_u8(opcode);
                b.put_u64(start);
                b.put_u64(length);
            });
        }
        // The summary CRC covers the summary section and the footer up to the CRC itself.
        tail.push(op::FOOTER);
        tail.put_u64(20);
        tail.put_u64(summary_start);
        tail.put_u64(summary_offset_start);
        let summary_crc = crc32fast::hash(&tail[summary_bytes_start..]);
        tail.put_u32(summary_crc);
        tail.extend_from_slice(MAGIC);
        self.write(&tail)?;
        Ok(self.offset)
    }
}

/// Schema and channel records, as written in the data section, split by opcode.
fn split_schemas_and_channels(records: &[u8]) -> (Vec<u8>, Vec<u8>) {
    let (mut schemas, mut channels) = (Vec::new(), Vec::new());
    let mut at = 0;
    while at + 9 <= records.len() {
        let length = u64::from_le_bytes(records[at + 1..at + 9].try_into().unwrap_or_default()) as usize;
        let end = (at + 9 + length).min(records.len());
        let target = if records[at] == op::SCHEMA { &mut schemas } else { &mut channels };
        target.extend_from_slice(&records[at..end]);
        at = end;
    }
    (schemas, channels)
}

/// Handed every message as it is written: its topic, its log time and its protobuf bytes (a
/// live view publishes them).
pub type MessageTap = Box<dyn FnMut(Topic, Duration, &[u8]) + Send>;

/// A recording being written. Messages go into the open chunk; full chunks go to the
/// compressor thread.
pub struct McapRecording {
    tap: Option<MessageTap>,
    path: PathBuf,
    chunk: OpenChunk,
    chunk_bytes: usize,
    sequences: [u32; Topic::ALL.len()],
    summary: SummaryRecords,
    to_file: Option<mpsc::SyncSender<ToFile>>,
    file_side: Option<JoinHandle<Result<u64, RecordError>>>,
    /// Record buffers of chunks already compressed.
    recycled: mpsc::Receiver<Vec<u8>>,
}

impl std::fmt::Debug for McapRecording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapRecording")
            .field("path", &self.path)
            .field("messages", &self.summary.message_count)
            .field("tapped", &self.tap.is_some())
            .finish_non_exhaustive()
    }
}

/// Channel id of a topic: its position in [`Topic::ALL`], from 1 (0 is "no channel").
fn channel_id(topic: Topic) -> u16 {
    topic as u16 + 1
}

impl McapRecording {
    /// Create `path` (replacing it) with every topic's channel and the metadata records.
    pub fn create(
        path: &Path,
        metadata: &RecordingMetadata,
        chunk_bytes: usize,
        compression: ChunkCompression,
    ) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io { path: path.to_path_buf(), source };
        let file = File::create(path).map_err(io)?;
        let compressor = Compressor::new(compression).map_err(io)?;
        let (recycle, recycled) = mpsc::channel::<Vec<u8>>();
        let mut head = Vec::new();
        head.extend_from_slice(MAGIC);
        head.put_record(op::HEADER, |b| {
            b.put_str("");
            b.put_str(concat!("cmor-recorder ", env!("CARGO_PKG_VERSION")));
        });
        let mut schemas_and_channels = Vec::new();
        let mut schema_ids: Vec<&str> = Vec::new();
        for topic in Topic::ALL {
            let schema_id = match schema_ids.iter().position(|name| *name == topic.schema_name()) {
                Some(index) => index as u16 + 1,
                None => {
                    schema_ids.push(topic.schema_name());
                    let id = schema_ids.len() as u16;
                    schemas_and_channels.put_record(op::SCHEMA, |b| {
                        b.put_u16(id);
                        b.put_str(topic.schema_name());
                        b.put_str("protobuf");
                        let schema = topic.schema();
                        b.put_u32(schema.len() as u32);
                        b.extend_from_slice(&schema);
                    });
                    id
                }
            };
            schemas_and_channels.put_record(op::CHANNEL, |b| {
                b.put_u16(channel_id(topic));
                b.put_u16(schema_id);
                b.put_str(topic.name());
                b.put_str("protobuf");
                b.put_map(&BTreeMap::new());
            });
        }
        head.extend_from_slice(&schemas_and_channels);
        let mut metadata_indexes = Vec::new();
        for (name, entries) in metadata {
            let offset = head.len() as u64;
            head.put_record(op::METADATA, |b| {
                b.put_str(name);
                b.put_map(entries);
            });
            metadata_indexes.put_record(op::METADATA_INDEX, |b| {
                b.put_u64(offset);
                b.put_u64(head.len() as u64 - offset);
                b.put_str(name);
            });
        }
        let mut file_side = FileSide {
            path: path.to_path_buf(),
            file,
            offset: 0,
            crc: crc32fast::Hasher::new(),
            chunk_indexes: Vec::new(),
            chunk_count: 0,
            metadata_indexes,
            metadata_count: metadata.len() as u32,
            compressor,
            compressed: Vec::new(),
            scratch: Vec::new(),
            recycle,
        };
        file_side.write(&head)?;
        let (to_file, from_writer) = mpsc::sync_channel::<ToFile>(4);
        let handle = std::thread::Builder::new()
            .name("mcap-compress".into())
            .spawn(move || {
                for job in from_writer {
                    match job {
                        ToFile::Chunk(chunk) => file_side.chunk(*chunk)?,
                        ToFile::Finish { summary_records } => return file_side.finish(summary_records),
                    }
                }
                Ok(file_side.offset)
            })
            .map_err(io)?;
        Ok(Self {
            tap: None,
            path: path.to_path_buf(),
            chunk: OpenChunk::new(Vec::with_capacity(chunk_bytes + 4096)),
            chunk_bytes: chunk_bytes.max(1),
            sequences: [0; Topic::ALL.len()],
            summary: SummaryRecords {
                schemas_and_channels,
                schema_count: schema_ids.len() as u16,
                channel_count: Topic::ALL.len() as u32,
                message_count: 0,
                channel_message_counts: [0; Topic::ALL.len()],
                message_bounds_ns: None,
            },
            to_file: Some(to_file),
            file_side: Some(handle),
            recycled,
        })
    }

    /// Record `message` on `topic` at `time` (the run's clock: log and publish time alike).
    /// Encoded in place, straight into the open chunk.
    pub fn write<M: prost::Message>(&mut self, topic: Topic, time: Duration, message: &M) -> Result<(), RecordError> {
        let length = message.encoded_len();
        let start = self.message_header(topic, time, length);
        message.encode_raw(&mut self.chunk.records);
        if let Some(tap) = &mut self.tap {
            tap(topic, time, &self.chunk.records[start..]);
        }
        self.after_message()
    }

    /// Hand every message from now on to `tap` as well, as it is written.
    pub fn set_tap(&mut self, tap: MessageTap) {
        self.tap = Some(tap);
    }

    /// A message record's header in the open chunk, for a body of `length` bytes to follow;
    /// where the body starts. The message is counted and indexed.
    fn message_header(&mut self, topic: Topic, time: Duration, length: usize) -> usize {
        let time_ns = u64::try_from(time.as_nanos()).unwrap_or(u64::MAX);
        let sequence = &mut self.sequences[topic.index()];
        let records = &mut self.chunk.records;
        self.chunk.index[topic.index()].push((time_ns, records.len() as u64));
        // One store of the 31 header bytes: opcode, length, channel, sequence, two times.
        let mut header = [0u8; 31];
        header[0] = op::MESSAGE;
        header[1..9].copy_from_slice(&(22 + length as u64).to_le_bytes());
        header[9..11].copy_from_slice(&channel_id(topic).to_le_bytes());
        header[11..15].copy_from_slice(&sequence.to_le_bytes());
        header[15..23].copy_from_slice(&time_ns.to_le_bytes());
        header[23..31].copy_from_slice(&time_ns.to_le_bytes());
        records.extend_from_slice(&header);
        records.reserve(length);
        *sequence = sequence.wrapping_add(1);
        self.chunk.start_ns = self.chunk.start_ns.min(time_ns);
        self.chunk.end_ns = self.chunk.end_ns.max(time_ns);
        let summary = &mut self.summary;
        summary.message_count += 1;
        summary.channel_message_counts[topic.index()] += 1;
        summary.message_bounds_ns = Some(match summary.message_bounds_ns {
            None => (time_ns, time_ns),
            Some((start, end)) => (start.min(time_ns), end.max(time_ns)),
        });
        records.len()
    }

    /// Close the chunk once it is full.
    fn after_message(&mut self) -> Result<(), RecordError> {
        if self.chunk.records.len() >= self.chunk_bytes {
            self.flush()?;
        }
        Ok(())
    }

    /// Close the open chunk and hand it to the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if self.chunk.records.is_empty() {
            return Ok(());
        }
        let records = match self.recycled.try_recv() {
            Ok(mut records) => {
                records.clear();
                records
            }
            Err(_) => Vec::with_capacity(self.chunk_bytes + 4096),
        };
        let chunk = std::mem::replace(&mut self.chunk, OpenChunk::new(records));
        self.send(ToFile::Chunk(Box::new(chunk)))
    }

    fn send(&mut self, job: ToFile) -> Result<(), RecordError> {
        let sent = self.to_file.as_ref().is_some_and(|to_file| to_file.send(job).is_ok());
        if sent {
            return Ok(());
        }
        // The file side stopped: its error says why.
        self.to_file = None;
        Err(self.join_file_side().err().unwrap_or_else(|| RecordError::Io {
            path: self.path.clone(),
            source: std::io::Error::other("the compressor thread stopped"),
        }))
    }

    fn join_file_side(&mut self) -> Result<u64, RecordError> {
        match self.file_side.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(RecordError::Io {
                path: self.path.clone(),
                source: std::io::Error::other("the compressor thread panicked"),
            }),
            None => Err(RecordError::Io { path: self.path.clone(), source: std::io::Error::other("already finished") }),
        }
    }

    /// Write the last chunk, the summary and the footer. Without this the file is still
    /// readable up to its last written chunk, but not indexed.
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        self.flush()?;
        let summary_records = std::mem::replace(
            &mut self.summary,
            SummaryRecords {
                schemas_and_channels: Vec::new(),
                schema_count: 0,
                channel_count: 0,
                message_count: 0,
                channel_message_counts: [0; Topic::ALL.len()],
                message_bounds_ns: None,
            },
        );
        let messages = summary_records.message_count;
        self.send(ToFile::Finish { summary_records })?;
        self.to_file = None;
        let bytes = self.join_file_side()?;
        Ok(RecordingSummary { messages, bytes })
    }
}

impl Drop for McapRecording {
    /// Dropped without `finish` (an error path): the chunks already handed over are written,
    /// the open one is lost, the file stays streamable.
    fn drop(&mut self) {
        self.to_file = None;
        if let Some(handle) = self.file_side.take() {
            let _ = handle.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{Log, LogLevel, log_line};
    use crate::read_recording;

    fn log(text: &str) -> Log {
        log_line(Duration::ZERO, LogLevel::Info, text.into(), "test".into(), String::new(), 0)
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join("cmor-recorder-tests");
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn metadata() -> RecordingMetadata {
        BTreeMap::from([("run".to_string(), BTreeMap::from([("seed".to_string(), "3".to_string())]))])
    }

    #[test]
    fn finished_file_is_indexed_with_message_indexes_and_crcs_for_the_mcap_crate() {
        let path = temp("finished.mcap");
        let mut recording = McapRecording::create(&path, &metadata(), 256, ChunkCompression::Zstd).unwrap();
        for i in 0..100u64 {
            recording.write(Topic::Log, Duration::from_millis(i), &log(&format!("line {i}"))).unwrap();
        }
        let summary = recording.finish().unwrap();
        assert_eq!(summary.messages, 100);
        let bytes = std::fs::read(&path).unwrap();
        let indexed = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
        assert!(indexed.chunk_indexes.len() > 5, "{} chunks", indexed.chunk_indexes.len());
        // Every message is indexed in its chunk (the first chunk holds the schemas and
        // channels alone).
        let indexed_messages: usize = indexed
            .chunk_indexes
            .iter()
            .filter(|chunk_index| !chunk_index.message_index_offsets.is_empty())
            .map(|chunk_index| {
                indexed.read_message_indexes(&bytes, chunk_index).unwrap().values().map(Vec::len).sum::<usize>()
            })
            .sum();
        assert_eq!(indexed_messages, 100);
        let stats = indexed.stats.expect("statistics");
        assert_eq!(stats.message_count, 100);
        assert_eq!(stats.metadata_count, 1);
        assert_eq!(indexed.channels.len(), Topic::ALL.len());
        let messages: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().collect::<Result<_, _>>().unwrap();
        assert_eq!(messages.len(), 100);
        assert_eq!(messages[7].channel.topic, "/log");
        let schema = messages[7].channel.schema.as_ref().unwrap();
        assert_eq!((schema.name.as_str(), schema.encoding.as_str()), ("foxglove.Log", "protobuf"));
        assert_eq!(messages[7].channel.message_encoding, "protobuf");
        let index = &indexed.metadata_indexes[0];
        assert_eq!(mcap::read::metadata(&bytes, index).unwrap().metadata["seed"], "3");
        let read = read_recording(&path).unwrap();
        assert_eq!(read.truncated, None);
        assert_eq!(read.decode::<Log>(Topic::Log).unwrap()[99].1.message, "line 99");
    }

    #[test]
    fn file_cut_mid_chunk_reads_up_to_the_last_whole_chunk() {
        let path = temp("cut.mcap");
        let mut recording = McapRecording::create(&path, &metadata(), 1000, ChunkCompression::Lz4).unwrap();
        for i in 0..1000u64 {
            recording.write(Topic::Log, Duration::from_millis(i), &log(&format!("line {i}"))).unwrap();
        }
        recording.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let chunks = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes;
        let cut_at = chunks[chunks.len() * 2 / 3].chunk_start_offset as usize + 20;
        let cut = temp("cut-short.mcap");
        std::fs::write(&cut, &bytes[..cut_at]).unwrap();
        let read = read_recording(&cut).unwrap();
        assert!(read.truncated.is_some());
        let logs = read.decode::<Log>(Topic::Log).unwrap();
        assert!(logs.len() > 300 && logs.len() < 1000, "{} messages", logs.len());
        for (i, (_, message)) in logs.iter().enumerate() {
            assert_eq!(message.message, format!("line {i}"));
        }
    }
}
