//! Reading a recording back (for `harness report` and `harness replay`), including one whose
//! writer died: everything up to the last complete chunk is returned and the damage is named.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::RecordError;
use crate::mcap_file::RecordingMetadata;
use crate::topics::Topic;

/// A recording's metadata and messages, by topic name, in file order.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The file read.
    pub path: PathBuf,
    /// What the run stored about itself.
    pub metadata: RecordingMetadata,
    /// Each topic's messages: log time and protobuf body, in file order.
    pub messages: BTreeMap<String, Vec<(Duration, Vec<u8>)>>,
    /// Why reading stopped before the end of a well-formed file (a writer that died), if it did.
    pub truncated: Option<String>,
    /// Parts of the file that were corrupt and skipped, by offset.
    pub damage: Vec<Damage>,
}

/// A corrupt part of a recording, skipped: where it starts and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Where it starts in the file.
    pub offset: u64,
    /// The log time of the last message read before it: what the recording holds whole.
    pub after: Duration,
    /// What is wrong with it.
    pub what: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at offset {}: {}", self.offset, self.what)
    }
}

impl Recording {
    /// Up to when the recording holds every message: the first damage, the end of a cut file;
    /// `None` for a whole file.
    pub fn whole_until(&self) -> Option<Duration> {
        let last = self.messages.values().filter_map(|m| m.last()).map(|(t, _)| *t).max().unwrap_or_default();
        let damaged = self.damage.iter().map(|d| d.after).min();
        match (damaged, &self.truncated) {
            (Some(at), _) => Some(at),
            (None, Some(_)) => Some(last),
            (None, None) => None,
        }
    }

    /// How many messages `topic` has.
    pub fn count(&self, topic: Topic) -> usize {
        self.messages.get(topic.name()).map_or(0, Vec::len)
    }

    /// Every message of `topic`, decoded.
    pub fn decode<T: prost::Message + Default>(&self, topic: Topic) -> Result<Vec<(Duration, T)>, RecordError> {
        let Some(messages) = self.messages.get(topic.name()) else {
            return Ok(Vec::new());
        };
        messages
            .iter()
            .enumerate()
            .map(|(index, (time, data))| {
                T::decode(data.as_slice()).map(|message| (*time, message)).map_err(|source| RecordError::Message {
                    path: self.path.clone(),
                    topic: topic.name().to_string(),
                    index,
                    source,
                })
            })
            .collect()
    }

    /// One metadata record's entry.
    pub fn metadata_entry(&self, record: &str, key: &str) -> Result<&str, RecordError> {
        metadata_entry(&self.path, &self.metadata, record, key)
    }
}

use crate::mcap_file::{MAGIC, op};
/// The largest chunk a recording's reader decompresses: the writer closes its chunks at 1 MiB.
const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// A little-endian cursor over untrusted bytes: every read is bounds-checked, every length is
/// checked against what is left before anything is allocated for it.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: u64) -> Result<&'a [u8], String> {
        let left = self.bytes.len() - self.at;
        let n =
            usize::try_from(n).ok().filter(|n| *n <= left).ok_or_else(|| format!("{n} bytes asked, {left} left"))?;
        let out = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(out)
    }
    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap_or_default()))
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap_or_default()))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap_or_default()))
    }
    fn string(&mut self) -> Result<String, String> {
        let len = self.u32()?;
        String::from_utf8(self.take(u64::from(len))?.to_vec()).map_err(|_| "a string is not UTF-8".to_string())
    }
    fn rest(&mut self) -> &'a [u8] {
        let out = &self.bytes[self.at..];
        self.at = self.bytes.len();
        out
    }
}

/// `record.key` of a recording's metadata; missing is an error naming the file.
fn metadata_entry<'a>(
    path: &Path,
    metadata: &'a RecordingMetadata,
    record: &str,
    key: &str,
) -> Result<&'a str, RecordError> {
    metadata
        .get(record)
        .and_then(|entries| entries.get(key))
        .map(String::as_str)
        .ok_or_else(|| RecordError::MissingMetadata { path: path.to_path_buf(), name: format!("{record}.{key}") })
}

