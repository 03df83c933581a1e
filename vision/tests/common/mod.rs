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

/// An EBML variable-size integer at `at`: (value without its marker, length).
pub fn ebml_vint(b: &[u8], at: usize) -> (u64, usize) {
    let len = b[at].leading_zeros() as usize + 1;
    assert!(len <= 8, "a vint at {at}");
    let mut v = (b[at] as u64) & ((1u64 << (8 - len)) - 1);
    for &x in &b[at + 1..at + len] {
        v = (v << 8) | x as u64;
    }
    (v, len)
}

/// The elements in `b[start..end]`: (id with its marker, data start, data end).
pub fn ebml_elements(b: &[u8], start: usize, end: usize) -> Vec<(u32, usize, usize)> {
    let mut out = Vec::new();
    let mut at = start;
    while at < end {
        let id_len = b[at].leading_zeros() as usize + 1;
        let id = b[at..at + id_len].iter().fold(0u32, |a, &x| (a << 8) | x as u32);
        let (size, size_len) = ebml_vint(b, at + id_len);
        let data = at + id_len + size_len;
        let stop = (data as u64 + size).min(end as u64) as usize;
        out.push((id, data, stop));
        at = stop;
    }
    out
}

/// A Matroska block (a SimpleBlock, or the Block of a BlockGroup).
pub struct MkvBlock {
    /// Its track number.
    pub track: u64,
    /// Its cluster's stamp, in the segment's ticks (ms by default).
    pub cluster_ticks: i64,
    /// Where its 16-bit stamp, relative to the cluster's, sits.
    pub stamp_at: usize,
    /// Its frame data: from after the stamp and flags to the block's end.
    pub payload: (usize, usize),
}

/// Every block of `mkv`, in file order.
pub fn mkv_blocks(mkv: &[u8]) -> Vec<MkvBlock> {
    const SEGMENT: u32 = 0x1853_8067;
    const CLUSTER: u32 = 0x1F43_B675;
    const TIMECODE: u32 = 0xE7;
    let mut out = Vec::new();
    for (_, s0, s1) in ebml_elements(mkv, 0, mkv.len()).into_iter().filter(|e| e.0 == SEGMENT) {
        for (_, c0, c1) in ebml_elements(mkv, s0, s1).into_iter().filter(|e| e.0 == CLUSTER) {
            let children = ebml_elements(mkv, c0, c1);
            let &(_, t0, t1) = children.iter().find(|e| e.0 == TIMECODE).expect("a cluster Timecode");
            let cluster_ticks = mkv[t0..t1].iter().fold(0i64, |a, &x| (a << 8) | x as i64);
            for &(id, b0, b1) in &children {
                let blocks = match id {
                    0xA3 => vec![(b0, b1)],
                    0xA0 => ebml_elements(mkv, b0, b1).into_iter().filter(|e| e.0 == 0xA1).map(|e| (e.1, e.2)).collect(),
                    _ => vec![],
                };
                for (d0, d1) in blocks {
                    let (track, len) = ebml_vint(mkv, d0);
                    out.push(MkvBlock { track, cluster_ticks, stamp_at: d0 + len, payload: (d0 + len + 3, d1) });
                }
            }
        }
    }
    out
}

/// The CodecPrivate data (the codec's set-up headers) of track `track` in
/// `mkv`: (start, end).
pub fn mkv_codec_private(mkv: &[u8], track: u64) -> Option<(usize, usize)> {
    const SEGMENT: u32 = 0x1853_8067;
    const TRACKS: u32 = 0x1654_AE6B;
    const TRACK_ENTRY: u32 = 0xAE;
    const TRACK_NUMBER: u32 = 0xD7;
    const CODEC_PRIVATE: u32 = 0x63A2;
    for (_, s0, s1) in ebml_elements(mkv, 0, mkv.len()).into_iter().filter(|e| e.0 == SEGMENT) {
        for (_, t0, t1) in ebml_elements(mkv, s0, s1).into_iter().filter(|e| e.0 == TRACKS) {
            for (_, e0, e1) in ebml_elements(mkv, t0, t1).into_iter().filter(|e| e.0 == TRACK_ENTRY) {
                let fields = ebml_elements(mkv, e0, e1);
                let number = fields.iter().find(|f| f.0 == TRACK_NUMBER).map(|f| mkv[f.1..f.2].iter().fold(0u64, |a, &x| (a << 8) | x as u64));
                if number == Some(track) {
                    return fields.iter().find(|f| f.0 == CODEC_PRIVATE).map(|f| (f.1, f.2));
                }
            }
        }
    }
    None
}
