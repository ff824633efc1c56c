//! Reading a recording back (for `harness report` and `harness replay`), including one whose
//! writer died: everything up to the last complete chunk is returned and the damage is named.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::de::DeserializeOwned;

use crate::RecordError;
use crate::mcap_file::RecordingMetadata;
use crate::topics::Topic;

/// A recording's metadata and messages, by topic name, in file order.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub metadata: RecordingMetadata,
    pub messages: BTreeMap<String, Vec<(Duration, Vec<u8>)>>,
    /// Why reading stopped before the end of a well-formed file (a writer that died), if it did.
    pub truncated: Option<String>,
}

impl Recording {
    pub fn count(&self, topic: Topic) -> usize {
        self.messages.get(topic.name()).map_or(0, Vec::len)
    }

    /// Every message of `topic`, decoded.
    pub fn decode<T: DeserializeOwned>(&self, topic: Topic) -> Result<Vec<(Duration, T)>, RecordError> {
        let Some(messages) = self.messages.get(topic.name()) else {
            return Ok(Vec::new());
        };
        messages
            .iter()
            .enumerate()
            .map(|(index, (time, data))| {
                serde_json::from_slice(data).map(|message| (*time, message)).map_err(|source| RecordError::Message {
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
        self.metadata
            .get(record)
            .and_then(|entries| entries.get(key))
            .map(String::as_str)
            .ok_or_else(|| RecordError::MissingMetadata { path: self.path.clone(), name: format!("{record}.{key}") })
    }
}

/// Read a whole MCAP file into memory.
pub fn read_recording(path: &Path) -> Result<Recording, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io { path: path.to_path_buf(), source })?;
    let mut options = enumset::EnumSet::new();
    options.insert(mcap::read::Options::IgnoreEndMagic);
    let records = mcap::read::ChunkFlattener::new_with_options(&bytes, options)
        .map_err(|source| RecordError::Mcap { path: path.to_path_buf(), source })?;
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut recording =
        Recording { path: path.to_path_buf(), metadata: BTreeMap::new(), messages: BTreeMap::new(), truncated: None };
    let mut saw_data_end = false;
    for record in records {
        let record = match record {
            Ok(record) => record,
            Err(error) => {
                recording.truncated = Some(error.to_string());
                break;
            }
        };
        match record {
            mcap::records::Record::Channel(channel) => {
                topics.insert(channel.id, channel.topic);
            }
            mcap::records::Record::Message { header, data } => {
                let topic =
                    topics.get(&header.channel_id).cloned().unwrap_or_else(|| format!("#{}", header.channel_id));
                recording
                    .messages
                    .entry(topic)
                    .or_default()
                    .push((Duration::from_nanos(header.log_time), data.into_owned()));
            }
            mcap::records::Record::Metadata(metadata) => {
                recording.metadata.insert(metadata.name, metadata.metadata);
            }
            mcap::records::Record::DataEnd(_) => saw_data_end = true,
            _ => {}
        }
    }
    if recording.truncated.is_none() && !saw_data_end {
        recording.truncated = Some("the file ends before its data-end record (the writer did not finish)".into());
    }
    Ok(recording)
}