/// What a recording says about itself, read on the way through it: everything but the
/// messages, which [`stream_recording`] hands out one at a time.
#[derive(Debug, Clone, Default)]
pub struct RecordingInfo {
    /// The file read.
    pub path: PathBuf,
    /// What the run stored about itself.
    pub metadata: RecordingMetadata,
    /// Why reading stopped before the end of a well-formed file (a writer that died), if it did.
    pub truncated: Option<String>,
    /// Parts of the file that were corrupt and skipped, by offset.
    pub damage: Vec<Damage>,
    /// Messages read, by topic name.
    pub topic_counts: BTreeMap<String, u64>,
    /// The latest log time read.
    pub last_time: Duration,
}

impl RecordingInfo {
    /// Messages read, on every topic.
    pub fn messages(&self) -> u64 {
        self.topic_counts.values().sum()
    }

    /// One metadata record's entry.
    pub fn metadata_entry(&self, record: &str, key: &str) -> Result<&str, RecordError> {
        metadata_entry(&self.path, &self.metadata, record, key)
    }
}

/// Where a message goes as the walk finds it: its topic, log time and body.
type Sink<'a> = dyn FnMut(&str, Duration, &[u8]) + 'a;

/// What the walk over a file's records has found so far.
struct Walk<'a> {
    info: RecordingInfo,
    topics: BTreeMap<u16, String>,
    sink: &'a mut Sink<'a>,
}

impl<'a> Walk<'a> {
    fn new(path: &Path, topics: BTreeMap<u16, String>, sink: &'a mut Sink<'a>) -> Self {
        Self { info: RecordingInfo { path: path.to_path_buf(), ..RecordingInfo::default() }, topics, sink }
    }

    fn message(&mut self, body: &[u8]) -> Result<(), String> {
        let mut c = Cursor { bytes: body, at: 0 };
        let channel_id = c.u16()?;
        let _sequence = c.u32()?;
        let log_time = c.u64()?;
        let _publish_time = c.u64()?;
        let data = c.rest();
        let topic = self
            .topics
            .get(&channel_id)
            .ok_or_else(|| format!("a message on channel {channel_id}, which no channel record names"))?;
        let time = Duration::from_nanos(log_time);
        self.info.last_time = self.info.last_time.max(time);
        match self.info.topic_counts.get_mut(topic.as_str()) {
            Some(count) => *count += 1,
            None => {
                self.info.topic_counts.insert(topic.clone(), 1);
            }
        }
        (self.sink)(topic, time, data);
        Ok(())
    }

    /// A message index: a known channel's (log time, offset) pairs, exactly filling the record.
    fn message_index(&mut self, body: &[u8]) -> Result<(), String> {
        let mut c = Cursor { bytes: body, at: 0 };
        let channel_id = c.u16()?;
        let entries_len = c.u32()?;
        if !self.topics.contains_key(&channel_id) {
            return Err(format!("a message index of channel {channel_id}, which no channel record names"));
        }
        if u64::from(entries_len) != body.len() as u64 - 6 || entries_len % 16 != 0 {
            return Err(format!("a message index of {entries_len} bytes of entries in a {}-byte record", body.len()));
        }
        Ok(())
    }

    fn channel(&mut self, body: &[u8]) -> Result<(), String> {
        let mut c = Cursor { bytes: body, at: 0 };
        let id = c.u16()?;
        let _schema = c.u16()?;
        let topic = c.string()?;
        // This reader reads this project's recordings: a topic they do not have is damage.
        if !Topic::ALL.iter().any(|known| known.name() == topic) {
            return Err(format!("channel {id} has topic `{}`, not one of a recording's", topic.escape_debug()));
        }
        self.topics.insert(id, topic);
        Ok(())
    }

    fn metadata(&mut self, body: &[u8]) -> Result<(), String> {
        let mut c = Cursor { bytes: body, at: 0 };
        let name = c.string()?;
        let map_len = c.u32()?;
        let mut map = Cursor { bytes: c.take(u64::from(map_len))?, at: 0 };
        let mut entries = BTreeMap::new();
        while map.at < map.bytes.len() {
            let key = map.string()?;
            entries.insert(key, map.string()?);
        }
        self.info.metadata.insert(name, entries);
        Ok(())
    }

