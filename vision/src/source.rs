//! Frame sources: video files (OpenCV/FFmpeg; H.264 and HEVC through
//! GStreamer straight to grey, see the `gst_file` module), image sequences, live
//! cameras (V4L2 or GStreamer); recordings (MCAP files, rosbag2 folders and
//! their `.db3` files) come through the `pendulum-recordings` crate, whose
//! `open` picks the source for any input.
//!
//! Each yields grey frames with a timestamp in seconds: the container's (or
//! the message's) when it has one, otherwise `index / fps`. Video files'
//! stamps go through [`crate::timebase::Timebase`]: a constant-rate stream
//! under coarse (millisecond) stamps gets the fitted line's times, 30 frames
//! of look-ahead later. Image sequences have no stamps: `index / fps`, 60 fps
//! unless told.

use std::path::Path;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;

use crate::error::{Result, VisionError};
use crate::gray::to_gray;
use crate::gst_file::GstGrey;
use crate::timebase::{Timebase, DEFAULT_LOOKAHEAD};

/// GStreamer's CRITICAL and WARNING log messages (GLib domain
/// "GStreamer") dropped while a handler from [`quiet_gstreamer`] is
/// installed.
extern "C" fn drop_glib_message(_domain: *const std::ffi::c_char, _level: std::ffi::c_int, _message: *const std::ffi::c_char, _data: *mut std::ffi::c_void) {}

/// GLib's G_LOG_LEVEL_CRITICAL | G_LOG_LEVEL_WARNING.
const GLIB_CRITICAL_AND_WARNING: std::ffi::c_int = 8 | 16;

/// Drops GStreamer's CRITICAL and WARNING messages until
/// [`loud_gstreamer`] is called with the returned handler id. A pipeline
/// that fails to start makes GStreamer print multi-line CRITICAL warnings
/// about its own clean-up, while OpenCV opens it and again from its
/// streaming threads afterwards; our error already says in one line what
/// failed. GLib is found at run time (it is loaded with OpenCV's GStreamer
/// backend); None when it is not there, and then nothing changes.
fn quiet_gstreamer() -> Option<std::ffi::c_uint> {
    type Handler = extern "C" fn(*const std::ffi::c_char, std::ffi::c_int, *const std::ffi::c_char, *mut std::ffi::c_void);
    type SetHandler = unsafe extern "C" fn(*const std::ffi::c_char, std::ffi::c_int, Handler, *mut std::ffi::c_void) -> std::ffi::c_uint;
    // SAFETY: g_log_set_handler has this signature in every GLib 2.x; the
    // handler is a function that lives as long as the process.
    unsafe {
        let sym = libc::dlsym(libc::RTLD_DEFAULT, c"g_log_set_handler".as_ptr());
        if sym.is_null() {
            return None;
        }
        let set: SetHandler = std::mem::transmute::<*mut std::ffi::c_void, SetHandler>(sym);
        Some(set(c"GStreamer".as_ptr(), GLIB_CRITICAL_AND_WARNING, drop_glib_message, std::ptr::null_mut()))
    }
}

/// Removes a handler of [`quiet_gstreamer`]: GStreamer's messages print again.
fn loud_gstreamer(id: std::ffi::c_uint) {
    type RemoveHandler = unsafe extern "C" fn(*const std::ffi::c_char, std::ffi::c_uint);
    // SAFETY: g_log_remove_handler's signature in every GLib 2.x; `id` came
    // from g_log_set_handler for the same domain.
    unsafe {
        let sym = libc::dlsym(libc::RTLD_DEFAULT, c"g_log_remove_handler".as_ptr());
        if !sym.is_null() {
            let remove: RemoveHandler = std::mem::transmute::<*mut std::ffi::c_void, RemoveHandler>(sym);
            remove(c"GStreamer".as_ptr(), id);
        }
    }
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
    /// Warnings about the input raised since the last call (timestamps
    /// that repeat or go backwards, a rate that stops being constant).
    fn take_warnings(&mut self) -> Vec<String> {
        Vec::new()
    }
    /// Whether the times mark the start of each exposure, as a video file's
    /// stamps and `index / fps` do (a message's header stamp is taken as
    /// given): the caller then adds half the exposure.
    fn stamps_at_exposure_start(&self) -> bool {
        false
    }
    /// True when the last frame's `t_s` is a live camera's capture stamp on
    /// the camera's own clock (a V4L2 buffer timestamp; not a GStreamer
    /// pipeline's, see [`VideoSource`]), rather than index / fps. A live loop then uses the stamps to
    /// remove the delivery jitter.
    fn capture_stamped(&self) -> bool {
        false
    }
}

