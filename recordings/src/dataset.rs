//! Dataset files: MCAP recordings of rendered frames with ground truth and
//! sensor streams, read back in constant memory. `pendulum-datasets`
//! renders and writes them (its `write::generate`), with the names below.
//!
//! Layout (interfaces.md §5): the rig as attachment `rig.toml`; metadata
//! `pendulum.dataset`; `/camera/image` as `foxglove.RawImage` (mono8) or
//! `foxglove.CompressedImage` (jpeg); `/pendulum/truth` ([`Truth`] with its
//! `frame` and `visible`) at each frame's mid-exposure;
//! `/pendulum/angle_sensor`, `/pendulum/gyro` and `/cart/encoder` at their
//! own rates.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use pendulum_control::plant::State;
use pendulum_vision::rig::Rig;

use crate::error::{RecordingError, Result};
use crate::image_msg;
use crate::mcap_stream::{McapItem, McapStream};
use crate::messages::{decode, AngleSensor, JsonMessage, Truth, IMAGE_TOPIC};

/// Name of the rig attachment.
pub const RIG_ATTACHMENT: &str = "rig.toml";
/// Name of the metadata record.
pub const METADATA_NAME: &str = "pendulum.dataset";
/// The metadata key of the exposure the frames were rendered with, s.
pub const EXPOSURE_KEY: &str = "exposure_s";

/// The exposure a dataset's metadata gives, s; None when it gives none, or
/// one that is not a number in [0, 1] s.
pub fn exposure_s(metadata: &BTreeMap<String, String>) -> Option<f64> {
    metadata.get(EXPOSURE_KEY)?.parse().ok().filter(|e: &f64| (0.0..=1.0).contains(e))
}

/// The metadata key saying how `/pendulum/truth` pairs with the frames.
pub const TRUTH_KEY: &str = "truth";
/// [`TRUTH_KEY`]'s value in `live --mcap` recordings of the simulated rig:
/// each frame's truth is the message with its ordinal in `frame`, at the
/// frame's true mid-exposure; the messages without `frame` are the dense
/// physics stream, for plots.
pub const TRUTH_PER_FRAME: &str = "per_frame";

/// The metadata of a `live --mcap` recording of the simulated rig, whose
/// frames were exposed for `exposure_s`.
pub fn live_metadata(exposure_s: f64) -> BTreeMap<String, String> {
    [("source", "live".to_string()), (TRUTH_KEY, TRUTH_PER_FRAME.to_string()), (EXPOSURE_KEY, exposure_s.to_string())].into_iter().map(|(k, v)| (k.to_string(), v)).collect()
}

/// Ground truth of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    /// 0-based frame index.
    pub frame: usize,
    /// Mid-exposure time, s.
    pub t_s: f64,
    /// State at mid-exposure.
    pub state: State,
    /// Every rod tag's printed area is in the image and uncovered for the whole exposure.
    pub visible: bool,
}

/// A frame read back from a dataset.
pub struct DatasetFrame {
    /// Frame index.
    pub frame: usize,
    /// Image timestamp (log time), s.
    pub t_s: f64,
    /// Decoded grey image.
    pub image: opencv::core::Mat,
    /// Its ground truth.
    pub truth: Option<FrameTruth>,
    /// The newest angle-sensor reading (t, θ) recorded before this frame.
    pub angle_sensor: Option<(f64, f64)>,
}

/// Streams a dataset's frames (constant memory).
pub struct DatasetReader {
    path: PathBuf,
    stream: McapStream,
    /// The rig stored in the file.
    pub rig: Rig,
    /// The metadata record.
    pub metadata: BTreeMap<String, String>,
    pending: Option<(f64, opencv::core::Mat)>,
    next_frame: usize,
    buffered: Vec<McapItem>,
    angle_sensor: Option<(f64, f64)>,
    /// Truth by frame ordinal ([`TRUTH_PER_FRAME`]), with the frames
    /// waiting for theirs.
    per_frame: Option<PerFrame>,
}

/// One message of a dataset's stream, parsed.
enum Parsed {
    Image(f64, opencv::core::Mat),
    Truth(Truth),
    Other,
}

/// Frames and truths of a [`TRUTH_PER_FRAME`] recording, matched by ordinal.
#[derive(Default)]
struct PerFrame {
    frames: std::collections::VecDeque<(f64, opencv::core::Mat)>,
    truths: BTreeMap<usize, FrameTruth>,
}

impl DatasetReader {
    /// Opens a dataset; the rig attachment must come before any frame.
    pub fn open(path: &Path) -> Result<Self> {
        let mut stream = McapStream::open(path)?;
        let mut rig = None;
        let mut metadata = BTreeMap::new();
        let mut buffered = Vec::new();
        let bad = |reason: String| RecordingError::Source { path: path.display().to_string(), reason };
        while rig.is_none() || metadata.is_empty() {
            match stream.next_item() {
                None => break,
                Some(Err(e)) => return Err(e),
                Some(Ok(McapItem::Attachment { name, data, .. })) if name == RIG_ATTACHMENT => {
                    let text = String::from_utf8(data).map_err(|_| bad(format!("the {RIG_ATTACHMENT} attachment is not UTF-8")))?;
                    rig = Some(Rig::from_toml(&text, path)?);
                }
                Some(Ok(McapItem::Metadata { name, entries })) if name == METADATA_NAME => metadata = entries,
                Some(Ok(item)) => {
                    buffered.push(item);
                    if buffered.len() > 16 {
                        break;
                    }
                }
            }
        }
        let rig = rig.ok_or_else(|| bad(format!(
                "no `{RIG_ATTACHMENT}` attachment, so not a dataset: a dataset carries its rig and each frame's ground truth, which recordings of `sim --mcap` and `demo` do not; make one with `pendulum dataset generate --preset clean --seed 1 -o clean.mcap` (or track the recording's frames with `pendulum track REC.mcap --rig RIG.toml`)"
            )))?;
        buffered.reverse();
        let per_frame = (metadata.get(TRUTH_KEY).map(String::as_str) == Some(TRUTH_PER_FRAME)).then(PerFrame::default);
        Ok(Self { path: path.to_path_buf(), stream, rig, metadata, pending: None, next_frame: 0, buffered, angle_sensor: None, per_frame })
    }

