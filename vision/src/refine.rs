//! Tracking a tag from its predicted corners, without the detector: each
//! edge of the black square is found along its normal near where the
//! tracker predicts it, the four fitted lines give the corners, and the
//! tag's own bitmap, read through the homography of those corners, checks
//! that the quad is that tag. A tracked frame then costs a few thousand
//! image samples instead of a detector call on the crops (AprilTag's
//! thresholding, segmentation and quad search are most of its time).
//! Anything doubtful (an edge not found along most of its length, a
//! mismatched bit, too little contrast, corners far from the prediction)
//! returns `None`, and the tracker falls back to the detector.
//!
//! Each edge point is the centroid of the intensity's derivative across
//! the edge, on the side of the strongest step of the right polarity
//! (white outside the black square, black inside): for a blurred edge that
//! is the centre of the blur, so a moving tag gives its mid-exposure
//! position, as the detector's corners do.

use nalgebra::{Matrix2, Matrix3, Point2, SMatrix, SVector, Vector2};
use opencv::core::Mat;
use opencv::prelude::*;

use crate::detect::TagDetection;
use crate::error::{check, Result};
use crate::tags::{TagBitmap, TAG36H11_BLACK_CELLS, TAG36H11_TOTAL_CELLS};

/// Settings of the edge search and the bitmap check.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineConfig {
    /// How far from the predicted edge to look, in cells of the tag (a
    /// cell is an eighth of the black square). Below one cell, so the
    /// black border's inner edge and the white margin's outer edge are
    /// never reached. The edge profile holds at most 15.5 px each side, so
    /// cells over 20 px search less. Default 0.75.
    pub search_cells: f64,
    /// Fraction of an edge's samples that must find it. Default 0.7.
    pub min_edge_fraction: f64,
    /// Least step across an edge, grey levels (of linear light for a
    /// gamma-encoded camera, as the tracker reads it). Default 12.
    pub min_step: f64,
    /// Most cells of the black border and the 6×6 data that may read
    /// wrong (of 64). Default 2.
    pub max_bad_cells: usize,
    /// Least difference between the tag's white and black cells, grey
    /// levels (of linear light, as `min_step`). Default 30.
    pub min_contrast: f64,
    /// Longest motion blur, in cells, of a tag followed by its edges, both
    /// as the tracker predicts it and as the edges' steps measure it (their
    /// median width over a sharp step's); a longer one goes to the detector
    /// (and its deblurring). Default 0.35: on `fast` (seeds 1–3) 0.5 cost ω
    /// 0.06°/s RMS, and 0.2 gained nothing over 0.35.
    pub max_blur_cells: f64,
}

impl RefineConfig {
    /// Checks every field against its range.
    pub fn validate(&self) -> Result<()> {
        let w = "RefineConfig";
        check(w, "search_cells", self.search_cells, "(0, 1) cells", self.search_cells > 0.0 && self.search_cells < 1.0)?;
        check(w, "min_edge_fraction", self.min_edge_fraction, "(0, 1]", self.min_edge_fraction > 0.0 && self.min_edge_fraction <= 1.0)?;
        check(w, "min_step", self.min_step, "[0, 255] grey levels", (0.0..=255.0).contains(&self.min_step))?;
        check(w, "max_bad_cells", self.max_bad_cells as f64, "[0, 64] cells", self.max_bad_cells <= 64)?;
        check(w, "min_contrast", self.min_contrast, "[0, 255] grey levels", (0.0..=255.0).contains(&self.min_contrast))?;
        check(w, "max_blur_cells", self.max_blur_cells, "[0, 8] cells", (0.0..=8.0).contains(&self.max_blur_cells))
    }
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self { search_cells: 0.75, min_edge_fraction: 0.7, min_step: 12.0, max_bad_cells: 2, min_contrast: 30.0, max_blur_cells: 0.35 }
    }
}

/// An 8-bit grey image as rows of bytes, for sampling.
pub struct GrayView<'a> {
    data: &'a [u8],
    stride: usize,
    w: usize,
    h: usize,
    /// Each pixel value's meaning (linear light for a gamma-encoded
    /// camera); None: the value itself.
    table: Option<&'a [f64; 256]>,
}