/// Video files, image-sequence patterns, devices and GStreamer pipelines.
pub struct VideoSource {
    cap: Decoder,
    name: String,
    index: usize,
    fps: f64,
    /// Container stamps through the time base; None: `index / fps`.
    timebase: Option<Timebase<(usize, Mat)>>,
    ended: bool,
    /// A file or image sequence (not a live camera).
    file: bool,
    /// A live camera's last frame carried the backend's capture stamp.
    stamped: bool,
    /// The backend's `CAP_PROP_POS_MSEC` is a capture stamp (V4L2's buffer
    /// time). Not for GStreamer: OpenCV 4.6 answers it with the sink's
    /// position query, the pipeline clock when the frame is read (measured
    /// on a 60 fps `multifilesrc … appsink sync=true` pipeline: arrival
    /// + 2.2 ms, wandering by 2 ms), so it carries the delivery jitter a
    /// capture stamp is there to remove; and on a file pipeline it runs a
    /// frame ahead and repeats.
    capture_stamps: bool,
    /// A live camera: the last capture stamp taken, s. A file: the largest
    /// stamp seen so far (a 0 after it is a drained frame).
    last_stamp_s: f64,
    total: Option<usize>,
    /// An image sequence: its pattern, for each frame's file.
    sequence: Option<Sequence>,
    /// An MJPG file read as its raw JPEG packets, each decoded straight to
    /// grey (see [`open_raw_jpeg`]).
    raw_jpeg: bool,
    /// Why an H.264 or HEVC file is not decoded by GStreamer (see
    /// [`VideoSource::decodes_luma_by_gstreamer`]).
    gst_fallback: Option<String>,
    /// The fallback was reported (once, with the first warnings taken).
    fallback_told: bool,
}

/// What decodes the frames.
enum Decoder {
    /// OpenCV's capture: FFmpeg (BGR, or an MJPG's raw packets), image
    /// sequences, V4L2 or a GStreamer pipeline.
    Cv(videoio::VideoCapture),
    /// GStreamer's own API: an H.264 or HEVC file straight to its luma plane.
    Gst(Box<GstGrey>),
}

/// Whether OpenCV's FFmpeg backend reports the stream as H.264 (`avc1` in
/// MP4, `H264` in Matroska, and the codec's other tags) or HEVC (`hvc1`,
/// `hev1`, `HEVC`…): the codecs decoded straight to their luma.
fn is_luma_codec(cap: &videoio::VideoCapture) -> bool {
    let fourcc = cap.get(videoio::CAP_PROP_FOURCC).unwrap_or(0.0) as u32;
    let tag: String = fourcc.to_le_bytes().iter().map(|b| b.to_ascii_lowercase() as char).collect();
    matches!(tag.as_str(), "avc1" | "avc3" | "h264" | "x264" | "davc" | "hvc1" | "hev1" | "hevc" | "h265" | "x265")
}