    /// The records inside a chunk, after its CRC is checked.
    fn chunk(&mut self, body: &[u8]) -> Result<(), String> {
        let mut c = Cursor { bytes: body, at: 0 };
        let _start = c.u64()?;
        let _end = c.u64()?;
        let size = c.u64()?;
        let crc = c.u32()?;
        let compression = c.string()?;
        let compressed_len = c.u64()?;
        let compressed = c.take(compressed_len)?;
        if size > MAX_CHUNK_BYTES {
            return Err(format!("claims {size} bytes uncompressed, more than a recording's chunk has"));
        }
        let records = match compression.as_str() {
            "" => compressed.to_vec(),
            // The capacity is the claimed size, bounded above: never more than that is allocated.
            "zstd" => zstd::bulk::decompress(compressed, size as usize).map_err(|e| format!("zstd: {e}"))?,
            "lz4" => {
                // At most one byte past the claimed size is read: a longer chunk is named below.
                let mut records = Vec::with_capacity(size as usize);
                let decoder = lz4_flex::frame::FrameDecoder::new(compressed);
                std::io::Read::read_to_end(&mut std::io::Read::take(decoder, size + 1), &mut records)
                    .map_err(|e| format!("lz4: {e}"))?;
                records
            }
            other => return Err(format!("compression `{other}` is not one this reader knows")),
        };
        if records.len() as u64 != size {
            return Err(format!("{} bytes uncompressed, {size} claimed", records.len()));
        }
        if crc != 0 && crc32fast::hash(&records) != crc {
            return Err(format!("CRC 0x{:08X}, the chunk says 0x{crc:08X}", crc32fast::hash(&records)));
        }
        // Checked whole before any of its messages goes out: a corrupt chunk hands out none.
        let mut inner = Cursor { bytes: &records, at: 0 };
        let mut parts = Vec::new();
        while inner.at < records.len() {
            let opcode = inner.take(1)?[0];
            let length = inner.u64()?;
            let body = inner.take(length)?;
            parts.push((opcode, body));
        }
        for (opcode, body) in parts {
            match opcode {
                op::CHANNEL => self.channel(body)?,
                op::MESSAGE => self.message(body)?,
                _ => {}
            }
        }
        Ok(())
    }
}

/// The bytes of a recording, wherever they are: a slice already read, or the file, read a
/// record at a time so that memory stays bounded whatever the file's size.
trait Source {
    fn len(&self) -> u64;
    /// `n` bytes at `at`; `None` where they run past the end.
    fn read(&self, at: u64, n: u64) -> std::io::Result<Option<std::borrow::Cow<'_, [u8]>>>;
}

impl Source for [u8] {
    fn len(&self) -> u64 {
        <[u8]>::len(self) as u64
    }

    fn read(&self, at: u64, n: u64) -> std::io::Result<Option<std::borrow::Cow<'_, [u8]>>> {
        let end = at.checked_add(n).filter(|end| *end <= Source::len(self));
        Ok(end.map(|end| std::borrow::Cow::Borrowed(&self[at as usize..end as usize])))
    }
}

struct FileSource {
    file: std::fs::File,
    len: u64,
}

impl Source for FileSource {
    fn len(&self) -> u64 {
        self.len
    }

    fn read(&self, at: u64, n: u64) -> std::io::Result<Option<std::borrow::Cow<'_, [u8]>>> {
        use std::os::unix::fs::FileExt as _;
        if at.checked_add(n).is_none_or(|end| end > self.len) {
            return Ok(None);
        }
        let mut bytes = vec![0; n as usize];
        self.file.read_exact_at(&mut bytes, at)?;
        Ok(Some(std::borrow::Cow::Owned(bytes)))
    }
}

/// The largest record read whole: a chunk's compressed body is far smaller than its
/// uncompressed bound. A longer length is corrupt, and is resynced past like one beyond the file.
const MAX_RECORD_BYTES: u64 = MAX_CHUNK_BYTES + (1 << 20);
/// Bytes scanned at a time for the next chunk after a record whose length cannot be trusted.
const SCAN_BLOCK_BYTES: u64 = 1 << 16;

