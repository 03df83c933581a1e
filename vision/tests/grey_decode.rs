//! MJPG files are decoded straight to grey from their JPEG packets; the
//! frames and stamps match OpenCV's own BGR path (FFmpeg decode, then
//! cvtColor), which is kept for every other codec.
use opencv::core::{Mat, Scalar, Size, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use pendulum_vision::source::{FrameSource, VideoSource};

/// Writes `n` colourful 320×240 frames with OpenCV's writer.
fn write_video(path: &std::path::Path, fourcc: [char; 4], n: usize) {
    let cc = videoio::VideoWriter::fourcc(fourcc[0], fourcc[1], fourcc[2], fourcc[3]).unwrap();
    let mut w = videoio::VideoWriter::new(path.to_str().unwrap(), cc, 60.0, Size::new(320, 240), true).unwrap();
    assert!(w.is_opened().unwrap());
    for k in 0..n {
        let mut img = Mat::new_rows_cols_with_default(240, 320, CV_8UC3, Scalar::all(0.0)).unwrap();
        for y in 0..240 {
            for x in 0..320 {
                let p = img.at_2d_mut::<opencv::core::Vec3b>(y, x).unwrap();
                *p = opencv::core::Vec3b::from([(x as usize + 3 * k) as u8, (y * 2) as u8, ((x ^ y) as usize * 7 + k) as u8]);
            }
        }
        imgproc::rectangle(&mut img, opencv::core::Rect::new(40 + k as i32 * 4, 60, 60, 60), Scalar::new(255.0, 255.0, 255.0, 0.0), -1, imgproc::LINE_8, 0).unwrap();
        w.write(&img).unwrap();
    }
    w.release().unwrap();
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

fn mean_abs_diff(a: &Mat, b: &Mat) -> f64 {
    let mut d = Mat::default();
    opencv::core::absdiff(a, b, &mut d).unwrap();
    opencv::core::mean_def(&d).unwrap()[0]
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
        let mut n = 0;
        while let Some(f) = src.next_frame() {
            let f = f.unwrap();
            assert_eq!(f.index, n);
            assert_eq!(f.gray.typ(), opencv::core::CV_8UC1);
            assert_eq!((f.gray.cols(), f.gray.rows()), (320, 240));
            // the JPEG's Y plane against BGR → grey: the same image to rounding
            let d = mean_abs_diff(&f.gray, &want[n]);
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
fn h264_with_b_frames_keeps_its_times_to_the_last_drained_frame() {
    // libx264 (OpenCV's FFmpeg writer) reorders frames; the decoder gives the
    // last ones after the final packet, which OpenCV stamps 0: they take the
    // next slots on the line, with no warning
    let dir = tempfile::tempdir().unwrap();
    for (name, cc, tol_s) in [("h.mp4", ['a', 'v', 'c', '1'], 1e-6), ("h.mkv", ['H', '2', '6', '4'], 0.05e-3)] {
        let path = dir.path().join(name);
        write_video(&path, cc, 40);
        let want = reference(&path);
        assert_eq!(want.len(), 40, "{name}");
        let mut src = VideoSource::open_file(path.to_str().unwrap(), None).unwrap();
        let mut n = 0;
        while let Some(f) = src.next_frame() {
            let f = f.unwrap();
            assert!(mean_abs_diff(&f.gray, &want[n]) < 1e-9, "{name} frame {n}");
            assert!((f.t_s - n as f64 / 60.0).abs() < tol_s, "{name} frame {n}: t {}", f.t_s);
            n += 1;
        }
        assert_eq!(n, 40, "{name}");
        assert_eq!(src.take_warnings(), Vec::<String>::new(), "{name}");
    }
}