/// Opens an MJPG video so that each read gives the frame's JPEG packet
/// (FFmpeg backend, `CAP_PROP_FORMAT` = −1, OpenCV ≥ 4.5), when the first
/// packet decodes on its own: `imdecode(IMREAD_GRAYSCALE)` then gives the
/// Y plane (libjpeg skips the chroma's IDCT, upsampling and the colour
/// conversion), where FFmpeg's own path decodes all three planes, converts
/// them to BGR and `cvtColor` takes grey back. None for other codecs, or an
/// MJPG whose packets lack their Huffman tables (webcam AVIs often do: FFmpeg
/// supplies the standard ones, libjpeg does not): then the normal path.
/// Raw packets come without stamps (OpenCV reports 0 for each), so only AVI
/// files take it, their frame k at k / fps as the container defines them.
fn open_raw_jpeg(path: &str) -> Option<videoio::VideoCapture> {
    let mjpg = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').ok()?;
    let probe = |cap: &mut videoio::VideoCapture| -> Option<bool> {
        if !cap.is_opened().ok()? || cap.get(videoio::CAP_PROP_FOURCC).ok()? as i32 != mjpg || !cap.set(videoio::CAP_PROP_FORMAT, -1.0).ok()? {
            return Some(false);
        }
        let mut packet = Mat::default();
        if !cap.read(&mut packet).ok()? || packet.empty() || packet.rows() != 1 {
            return Some(false);
        }
        let grey = opencv::imgcodecs::imdecode(&packet, opencv::imgcodecs::IMREAD_GRAYSCALE).ok()?;
        let (w, h) = (cap.get(videoio::CAP_PROP_FRAME_WIDTH).ok()?, cap.get(videoio::CAP_PROP_FRAME_HEIGHT).ok()?);
        Some(grey.cols() as f64 == w && grey.rows() as f64 == h && grey.typ() == opencv::core::CV_8UC1)
    };
    let mut cap = videoio::VideoCapture::from_file(path, videoio::CAP_FFMPEG).ok()?;
    if !probe(&mut cap)? {
        return None;
    }
    // from the start again, in raw mode
    let mut cap = videoio::VideoCapture::from_file(path, videoio::CAP_FFMPEG).ok()?;
    cap.set(videoio::CAP_PROP_FORMAT, -1.0).ok()?.then_some(cap)
}

/// Frame rate of inputs that have none (image sequences), unless `--fps` says.
pub const DEFAULT_FPS: f64 = 60.0;

/// An image sequence's files: `printf`'s `%d` or `%0Nd` in the pattern, from
/// the first number that exists (0 to 1000, as OpenCV's sequence reader looks).
struct Sequence {
    prefix: String,
    width: usize,
    suffix: String,
    first: usize,
    /// The file that stopped it, and why.
    damaged: Option<String>,
    told: bool,
}

impl Sequence {
    fn new(pattern: &str) -> Option<Self> {
        let at = pattern.find('%')?;
        let rest = &pattern[at + 1..];
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        let suffix = rest[digits.len()..].strip_prefix('d')?.to_string();
        let width = digits.trim_start_matches('0').parse().unwrap_or(0);
        let mut seq = Sequence { prefix: pattern[..at].to_string(), width, suffix, first: 0, damaged: None, told: false };
        seq.first = (0..=1000).find(|&n| Path::new(&seq.name(n)).exists())?;
        Some(seq)
    }

    fn name(&self, n: usize) -> String {
        format!("{}{:0w$}{}", self.prefix, n, self.suffix, w = self.width)
    }

    /// The file of frame `index`, when it exists.
    fn file(&self, index: usize) -> Option<String> {
        let f = self.name(self.first + index);
        Path::new(&f).exists().then_some(f)
    }
}

