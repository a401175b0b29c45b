//! Reading a recording back: every message of every channel, by topic, in the order
//! written.

use crate::RecordError;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One recorded message.
#[derive(Debug, Clone)]
pub struct Msg {
    /// Sim time (ns).
    pub log_time: u64,
    pub sequence: u32,
    pub data: Vec<u8>,
}

/// A whole recording in memory.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub path: PathBuf,
    /// Topic → its schema's name.
    pub schemas: BTreeMap<String, String>,
    /// Topic → its messages, in the order written.
    pub messages: BTreeMap<String, Vec<Msg>>,
    /// Set when this is what an unfinished recording holds (`run.mcap.part`: the world
    /// died before it finished it): why it ends where it does.
    pub truncated: Option<String>,
}

impl Recording {
    /// A run directory's recording: `run.mcap`, or, when the world died before it
    /// finished it, what `run.mcap.part` holds up to its last whole chunk (then
    /// [`Recording::truncated`] says so).
    pub fn open_run(dir: &Path) -> Result<Self, RecordError> {
        let path = dir.join(crate::RECORDING_FILE);
        let part = dir.join(format!("{}.part", crate::RECORDING_FILE));
        if !path.exists() && part.exists() {
            return Self::read(&part, true);
        }
        Self::open(&path)
    }

    /// Reads `path` (a `run.mcap`).
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        Self::read(path, false)
    }

    /// Reads `path`; `unfinished`: it is a `.part` file, read as far as it goes.
    fn read(path: &Path, unfinished: bool) -> Result<Self, RecordError> {
        let bytes = std::fs::read(path).map_err(|e| RecordError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        let mcap_err = |e: mcap::McapError| RecordError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut rec = Recording {
            path: path.to_path_buf(),
            ..Self::default()
        };
        if unfinished {
            rec.truncated = Some(format!(
                "{} is an unfinished recording (the world did not finish it)",
                path.display()
            ));
        }
        for m in mcap::MessageStream::new(&bytes).map_err(mcap_err)? {
            let m = match m {
                Ok(m) => m,
                Err(e) if unfinished => {
                    rec.truncated = Some(format!(
                        "{} is an unfinished recording (the world did not finish it); read up to its last whole chunk ({e})",
                        path.display()
                    ));
                    break;
                }
                Err(e) => return Err(mcap_err(e)),
            };
            let topic = m.channel.topic.clone();
            if !rec.schemas.contains_key(&topic) {
                let name = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
                rec.schemas.insert(topic.clone(), name);
            }
            rec.messages.entry(topic).or_default().push(Msg {
                log_time: m.log_time,
                sequence: m.sequence,
                data: m.data.into_owned(),
            });
        }
        Ok(rec)
    }

    /// The messages of `topic` (none when it has none).
    pub fn topic(&self, topic: &str) -> &[Msg] {
        self.messages.get(topic).map(Vec::as_slice).unwrap_or(&[])
    }

    /// The messages of `topic` decoded as `T`, with their sim time (s).
    pub fn decode<T: DeserializeOwned>(&self, topic: &str) -> Result<Vec<(f64, T)>, RecordError> {
        self.topic(topic)
            .iter()
            .map(|m| {
                serde_json::from_slice(&m.data)
                    .map(|v| (m.log_time as f64 * 1e-9, v))
                    .map_err(|e| RecordError::Decode {
                        topic: topic.to_string(),
                        sequence: m.sequence,
                        message: e.to_string(),
                    })
            })
            .collect()
    }
}