/// Where the next chunk that checks out starts, after a record whose length cannot be trusted.
fn next_good_chunk<S: Source + ?Sized>(
    source: &S,
    from: u64,
    topics: &BTreeMap<u16, String>,
) -> std::io::Result<Option<u64>> {
    let len = source.len();
    let mut block_start = from;
    while block_start + 9 <= len {
        let block_len = SCAN_BLOCK_BYTES.min(len - block_start);
        let Some(block) = source.read(block_start, block_len)? else { break };
        for (i, _) in block.iter().enumerate().filter(|(_, byte)| **byte == op::CHUNK) {
            let at = block_start + i as u64;
            let Some(header) = source.read(at + 1, 8)? else { continue };
            let length = u64::from_le_bytes(header[..].try_into().unwrap_or_default());
            if length > MAX_RECORD_BYTES {
                continue;
            }
            let Some(body) = source.read(at + 9, length)? else { continue };
            let mut ignore = |_: &str, _: Duration, _: &[u8]| {};
            let mut probe = Walk::new(Path::new(""), topics.clone(), &mut ignore);
            if probe.chunk(&body).is_ok() {
                return Ok(Some(at));
            }
        }
        block_start += block_len;
    }
    Ok(None)
}

/// Read a whole MCAP file into memory. Written for files that may be damaged: every length is
/// checked against the file before anything is allocated for it (the `mcap` crate's reader
/// allocates what a corrupt length asks for, and one flipped bit aborted the process), chunk
/// CRCs are checked, a corrupt chunk is named with its offset and skipped, and a file that ends
/// early is read up to its last whole record.
pub fn read_recording(path: &Path) -> Result<Recording, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io { path: path.to_path_buf(), source })?;
    parse_recording(path, &bytes)
}

/// [`read_recording`] of bytes already read; `path` names them in errors.
pub fn parse_recording(path: &Path, bytes: &[u8]) -> Result<Recording, RecordError> {
    let mut messages: BTreeMap<String, Vec<(Duration, Vec<u8>)>> = BTreeMap::new();
    let mut keep = |topic: &str, time: Duration, data: &[u8]| match messages.get_mut(topic) {
        Some(list) => list.push((time, data.to_vec())),
        None => {
            messages.insert(topic.to_string(), vec![(time, data.to_vec())]);
        }
    };
    let info = walk(path, bytes, &mut keep)?;
    Ok(Recording { path: info.path, metadata: info.metadata, messages, truncated: info.truncated, damage: info.damage })
}