/// Why an image file is cut short, for the formats whose end is marked: a
/// PNG must end in its IEND chunk, a JPEG in its EOI marker (each within its
/// last 64 bytes: some writers pad). None for other files and whole ones.
pub fn damaged_image(path: &Path) -> Option<String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    let mut head = [0u8; 8];
    f.read_exact(&mut head).ok()?;
    let png = head == [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    let jpeg = head[..2] == [0xff, 0xd8];
    if !png && !jpeg {
        return None;
    }
    let tail_len = len.min(64);
    f.seek(SeekFrom::Start(len - tail_len)).ok()?;
    let mut tail = vec![0u8; tail_len as usize];
    f.read_exact(&mut tail).ok()?;
    // the IEND chunk (its length, type and CRC), near the end: some writers pad after it
    const IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];
    if png && !tail.windows(IEND.len()).any(|w| w == IEND) {
        return Some(format!("a PNG cut short ({len} bytes, no IEND chunk at its end)"));
    }
    if jpeg && !tail.windows(2).any(|w| w == [0xff, 0xd9]) {
        return Some(format!("a JPEG cut short ({len} bytes, no end-of-image marker)"));
    }
    None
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
        Self::open_file_with(path, fps, true)
    }

    /// As [`Self::open_file`], but an H.264 or HEVC file goes through OpenCV's
    /// FFmpeg path (decode to BGR, then grey), as every codec but MJPG did
    /// before GStreamer's grey path: for comparisons of the two.
    pub fn open_file_via_ffmpeg(path: &str, fps: Option<f64>) -> Result<Self> {
        Self::open_file_with(path, fps, false)
    }

    fn open_file_with(path: &str, fps: Option<f64>, gstreamer: bool) -> Result<Self> {
        check_fps(path, fps)?;
        let pattern = path.contains('%');
        if !pattern && !Path::new(path).exists() {
            return Err(source_err(path, "no such file"));
        }
        // a cut-short image stops here, before its decoder prints its own
        // line (libpng's "Read Error"), and says which file
        if !pattern {
            if let Some(why) = damaged_image(Path::new(path)) {
                return Err(source_err(path, why));
            }
        }
        let sequence = pattern.then(|| Sequence::new(path)).flatten();
        let api = if pattern { videoio::CAP_IMAGES } else { videoio::CAP_FFMPEG };
        // raw packets carry no stamps (OpenCV reports 0 for each): only AVI,
        // whose frames are one interval apart by design, takes that path
        let avi = Path::new(path).extension().is_some_and(|e| e.eq_ignore_ascii_case("avi"));
        let raw = if pattern || !avi { None } else { open_raw_jpeg(path) };
        let raw_jpeg = raw.is_some();
        let cap = match raw {
            Some(cap) => cap,
            None => videoio::VideoCapture::from_file(path, api).map_err(|e| source_err(path, format!("OpenCV cannot open it: {e}")))?,
        };
        if !cap.is_opened()? {
            return Err(source_err(path, if pattern { "OpenCV finds no image matching the pattern" } else { "OpenCV/FFmpeg cannot decode it as a video" }));
        }
        // OpenCV reports 1 fps for an image sequence: it has no rate of its own
        let container_fps = if pattern { 0.0 } else { cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0) };
        let total = cap.get(videoio::CAP_PROP_FRAME_COUNT).ok().filter(|n| *n > 0.0).map(|n| n as usize);
        let fps = fps.or((container_fps > 0.0 && container_fps.is_finite()).then_some(container_fps)).unwrap_or(DEFAULT_FPS);
        let timebase = (!pattern && !raw_jpeg).then(|| Timebase::new(fps, DEFAULT_LOOKAHEAD));
        // H.264 and HEVC straight to their luma through GStreamer, when it
        // can; the rate and frame count stay FFmpeg's, for the same file
        // either way
        let luma = gstreamer && !pattern && !raw_jpeg && is_luma_codec(&cap);
        let mut gst_fallback = None;
        let cap = match luma.then(|| GstGrey::open(path)) {
            Some(Ok(g)) => Decoder::Gst(Box::new(g)),
            // FFmpeg decodes it instead: the same frames, through BGR
            Some(Err(why)) => {
                gst_fallback = Some(why);
                Decoder::Cv(cap)
            }
            None => Decoder::Cv(cap),
        };
        Ok(Self { cap, name: path.to_string(), index: 0, fps, timebase, ended: false, file: true, stamped: false, capture_stamps: false, last_stamp_s: f64::NEG_INFINITY, total, sequence, raw_jpeg, gst_fallback, fallback_told: false })
    }

    /// Opens a live camera: a device index (`0`), a path (`/dev/video0`) or
    /// a GStreamer pipeline (anything with `!`). Timestamps are index/fps
    /// unless the backend reports them.
    pub fn open_camera(spec: &str, fps: Option<f64>) -> Result<Self> {
        check_fps(spec, fps)?;
        let cap = if spec.contains('!') {
            // a pipeline that fails to start makes GStreamer complain about
            // its clean-up, now and later from its threads: quiet for good
            // then; a pipeline that works keeps GStreamer's messages
            let quiet = quiet_gstreamer();
            let cap = videoio::VideoCapture::from_file(spec, videoio::CAP_GSTREAMER);
            if let (Some(id), true) = (quiet, cap.as_ref().is_ok_and(|c| c.is_opened().unwrap_or(false))) {
                loud_gstreamer(id);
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
        let fps = fps.or((container_fps > 0.0).then_some(container_fps)).unwrap_or(DEFAULT_FPS);
        let capture_stamps = !spec.contains('!');
        let cap = Decoder::Cv(cap);
        Ok(Self { cap, name: spec.to_string(), index: 0, fps, timebase: None, ended: false, file: false, stamped: false, capture_stamps, last_stamp_s: f64::NEG_INFINITY, total: None, sequence: None, raw_jpeg: false, gst_fallback: None, fallback_told: false })
    }

    /// Frame rate used for index-based timestamps.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Whether frames are decoded straight to grey from their JPEG packets.
    pub fn decodes_jpeg_to_grey(&self) -> bool {
        self.raw_jpeg
    }

    /// Whether an H.264 or HEVC file is decoded straight to its luma by
    /// GStreamer (the `gst_file` module); false for other codecs, and for
    /// such a file GStreamer could not start on
    /// ([`Self::gstreamer_fallback`]), which FFmpeg then decodes through BGR.
    pub fn decodes_luma_by_gstreamer(&self) -> bool {
        matches!(self.cap, Decoder::Gst(_))
    }

    /// Why an H.264 or HEVC file is decoded by FFmpeg through BGR, not by
    /// GStreamer straight to grey (a missing plugin, say).
    pub fn gstreamer_fallback(&self) -> Option<&str> {
        self.gst_fallback.as_deref()
    }
}

impl VideoSource {
    /// The next decoded frame in file order, with its stamp in ms (NaN
    /// when the backend has none); None at the end.
    fn decode(&mut self) -> Option<Result<(usize, Mat, f64)>> {
        let (m, ms) = match &mut self.cap {
            Decoder::Gst(g) => match g.next()? {
                Ok((gray, t_s)) => (gray, t_s.map_or(f64::NAN, |t| t * 1e3)),
                Err(e) => return Some(Err(e)),
            },
            Decoder::Cv(cap) => {
                if let Some(seq) = self.sequence.as_mut() {
                    if seq.damaged.is_some() {
                        return None;
                    }
                    let file = seq.file(self.index);
                    if let Some(why) = file.as_deref().and_then(|f| damaged_image(Path::new(f))) {
                        seq.damaged = Some(format!("{}: {why}; the sequence ends there, after {} frame{}", file.unwrap_or_default(), self.index, if self.index == 1 { "" } else { "s" }));
                        return None;
                    }
                }
                let mut m = Mat::default();
                match cap.read(&mut m) {
                    Ok(true) if !m.empty() => {}
                    Ok(_) => return None,
                    Err(e) => return Some(Err(source_err(&self.name, format!("decoding frame {}: {e}", self.index)))),
                }
                (m, cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN))
            }
        };
        let gray = if self.raw_jpeg {
            match opencv::imgcodecs::imdecode(&m, opencv::imgcodecs::IMREAD_GRAYSCALE) {
                Ok(g) if !g.empty() => g,
                Ok(_) => return Some(Err(source_err(&self.name, format!("frame {}: its JPEG does not decode", self.index)))),
                Err(e) => return Some(Err(source_err(&self.name, format!("frame {}: its JPEG does not decode: {e}", self.index)))),
            }
        } else if m.channels() == 1 {
            // already grey: no copy
            m
        } else {
            match to_gray(&m) {
                Ok(g) => g,
                Err(e) => return Some(Err(e)),
            }
        };
        let index = self.index;
        self.index += 1;
        Some(Ok((index, gray, ms)))
    }
}