impl<'a> GrayView<'a> {
    /// A view of a CV_8UC1 `Mat` of at least 2×2 pixels, its rows padded
    /// or not (a crop of a larger image, a row stride from a ROS message);
    /// `None` for any other.
    pub fn new(m: &'a Mat) -> Option<Self> {
        if m.typ() != opencv::core::CV_8UC1 || m.cols() < 2 || m.rows() < 2 || m.data().is_null() {
            return None;
        }
        let (w, h) = (m.cols() as usize, m.rows() as usize);
        let stride = m.step1(0).ok()?;
        if stride < w {
            return None;
        }
        // SAFETY: a Mat's pixels run from `data()` over `rows` rows of
        // `step1(0)` bytes (1-byte elements), the last row `cols` long; the
        // slice lives as long as the borrow of `m`.
        let data = unsafe { std::slice::from_raw_parts(m.data(), (h - 1) * stride + w) };
        Some(Self { data, stride, w, h, table: None })
    }

    /// The same view, each pixel value read through `table` (see
    /// `Tracker`'s linear light for a gamma-encoded camera).
    pub fn with_table(self, table: Option<&'a [f64; 256]>) -> Self {
        Self { table, ..self }
    }

    #[inline]
    fn at(&self, i: usize) -> f64 {
        match self.table {
            None => f64::from(self.data[i]),
            Some(t) => t[usize::from(self.data[i])],
        }
    }

    /// Bilinear sample at (x, y), OpenCV pixel centres; `None` outside.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0 && x <= (self.w - 1) as f64 && y <= (self.h - 1) as f64) {
            return None;
        }
        let (x0, y0) = ((x as usize).min(self.w - 2), (y as usize).min(self.h - 2));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let i = y0 * self.stride + x0;
        let (a, b) = (self.at(i), self.at(i + 1));
        let (c, d) = (self.at(i + self.stride), self.at(i + self.stride + 1));
        Some((a + (b - a) * fx) * (1.0 - fy) + (c + (d - c) * fx) * fy)
    }
}

/// Step along the normal between profile samples, px.
const STEP_PX: f64 = 0.5;

/// Widest step along the normal, px, of an edge not smeared by motion, as
/// [`edge_point`] measures it (bilinear samples 0.5 px apart, the
/// derivative above a tenth of its peak): 2.5 px is the median and 90th
/// percentile of a sharp edge on `clean`, `noisy`, `far` and `stress`, and
/// a 0.7 px defocus (`vision/tests/edge_tracking.rs`) adds about 1 px,
/// which a blur of its own should not refuse.
const SHARP_STEP_PX: f64 = 3.5;

/// One point on an edge: the derivative's centroid along the normal from
/// `p` (outward `n`) within ±`range` px, the step's size and its width
/// along the normal, px; `None` if no step of the right polarity reaches
/// `min_step`.
fn edge_point(img: &GrayView, p: Point2<f64>, n: Vector2<f64>, range: f64, min_step: f64) -> Option<(Point2<f64>, f64, f64)> {
    // at most 31 samples each side (±15.5 px), so the profile stays centred
    let mut prof = [0.0f64; 63];
    let k = ((range / STEP_PX).ceil() as usize).min(prof.len() / 2);
    let m = 2 * k + 1;
    for (i, v) in prof.iter_mut().enumerate().take(m) {
        let s = (i as f64 - k as f64) * STEP_PX;
        *v = img.sample(p.x + s * n.x, p.y + s * n.y)?;
    }
    // derivative between samples i and i+1, positive when brighter outward
    let d = |i: usize| prof[i + 1] - prof[i];
    let best = (0..m - 1).max_by(|&a, &b| d(a).total_cmp(&d(b)))?;
    let peak = d(best);
    if peak <= 0.0 {
        return None;
    }
    // the step: the run of positive derivative around the peak
    let (mut lo, mut hi) = (best, best);
    while lo > 0 && d(lo - 1) > 0.1 * peak {
        lo -= 1;
    }
    while hi + 2 < m && d(hi + 1) > 0.1 * peak {
        hi += 1;
    }
    let (mut sw, mut sws) = (0.0, 0.0);
    for i in lo..=hi {
        let s = (i as f64 - k as f64 + 0.5) * STEP_PX;
        sw += d(i);
        sws += d(i) * s;
    }
    if sw < min_step {
        return None;
    }
    let s = sws / sw;
    Some((p + s * n, sw, (hi - lo + 1) as f64 * STEP_PX))
}

