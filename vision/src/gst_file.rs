//! H.264 and HEVC files decoded straight to grey by GStreamer, each frame
//! with its own presentation stamp.
//!
//! OpenCV 4.6's FFmpeg backend gives their frames only as BGR (`swscale`
//! from the decoder's YUV, then our `cvtColor` back to grey), and neither
//! of its ways around that keeps a frame's stamp: its GStreamer backend
//! answers `CAP_PROP_POS_MSEC` with a position query, and its raw-packet
//! mode reports 0. Here GStreamer's own API runs `filesrc ! decodebin !
//! videoconvert ! appsink`: the decoder's planar YUV reaches the sink
//! untouched (`videoconvert` passes a planar 8-bit format through), each
//! buffer carries its presentation time, and the Y plane is copied once into
//! the frame's grey image. Video-range luma (16–235, as H.264 and HEVC streams
//! usually are) is stretched to 0–255 in that copy, the scale FFmpeg's BGR
//! conversion and `cvtColor` give. The grey levels come out nearer the
//! frames as written than through that round trip, which reads flat
//! colours 2 levels dark and clips saturated ones (`tests/grey_decode.rs`,
//! `tests/h264_variable_rate.rs`).
//!
//! The decoders are FFmpeg's (`avdec_h264`, `avdec_h265`, from Debian's
//! `gstreamer1.0-libav`).
//! A file GStreamer cannot preroll (no such plugin, a stream it refuses)
//! is left to OpenCV's FFmpeg path. The stream ends at the decoder's first
//! failure, as FFmpeg's path does (see [`GstGrey::next`]).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer_video::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_video as gst_video;
use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

use crate::error::{Result, VisionError};

/// Planar 8-bit formats whose first plane is the full-size luma.
const LUMA_FIRST: [&str; 6] = ["I420", "YV12", "NV12", "Y42B", "Y444", "GRAY8"];

/// How long a file may take to deliver its first frame.
const PREROLL_TIMEOUT: Duration = Duration::from_secs(20);

/// How long a frame may take once the stream runs, before the decoder is
/// taken for stuck.
const FRAME_TIMEOUT: Duration = Duration::from_secs(30);

/// A decoded grey frame and its presentation time, s, from the first
/// frame's (None: no stamp).
pub(crate) type GreyFrame = (Mat, Option<f64>);

/// A file being decoded by GStreamer to its luma plane.
pub(crate) struct GstGrey {
    pipeline: gst::Pipeline,
    sink: gst_app::AppSink,
    name: String,
    /// The stream's luma is full range (0–255): copied as it is.
    full_range: bool,
    /// The caps `info` and `full_range` were read from.
    caps: Option<gst::Caps>,
    info: Option<gst_video::VideoInfo>,
    ended: bool,
    /// Filled by the pipeline's threads.
    shared: Arc<Shared>,
    /// Frames given out so far.
    delivered: u64,
    /// The decoder's error was taken off the bus: it puts out no more.
    decoder_stopped: bool,
    /// The first frame's stream time, ns: the stamps' origin.
    origin_ns: Option<i64>,
    warnings: Vec<String>,
}

/// What the pipeline's threads tell the reader.
#[derive(Default)]
struct Shared {
    /// Frames that have reached `videoconvert`.
    frames_out: AtomicU64,
    /// The video decoder whose stream is linked to us, once known.
    linked_decoder: Mutex<Option<gst::Element>>,
    /// The decoder's first warning or error: how many frames it had put
    /// out before it, and its message.
    damage: Mutex<Option<(u64, String)>>,
}

/// Video-range luma to grey levels: 16 → 0, 235 → 255, clipped, rounded
/// to nearest as FFmpeg's conversion to BGR and `cvtColor` back round it.
/// `convertTo`'s vector loop: a 256-entry `cv::LUT` costs 0.25 ms more a
/// 640×480 frame (its parallel loop), a scalar table about as much.
fn stretch_video_range(luma: &Mat, gray: &mut Mat) -> opencv::Result<()> {
    luma.convert_to(gray, CV_8UC1, 255.0 / 219.0, -16.0 * 255.0 / 219.0)
}

