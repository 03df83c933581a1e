//! Frames from recordings: [`McapSource`], vision's [`FrameSource`] over the
//! images of one topic of an MCAP file (our datasets, Foxglove or ROS 2), of
//! a rosbag2 sqlite3 `.db3` file, or of a whole rosbag2 folder read file by
//! file in its metadata's order; and [`open`], which picks the source for
//! any input `track` takes.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::path::Path;

use pendulum_vision::source::{Frame, FrameSource, VideoSource};
use std::sync::Arc;

use crate::db3::Db3Stream;
use crate::error::{RecordingError, Result};
use crate::image_msg::{self, IMAGE_SCHEMAS};
use crate::mcap_stream::{ChannelInfo, McapItem, McapStream};
use crate::rosbag::{self, BagPlan, StorageFile, StorageKind};

/// One open storage file.
enum Storage {
    Mcap(McapStream),
    /// A sqlite3 file, and the decompressed copy it reads when the bag's
    /// files are zstd-compressed whole (removed on drop).
    Db3(Db3Stream, #[allow(dead_code)] Option<tempfile::NamedTempFile>),
}

/// The images of one topic of a recording (an MCAP file, or a rosbag2 bag
/// with MCAP or sqlite3 storage), in order, across its storage files.
pub struct McapSource {
    name: String,
    files: VecDeque<StorageFile>,
    current: Option<(String, Storage)>,
    /// The image topic: the one asked for, or the first image topic met.
    topic: Option<String>,
    asked_topic: bool,
    index: usize,
    total: Option<usize>,
    /// Topics met (name → type), for the message when none holds images.
    seen: BTreeMap<String, String>,
    finished: bool,
}

/// The first bytes of a zstd frame.
const ZSTD_MAGIC: [u8; 4] = [0x28, 0xB5, 0x2F, 0xFD];

fn source_err(name: &str, reason: impl Into<String>) -> RecordingError {
    RecordingError::Source { path: name.to_string(), reason: reason.into() }
}

fn is_image(c: &ChannelInfo) -> bool {
    IMAGE_SCHEMAS.contains(&c.schema_name.as_str())
}

impl McapSource {
    /// Opens a recording; `topic` picks the image topic (default: the first
    /// topic with an image type). The first storage file is opened here, so
    /// a file that is not what it claims fails before any frame.
    pub fn open(plan: BagPlan, topic: Option<&str>) -> Result<Self> {
        let total = plan_count(&plan, topic);
        let mut s = Self {
            name: plan.name,
            files: plan.files.into(),
            current: None,
            topic: topic.map(str::to_string),
            asked_topic: topic.is_some(),
            index: 0,
            total,
            seen: BTreeMap::new(),
            finished: false,
        };
        s.open_next()?;
        if s.total.is_none() {
            s.total = match &s.current {
                Some((_, Storage::Db3(db, _))) if s.files.is_empty() => db.queued(),
                _ => None,
            };
        }
        Ok(s)
    }

    /// Opens the next storage file; false when there is none.
    fn open_next(&mut self) -> Result<bool> {
        let Some(file) = self.files.pop_front() else { return Ok(false) };
        let name = file.path.display().to_string();
        let storage = match file.kind {
            StorageKind::Mcap if file.file_zstd => {
                let f = File::open(&file.path).map_err(|error| RecordingError::Io { path: file.path.clone(), error })?;
                let z = zstd::Decoder::new(f).map_err(|error| RecordingError::Zstd { what: name.clone(), error })?;
                Storage::Mcap(McapStream::from_reader(&file.path, Box::new(z), None))
            }
            StorageKind::Mcap => Storage::Mcap(McapStream::open(&file.path)?),
            StorageKind::Sqlite3 => {
                let (mut db, tmp) = if file.file_zstd {
                    let tmp = decompress_to_temp(&file.path)?;
                    (Db3Stream::open_as(tmp.path(), &file.path)?, Some(tmp))
                } else {
                    (Db3Stream::open(&file.path)?, None)
                };
                for t in db.topics() {
                    self.seen.insert(t.topic.clone(), t.schema_name.clone());
                }
                if self.topic.is_none() {
                    self.topic = db.topics().iter().find(|t| is_image(t)).map(|t| t.topic.clone());
                }
                if let Some(t) = &self.topic {
                    db.select(t)?;
                }
                Storage::Db3(db, tmp)
            }
        };
        self.current = Some((name, storage));
        Ok(true)
    }