/// A line through weighted points, as (point on it, unit direction), by
/// total least squares; `None` for fewer than two points.
fn fit_line(pts: &[(Point2<f64>, f64)]) -> Option<(Point2<f64>, Vector2<f64>)> {
    let w: f64 = pts.iter().map(|p| p.1).sum();
    if pts.len() < 2 || w <= 0.0 {
        return None;
    }
    let c = pts.iter().fold(Vector2::zeros(), |a, p| a + p.1 * p.0.coords) / w;
    let mut s = Matrix2::zeros();
    for (p, wi) in pts {
        let r = p.coords - c;
        s += *wi * r * r.transpose();
    }
    // the scatter's major axis, in closed form
    let phi = 0.5 * (2.0 * s[(0, 1)]).atan2(s[(0, 0)] - s[(1, 1)]);
    Some((Point2::from(c), Vector2::new(phi.cos(), phi.sin())))
}

fn intersect(a: &(Point2<f64>, Vector2<f64>), b: &(Point2<f64>, Vector2<f64>)) -> Option<Point2<f64>> {
    let m = Matrix2::new(a.1.x, -b.1.x, a.1.y, -b.1.y);
    let t = m.try_inverse()? * (b.0 - a.0);
    Some(a.0 + t.x * a.1)
}

/// The four edge lines of the quad `c` (BL, BR, TR, TL), each found within
/// ±`range` px of where `c` puts it; `None` if an edge is not found, or if
/// its steps' median width exceeds `max_width` px (a blurred edge).
fn edges(img: &GrayView, c: &[Point2<f64>; 4], range: f64, max_width: f64, cfg: &RefineConfig) -> Option<[(Point2<f64>, Vector2<f64>); 4]> {
    let centre = Point2::from(c.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / 4.0);
    let mut lines = [(Point2::origin(), Vector2::zeros()); 4];
    let mut pts = Vec::with_capacity(32);
    let mut widths = Vec::with_capacity(32);
    for e in 0..4 {
        let (a, b) = (c[e], c[(e + 1) % 4]);
        let len = (b - a).norm();
        let u = (b - a) / len;
        let mut n = Vector2::new(u.y, -u.x);
        if n.dot(&(a - centre)) < 0.0 {
            n = -n;
        }
        // samples over the middle 80 %: the corners' neighbourhoods mix two edges
        let m = ((len / 2.0).round() as usize).clamp(4, 32);
        pts.clear();
        widths.clear();
        for j in 0..m {
            let t = 0.1 + 0.8 * (j as f64 + 0.5) / m as f64;
            if let Some((q, w, width)) = edge_point(img, a + t * len * u, n, range, cfg.min_step) {
                pts.push((q, w));
                widths.push(width);
            }
        }
        if (pts.len() as f64) < cfg.min_edge_fraction * m as f64 {
            return None;
        }
        widths.sort_by(f64::total_cmp);
        if widths[widths.len() / 2] > max_width {
            return None;
        }
        let mut line = fit_line(&pts)?;
        // one pass without the points more than half a pixel off the line
        let off = |p: &Point2<f64>, l: &(Point2<f64>, Vector2<f64>)| {
            let r = p - l.0;
            (r.x * l.1.y - r.y * l.1.x).abs()
        };
        let before = pts.len();
        pts.retain(|(p, _)| off(p, &line) <= 0.5);
        if pts.len() < before {
            if (pts.len() as f64) < cfg.min_edge_fraction * m as f64 {
                return None;
            }
            line = fit_line(&pts)?;
        }
        lines[e] = line;
    }
    Some(lines)
}

/// The homography taking tag-cell coordinates (column, row across the
/// 10-cell image, row 0 at the top) to pixels, from the black square's
/// corners BL, BR, TR, TL.
fn homography(c: &[Point2<f64>; 4]) -> Option<Matrix3<f64>> {
    let (lo, hi) = (1.0, (TAG36H11_TOTAL_CELLS - 1) as f64);
    let src = [(lo, hi), (hi, hi), (hi, lo), (lo, lo)];
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for (i, ((u, v), p)) in src.iter().zip(c).enumerate() {
        a.row_mut(2 * i).copy_from_slice(&[*u, *v, 1.0, 0.0, 0.0, 0.0, -u * p.x, -v * p.x]);
        a.row_mut(2 * i + 1).copy_from_slice(&[0.0, 0.0, 0.0, *u, *v, 1.0, -u * p.y, -v * p.y]);
        b[2 * i] = p.x;
        b[2 * i + 1] = p.y;
    }
    let h = a.lu().solve(&b)?;
    Some(Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0))
}

