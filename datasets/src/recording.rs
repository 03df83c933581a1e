//! MCAP recordings that open in Foxglove: JSON scalar topics with a
//! `jsonschema`, Foxglove protobuf images, and attachments (interfaces.md §5).
//!
//! Log time is the sample's own timestamp in nanoseconds. The file is written
//! to a temporary and renamed into place by [`Recorder::finish`].

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::MessageHeader;

use crate::error::{DatasetError, Result};
use crate::output::AtomicFile;

/// A JSON topic of the contract: name and JSON schema.
#[derive(Debug, Clone, Copy)]
pub struct JsonTopic {
    /// Topic name.
    pub topic: &'static str,
    /// Schema name shown in Foxglove.
    pub schema_name: &'static str,
    /// The JSON schema text.
    pub schema: &'static str,
}

/// `/pendulum/truth`: {t, theta, omega, x, v}. Synthetic or simulated runs only.
pub const TRUTH: JsonTopic = JsonTopic {
    topic: "/pendulum/truth",
    schema_name: "pendulum.Truth",
    schema: r#"{"type":"object","properties":{"t":{"type":"number","description":"s"},"theta":{"type":"number","description":"rad"},"omega":{"type":"number","description":"rad/s"},"x":{"type":"number","description":"m"},"v":{"type":"number","description":"m/s"}},"required":["t","theta","omega","x","v"]}"#,
};
/// `/pendulum/angle_sensor`: {t, theta}.
pub const ANGLE_SENSOR: JsonTopic = JsonTopic {
    topic: "/pendulum/angle_sensor",
    schema_name: "pendulum.AngleSensor",
    schema: r#"{"type":"object","properties":{"t":{"type":"number","description":"s"},"theta":{"type":"number","description":"rad"}},"required":["t","theta"]}"#,
};
/// `/pendulum/estimate`: {t, theta, omega, x, valid, latency_ms}.
pub const ESTIMATE: JsonTopic = JsonTopic {
    topic: "/pendulum/estimate",
    schema_name: "pendulum.Estimate",
    schema: r#"{"type":"object","properties":{"t":{"type":"number","description":"s"},"theta":{"type":["number","null"],"description":"rad"},"omega":{"type":["number","null"],"description":"rad/s"},"x":{"type":["number","null"],"description":"m"},"valid":{"type":"boolean"},"latency_ms":{"type":["number","null"],"description":"the camera's latency, ms from mid-exposure to arrival (track: per-frame processing time)"},"horizon_ms":{"type":"number","description":"sim and live: ms the observer predicted past its newest reading"}},"required":["t","theta","omega","x","valid","latency_ms"]}"#,
};
/// `/cart/command`: {t, force, gains?}.
pub const COMMAND: JsonTopic = JsonTopic {
    topic: "/cart/command",
    schema_name: "pendulum.Command",
    schema: r#"{"type":"object","properties":{"t":{"type":"number","description":"s"},"force":{"type":"number","description":"N"},"gains":{"type":"object","properties":{"kp":{"type":"number"},"ki":{"type":"number"},"kd":{"type":"number"}}},"stop":{"type":"boolean","description":"the final message of a live run: the cart confirmed the stop"},"reason":{"type":"string","description":"why the motors were stopped"}},"required":["t","force"]}"#,
};
/// `/pendulum/gyro`: {t, omega} from the simulated gyro.
pub const GYRO: JsonTopic = JsonTopic {
    topic: "/pendulum/gyro",
    schema_name: "pendulum.Gyro",
    schema: r#"{"type":"object","properties":{"t":{"type":"number","description":"s"},"omega":{"type":"number","description":"rad/s"}},"required":["t","omega"]}"#,
};
/// `/cart/encoder`: {t, x} from the simulated cart encoder.
pub const ENCODER: JsonTopic = JsonTopic {
    topic: "/cart/encoder",
    schema_name: "pendulum.Encoder",
    schema: r#"{"type":"object","properties":{"t":{"type":"number","description":"s"},"x":{"type":"number","description":"m"}},"required":["t","x"]}"#,
};

/// Seconds to MCAP nanoseconds (negative times clamp to 0).
pub fn seconds_to_ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// An MCAP file being written.
pub struct Recorder {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    file: Option<AtomicFile>,
    channels: HashMap<String, (u16, u32)>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("channels", &self.channels.keys().collect::<Vec<_>>()).finish()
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
        let writer = opts.create(BufWriter::new(handle))?;
        Ok(Self { writer: Some(writer), file: Some(file), channels: HashMap::new() })
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>> {
        self.writer.as_mut().ok_or_else(|| DatasetError::Invalid("recording already finished".into()))
    }