    fn item(&mut self) -> Option<Result<McapItem>> {
        if let Some(i) = self.buffered.pop() {
            return Some(Ok(i));
        }
        self.stream.next_item()
    }

    fn emit(&mut self, t_s: f64, image: opencv::core::Mat, truth: Option<FrameTruth>) -> DatasetFrame {
        self.next_frame += 1;
        DatasetFrame { frame: self.next_frame - 1, t_s, image, truth, angle_sensor: self.angle_sensor }
    }

    /// A message of the frames' stream: an image decoded to grey, a truth,
    /// or neither (an angle-sensor reading is kept as the newest).
    fn parse(&mut self, channel: &str, schema: &str, log_time_ns: u64, data: &[u8]) -> Result<Parsed> {
        if channel == IMAGE_TOPIC {
            let img = image_msg::decode(schema, data)
                .and_then(|d| Ok(image_msg::to_gray(&d.mat)?))
                .map_err(|e| RecordingError::Frame { file: self.path.display().to_string(), index: self.next_frame, error: Box::new(e) })?;
            return Ok(Parsed::Image(log_time_ns as f64 * 1e-9, img));
        }
        if channel == AngleSensor::TOPIC.topic {
            if let Ok(a) = decode::<AngleSensor>(&self.path, log_time_ns, data) {
                self.angle_sensor = Some((a.t, a.theta));
            }
        } else if channel == Truth::TOPIC.topic {
            return Ok(Parsed::Truth(decode::<Truth>(&self.path, log_time_ns, data)?));
        }
        Ok(Parsed::Other)
    }

    fn truth_of(v: &Truth, frame: usize) -> FrameTruth {
        FrameTruth { frame, t_s: v.t, state: State { x_m: v.x, v_m_s: v.v, theta_rad: v.theta, omega_rad_s: v.omega }, visible: v.visible.unwrap_or(true) }
    }

    /// The next frame of a [`TRUTH_PER_FRAME`] recording, with the truth
    /// whose `frame` is its ordinal (None when the recording has none for it).
    fn next_per_frame(&mut self) -> Option<Result<DatasetFrame>> {
        loop {
            let pf = self.per_frame.as_mut()?;
            let k = self.next_frame;
            // a frame is ready once its truth is in, or once a later frame or
            // truth shows that its own will not come
            if !pf.frames.is_empty() && (pf.truths.contains_key(&k) || pf.frames.len() > 1 || pf.truths.range(k + 1..).next().is_some()) {
                let (t_s, image) = pf.frames.pop_front()?;
                let truth = pf.truths.remove(&k);
                pf.truths.retain(|&j, _| j > k);
                return Some(Ok(self.emit(t_s, image, truth)));
            }
            match self.item() {
                None => {
                    let pf = self.per_frame.as_mut()?;
                    let (t_s, image) = pf.frames.pop_front()?;
                    let truth = pf.truths.remove(&self.next_frame);
                    return Some(Ok(self.emit(t_s, image, truth)));
                }
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(McapItem::Message { channel, log_time_ns, data })) => match self.parse(&channel.topic, &channel.schema_name, log_time_ns, &data) {
                    Err(e) => return Some(Err(e)),
                    Ok(Parsed::Image(t_s, img)) => self.per_frame.as_mut()?.frames.push_back((t_s, img)),
                    // the dense physics stream carries no ordinal
                    Ok(Parsed::Truth(v)) => {
                        if let Some(f) = v.frame {
                            self.per_frame.as_mut()?.truths.insert(f as usize, Self::truth_of(&v, f as usize));
                        }
                    }
                    Ok(Parsed::Other) => {}
                },
                Some(Ok(_)) => {}
            }
        }
    }

    /// The next frame with its truth; None at the end.
    pub fn next_frame(&mut self) -> Option<Result<DatasetFrame>> {
        if self.per_frame.is_some() {
            return self.next_per_frame();
        }
        loop {
            match self.item() {
                None => return self.pending.take().map(|(t_s, image)| Ok(self.emit(t_s, image, None))),
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(McapItem::Message { channel, log_time_ns, data })) => match self.parse(&channel.topic, &channel.schema_name, log_time_ns, &data) {
                    Err(e) => return Some(Err(e)),
                    Ok(Parsed::Image(t_s, img)) => {
                        if let Some((t_s, image)) = self.pending.replace((t_s, img)) {
                            return Some(Ok(self.emit(t_s, image, None)));
                        }
                    }
                    Ok(Parsed::Truth(v)) => {
                        let truth = Self::truth_of(&v, v.frame.map_or(self.next_frame, |f| f as usize));
                        if let Some((t_s, image)) = self.pending.take() {
                            return Some(Ok(self.emit(t_s, image, Some(truth))));
                        }
                    }
                    Ok(Parsed::Other) => {}
                },
                Some(Ok(_)) => {}
            }
        }
    }
}