/// White–black contrast of the tag's cells read through `h`, if at most
/// `cfg.max_bad_cells` of the black border's and data's 64 cells read wrong
/// and the contrast reaches `cfg.min_contrast`.
fn check_bitmap(img: &GrayView, h: &Matrix3<f64>, bits: &TagBitmap, cfg: &RefineConfig) -> Option<f64> {
    let n = TAG36H11_TOTAL_CELLS;
    let mut vals = [0.0f64; 64];
    let (mut sw, mut nw, mut sb, mut nb) = (0.0, 0, 0.0, 0);
    let mut k = 0;
    for row in 1..n - 1 {
        for col in 1..n - 1 {
            let q = h * nalgebra::Vector3::new(col as f64 + 0.5, row as f64 + 0.5, 1.0);
            let v = img.sample(q.x / q.z, q.y / q.z)?;
            vals[k] = v;
            k += 1;
            if bits.white(row, col) {
                sw += v;
                nw += 1;
            } else {
                sb += v;
                nb += 1;
            }
        }
    }
    if nw == 0 || nb == 0 {
        return None;
    }
    let (white, black) = (sw / nw as f64, sb / nb as f64);
    let contrast = white - black;
    if contrast < cfg.min_contrast {
        return None;
    }
    let thr = 0.5 * (white + black);
    let mut bad = 0;
    k = 0;
    for row in 1..n - 1 {
        for col in 1..n - 1 {
            if (vals[k] > thr) != bits.white(row, col) {
                bad += 1;
            }
            k += 1;
        }
    }
    (bad <= cfg.max_bad_cells).then_some(contrast)
}

/// The tag `bits` found from its predicted black-square corners
/// `predicted` (BL, BR, TR, TL, OpenCV pixels), or `None` when any check
/// fails (a step along an edge measured wider than a sharp one by more
/// than `cfg.max_blur_cells` is one), and for a tag under 12 px across
/// (cells under 1.5 px: too few pixels per edge). The detection's `margin`
/// is the white–black contrast of its cells, in grey levels.
pub fn track_tag(img: &GrayView, predicted: &[Point2<f64>; 4], bits: &TagBitmap, cfg: &RefineConfig) -> Option<TagDetection> {
    let side = (0..4).map(|e| (predicted[(e + 1) % 4] - predicted[e]).norm()).fold(f64::INFINITY, f64::min);
    let cell = side / TAG36H11_BLACK_CELLS as f64;
    if !(cell >= 1.5) {
        return None;
    }
    let range = cfg.search_cells * cell;
    // wide around the prediction, then narrow around the first fit (but
    // never under 1.5 px: a sharp edge's step spans two pixels)
    // a step wider than a sharp one by more than the blur allowed is a
    // smeared edge: the first pass's window is wide enough to see it
    let max_width = SHARP_STEP_PX + cfg.max_blur_cells * cell;
    let mut c = *predicted;
    for (pass, range) in [range, (0.4 * cell).max(1.5).min(range)].into_iter().enumerate() {
        let l = edges(img, &c, range, if pass == 0 { max_width } else { f64::INFINITY }, cfg)?;
        c = [intersect(&l[3], &l[0])?, intersect(&l[0], &l[1])?, intersect(&l[1], &l[2])?, intersect(&l[2], &l[3])?];
    }
    if c.iter().zip(predicted).any(|(a, b)| (a - b).norm() > range + cell) || !crate::detect::plausible_quad(&c) {
        return None;
    }
    let h = homography(&c)?;
    let contrast = check_bitmap(img, &h, bits, cfg)?;
    Some(TagDetection { id: bits.id, corners_px: c, margin: contrast })
}

/// A view of `m` for [`track_tag`]; an error for an image that is not
/// 8-bit grey.
pub fn view(m: &Mat) -> Result<GrayView<'_>> {
    GrayView::new(m).ok_or_else(|| crate::error::VisionError::Other("a tracked frame must be an 8-bit grey image of at least 2×2 pixels".into()))
}