    /// Declares a JSON topic (idempotent).
    pub fn add_json_topic(&mut self, t: &JsonTopic) -> Result<()> {
        if self.channels.contains_key(t.topic) {
            return Ok(());
        }
        let w = self.writer()?;
        let schema = w.add_schema(t.schema_name, "jsonschema", t.schema.as_bytes())?;
        let ch = w.add_channel(schema, t.topic, "json", &BTreeMap::new())?;
        self.channels.insert(t.topic.to_string(), (ch, 0));
        Ok(())
    }

    /// Declares a topic with a foxglove well-known schema (protobuf).
    pub fn add_foxglove_topic<T: foxglove::Encode>(&mut self, topic: &str) -> Result<()> {
        if self.channels.contains_key(topic) {
            return Ok(());
        }
        let schema = T::get_schema().ok_or_else(|| DatasetError::Invalid(format!("no schema for {topic}")))?;
        let encoding = T::get_message_encoding();
        let w = self.writer()?;
        let sid = w.add_schema(&schema.name, &schema.encoding, &schema.data)?;
        let ch = w.add_channel(sid, topic, &encoding, &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), (ch, 0));
        Ok(())
    }

    /// Declares a topic with an arbitrary schema (e.g. ROS 2 `ros2msg` + `cdr`).
    pub fn add_topic(&mut self, topic: &str, schema_name: &str, schema_encoding: &str, schema: &[u8], message_encoding: &str) -> Result<()> {
        if self.channels.contains_key(topic) {
            return Ok(());
        }
        let w = self.writer()?;
        let sid = w.add_schema(schema_name, schema_encoding, schema)?;
        let ch = w.add_channel(sid, topic, message_encoding, &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), (ch, 0));
        Ok(())
    }

    /// Writes raw message bytes on a declared topic at `t_ns`.
    pub fn write_bytes(&mut self, topic: &str, t_ns: u64, data: &[u8]) -> Result<()> {
        let (ch, seq) = {
            let entry = self.channels.get_mut(topic).ok_or_else(|| DatasetError::UnknownTopic(topic.into()))?;
            entry.1 += 1;
            *entry
        };
        let header = MessageHeader { channel_id: ch, sequence: seq, log_time: t_ns, publish_time: t_ns };
        self.writer()?.write_to_known_channel(&header, data)?;
        Ok(())
    }

    /// Writes a JSON message (declaring the topic on first use).
    pub fn write_json(&mut self, topic: &JsonTopic, t_ns: u64, value: &serde_json::Value) -> Result<()> {
        self.add_json_topic(topic)?;
        let bytes = serde_json::to_vec(value)?;
        self.write_bytes(topic.topic, t_ns, &bytes)
    }

    /// Writes a foxglove message (declaring the topic on first use).
    pub fn write_foxglove<T: foxglove::Encode>(&mut self, topic: &str, t_ns: u64, msg: &T) -> Result<()> {
        self.add_foxglove_topic::<T>(topic)?;
        let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(1024));
        msg.encode(&mut buf).map_err(|e| DatasetError::Invalid(format!("encoding {topic}: {e}")))?;
        self.write_bytes(topic, t_ns, &buf)
    }

    /// Adds an attachment (e.g. the rig file).
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<()> {
        let att = mcap::Attachment { log_time: 0, create_time: 0, name: name.into(), media_type: media_type.into(), data: Cow::Borrowed(data) };
        self.writer()?.attach(&att)?;
        Ok(())
    }

    /// Adds a metadata record.
    pub fn metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<()> {
        let md = mcap::records::Metadata { name: name.into(), metadata: entries };
        self.writer()?.write_metadata(&md)?;
        Ok(())
    }

    /// Writes the summary and renames the file into place.
    pub fn finish(mut self) -> Result<()> {
        if let Some(mut w) = self.writer.take() {
            w.finish()?;
            let mut inner = w.into_inner();
            std::io::Write::flush(&mut inner).map_err(|error| DatasetError::Io { path: self.dest(), error })?;
        }
        if let Some(f) = self.file.take() {
            f.commit()?;
        }
        Ok(())
    }

    fn dest(&self) -> std::path::PathBuf {
        self.file.as_ref().map(|f| f.dest().to_path_buf()).unwrap_or_default()
    }
}