/// Caps of a stream that is not video (audio, subtitles, captions).
fn not_video(caps_name: &str) -> bool {
    ["audio/", "text/", "subpicture/", "subtitle/", "closedcaption/", "application/x-ass", "application/x-ssa", "application/x-subtitle"].iter().any(|p| caps_name.starts_with(p))
}

/// A video decoder (not an audio one: an audio track's troubles are not the
/// video's).
fn is_video_decoder(el: &gst::Element) -> bool {
    el.factory().is_some_and(|f| {
        let klass = f.klass();
        klass.contains("Decoder") && klass.contains("Video")
    })
}

fn source_err(name: &str, reason: impl Into<String>) -> VisionError {
    VisionError::Source { path: name.to_string(), reason: reason.into() }
}

impl GstGrey {
    /// Starts decoding `path` and waits for its first frame. An error (a
    /// missing plugin, a stream GStreamer refuses) says why, and the caller
    /// keeps OpenCV's FFmpeg path.
    pub(crate) fn open(path: &str) -> std::result::Result<Self, String> {
        gst::init().map_err(|e| format!("GStreamer does not start: {e}"))?;
        let make = |factory: &str| gst::ElementFactory::make(factory).build().map_err(|_| format!("GStreamer has no {factory} element"));
        let src = make("filesrc")?;
        src.set_property("location", path);
        let decode = make("decodebin")?;
        let convert = make("videoconvert")?;
        let caps = gst::Caps::builder("video/x-raw").field("format", gst::List::new(LUMA_FIRST)).build();
        // a few decoded frames ahead, no more: memory stays bounded
        let sink = gst_app::AppSink::builder().caps(&caps).sync(false).max_buffers(4).drop(false).enable_last_sample(false).build();
        let pipeline = gst::Pipeline::new();
        pipeline.add_many([&src, &decode, &convert, sink.upcast_ref()]).map_err(|e| e.to_string())?;
        src.link(&decode).map_err(|e| e.to_string())?;
        convert.link(&sink).map_err(|e| e.to_string())?;
        let bin = decode.downcast_ref::<gst::Bin>().ok_or("decodebin is not a bin")?;
        // audio, subtitles and the like are left undecoded (and unlinked):
        // nothing of theirs can fail or cost the video anything
        decode.connect("autoplug-continue", false, |args| {
            let caps = args.get(2).and_then(|v| v.get::<gst::Caps>().ok());
            let name = caps.as_ref().and_then(|c| c.structure(0)).map(|s| s.name().to_string()).unwrap_or_default();
            Some((!not_video(&name)).to_value())
        });
        // FFmpeg's video decoders only (`avdec_*`): what `max-errors` and the
        // frame count below are made for; a hardware decoder ranked above
        // them is skipped
        if let Some(ty) = gst::glib::Type::from_name("GstAutoplugSelectResult") {
            let nick = |nick: &str| gst::glib::EnumClass::with_type(ty).and_then(|c| c.value_by_nick(nick).map(|v| v.value()));
            if let (Some(try_it), Some(skip)) = (nick("try"), nick("skip")) {
                decode.connect("autoplug-select", false, move |args| {
                    let factory = args.get(3).and_then(|v| v.get::<gst::ElementFactory>().ok());
                    let other_video_decoder = factory.is_some_and(|f| {
                        let klass = f.klass();
                        klass.contains("Decoder") && klass.contains("Video") && !f.name().starts_with("avdec_")
                    });
                    let answer = if other_video_decoder { skip } else { try_it };
                    // the type's zero value is "try"
                    Some(gst::glib::EnumClass::with_type(ty).and_then(|c| c.to_value(answer)).unwrap_or_else(|| gst::glib::Value::from_type(ty)))
                });
            }
        }
        bin.connect_element_added(|_, el| {
            // a GStreamer decoder drops a frame it fails on and goes on, and by
            // default (`max-errors` −1 in GStreamer 1.22) never says so: at 0
            // its first failure is an error message
            if is_video_decoder(el) && el.has_property_with_type("max-errors", i32::static_type()) {
                el.set_property("max-errors", 0i32);
            }
        });
        // damage: the first warning or error of the decoder that feeds us,
        // with the number of frames that had reached us by then (counted
        // where they enter `videoconvert`; a decoder posts from the thread
        // that pushes its frames, so the count is exact)
        let shared = Arc::new(Shared::default());
        if let Some(pad) = convert.static_pad("sink") {
            let count = shared.clone();
            pad.add_probe(gst::PadProbeType::BUFFER, move |_, _| {
                count.frames_out.fetch_add(1, Ordering::SeqCst);
                gst::PadProbeReturn::Ok
            });
        }
        let weak = convert.downgrade();
        let on_pad = shared.clone();
        // the first video stream only; other streams stay unlinked
        decode.connect_pad_added(move |_, pad| {
            let Some(convert) = weak.upgrade() else { return };
            let caps = pad.current_caps().unwrap_or_else(|| pad.query_caps(None));
            let video = caps.structure(0).is_some_and(|s| s.name().starts_with("video/"));
            if let Some(sinkpad) = convert.static_pad("sink") {
                // the decoder behind the exposed pad
                let decoder = pad.downcast_ref::<gst::GhostPad>().and_then(|g| g.target()).and_then(|t| t.parent_element()).filter(is_video_decoder);
                if video && !sinkpad.is_linked() && pad.link(&sinkpad).is_ok() {
                    *on_pad.linked_decoder.lock().unwrap_or_else(|e| e.into_inner()) = decoder;
                } else if let Some(other) = decoder.filter(|d| d.has_property_with_type("max-errors", i32::static_type())) {
                    // another video stream's decoder: back to GStreamer's
                    // default (drop quietly, never fail), so that its
                    // troubles cannot end the stream we read
                    other.set_property("max-errors", -1i32);
                }
            }
        });
        let bus = pipeline.bus().ok_or("the pipeline has no bus")?;
        let on_msg = shared.clone();
        bus.set_sync_handler(move |_, msg| {
            let text = match msg.view() {
                gst::MessageView::Warning(w) => w.error().to_string(),
                gst::MessageView::Error(e) => e.error().to_string(),
                gst::MessageView::AsyncDone(_) => return gst::BusSyncReply::Pass,
                // nothing else is read: nothing else piles up
                _ => return gst::BusSyncReply::Drop,
            };
            let src = msg.src().and_then(|s| s.downcast_ref::<gst::Element>());
            // the decoder that feeds us; any video decoder while that is not known
            let ours = match on_msg.linked_decoder.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
                Some(d) => src == Some(d),
                None => src.is_some_and(is_video_decoder),
            };
            if ours {
                let mut damage = on_msg.damage.lock().unwrap_or_else(|e| e.into_inner());
                if damage.is_none() {
                    *damage = Some((on_msg.frames_out.load(Ordering::SeqCst), text));
                }
            }
            match msg.view() {
                gst::MessageView::Error(_) => gst::BusSyncReply::Pass,
                _ => gst::BusSyncReply::Drop,
            }
        });
        let me = Self { pipeline, sink, name: path.to_string(), full_range: false, caps: None, info: None, ended: false, shared, delivered: 0, decoder_stopped: false, origin_ns: None, warnings: Vec::new() };
        me.pipeline.set_state(gst::State::Paused).map_err(|_| "GStreamer cannot start decoding it".to_string())?;
        let msg = bus.timed_pop_filtered(gst::ClockTime::from_nseconds(PREROLL_TIMEOUT.as_nanos() as u64), &[gst::MessageType::AsyncDone, gst::MessageType::Error]);
        match msg.as_ref().map(|m| m.view()) {
            Some(gst::MessageView::AsyncDone(_)) => {}
            Some(gst::MessageView::Error(e)) => return Err(format!("GStreamer cannot decode it: {}", e.error())),
            _ => return Err("GStreamer gives no first frame".to_string()),
        }
        me.pipeline.set_state(gst::State::Playing).map_err(|_| "GStreamer cannot play it".to_string())?;
        Ok(me)
    }

    /// The pipeline's first error message, if one is waiting on the bus.
    fn bus_error(&self) -> Option<String> {
        let bus = self.pipeline.bus()?;
        let msg = bus.pop_filtered(&[gst::MessageType::Error])?;
        match msg.view() {
            gst::MessageView::Error(e) => Some(e.error().to_string()),
            _ => None,
        }
    }

    /// Warnings raised since the last call.
    pub(crate) fn take_warnings(&mut self) -> Vec<String> {
        std::mem::take(&mut self.warnings)
    }

    /// The decoder's first complaint, once every frame it had put out
    /// before it has been given out: (frames before it, message).
    fn damage_reached(&self) -> Option<(u64, String)> {
        let damage = self.shared.damage.lock().unwrap_or_else(|e| e.into_inner());
        damage.as_ref().filter(|(before, _)| self.delivered >= *before).cloned()
    }

    /// The next frame in presentation order; None at the end. The stream
    /// ends at the first damage the decoder reports: frames after it may
    /// be concealment (old content moved by damaged references: a
    /// plausible image of the rod where it no longer is), and are not
    /// given out, as FFmpeg's path stops at its first decoding error.
    pub(crate) fn next(&mut self) -> Option<Result<GreyFrame>> {
        if self.ended {
            return None;
        }
        let start = Instant::now();
        loop {
            // checked before each pull and after it: the damage may come while waiting
            if self.damage_reached().is_some() {
                return self.end_at_damage();
            }
            if let Some(sample) = self.sink.try_pull_sample(gst::ClockTime::from_mseconds(100)) {
                if self.damage_reached().is_some() {
                    continue;
                }
                self.delivered += 1;
                return Some(self.grey(&sample));
            }
            if self.decoder_stopped {
                // its frames before the error were queued before it was
                // posted: none left, whatever the count said
                return self.end_at_damage();
            }
            // the video's end first: an error posted by then is told, not fatal
            if self.sink.is_eos() {
                self.ended = true;
                if let Some(e) = self.bus_error() {
                    self.warnings.push(format!("GStreamer reported an error by the end of the video: {e}"));
                }
                return None;
            }
            if let Some(e) = self.bus_error() {
                // the decoder's own error ends the stream once the frames
                // it put out before it are given out; any other is an error
                if self.shared.damage.lock().unwrap_or_else(|e| e.into_inner()).is_some() {
                    self.decoder_stopped = true;
                    continue;
                }
                self.ended = true;
                return Some(Err(source_err(&self.name, format!("GStreamer stops decoding: {e}"))));
            }
            if start.elapsed() > FRAME_TIMEOUT {
                self.ended = true;
                return Some(Err(source_err(&self.name, format!("GStreamer delivers no frame for {} s", FRAME_TIMEOUT.as_secs()))));
            }
        }
    }

    /// Ends the stream at the damage the decoder reported, with a warning.
    fn end_at_damage(&mut self) -> Option<Result<GreyFrame>> {
        self.ended = true;
        let damage = self.shared.damage.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let why = damage.map_or_else(String::new, |(_, why)| format!(" ({why})"));
        self.warnings.push(format!(
            "the decoder reports damage after {} frames{why}; the rest of the file is not read: frames decoded from damaged data can show old content, the rod where it no longer is",
            self.delivered
        ));
        None
    }

    fn grey(&mut self, sample: &gst::Sample) -> Result<GreyFrame> {
        let caps = sample.caps().ok_or_else(|| source_err(&self.name, "a decoded frame without caps"))?;
        // the same caps object frame after frame: compared by pointer first
        if self.caps.as_ref().is_none_or(|c| c.as_ptr() != caps.as_ptr() && c.as_ref() != caps) {
            let info = gst_video::VideoInfo::from_caps(caps).map_err(|_| source_err(&self.name, format!("GStreamer's frames are not video: {caps}")))?;
            let full = info.format() == gst_video::VideoFormat::Gray8 || info.colorimetry().range() == gst_video::VideoColorRange::Range0_255;
            self.full_range = full;
            self.caps = Some(caps.to_owned());
            self.info = Some(info);
        }
        let info = self.info.as_ref().expect("set above");
        let buffer = sample.buffer().ok_or_else(|| source_err(&self.name, "a decoded frame without data"))?;
        let frame = gst_video::VideoFrameRef::from_buffer_ref_readable(buffer, info).map_err(|_| source_err(&self.name, "a decoded frame that cannot be read"))?;
        let (w, h) = (info.width() as usize, info.height() as usize);
        let stride = frame.plane_stride()[0] as usize;
        let plane = frame.plane_data(0).map_err(|e| source_err(&self.name, format!("a decoded frame's luma: {e}")))?;
        // gst_video_frame_map has checked the plane against the buffer
        // (plane_data is stride × height bytes); kept as the header's guard
        if w == 0 || h == 0 || stride < w || plane.len() < stride * (h - 1) + w {
            return Err(source_err(&self.name, format!("a decoded {w}×{h} frame with a luma plane of {} bytes", plane.len())));
        }
        // SAFETY: the header borrows the mapped plane (h rows of `stride`
        // bytes, checked above), is only read, and is dropped at the end of
        // this function, before `frame` unmaps the buffer
        let luma = unsafe { Mat::new_rows_cols_with_data_unsafe(h as i32, w as i32, CV_8UC1, plane.as_ptr() as *mut std::ffi::c_void, stride) }?;
        let mut gray = Mat::default();
        if self.full_range {
            luma.copy_to(&mut gray)?;
        } else {
            stretch_video_range(&luma, &mut gray)?;
        }
        let segment = sample.segment().and_then(|s| s.downcast_ref::<gst::ClockTime>());
        let stream_ns = buffer.pts().and_then(|pts| segment.map_or(Some(pts), |s| s.to_stream_time(pts))).map(|t| t.nseconds() as i64);
        // from the first frame's, as OpenCV's FFmpeg backend counts them
        // (from the stream's start): a file cut from a longer recording
        // starts at 0 on either path
        let origin = *self.origin_ns.get_or_insert(stream_ns.unwrap_or(0));
        let t_s = stream_ns.map(|t| (t - origin) as f64 * 1e-9);
        Ok((gray, t_s))
    }
}

impl Drop for GstGrey {
    fn drop(&mut self) {
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn video_range_luma_stretches_to_full_range_rounded_and_clipped() {
        let codes: Vec<u8> = (0..=255).collect();
        let luma = Mat::from_slice(&codes).unwrap().try_clone().unwrap();
        let mut gray = Mat::default();
        stretch_video_range(&luma, &mut gray).unwrap();
        let got = gray.data_bytes().unwrap();
        for (y, g) in got.iter().enumerate() {
            // the nearest level: (y − 16)·255/219 is never within 0.006 of a half
            let want = ((y as f64 - 16.0) * 255.0 / 219.0).round().clamp(0.0, 255.0) as u8;
            assert_eq!(*g, want, "luma {y}");
        }
        assert_eq!((got[16], got[235], got[0], got[255], got[126]), (0, 255, 0, 255, 128));
    }
}
