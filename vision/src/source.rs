//! Frame sources: video files (OpenCV/FFmpeg), image sequences, MCAP files
//! (our datasets and ROS 2 bags), live cameras (V4L2 or GStreamer).
//!
//! Each yields grey frames with a timestamp in seconds: the container's (or
//! the message's) when it has one, otherwise `index / fps`.

use std::path::Path;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;

use crate::error::{Result, VisionError};
use crate::image_msg::{self, IMAGE_SCHEMAS};
use crate::mcap_stream::{McapItem, McapStream};

/// A grey frame and its time.
pub struct Frame {
    /// 0-based index in the input.
    pub index: usize,
    /// Timestamp, s.
    pub t_s: f64,
    /// CV_8UC1 image.
    pub gray: Mat,
}

/// Something that yields frames in order.
pub trait FrameSource {
    /// The next frame; None at the end.
    fn next_frame(&mut self) -> Option<Result<Frame>>;
    /// Total frames when known (for progress bars).
    fn len_hint(&self) -> Option<usize> {
        None
    }
}

/// Video files, image-sequence patterns, devices and GStreamer pipelines.
pub struct VideoSource {
    cap: videoio::VideoCapture,
    name: String,
    index: usize,
    fps: f64,
    use_container_time: bool,
    last_t: f64,
    total: Option<usize>,
}

fn source_err(name: &str, reason: impl Into<String>) -> VisionError {
    VisionError::Source { path: name.to_string(), reason: reason.into() }
}

fn check_fps(name: &str, fps: Option<f64>) -> Result<()> {
    match fps {
        Some(f) if !(f > 0.0 && f.is_finite()) => Err(source_err(name, format!("the frame rate must be a positive number, got {f}"))),
        _ => Ok(()),
    }
}

impl VideoSource {
    /// Opens a file or pattern (`frames/%05d.png`). `fps` overrides the
    /// container's rate for index-based timestamps.
    pub fn open_file(path: &str, fps: Option<f64>) -> Result<Self> {
        check_fps(path, fps)?;
        let pattern = path.contains('%');
        if !pattern && !Path::new(path).exists() {
            return Err(source_err(path, "no such file"));
        }
        let api = if pattern { videoio::CAP_IMAGES } else { videoio::CAP_FFMPEG };
        let cap = videoio::VideoCapture::from_file(path, api).map_err(|e| source_err(path, format!("OpenCV cannot open it: {e}")))?;
        if !cap.is_opened()? {
            return Err(source_err(path, if pattern { "OpenCV finds no image matching the pattern" } else { "OpenCV/FFmpeg cannot decode it as a video" }));
        }
        let container_fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        let total = cap.get(videoio::CAP_PROP_FRAME_COUNT).ok().filter(|n| *n > 0.0).map(|n| n as usize);
        let fps = fps.or((container_fps > 0.0 && container_fps.is_finite()).then_some(container_fps)).unwrap_or(60.0);
        Ok(Self { cap, name: path.to_string(), index: 0, fps, use_container_time: !pattern, last_t: f64::NEG_INFINITY, total })
    }

    /// Opens a live camera: a device index (`0`), a path (`/dev/video0`) or
    /// a GStreamer pipeline (anything with `!`). Timestamps are index/fps
    /// unless the backend reports them.
    pub fn open_camera(spec: &str, fps: Option<f64>) -> Result<Self> {
        check_fps(spec, fps)?;
        let cap = if spec.contains('!') {
            videoio::VideoCapture::from_file(spec, videoio::CAP_GSTREAMER)
        } else if let Ok(i) = spec.parse::<i32>() {
            videoio::VideoCapture::new(i, videoio::CAP_V4L2)
        } else {
            videoio::VideoCapture::from_file(spec, videoio::CAP_V4L2)
        }
        .map_err(|e| source_err(spec, format!("OpenCV cannot open the camera: {e}")))?;
        if !cap.is_opened()? {
            // Disposing a GStreamer pipeline that failed to start makes GLib
            // print CRITICAL warnings (the elements are still READY); the
            // process is about to report the error and exit, so let it go.
            std::mem::forget(cap);
            return Err(source_err(spec, "the camera or pipeline cannot be opened"));
        }
        let container_fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        let fps = fps.or((container_fps > 0.0).then_some(container_fps)).unwrap_or(60.0);
        Ok(Self { cap, name: spec.to_string(), index: 0, fps, use_container_time: false, last_t: f64::NEG_INFINITY, total: None })
    }

