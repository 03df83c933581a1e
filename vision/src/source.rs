//! Frame sources: video files (OpenCV/FFmpeg), image sequences, live
//! cameras (V4L2 or GStreamer); recordings (MCAP files, rosbag2 folders and
//! their `.db3` files) come through [`crate::bag_source`].
//!
//! Each yields grey frames with a timestamp in seconds: the container's (or
//! the message's) when it has one, otherwise `index / fps`.

use std::path::Path;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;

use crate::bag_source::BagSource;
use crate::error::{Result, VisionError};
use crate::image_msg;
use crate::rosbag::{self, BagPlan};

/// Runs `f` with the process's stderr (file descriptor 2, where GLib and
/// OpenCV write) sent to a temporary file, and returns what was written
/// meanwhile. Anything another thread prints in that window goes there too:
/// call it only around short, single-threaded set-up steps. Falls back to
/// running `f` as is when the redirection cannot be made.
fn with_stderr_captured<T>(f: impl FnOnce() -> T) -> (T, String) {
    use std::io::{Read, Seek};
    use std::os::fd::AsRawFd;
    let Ok(mut file) = tempfile::tempfile() else { return (f(), String::new()) };
    // SAFETY: dup/dup2/close on descriptors we own or on fd 2, which is
    // restored before returning.
    let saved = unsafe { libc::dup(2) };
    if saved < 0 || unsafe { libc::dup2(file.as_raw_fd(), 2) } < 0 {
        if saved >= 0 {
            unsafe { libc::close(saved) };
        }
        return (f(), String::new());
    }
    let out = f();
    unsafe {
        libc::dup2(saved, 2);
        libc::close(saved);
    }
    let mut text = String::new();
    let _ = file.rewind().and_then(|_| file.read_to_string(&mut text));
    (out, text)
}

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
            // A pipeline that fails to start makes GStreamer print
            // multi-line CRITICAL warnings while OpenCV gives up on it; our
            // error says in one line what failed, so keep them off the
            // terminal (and pass on anything printed by a pipeline that works).
            let (cap, printed) = with_stderr_captured(|| videoio::VideoCapture::from_file(spec, videoio::CAP_GSTREAMER));
            if cap.as_ref().is_ok_and(|c| c.is_opened().unwrap_or(false)) {
                eprint!("{printed}");
            }
            cap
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

/// Opens VIDEO as `track` reads it: a rosbag2 folder (or its
/// `metadata.yaml`), a storage file (`.mcap`, `.db3`, or a file that starts
/// like one) through [`BagSource`]; image patterns and everything else
/// through OpenCV.
pub fn open(input: &str, fps: Option<f64>, topic: Option<&str>) -> Result<Box<dyn FrameSource>> {
    let path = Path::new(input);
    if !input.contains('%') {
        if path.is_dir() {
            return Ok(Box::new(BagSource::open(BagPlan::from_dir(path)?, topic)?));
        }
        if path.file_name().is_some_and(|n| n == rosbag::METADATA_FILE) {
            let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            return Ok(Box::new(BagSource::open(BagPlan::from_dir(dir)?, topic)?));
        }
        if !path.exists() {
            return Err(source_err(input, "no such file"));
        }
        if let Some(plan) = BagPlan::from_file(path)? {
            return Ok(Box::new(BagSource::open(plan, topic)?));
        }
    }
    Ok(Box::new(VideoSource::open_file(input, fps)?))
}