/// Read a recording once, front to back, handing each message to `on_message` (topic, log
/// time, body) as it is read, with memory bounded by one chunk whatever the file's length:
/// for reports of long runs. Checked as [`read_recording`] checks: a corrupt chunk hands out
/// none of its messages, and the returned info names the damage.
pub fn stream_recording(
    path: &Path,
    mut on_message: impl FnMut(&str, Duration, &[u8]),
) -> Result<RecordingInfo, RecordError> {
    let io = |source| RecordError::Io { path: path.to_path_buf(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    walk(path, &FileSource { file, len }, &mut on_message)
}

fn walk<'a, S: Source + ?Sized>(path: &Path, source: &S, sink: &'a mut Sink<'a>) -> Result<RecordingInfo, RecordError> {
    let io = |source| RecordError::Io { path: path.to_path_buf(), source };
    if source.read(0, MAGIC.len() as u64).map_err(io)?.is_none_or(|start| *start != *MAGIC) {
        return Err(RecordError::NotMcap { path: path.to_path_buf() });
    }
    let len = source.len();
    let mut walk = Walk::new(path, BTreeMap::new(), sink);
    let mut at = MAGIC.len() as u64;
    let mut saw_data_end = false;
    // The CRC of everything before the data-end record, which that record repeats: damage
    // no other check sees (a chunk's opcode flipped to a message index's) shows here.
    let mut data_crc = crc32fast::Hasher::new();
    data_crc.update(MAGIC);
    while at < len {
        let Some(header) = source.read(at, 9).map_err(io)? else {
            walk.info.truncated = Some(format!("the file ends inside a record header at offset {at}"));
            break;
        };
        let opcode = header[0];
        let length = u64::from_le_bytes(header[1..9].try_into().unwrap_or_default());
        let body = if length <= MAX_RECORD_BYTES { source.read(at + 9, length).map_err(io)? } else { None };
        let Some(body) = body else {
            // A length beyond the file: the file was cut there, or the length is corrupt.
            match next_good_chunk(source, at + 1, &walk.topics).map_err(io)? {
                Some(next) => {
                    let what = format!("a record (opcode 0x{opcode:02X}) claims {length} bytes, beyond the file");
                    walk.info.damage.push(Damage { offset: at, after: walk.info.last_time, what });
                    at = next;
                    continue;
                }
                None => {
                    walk.info.truncated = Some(format!("the file ends inside a record at offset {at}"));
                    break;
                }
            }
        };
        let result = match opcode {
            op::CHUNK => walk.chunk(&body),
            op::CHANNEL => walk.channel(&body),
            // Seen here, a message is a flipped opcode (a message index's 0x07 reads as one).
            op::MESSAGE => Err("a message outside a chunk, where the writer puts none".to_string()),
            op::METADATA => walk.metadata(&body),
            // A chunk's message indexes follow it; this reader walks the chunk itself, and
            // checks only that they are message indexes.
            op::MESSAGE_INDEX => walk.message_index(&body),
            op::HEADER | op::SCHEMA => Ok(()),
            op::DATA_END => {
                saw_data_end = true;
                let written_crc =
                    (body.len() == 4).then(|| u32::from_le_bytes(body[..].try_into().unwrap_or_default()));
                match written_crc {
                    None => Err(format!("a data-end record of {} bytes, not 4", body.len())),
                    Some(0) => Ok(()),
                    // Damage already named explains a mismatch.
                    Some(_) if !walk.info.damage.is_empty() => Ok(()),
                    Some(written) if written == data_crc.clone().finalize() => Ok(()),
                    Some(written) => Err(format!(
                        "the data section's CRC is 0x{:08X}, its data-end record says 0x{written:08X}: it is \
                         corrupt where no other check looks",
                        data_crc.clone().finalize()
                    )),
                }
            }
            // The writer puts nothing else in the data section.
            other => Err(format!("a record of opcode 0x{other:02X} where the data section has none")),
        };
        if let Err(what) = result {
            let kind = if opcode == op::CHUNK { "chunk" } else { "record" };
            let what = format!("corrupt {kind}: {what}");
            walk.info.damage.push(Damage { offset: at, after: walk.info.last_time, what });
        }
        if saw_data_end {
            break;
        }
        data_crc.update(&header);
        data_crc.update(&body);
        at += 9 + length;
    }
    let mut info = walk.info;
    if info.truncated.is_none() && !saw_data_end {
        info.truncated = Some("the file ends before its data-end record (the writer did not finish)".into());
    }
    let ends_with_magic = len >= MAGIC.len() as u64
        && source.read(len - MAGIC.len() as u64, MAGIC.len() as u64).map_err(io)?.is_some_and(|end| *end == *MAGIC);
    if info.truncated.is_none() && !ends_with_magic {
        info.truncated = Some("the file does not end with the MCAP magic (its summary was cut)".into());
    }
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap_file::{ChunkCompression, McapRecording};
    use crate::messages::{Log, LogLevel, log_line};

    fn log(i: u64) -> Log {
        log_line(Duration::ZERO, LogLevel::Info, format!("line {i}"), "test".into(), String::new(), 0)
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("cmor-reader-tests-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    /// A finished recording of `messages` log lines in chunks of about 512 bytes.
    fn recording(name: &str, messages: u64) -> (PathBuf, Vec<u8>) {
        let path = temp(name);
        let metadata = BTreeMap::from([("run".to_string(), BTreeMap::from([("seed".to_string(), "3".to_string())]))]);
        let mut recording = McapRecording::create(&path, &metadata, 512, ChunkCompression::default()).unwrap();
        for i in 0..messages {
            recording.write(Topic::Log, Duration::from_millis(i), &log(i)).unwrap();
        }
        recording.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        (path, bytes)
    }

    /// Each top-level chunk record: its offset and the byte range of its compressed payload.
    fn chunks(bytes: &[u8]) -> Vec<(usize, std::ops::Range<usize>)> {
        let mut out = Vec::new();
        let mut at = MAGIC.len();
        while at + 9 <= bytes.len() {
            let length = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            if bytes[at] == op::CHUNK {
                // start, end, size, crc, the compression's name (4 + its length), compressed
                // length: 8 + 8 + 8 + 4 + (4 + n) + 8.
                let name_len = u32::from_le_bytes(bytes[at + 9 + 28..at + 9 + 32].try_into().unwrap()) as usize;
                out.push((at, at + 9 + 40 + name_len..at + 9 + length));
            }
            if bytes[at] == op::DATA_END {
                break;
            }
            at += 9 + length;
        }
        out
    }

    fn read_bytes(name: &str, bytes: &[u8]) -> Result<Recording, RecordError> {
        let path = temp(name);
        std::fs::write(&path, bytes).unwrap();
        read_recording(&path)
    }

    #[test]
    fn single_bit_flips_anywhere_never_panic_and_flips_in_a_chunk_are_named() {
        let (path, clean) = recording("flips.mcap", 200);
        let original = read_recording(&path).unwrap();
        assert!(chunks(&clean).len() > 5, "{} chunks", chunks(&clean).len());
        let flipped = temp("flipped.mcap");
        let mut unnoticed_in_chunks = 0;
        // Every other byte, a bit each that walks through the byte's eight.
        for offset in (0..clean.len()).step_by(2) {
            let mut bytes = clean.clone();
            bytes[offset] ^= 1 << (offset / 2 % 8);
            std::fs::write(&flipped, &bytes).unwrap();
            let Ok(read) = read_recording(&flipped) else { continue };
            assert!(read.count(Topic::Log) <= 200, "offset {offset}");
            // Every message read is one that was written, where it was written.
            let lines = read.messages.get("/log").cloned().unwrap_or_default();
            let written = &original.messages["/log"];
            assert!(lines.iter().all(|m| written.contains(m)), "flip at {offset}: a message changed unnoticed");
            let noticed = !read.damage.is_empty() || read.truncated.is_some();
            if !noticed && read.messages != original.messages {
                unnoticed_in_chunks += 1;
            }
        }
        // What goes unnoticed changed no message: bits of a chunk's time bounds, of a record
        // zstd does not use, of the summary.
        assert_eq!(unnoticed_in_chunks, 0);
    }

    #[test]
    fn a_corrupt_chunk_is_named_by_offset_and_skipped_and_the_rest_read() {
        let (_, clean) = recording("skip.mcap", 200);
        let (offset, payload) = chunks(&clean)[2].clone();
        let mut bytes = clean.clone();
        bytes[payload.start + payload.len() / 2] ^= 0xFF;
        let read = read_bytes("skip-corrupt.mcap", &bytes).unwrap();
        assert_eq!(read.truncated, None);
        assert_eq!(read.damage.len(), 1, "{:?}", read.damage);
        assert_eq!(read.damage[0].offset, offset as u64);
        let lines: Vec<String> = read.decode::<Log>(Topic::Log).unwrap().into_iter().map(|(_, m)| m.message).collect();
        assert!(lines.len() > 150 && lines.len() < 200, "{}", lines.len());
        assert_eq!(lines[0], "line 0");
        assert_eq!(lines.last().map(String::as_str), Some("line 199"));
    }

    /// What streaming a file hands out: (topic, time, body) in order, and the info.
    fn streamed(path: &Path) -> (Vec<(String, Duration, Vec<u8>)>, RecordingInfo) {
        let mut seen = Vec::new();
        let info = stream_recording(path, |topic, at, body| seen.push((topic.to_string(), at, body.to_vec()))).unwrap();
        (seen, info)
    }

    #[test]
    fn streaming_a_file_hands_out_what_reading_it_whole_holds_cut_or_damaged_alike() {
        let (path, bytes) = recording("streamed.mcap", 300);
        let mut damaged = bytes.clone();
        let (_, payload) = &chunks(&bytes)[2];
        damaged[payload.start + 3] ^= 0x10;
        let cut = &bytes[..bytes.len() * 2 / 3];
        // A chunk length beyond the file: the walk resyncs at the next chunk that checks out.
        let mut resynced = bytes.clone();
        resynced[chunks(&bytes)[1].0 + 8] = 0x7F;
        for (name, file) in
            [("whole", &bytes[..]), ("damaged", &damaged[..]), ("cut", cut), ("resynced", &resynced[..])]
        {
            let path = temp(&format!("streamed-{name}.mcap"));
            std::fs::write(&path, file).unwrap();
            let whole = read_recording(&path).unwrap();
            let (seen, info) = streamed(&path);
            let expected: Vec<(String, Duration, Vec<u8>)> = whole
                .messages
                .iter()
                .flat_map(|(topic, list)| list.iter().map(move |(at, body)| (topic.clone(), *at, body.clone())))
                .collect();
            assert_eq!(seen, expected, "{name}");
            assert_eq!(info.truncated, whole.truncated, "{name}");
            assert_eq!(info.damage, whole.damage, "{name}");
            assert_eq!(info.metadata, whole.metadata, "{name}");
            assert_eq!(info.messages(), expected.len() as u64, "{name}");
            assert_eq!(info.metadata_entry("run", "seed").unwrap(), "3");
        }
        let (seen, info) = streamed(&path);
        assert_eq!((seen.len(), info.truncated, info.damage.len()), (300, None, 0));
    }

    #[test]
    fn a_chunk_length_beyond_the_file_is_skipped_to_the_next_good_chunk() {
        let (_, clean) = recording("length.mcap", 200);
        let (offset, _) = chunks(&clean)[1];
        let mut bytes = clean.clone();
        bytes[offset + 8] = 0x7F; // the length's top byte: petabytes
        let read = read_bytes("length-corrupt.mcap", &bytes).unwrap();
        assert_eq!(read.damage.first().map(|d| d.offset), Some(offset as u64), "{:?}", read.damage);
        assert!(read.damage[0].what.contains("beyond the file"), "{}", read.damage[0]);
        assert!(read.count(Topic::Log) > 150, "{}", read.count(Topic::Log));
    }

    #[test]
    fn non_finite_numbers_read_back_as_written_in_every_message() {
        use crate::messages::{TrackingError, Wheels};
        let path = temp("nan.mcap");
        let mut recording = McapRecording::create(&path, &BTreeMap::new(), 512, ChunkCompression::default()).unwrap();
        let error = TrackingError {
            law_x_e_m: f64::NAN,
            law_y_e_m: f64::INFINITY,
            law_theta_e_rad: 0.5,
            true_position_error_m: f64::NEG_INFINITY,
            ..TrackingError::default()
        };
        recording.write(Topic::TrackingError, Duration::ZERO, &error).unwrap();
        let wheels = Wheels {
            commanded_right_rad_s: f64::NAN,
            commanded_left_rad_s: 1.0,
            actual_rad_s: vec![1.0, f64::NAN, 2.0, 3.0],
            ..Wheels::default()
        };
        recording.write(Topic::Wheels, Duration::ZERO, &wheels).unwrap();
        recording.finish().unwrap();
        let read = read_recording(&path).unwrap();
        let (_, error) = read.decode::<TrackingError>(Topic::TrackingError).unwrap().remove(0);
        assert!(error.law_x_e_m.is_nan());
        assert_eq!((error.law_y_e_m, error.true_position_error_m), (f64::INFINITY, f64::NEG_INFINITY));
        assert_eq!(error.law_theta_e_rad, 0.5);
        let (_, wheels) = read.decode::<Wheels>(Topic::Wheels).unwrap().remove(0);
        assert!(wheels.commanded_right_rad_s.is_nan() && wheels.actual_rad_s[1].is_nan());
        assert_eq!(wheels.actual_rad_s[3], 3.0);
    }

    #[test]
    fn a_message_that_is_not_its_topics_type_is_an_error_naming_topic_and_index() {
        let recording = Recording {
            path: PathBuf::from("run/recording.mcap"),
            metadata: BTreeMap::new(),
            messages: BTreeMap::from([("/slip".to_string(), vec![(Duration::ZERO, vec![0x0A, 0xFF])])]),
            truncated: None,
            damage: Vec::new(),
        };
        let error = recording.decode::<crate::messages::Slip>(Topic::Slip).unwrap_err().to_string();
        assert!(error.starts_with("run/recording.mcap: topic /slip: message 0:"), "{error}");
    }

    #[test]
    fn a_missing_closing_magic_and_a_foreign_file_are_flagged() {
        let (_, clean) = recording("magic.mcap", 20);
        let read = read_bytes("no-magic.mcap", &clean[..clean.len() - 3]).unwrap();
        assert!(read.truncated.as_deref().is_some_and(|t| t.contains("magic")), "{:?}", read.truncated);
        assert_eq!(read.count(Topic::Log), 20);
        assert!(matches!(read_bytes("foreign.mcap", b"PK\x03\x04 a zip"), Err(RecordError::NotMcap { .. })));
        assert!(matches!(read_bytes("empty.mcap", b""), Err(RecordError::NotMcap { .. })));
    }
}
