//! An H.264 file whose frames are not evenly spaced keeps each frame's own
//! stamp on GStreamer's grey path, the last reordered frames included.
//!
//! OpenCV's writer makes only constant-rate files, so the test writes one
//! (libx264, B-frames and all, in Matroska) and rewrites its blocks' stamps:
//! the first 20 frames 25 ms apart, the last 20 10 ms apart. A Matroska
//! block's stamp is its presentation time (16 bits, relative to its
//! cluster's), so the new times need no change to the stream itself.
mod common;
use common::{diff_stats, mkv_blocks, write_clip};
use opencv::core::{Mat, Scalar, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use pendulum_vision::source::{FrameSource, VideoSource};

const N: usize = 40;
const FPS: f64 = 60.0;

/// The new presentation time of the frame at slot `k` (k / 60 s before), ms.
fn new_ms(k: usize) -> i64 {
    if k < 20 {
        25 * k as i64
    } else {
        500 + 10 * (k as i64 - 20)
    }
}

/// `mkv` with every block of its one track moved from slot k = t·60/1000
/// to `new_ms(k)`; returns the new file and how many blocks it moved.
fn retimed(mkv: &[u8]) -> (Vec<u8>, usize) {
    let mut out = mkv.to_vec();
    let blocks = mkv_blocks(mkv);
    for b in &blocks {
        let at = b.stamp_at;
        let rel = i16::from_be_bytes([mkv[at], mkv[at + 1]]) as i64;
        let slot = ((b.cluster_ticks + rel) as f64 * FPS / 1000.0).round() as usize;
        let rel_new = i16::try_from(new_ms(slot) - b.cluster_ticks).expect("within the cluster's reach");
        out[at..at + 2].copy_from_slice(&rel_new.to_be_bytes());
    }
    (out, blocks.len())
}

/// Writes the clip; returns its frames in grey, as written.
fn write_video(path: &std::path::Path) -> Vec<Mat> {
    write_clip(path, ['H', '2', '6', '4'], FPS, N, |k| {
        let mut img = Mat::new_rows_cols_with_default(240, 320, CV_8UC3, Scalar::new(40.0, 90.0, 140.0, 0.0)).unwrap();
        imgproc::rectangle(&mut img, opencv::core::Rect::new(20 + k as i32 * 6, 60, 50, 80), Scalar::new(250.0, 240.0, 230.0, 0.0), -1, imgproc::LINE_8, 0).unwrap();
        imgproc::circle(&mut img, opencv::core::Point::new(160, 200 - k as i32 * 3), 12, Scalar::all(10.0), -1, imgproc::LINE_AA, 0).unwrap();
        img
    })
}

/// FFmpeg's own path: frames as grey and their stamps, ms.
fn reference(path: &std::path::Path) -> Vec<(Mat, f64)> {
    let mut cap = videoio::VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
    let mut out = Vec::new();
    let mut m = Mat::default();
    while cap.read(&mut m).unwrap() && !m.empty() {
        let t = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap();
        let mut g = Mat::default();
        imgproc::cvt_color_def(&m, &mut g, imgproc::COLOR_BGR2GRAY).unwrap();
        out.push((g, t));
    }
    out
}

#[test]
fn a_variable_rate_h264_file_keeps_every_frame_stamp() {
    let dir = tempfile::tempdir().unwrap();
    let cfr = dir.path().join("cfr.mkv");
    let written = write_video(&cfr);
    let (bytes, moved) = retimed(&std::fs::read(&cfr).unwrap());
    assert_eq!(moved, N, "one block a frame");
    let vfr = dir.path().join("vfr.mkv");
    std::fs::write(&vfr, bytes).unwrap();

    // FFmpeg reads the new stamps but for the frames its decoder drains after
    // the last packet, which OpenCV stamps 0
    let want = reference(&vfr);
    assert_eq!(want.len(), N);
    let drained = want.iter().rev().take_while(|w| w.1 == 0.0).count();
    assert!(drained > 0, "libx264's B-frames leave frames to drain");
    for (k, (_, t)) in want.iter().enumerate().take(N - drained) {
        assert!((t - new_ms(k) as f64).abs() < 1e-6, "FFmpeg reads frame {k} at {t} ms, the new stamp is {}", new_ms(k));
    }

    // GStreamer's grey path: every frame at its own stamp, the drained ones too
    let mut src = VideoSource::open_file(vfr.to_str().unwrap(), None).unwrap();
    assert!(src.decodes_luma_by_gstreamer(), "{:?}", src.gstreamer_fallback());
    let (mut n, mut luma_err, mut bgr_err) = (0, 0.0, 0.0);
    while let Some(f) = src.next_frame() {
        let f = f.unwrap();
        assert!((f.t_s * 1e3 - new_ms(n) as f64).abs() < 1e-6, "frame {n}: t {} ms, its stamp {} ms", f.t_s * 1e3, new_ms(n));
        // the luma against the frame as written: as close as FFmpeg's BGR
        // round trip gets, or closer (that one reads 2 levels dark here)
        let (mean, max) = diff_stats(&f.gray, &written[n]);
        let (bgr_mean, bgr_max) = diff_stats(&want[n].0, &written[n]);
        assert!(mean <= bgr_mean + 0.05 && mean < 1.0 && max <= bgr_max + 2.0, "frame {n}: |Δ| from the frame written: mean {mean:.2}, max {max} (BGR path {bgr_mean:.2}, {bgr_max})");
        luma_err += mean / N as f64;
        bgr_err += bgr_mean / N as f64;
        n += 1;
    }
    assert_eq!(n, N);
    println!("|Δ| from the frames written, mean: GStreamer's luma {luma_err:.2}, FFmpeg's BGR {bgr_err:.2} grey levels");
    // stamps off a line from the first window on are the container's to keep: no warning
    assert_eq!(src.take_warnings(), Vec::<String>::new());

    // FFmpeg's BGR path, through the same time base: the same stamps but for
    // the drained frames, which follow one interval after the one before
    let mut bgr = VideoSource::open_file_via_ffmpeg(vfr.to_str().unwrap(), None).unwrap();
    assert!(!bgr.decodes_luma_by_gstreamer());
    let mut times = Vec::new();
    while let Some(f) = bgr.next_frame() {
        times.push(f.unwrap().t_s * 1e3);
    }
    assert_eq!(times.len(), N);
    for (k, t) in times.iter().enumerate().take(N - drained) {
        assert!((t - new_ms(k) as f64).abs() < 1e-6, "FFmpeg path, frame {k}: {t} ms");
    }
    let off: Vec<f64> = (N - drained..N).map(|k| times[k] - new_ms(k) as f64).collect();
    println!("FFmpeg path: the {drained} drained frames are off their stamps by {off:.3?} ms");
}

#[test]
fn a_file_cut_from_a_longer_recording_counts_from_its_first_frame_on_either_path() {
    // every block 1 s later, as in a file cut from a longer recording:
    // OpenCV's FFmpeg backend counts stamps from the stream's start, and so
    // does GStreamer's grey path
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.mkv");
    write_video(&path);
    let mut bytes = std::fs::read(&path).unwrap();
    for b in mkv_blocks(&bytes.clone()) {
        let at = b.stamp_at;
        let rel = i16::from_be_bytes([bytes[at], bytes[at + 1]]) + 1000;
        bytes[at..at + 2].copy_from_slice(&rel.to_be_bytes());
    }
    std::fs::write(&path, bytes).unwrap();
    let times = |mut src: VideoSource| {
        let mut t = Vec::new();
        while let Some(f) = src.next_frame() {
            t.push(f.unwrap().t_s);
        }
        t
    };
    let grey = VideoSource::open_file(path.to_str().unwrap(), None).unwrap();
    assert!(grey.decodes_luma_by_gstreamer());
    let (grey, bgr) = (times(grey), times(VideoSource::open_file_via_ffmpeg(path.to_str().unwrap(), None).unwrap()));
    assert_eq!((grey.len(), bgr.len()), (N, N));
    for (k, (g, b)) in grey.iter().zip(&bgr).enumerate() {
        // each on its line through the millisecond stamps (FFmpeg's without
        // its two drained frames), within 0.05 ms of frame / fps
        let t = k as f64 / FPS;
        assert!((g - t).abs() < 0.05e-3 && (b - t).abs() < 0.05e-3, "frame {k}: {g} s on the grey path, {b} s on FFmpeg's, {t} s by its slot");
    }
}
