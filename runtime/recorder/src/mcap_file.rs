//! The MCAP sink of the recording's foxglove context. foxglove's own `McapWriter` writes every
//! message's `publish_time` as its `log_time` and numbers `sequence` itself; the recording's
//! contract wants the sample's own (docs/RECORDING.md), so this sink writes with the `mcap`
//! crate: zstd chunks, chunk index and summary, and for the `covey-repr-c` channels the header
//! fields read from the sample's bytes.

use crate::schema::{header_offsets, u64_at};
use foxglove::{ChannelId, FoxgloveError, Metadata, RawChannel, Sink, SinkId};
use mcap::records::MessageHeader;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Mutex;

/// Where a channel's messages go in the file, and how their header is filled.
struct Known {
    mcap_id: u16,
    /// (sequence, publish_time) offsets in a sample; `None`: numbered here, published at log time.
    header: Option<(usize, usize)>,
    next_sequence: u32,
}

struct Inner {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: HashMap<ChannelId, Known>,
    schemas: HashMap<(String, String), u16>,
    /// The first write error (later writes are dropped and counted).
    error: Option<String>,
    messages: u64,
}

/// An MCAP file fed by a foxglove context.
pub struct McapFile {
    id: SinkId,
    inner: Mutex<Inner>,
}

/// What a finished file holds.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FileTotals {
    pub messages: u64,
    pub bytes: u64,
}

fn fail(e: impl std::fmt::Display) -> FoxgloveError {
    FoxgloveError::Unspecified(e.to_string().into())
}

impl McapFile {
    /// Creates (or truncates) `path` as an MCAP file with zstd chunks.
    ///
    /// # Errors
    /// The file cannot be created.
    pub fn create(path: &Path) -> Result<McapFile, String> {
        let file = File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("covey")
            .create(BufWriter::new(file))
            .map_err(|e| format!("cannot start the MCAP file {}: {e}", path.display()))?;
        Ok(McapFile {
            id: SinkId::next(),
            inner: Mutex::new(Inner {
                writer: Some(writer),
                channels: HashMap::new(),
                schemas: HashMap::new(),
                error: None,
                messages: 0,
            }),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Writes a metadata record.
    ///
    /// # Errors
    /// The file was finished, or the write failed.
    pub fn metadata(&self, name: &str, values: BTreeMap<String, String>) -> Result<(), String> {
        let mut inner = self.lock();
        let w = inner.writer.as_mut().ok_or("the MCAP file is finished")?;
        w.write_metadata(&mcap::records::Metadata { name: name.to_string(), metadata: values })
            .map_err(|e| format!("cannot write metadata {name}: {e}"))
    }

    /// Ends the file: the last chunk, the index and the summary; the totals written.
    ///
    /// # Errors
    /// A write failed (now or earlier).
    pub fn finish(&self) -> Result<FileTotals, String> {
        let mut inner = self.lock();
        let Some(mut w) = inner.writer.take() else { return Err("the MCAP file was finished before".into()) };
        w.finish().map_err(|e| format!("cannot finish the MCAP file: {e}"))?;
        let buf = w.into_inner();
        let file = buf.into_inner().map_err(|e| format!("cannot flush the MCAP file: {}", e.error()))?;
        file.sync_all().map_err(|e| format!("cannot sync the MCAP file: {e}"))?;
        let bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
        if let Some(e) = inner.error.take() {
            return Err(e);
        }
        Ok(FileTotals { messages: inner.messages, bytes })
    }

    fn known(inner: &mut Inner, channel: &RawChannel) -> Result<u16, FoxgloveError> {
        if let Some(k) = inner.channels.get(&channel.id()) {
            return Ok(k.mcap_id);
        }
        let Inner { writer, schemas, channels, .. } = inner;
        let w = writer.as_mut().ok_or_else(|| fail("the MCAP file is finished"))?;
        let (schema_id, header) = match channel.schema() {
            Some(s) => {
                let key = (s.name.clone(), s.encoding.clone());
                let id = match schemas.get(&key) {
                    Some(&id) => id,
                    None => {
                        let id = w.add_schema(&s.name, &s.encoding, &s.data).map_err(fail)?;
                        schemas.insert(key, id);
                        id
                    }
                };
                (id, header_offsets(&s.name))
            }
            None => (0, None),
        };
        let mcap_id = w
            .add_channel(schema_id, channel.topic(), channel.message_encoding(), channel.metadata())
            .map_err(fail)?;
        channels.insert(channel.id(), Known { mcap_id, header, next_sequence: 0 });
        Ok(mcap_id)
    }
}

impl Sink for McapFile {
    fn id(&self) -> SinkId {
        self.id
    }

    fn log(&self, channel: &RawChannel, msg: &[u8], metadata: &Metadata) -> Result<(), FoxgloveError> {
        let mut inner = self.lock();
        let result = (|| {
            let channel_id = Self::known(&mut inner, channel)?;
            let known = inner.channels.get_mut(&channel.id()).expect("just added");
            let (sequence, publish_time) = match known.header {
                Some((seq, publish)) => (u64_at(msg, seq) as u32, u64_at(msg, publish)),
                None => {
                    known.next_sequence = known.next_sequence.wrapping_add(1);
                    (known.next_sequence, metadata.log_time)
                }
            };
            let header = MessageHeader { channel_id, sequence, log_time: metadata.log_time, publish_time };
            let w = inner.writer.as_mut().ok_or_else(|| fail("the MCAP file is finished"))?;
            w.write_to_known_channel(&header, msg).map_err(fail)?;
            inner.messages += 1;
            Ok(())
        })();
        if let Err(e) = &result {
            inner.error.get_or_insert_with(|| format!("cannot write to the MCAP file: {e}"));
        }
        result
    }
}
