//! MJPG files are decoded straight to grey from their JPEG packets, H.264
//! and HEVC files by GStreamer to their luma; the frames and stamps match OpenCV's
//! own BGR path (FFmpeg decode, then cvtColor), which is kept for every
//! other codec.
mod common;
use common::{diff_stats, mkv_blocks, mkv_codec_private, write_clip};
use opencv::core::{Mat, Scalar, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use pendulum_vision::source::{FrameSource, VideoSource};

/// Writes `n` colourful 320×240 frames with OpenCV's writer; returns them
/// in grey, as written.
fn write_video(path: &std::path::Path, fourcc: [char; 4], n: usize) -> Vec<Mat> {
    write_clip(path, fourcc, 60.0, n, |k| {
        let mut img = Mat::new_rows_cols_with_default(240, 320, CV_8UC3, Scalar::all(0.0)).unwrap();
        for y in 0..240 {
            for x in 0..320 {
                let p = img.at_2d_mut::<opencv::core::Vec3b>(y, x).unwrap();
                *p = opencv::core::Vec3b::from([(x as usize + 3 * k) as u8, (y * 2) as u8, ((x ^ y) as usize * 7 + k) as u8]);
            }
        }
        imgproc::rectangle(&mut img, opencv::core::Rect::new(40 + k as i32 * 4, 60, 60, 60), Scalar::new(255.0, 255.0, 255.0, 0.0), -1, imgproc::LINE_8, 0).unwrap();
        img
    })
}

/// OpenCV's own path: decode to BGR, then grey.
fn reference(path: &std::path::Path) -> Vec<Mat> {
    let mut cap = videoio::VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
    let mut out = Vec::new();
    let mut m = Mat::default();
    while cap.read(&mut m).unwrap() && !m.empty() {
        let mut g = Mat::default();
        imgproc::cvt_color_def(&m, &mut g, imgproc::COLOR_BGR2GRAY).unwrap();
        out.push(g);
    }
    out
}

#[test]
fn mjpg_frames_come_straight_to_grey_and_match_the_bgr_path() {
    let dir = tempfile::tempdir().unwrap();
    // MJPG in Matroska keeps FFmpeg's path: raw packets carry no stamps
    for (name, cc, raw) in [("v.avi", ['M', 'J', 'P', 'G'], true), ("v.mp4", ['m', 'p', '4', 'v'], false), ("m.mkv", ['M', 'J', 'P', 'G'], false)] {
        let path = dir.path().join(name);
        write_video(&path, cc, 20);
        let want = reference(&path);
        assert_eq!(want.len(), 20);
        let mut src = VideoSource::open_file(path.to_str().unwrap(), None).unwrap();
        assert_eq!(src.decodes_jpeg_to_grey(), raw, "{name}");
        assert!(!src.decodes_luma_by_gstreamer(), "{name}");
        let mut n = 0;
        while let Some(f) = src.next_frame() {
            let f = f.unwrap();
            assert_eq!(f.index, n);
            assert_eq!(f.gray.typ(), opencv::core::CV_8UC1);
            assert_eq!((f.gray.cols(), f.gray.rows()), (320, 240));
            // the JPEG's Y plane against BGR → grey: the same image to rounding
            let d = diff_stats(&f.gray, &want[n]).0;
            assert!(d < 1.5, "{name} frame {n}: mean |Δ| {d:.2} grey levels");
            // Matroska's 1 ms stamps, fitted
            assert!((f.t_s - n as f64 / 60.0).abs() < 0.05e-3, "{name} frame {n}: t {}", f.t_s);
            n += 1;
        }
        assert_eq!(n, 20, "{name}");
        assert_eq!(src.take_warnings(), Vec::<String>::new(), "{name}");
    }
}

#[test]
fn h264_and_hevc_come_straight_to_grey_with_their_stamps_to_the_last_reordered_frame() {
    // libx264 and libx265 (OpenCV's FFmpeg writer) reorder frames (B-frames). GStreamer
    // decodes them to their luma, each with its own presentation time, and
    // the luma's video range is stretched to 0–255. FFmpeg's path stamps the
    // frames it drains after the last packet 0: those take the next slots
    // on the line, with no warning.
    let dir = tempfile::tempdir().unwrap();
    for (name, cc, tol_s) in [("h.mp4", ['a', 'v', 'c', '1'], 1e-6), ("h.mkv", ['H', '2', '6', '4'], 0.05e-3), ("h265.mp4", ['h', 'v', 'c', '1'], 1e-6), ("h265.mkv", ['H', 'E', 'V', 'C'], 0.05e-3)] {
        let path = dir.path().join(name);
        let written = write_video(&path, cc, 40);
        let want = reference(&path);
        assert_eq!(want.len(), 40, "{name}");
        let (mut luma_err, mut bgr_err) = (0.0, 0.0);
        for gst in [true, false] {
            let p = path.to_str().unwrap();
            let mut src = if gst { VideoSource::open_file(p, None) } else { VideoSource::open_file_via_ffmpeg(p, None) }.unwrap();
            assert_eq!(src.decodes_luma_by_gstreamer(), gst, "{name}: {:?}", src.gstreamer_fallback());
            let mut n = 0;
            while let Some(f) = src.next_frame() {
                let f = f.unwrap();
                if gst {
                    // the luma against the frame as written: closer than FFmpeg's
                    // BGR round trip, which clips these saturated colours
                    let (mean, _) = diff_stats(&f.gray, &written[n]);
                    let (bgr_mean, _) = diff_stats(&want[n], &written[n]);
                    assert!(mean < 5.0 && mean <= bgr_mean, "{name} frame {n}: |Δ| from the frame written: mean {mean:.2} (BGR path {bgr_mean:.2})");
                    luma_err += mean / 40.0;
                    bgr_err += bgr_mean / 40.0;
                } else {
                    assert_eq!(diff_stats(&f.gray, &want[n]).1, 0.0, "{name} frame {n}: the BGR path is OpenCV's own");
                }
                assert!((f.t_s - n as f64 / 60.0).abs() < tol_s, "{name} frame {n}: t {}", f.t_s);
                n += 1;
            }
            assert_eq!(n, 40, "{name}");
            assert_eq!(src.take_warnings(), Vec::<String>::new(), "{name}");
        }
        println!("{name}: |Δ| from the frames written, mean: GStreamer's luma {luma_err:.2}, FFmpeg's BGR {bgr_err:.2} grey levels");
    }
}

#[test]
fn h264_beside_an_audio_track_in_a_file_gstreamer_muxed() {
    // GStreamer's own muxer (gst-launch-1.0) puts libx264's stream beside a
    // Vorbis track in Matroska: the audio is left alone, and every frame
    // decodes as it does from the MP4 it came from, stamped by Matroska
    let dir = tempfile::tempdir().unwrap();
    let mp4 = dir.path().join("h.mp4");
    write_video(&mp4, ['a', 'v', 'c', '1'], 40);
    let mkv = dir.path().join("av.mkv");
    let pipeline = format!(
        "filesrc location={} ! qtdemux ! queue ! mux. audiotestsrc num-buffers=60 ! audioconvert ! vorbisenc ! queue ! mux. matroskamux name=mux ! filesink location={}",
        mp4.display(),
        mkv.display()
    );
    let out = std::process::Command::new("gst-launch-1.0").arg("-q").args(pipeline.split(' ')).output().expect("gst-launch-1.0 (Debian's gstreamer1.0-tools)");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut from_mp4 = VideoSource::open_file(mp4.to_str().unwrap(), None).unwrap();
    let mut src = VideoSource::open_file(mkv.to_str().unwrap(), None).unwrap();
    assert!(src.decodes_luma_by_gstreamer(), "{:?}", src.gstreamer_fallback());
    let mut n = 0;
    while let Some(f) = src.next_frame() {
        let f = f.unwrap();
        let g = from_mp4.next_frame().unwrap().unwrap();
        assert_eq!(diff_stats(&f.gray, &g.gray).1, 0.0, "frame {n}: the same stream decodes to the same luma");
        assert!((f.t_s - n as f64 / 60.0).abs() < 0.05e-3, "frame {n}: t {}", f.t_s);
        n += 1;
    }
    assert_eq!(n, 40);
    assert!(from_mp4.next_frame().is_none());
    assert_eq!(src.take_warnings(), Vec::<String>::new());

    // the audio's set-up headers garbled: the audio is never decoded, so
    // the video neither fails to start nor stops (a Vorbis decoder given
    // these headers fails at once, and its error stopped the whole file)
    let mut bytes = std::fs::read(&mkv).unwrap();
    let (p0, p1) = mkv_codec_private(&bytes, 2).expect("the audio's CodecPrivate");
    bytes[p0 + 3..p1].fill(0x5a);
    let bad_audio = dir.path().join("bad_audio.mkv");
    std::fs::write(&bad_audio, bytes).unwrap();
    let mut src = VideoSource::open_file(bad_audio.to_str().unwrap(), None).unwrap();
    assert!(src.decodes_luma_by_gstreamer(), "{:?}", src.gstreamer_fallback());
    let mut n = 0;
    while let Some(f) = src.next_frame() {
        f.unwrap();
        n += 1;
    }
    assert_eq!((n, src.take_warnings()), (40, Vec::<String>::new()));

    // the video's blocks 20–23 damaged, the audio intact: the stream ends at
    // the damage, and every frame given out is the intact file's, exactly
    // (the audio's own decoded buffers are no video frames to count)
    let mut bytes = std::fs::read(&mkv).unwrap();
    let blocks = mkv_blocks(&bytes);
    let video = blocks.iter().filter(|b| b.track == 1).collect::<Vec<_>>();
    assert_eq!(video.len(), 40, "track 1 is the video");
    assert!(blocks.iter().any(|b| b.track == 2), "track 2 is the audio");
    for b in &video[20..24] {
        bytes[b.payload.0..b.payload.1].fill(0x5a);
    }
    let damaged = dir.path().join("damaged.mkv");
    std::fs::write(&damaged, bytes).unwrap();
    let mut intact = VideoSource::open_file(mkv.to_str().unwrap(), None).unwrap();
    let mut src = VideoSource::open_file(damaged.to_str().unwrap(), None).unwrap();
    let mut n = 0;
    while let Some(f) = src.next_frame() {
        let g = intact.next_frame().unwrap().unwrap();
        assert_eq!(diff_stats(&f.unwrap().gray, &g.gray).1, 0.0, "frame {n} of the damaged file is not the intact one's");
        n += 1;
    }
    let warnings = src.take_warnings();
    println!("damaged video beside audio: {n} of 40 frames, {warnings:?}");
    assert!((8..24).contains(&n), "{n} frames given out");
    assert!(warnings.iter().any(|w| w.contains("the decoder reports damage after")), "{warnings:?}");
}

#[test]
fn the_first_of_two_video_streams_is_read_and_the_other_cannot_stop_it() {
    // two H.264 streams of different frames, muxed by gst-launch-1.0 into one
    // Matroska file: one is read; damage in the other, whose decoder does not
    // feed us, ends nothing
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.mp4"), dir.path().join("b.mp4"));
    write_video(&a, ['a', 'v', 'c', '1'], 40);
    write_clip(&b, ['a', 'v', 'c', '1'], 60.0, 40, |k| Mat::new_rows_cols_with_default(240, 320, CV_8UC3, Scalar::all(4.0 * k as f64)).unwrap());
    let mkv = dir.path().join("two.mkv");
    let pipeline = format!(
        "filesrc location={} ! qtdemux ! queue ! mux. filesrc location={} ! qtdemux ! queue ! mux. matroskamux name=mux ! filesink location={}",
        a.display(),
        b.display(),
        mkv.display()
    );
    let out = std::process::Command::new("gst-launch-1.0").arg("-q").args(pipeline.split(' ')).output().expect("gst-launch-1.0 (Debian's gstreamer1.0-tools)");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let frames = |path: &std::path::Path| {
        let mut src = VideoSource::open_file(path.to_str().unwrap(), None).unwrap();
        assert!(src.decodes_luma_by_gstreamer(), "{:?}", src.gstreamer_fallback());
        let mut out = Vec::new();
        while let Some(f) = src.next_frame() {
            out.push(f.unwrap().gray);
        }
        (out, src.take_warnings())
    };
    let (got, warnings) = frames(&mkv);
    assert_eq!((got.len(), warnings.len()), (40, 0), "{warnings:?}");
    let (from_a, from_b) = (frames(&a).0, frames(&b).0);
    let same = |x: &[Mat], y: &[Mat]| x.iter().zip(y).all(|(p, q)| diff_stats(p, q).1 == 0.0);
    let ours = if same(&got, &from_a) { 1 } else if same(&got, &from_b) { 2 } else { panic!("the frames are neither stream's") };
    // the other stream's blocks 10–30 damaged: ours is read whole
    let mut bytes = std::fs::read(&mkv).unwrap();
    let other: Vec<_> = mkv_blocks(&bytes).into_iter().filter(|b| b.track == 3 - ours).collect();
    assert_eq!(other.len(), 40);
    for blk in &other[10..30] {
        bytes[blk.payload.0..blk.payload.1].fill(0x5a);
    }
    let damaged = dir.path().join("two_damaged.mkv");
    std::fs::write(&damaged, bytes).unwrap();
    let (got, warnings) = frames(&damaged);
    assert_eq!(warnings, Vec::<String>::new());
    assert!(got.len() == 40 && same(&got, if ours == 1 { &from_a } else { &from_b }), "{} frames", got.len());
}