impl FrameSource for VideoSource {
    fn next_frame(&mut self) -> Option<Result<Frame>> {
        if !self.file {
            // a live camera: the backend's buffer time when it keeps one
            // (it then rises frame by frame), else index / fps
            let (index, gray, ms) = match self.decode()? {
                Ok(next) => next,
                Err(e) => return Some(Err(e)),
            };
            self.stamped = self.capture_stamps && ms.is_finite() && ms > 0.0 && ms * 1e-3 > self.last_stamp_s;
            if self.stamped {
                self.last_stamp_s = ms * 1e-3;
            }
            let stamp = self.stamped.then_some(ms * 1e-3);
            return Some(Ok(Frame { index, t_s: stamp.unwrap_or(index as f64 / self.fps), gray }));
        }
        if self.timebase.is_none() {
            return self.decode().map(|r| r.map(|(index, gray, _)| Frame { index, t_s: index as f64 / self.fps, gray }));
        }
        loop {
            if let Some((t_s, (index, gray))) = self.timebase.as_mut().and_then(|tb| if self.ended { tb.pop_at_end() } else { tb.pop() }) {
                return Some(Ok(Frame { index, t_s, gray }));
            }
            if self.ended {
                return None;
            }
            match self.decode() {
                Some(Ok((index, gray, ms))) => {
                    let frame = (index, gray);
                    // 0 after stamped frames: FFmpeg's decoder draining its
                    // reordered frames after the last packet (H.264 with B-frames);
                    // GStreamer stamps every frame
                    let drained = ms == 0.0 && self.last_stamp_s > 0.0 && matches!(self.cap, Decoder::Cv(_));
                    if ms.is_finite() {
                        self.last_stamp_s = self.last_stamp_s.max(ms * 1e-3);
                    }
                    if let Some(tb) = self.timebase.as_mut() {
                        if drained {
                            tb.push_drained(frame);
                        } else {
                            tb.push(ms * 1e-3, frame);
                        }
                    }
                }
                Some(Err(e)) => return Some(Err(e)),
                None => self.ended = true,
            }
        }
    }