    /// Frame rate used for index-based timestamps.
    pub fn fps(&self) -> f64 {
        self.fps
    }
}

impl FrameSource for VideoSource {
    fn next_frame(&mut self) -> Option<Result<Frame>> {
        let mut m = Mat::default();
        match self.cap.read(&mut m) {
            Ok(true) if !m.empty() => {}
            Ok(_) => return None,
            Err(e) => return Some(Err(source_err(&self.name, format!("decoding frame {}: {e}", self.index)))),
        }
        let gray = match image_msg::to_gray(&m) {
            Ok(g) => g,
            Err(e) => return Some(Err(e)),
        };
        let index_t = self.index as f64 / self.fps;
        let t = if self.use_container_time {
            let ms = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN);
            // containers without timestamps report 0 or repeat values
            if ms.is_finite() && ms * 1e-3 > self.last_t { ms * 1e-3 } else { index_t }
        } else {
            index_t
        };
        self.last_t = t;
        let f = Frame { index: self.index, t_s: t, gray };
        self.index += 1;
        Some(Ok(f))
    }

    fn len_hint(&self) -> Option<usize> {
        self.total
    }
}

/// Images of one topic of an MCAP file (Foxglove or ROS 2 messages).
pub struct McapSource {
    stream: McapStream,
    topic: Option<String>,
    name: String,
    index: usize,
    total: Option<usize>,
}

impl McapSource {
    /// Opens a file; `topic` picks the image topic (default: the first
    /// channel with an image schema).
    pub fn open(path: &Path, topic: Option<&str>) -> Result<Self> {
        let stream = McapStream::open(path)?;
        let total = Self::count_from_summary(path, topic);
        Ok(Self { stream, topic: topic.map(str::to_string), name: path.display().to_string(), index: 0, total })
    }

    fn count_from_summary(path: &Path, topic: Option<&str>) -> Option<usize> {
        // the summary's statistics give message counts per channel without
        // reading the data; best effort (used only for progress bars)
        // (files above 64 MiB are not read twice: no count, a spinner instead)
        let len = std::fs::metadata(path).ok()?.len();
        if len > 64 << 20 {
            return None;
        }
        let bytes = std::fs::read(path).ok()?;
        let summary = mcap::Summary::read(&bytes).ok()??;
        let stats = summary.stats?;
        let ch = summary.channels.values().find(|c| match topic {
            Some(t) => c.topic == t,
            None => c.schema.as_ref().is_some_and(|s| IMAGE_SCHEMAS.contains(&s.name.as_str())),
        })?;
        stats.channel_message_counts.get(&ch.id).map(|n| *n as usize)
    }
}

impl FrameSource for McapSource {
    fn next_frame(&mut self) -> Option<Result<Frame>> {
        loop {
            match self.stream.next_item()? {
                Err(e) => return Some(Err(e)),
                Ok(McapItem::Message { channel, log_time_ns, data }) => {
                    let wanted = match &self.topic {
                        Some(t) => &channel.topic == t,
                        None => IMAGE_SCHEMAS.contains(&channel.schema_name.as_str()),
                    };
                    if !wanted {
                        continue;
                    }
                    if self.topic.is_none() {
                        self.topic = Some(channel.topic.clone());
                    }
                    let img = match image_msg::decode(&channel.schema_name, &data).and_then(|d| Ok((image_msg::to_gray(&d.mat)?, d.stamp_ns))) {
                        Ok(v) => v,
                        Err(e) => return Some(Err(source_err(&self.name, format!("frame {}: {e}", self.index)))),
                    };
                    // the message's header stamp when it has one, else log time
                    let ns = img.1.filter(|s| *s > 0).unwrap_or(log_time_ns);
                    let f = Frame { index: self.index, t_s: ns as f64 * 1e-9, gray: img.0 };
                    self.index += 1;
                    return Some(Ok(f));
                }
                Ok(_) => continue,
            }
        }
    }

    fn len_hint(&self) -> Option<usize> {
        self.total
    }
}

/// Opens VIDEO as `track` reads it: `.mcap` files through [`McapSource`],
/// everything else through OpenCV.
pub fn open(input: &str, fps: Option<f64>, topic: Option<&str>) -> Result<Box<dyn FrameSource>> {
    if input.to_ascii_lowercase().ends_with(".mcap") {
        if !Path::new(input).exists() {
            return Err(source_err(input, "no such file"));
        }
        return Ok(Box::new(McapSource::open(Path::new(input), topic)?));
    }
    Ok(Box::new(VideoSource::open_file(input, fps)?))
}
