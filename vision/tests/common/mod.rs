//! Helpers shared by the decoding tests.
#![allow(dead_code)]

use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};

/// Mean and largest |a − b|, grey levels.
pub fn diff_stats(a: &Mat, b: &Mat) -> (f64, f64) {
    let mut d = Mat::default();
    opencv::core::absdiff(a, b, &mut d).unwrap();
    let mut max = 0.0;
    opencv::core::min_max_loc(&d, None, Some(&mut max), None, None, &opencv::core::no_array()).unwrap();
    (opencv::core::mean_def(&d).unwrap()[0], max)
}

/// Writes the 320×240 BGR frames `draw(0..n)` with OpenCV's writer (FFmpeg)
/// as `fourcc` at `fps`; returns them in grey, as written.
pub fn write_clip(path: &std::path::Path, fourcc: [char; 4], fps: f64, n: usize, draw: impl Fn(usize) -> Mat) -> Vec<Mat> {
    let cc = videoio::VideoWriter::fourcc(fourcc[0], fourcc[1], fourcc[2], fourcc[3]).unwrap();
    let mut w = videoio::VideoWriter::new(path.to_str().unwrap(), cc, fps, Size::new(320, 240), true).unwrap();
    assert!(w.is_opened().unwrap());
    let mut written = Vec::new();
    for k in 0..n {
        let img = draw(k);
        w.write(&img).unwrap();
        let mut g = Mat::default();
        imgproc::cvt_color_def(&img, &mut g, imgproc::COLOR_BGR2GRAY).unwrap();
        written.push(g);
    }
    w.release().unwrap();
    written
}