    /// The next message of the current file, or None at its end.
    fn next_message(&mut self) -> Option<Result<(Arc<ChannelInfo>, u64, Vec<u8>)>> {
        let (_, storage) = self.current.as_mut()?;
        match storage {
            Storage::Db3(db, _) => db.next_message(),
            Storage::Mcap(stream) => loop {
                match stream.next_item()? {
                    Err(e) => return Some(Err(e)),
                    Ok(McapItem::Message { channel, log_time_ns, data }) => {
                        if !self.seen.contains_key(&channel.topic) {
                            self.seen.insert(channel.topic.clone(), channel.schema_name.clone());
                        }
                        let wanted = match &self.topic {
                            Some(t) => &channel.topic == t,
                            None => is_image(&channel),
                        };
                        if wanted {
                            self.topic.get_or_insert_with(|| channel.topic.clone());
                            return Some(Ok((channel, log_time_ns, data)));
                        }
                    }
                    Ok(_) => {}
                }
            },
        }
    }

    /// Decodes one image message into a grey frame.
    fn frame(&self, file: &str, channel: &ChannelInfo, log_time_ns: u64, data: Vec<u8>) -> Result<Frame> {
        let fail = |error: RecordingError| RecordingError::Frame { file: file.to_string(), index: self.index, error: Box::new(error) };
        if channel.schema_name.starts_with("sensor_msgs/") && channel.message_encoding != "cdr" {
            return Err(fail(RecordingError::Image(format!("topic {} is serialized as `{}`; only cdr is read", channel.topic, channel.message_encoding))));
        }
        // rosbag2's per-message compression, told by the zstd frame magic (a
        // CDR payload starts with its 0x00 encapsulation byte), so a .db3 or
        // .mcap read without its metadata.yaml is decoded as well
        let data = if data.starts_with(&ZSTD_MAGIC) {
            zstd::stream::decode_all(&data[..]).map_err(|error| fail(RecordingError::Zstd { what: format!("its {} message", channel.topic), error }))?
        } else {
            data
        };
        let decoded = image_msg::decode(&channel.schema_name, &data).map_err(fail)?;
        let gray = image_msg::to_gray(&decoded.mat).map_err(|e| fail(e.into()))?;
        // the message's header stamp when it has one, else the log time
        let ns = decoded.stamp_ns.filter(|s| *s > 0).unwrap_or(log_time_ns);
        Ok(Frame { index: self.index, t_s: ns as f64 * 1e-9, gray })
    }

