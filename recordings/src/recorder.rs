//! MCAP recordings that open in Foxglove: JSON scalar topics with a
//! `jsonschema` ([`crate::messages`]), Foxglove protobuf images, and
//! attachments (interfaces.md §5).
//!
//! Log time is the sample's own timestamp in nanoseconds. The file is written
//! to a temporary and renamed into place by [`Recorder::finish`].

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;
use pendulum_outputs::AtomicFile;

use crate::error::{RecordingError, Result};
use crate::messages::{JsonMessage, JsonTopic, IMAGE_TOPIC};

/// An MCAP file being written.
pub struct Recorder {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    file: Option<AtomicFile>,
    dest: PathBuf,
    channels: HashMap<String, (u16, u32)>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("dest", &self.dest).field("channels", &self.channels.keys().collect::<Vec<_>>()).finish()
    }
}

impl Recorder {
    /// Starts a recording at `path` (written under a temporary name until
    /// [`Self::finish`]). Chunks are LZ4-compressed.
    pub fn create(path: &Path) -> Result<Self> {
        let file = AtomicFile::create(path)?;
        let handle = file.reopen()?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("")
            .library(concat!("pendulum ", env!("CARGO_PKG_VERSION")));
        let writer = opts.create(BufWriter::new(handle)).map_err(|error| RecordingError::McapWrite { path: path.to_path_buf(), error })?;
        Ok(Self { writer: Some(writer), file: Some(file), dest: path.to_path_buf(), channels: HashMap::new() })
    }

    /// Runs `f` on the writer, naming the file in its error.
    fn with_writer<T>(&mut self, f: impl FnOnce(&mut mcap::Writer<BufWriter<File>>) -> mcap::McapResult<T>) -> Result<T> {
        let w = self.writer.as_mut().ok_or(RecordingError::Finished)?;
        f(w).map_err(|error| RecordingError::McapWrite { path: self.dest.clone(), error })
    }

    /// Declares a topic with any schema (idempotent): a JSON schema, a
    /// Foxglove protobuf schema, or ROS 2's `ros2msg` with `cdr` messages.
    pub fn add_topic(&mut self, topic: &str, schema_name: &str, schema_encoding: &str, schema: &[u8], message_encoding: &str) -> Result<()> {
        if self.channels.contains_key(topic) {
            return Ok(());
        }
        let ch = self.with_writer(|w| {
            let sid = w.add_schema(schema_name, schema_encoding, schema)?;
            w.add_channel(sid, topic, message_encoding, &BTreeMap::new())
        })?;
        self.channels.insert(topic.to_string(), (ch, 0));
        Ok(())
    }

    /// Declares a JSON topic (idempotent).
    pub fn add_json_topic(&mut self, t: &JsonTopic) -> Result<()> {
        self.add_topic(t.topic, t.schema_name, "jsonschema", t.schema().as_bytes(), "json")
    }

    /// Declares a topic with a foxglove well-known schema (protobuf).
    pub fn add_foxglove_topic<T: foxglove::Encode>(&mut self, topic: &str) -> Result<()> {
        if self.channels.contains_key(topic) {
            return Ok(());
        }
        let schema = T::get_schema().ok_or_else(|| RecordingError::Image(format!("{topic}: the message type has no schema")))?;
        self.add_topic(topic, &schema.name, &schema.encoding, &schema.data, &T::get_message_encoding())
    }

    /// Writes raw message bytes on a declared topic at `t_ns`.
    pub fn write_bytes(&mut self, topic: &str, t_ns: u64, data: &[u8]) -> Result<()> {
        let (ch, seq) = {
            let entry = self.channels.get_mut(topic).ok_or_else(|| RecordingError::UnknownTopic(topic.into()))?;
            entry.1 += 1;
            *entry
        };
        let header = MessageHeader { channel_id: ch, sequence: seq, log_time: t_ns, publish_time: t_ns };
        self.with_writer(|w| w.write_to_known_channel(&header, data))
    }

    /// Writes a message of a JSON topic at its own time `t` (declaring the
    /// topic on first use).
    pub fn write<M: JsonMessage>(&mut self, t_ns: u64, msg: &M) -> Result<()> {
        self.add_json_topic(&M::TOPIC)?;
        let bytes = serde_json::to_vec(msg).map_err(|e| RecordingError::Encode { topic: M::TOPIC.topic.into(), error: Box::new(e) })?;
        self.write_bytes(M::TOPIC.topic, t_ns, &bytes)
    }

    /// Writes a foxglove message (declaring the topic on first use).
    pub fn write_foxglove<T>(&mut self, topic: &str, t_ns: u64, msg: &T) -> Result<()>
    where
        T: foxglove::Encode,
        T::Error: Send + Sync + 'static,
    {
        self.add_foxglove_topic::<T>(topic)?;
        let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(1024));
        msg.encode(&mut buf).map_err(|e| RecordingError::Encode { topic: topic.into(), error: Box::new(e) })?;
        self.write_bytes(topic, t_ns, &buf)
    }

    /// Writes a JPEG on [`IMAGE_TOPIC`], stamped `t_ns` in its header and
    /// its log time alike.
    pub fn write_jpeg(&mut self, t_ns: u64, jpeg: Vec<u8>) -> Result<()> {
        self.write_foxglove(IMAGE_TOPIC, t_ns, &crate::image_msg::jpeg_message(t_ns, jpeg))
    }

    /// Adds an attachment (e.g. the rig file).
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<()> {
        let att = mcap::Attachment { log_time: 0, create_time: 0, name: name.into(), media_type: media_type.into(), data: Cow::Borrowed(data) };
        self.with_writer(|w| w.attach(&att))
    }

    /// Adds a metadata record.
    pub fn metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<()> {
        let md = mcap::records::Metadata { name: name.into(), metadata: entries };
        self.with_writer(|w| w.write_metadata(&md))
    }

    /// Writes the summary and renames the file into place.
    pub fn finish(mut self) -> Result<()> {
        if self.writer.is_some() {
            self.with_writer(|w| w.finish())?;
        }
        if let Some(w) = self.writer.take() {
            let mut inner = w.into_inner();
            std::io::Write::flush(&mut inner).map_err(|error| RecordingError::Io { path: self.dest.clone(), error })?;
        }
        if let Some(f) = self.file.take() {
            f.commit()?;
        }
        Ok(())
    }
}