    fn len_hint(&self) -> Option<usize> {
        self.total
    }

    fn take_warnings(&mut self) -> Vec<String> {
        let name = &self.name;
        let mut out = Vec::new();
        if let (Some(why), false) = (&self.gst_fallback, self.fallback_told) {
            self.fallback_told = true;
            // a plugin missing is the usual cause, and has a cure
            let hint = if why.contains("missing") || why.contains("has no") { "; Debian's gstreamer1.0-libav has the decoders" } else { "" };
            out.push(format!("{name}: H.264 or HEVC is decoded through FFmpeg's BGR, not straight to grey by GStreamer ({why}{hint})"));
        }
        if let Decoder::Gst(g) = &mut self.cap {
            out.extend(g.take_warnings().into_iter().map(|w| format!("{name}: {w}")));
        }
        out.extend(self.timebase.as_mut().map(|tb| tb.take_warnings().into_iter().map(|w| format!("{name}: {w}")).collect::<Vec<_>>()).unwrap_or_default());
        if let Some(why) = self.sequence.as_mut().and_then(|s| s.damaged.as_ref().filter(|_| !s.told).cloned().map(|w| (s, w))) {
            why.0.told = true;
            out.push(why.1);
        }
        out
    }

    fn stamps_at_exposure_start(&self) -> bool {
        self.file
    }

    fn capture_stamped(&self) -> bool {
        self.stamped
    }
}