    fn no_image_error(&self) -> RecordingError {
        let topics = if self.seen.is_empty() { "it has no messages".to_string() } else { format!("it has {}", self.seen.iter().map(|(t, ty)| format!("{t} ({ty})")).collect::<Vec<_>>().join(", ")) };
        match (&self.topic, self.asked_topic) {
            (Some(t), true) => source_err(&self.name, format!("no image on topic `{t}`; {topics}")),
            _ => source_err(&self.name, format!("no image topic ({}); {topics}", IMAGE_SCHEMAS.join(", "))),
        }
    }
}

/// The frame count metadata.yaml promises for the topic that will be read.
fn plan_count(plan: &BagPlan, topic: Option<&str>) -> Option<usize> {
    if let [only] = plan.files.as_slice() {
        if only.kind == StorageKind::Mcap && !only.file_zstd && plan.topic_counts.is_empty() {
            return mcap_count_from_summary(&only.path, topic);
        }
    }
    let t = plan.topic_counts.iter().find(|t| match topic {
        Some(name) => t.topic == name,
        None => IMAGE_SCHEMAS.contains(&t.type_name.as_str()),
    })?;
    Some(t.count as usize)
}

/// Message count of the image channel from an MCAP summary, read by
/// seeking to the footer (the data is not read); for progress bars only.
fn mcap_count_from_summary(path: &Path, topic: Option<&str>) -> Option<usize> {
    let summary = crate::mcap_stream::read_summary(path).ok()??;
    let stats = summary.stats?;
    // without --topic the reader takes the first image channel met; writers
    // number channels in the order they first write to them
    let ch = summary
        .channels
        .values()
        .filter(|c| match topic {
            Some(t) => c.topic == t,
            None => c.schema.as_ref().is_some_and(|s| IMAGE_SCHEMAS.contains(&s.name.as_str())),
        })
        .min_by_key(|c| c.id)?;
    stats.channel_message_counts.get(&ch.id).map(|n| *n as usize)
}

fn decompress_to_temp(path: &Path) -> Result<tempfile::NamedTempFile> {
    let name = path.display().to_string();
    let fail = |error: std::io::Error| RecordingError::Zstd { what: name.clone(), error };
    let f = File::open(path).map_err(|error| RecordingError::Io { path: path.to_path_buf(), error })?;
    let mut tmp = tempfile::Builder::new().prefix(".pendulum-db3-").suffix(".db3").tempfile().map_err(fail)?;
    let mut z = zstd::Decoder::new(f).map_err(fail)?;
    std::io::copy(&mut z, tmp.as_file_mut()).map_err(fail)?;
    Ok(tmp)
}

impl FrameSource for McapSource {
    fn next_frame(&mut self) -> Option<pendulum_vision::Result<Frame>> {
        self.next_image().map(|r| r.map_err(|e| pendulum_vision::VisionError::External(Box::new(e))))
    }

    fn len_hint(&self) -> Option<usize> {
        self.total
    }
}

impl McapSource {
    /// The next frame with this crate's error; None at the end.
    pub fn next_image(&mut self) -> Option<Result<Frame>> {
        if self.finished {
            return None;
        }
        loop {
            match self.next_message() {
                Some(Ok((channel, log_time_ns, data))) => {
                    let file = self.current.as_ref().map(|c| c.0.clone()).unwrap_or_default();
                    let f = self.frame(&file, &channel, log_time_ns, data);
                    if f.is_ok() {
                        self.index += 1;
                    }
                    return Some(f);
                }
                Some(Err(e)) => {
                    self.finished = true;
                    return Some(Err(e));
                }
                None => {
                    self.current = None;
                    match self.open_next() {
                        Ok(true) => continue,
                        Ok(false) => {
                            self.finished = true;
                            return (self.index == 0).then(|| Err(self.no_image_error()));
                        }
                        Err(e) => {
                            self.finished = true;
                            return Some(Err(e));
                        }
                    }
                }
            }
        }
    }
}

/// Opens VIDEO as `track` reads it: a rosbag2 folder (or its
/// `metadata.yaml`), a storage file (`.mcap`, `.db3`, or a file that starts
/// like one) through [`McapSource`]; image patterns and everything else
/// through OpenCV ([`VideoSource`]).
pub fn open(input: &str, fps: Option<f64>, topic: Option<&str>) -> Result<Box<dyn FrameSource>> {
    let path = Path::new(input);
    if !input.contains('%') {
        if path.is_dir() {
            return Ok(Box::new(McapSource::open(BagPlan::from_dir(path)?, topic)?));
        }
        if path.file_name().is_some_and(|n| n == rosbag::METADATA_FILE) {
            let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            return Ok(Box::new(McapSource::open(BagPlan::from_dir(dir)?, topic)?));
        }
        if !path.exists() {
            return Err(source_err(input, "no such file"));
        }
        if let Some(plan) = BagPlan::from_file(path)? {
            return Ok(Box::new(McapSource::open(plan, topic)?));
        }
    }
    Ok(Box::new(VideoSource::open_file(input, fps)?))
}
