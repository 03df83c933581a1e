//! Tag detection: the AprilTag C library (default) or OpenCV's aruco module,
//! both returning corners in OpenCV's pixel convention, ordered BL, BR, TR,
//! TL of the upright tag, filtered to the rig's ids.

use apriltag::{DetectorBuilder, Family, Image};
use nalgebra::Point2;
use opencv::core::{Mat, Ptr, Rect, Vector};
use opencv::prelude::*;

use crate::error::{check, Result, VisionError};

/// The AprilTag library reports corners +0.5 px off OpenCV's convention
/// (pixel centres at integers): measured +0.499/+0.503 px on rendered frames.
pub const APRILTAG_PIXEL_OFFSET: f64 = 0.5;

/// OpenCV's CORNER_REFINE_APRILTAG runs the AprilTag library's quad code and
/// inherits its half-pixel convention: measured against our AprilTag
/// corners on rendered frames, aruco's are +0.51/+0.32 px off before this
/// correction.
pub const ARUCO_APRILTAG_REFINE_OFFSET: f64 = 0.5;

/// One detected tag.
#[derive(Debug, Clone, PartialEq)]
pub struct TagDetection {
    /// Tag id.
    pub id: u32,
    /// Corners in OpenCV pixels, order BL, BR, TR, TL.
    pub corners_px: [Point2<f64>; 4],
    /// Decoding confidence: AprilTag's decision margin, 0 for aruco, and
    /// for a tag tracked from its edges ([`crate::refine`]) the contrast
    /// of its white and black cells in grey levels.
    pub margin: f64,
}

/// Which detector to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// AprilTag 3 C library (the `apriltag` crate).
    #[default]
    AprilTag,
    /// OpenCV 4.6 aruco with DICT_APRILTAG_36h11 and CORNER_REFINE_APRILTAG.
    Aruco,
}

/// Detector settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorConfig {
    /// Backend. Default AprilTag.
    pub backend: Backend,
    /// AprilTag `quad_decimate`: detect quads on an image this many times
    /// smaller, improving speed at a cost of pose accuracy and of the
    /// smallest detectable tag. Default 1 (full resolution; ROI tracking
    /// keeps it fast).
    pub decimate: f32,
    /// AprilTag `quad_sigma`: Gaussian blur before quad detection, px;
    /// helps noisy images, costs sharpness. Default 0.
    pub sigma: f32,
    /// AprilTag `refine_edges`: snap quad edges to strong gradients; cheap
    /// and more accurate with decimation. Default true.
    pub refine_edges: bool,
    /// AprilTag worker threads. Default 1 (the controller needs the rest).
    pub threads: u8,
    /// Maximum corrected bits accepted. More finds damaged tags but admits
    /// false positives. Default 1.
    pub max_hamming: usize,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self { backend: Backend::AprilTag, decimate: 1.0, sigma: 0.0, refine_edges: true, threads: 1, max_hamming: 1 }
    }
}

/// Largest AprilTag `quad_decimate`: beyond 8 a 640×480 image is 80×60
/// and no tag the rigs use is found (and the C library misbehaves).
pub const MAX_DECIMATE: f32 = 8.0;
/// Largest `quad_sigma`, px: more blurs every tag away.
pub const MAX_SIGMA_PX: f32 = 10.0;
/// Most corrected bits: tag36h11's minimum Hamming distance is 11, and the
/// C library's lookup tables grow steeply past 3.
pub const MAX_HAMMING: usize = 3;

impl DetectorConfig {
    /// Checks every field against its range.
    pub fn validate(&self) -> Result<()> {
        let d = self.decimate;
        check("DetectorConfig", "decimate", d as f64, "[1, 8]", (1.0..=MAX_DECIMATE).contains(&d))?;
        check("DetectorConfig", "sigma", self.sigma as f64, "[0, 10] px", (0.0..=MAX_SIGMA_PX).contains(&self.sigma))?;
        check("DetectorConfig", "threads", self.threads as f64, "[1, 255]", self.threads >= 1)?;
        check("DetectorConfig", "max_hamming", self.max_hamming as f64, "[0, 3]", self.max_hamming <= MAX_HAMMING)
    }
}

/// A configured detector.
pub struct Detector {
    cfg: DetectorConfig,
    april: Option<apriltag::Detector>,
    aruco: Option<(Ptr<opencv::aruco::Dictionary>, Ptr<opencv::aruco::DetectorParameters>)>,
    scratch: Option<Image>,
    /// Maps each pixel value as it is read ([`Detector::set_table`]).
    table: Option<Box<[u8; 256]>>,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector").field("cfg", &self.cfg).finish()
    }
}

fn other(e: impl std::fmt::Display) -> VisionError {
    VisionError::Other(e.to_string())
}

impl Detector {
    /// Builds the backend.
    pub fn new(cfg: DetectorConfig) -> Result<Self> {
        cfg.validate()?;
        let mut d = Self { cfg: cfg.clone(), april: None, aruco: None, scratch: None, table: None };
        match cfg.backend {
            Backend::AprilTag => {
                let mut det = DetectorBuilder::new().add_family_bits(Family::tag_36h11(), cfg.max_hamming).build().map_err(other)?;
                det.set_decimation(cfg.decimate);
                det.set_sigma(cfg.sigma);
                det.set_refine_edges(cfg.refine_edges);
                det.set_thread_number(cfg.threads);
                d.april = Some(det);
            }
            Backend::Aruco => {
                let dict = opencv::aruco::get_predefined_dictionary(opencv::aruco::PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_36h11)?;
                let mut params = opencv::aruco::DetectorParameters::create()?;
                params.set_corner_refinement_method(opencv::aruco::CORNER_REFINE_APRILTAG);
                d.aruco = Some((dict, params));
            }
        }
        Ok(d)
    }

    /// Changes the AprilTag quad decimation for the next calls.
    pub fn set_decimation(&mut self, decimate: f32) {
        if let Some(d) = self.april.as_mut() {
            if decimate >= 1.0 {
                d.set_decimation(decimate);
            }
        }
    }

    /// Maps every pixel value through `table` as the detector reads it
    /// (a gamma-encoded camera's values to linear light), or reads them as
    /// they are (None).
    pub fn set_table(&mut self, table: Option<[u8; 256]>) {
        self.table = table.map(Box::new);
    }

    /// The table set by [`Detector::set_table`].
    pub fn table(&self) -> Option<[u8; 256]> {
        self.table.as_deref().copied()
    }

    /// The settings.
    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }

    /// Detects tags in `gray` (CV_8UC1), optionally only inside `roi`.
    pub fn detect(&mut self, gray: &Mat, roi: Option<Rect>) -> Result<Vec<TagDetection>> {
        let full = Rect::new(0, 0, gray.cols(), gray.rows());
        let r = roi.map(|r| r & full).unwrap_or(full);
        if r.width < 8 || r.height < 8 {
            return Ok(Vec::new());
        }
        let view = Mat::roi(gray, r)?;
        let (ox, oy) = (r.x as f64, r.y as f64);
        match (self.cfg.backend, &self.table) {
            (Backend::AprilTag, _) => self.detect_april(&view, ox, oy),
            (Backend::Aruco, None) => self.detect_aruco(&view, ox, oy),
            (Backend::Aruco, Some(t)) => {
                let mut mapped = Mat::default();
                opencv::core::lut(&view, &Mat::from_slice(&t[..])?, &mut mapped)?;
                self.detect_aruco(&mapped, ox, oy)
            }
        }
    }

    /// Detects in several crops with one detector call: the crops are laid
    /// side by side in one mosaic (separated by mid-grey gaps), which saves
    /// the detector's fixed cost per call. Falls back to one call per crop
    /// for aruco.
    pub fn detect_rois(&mut self, gray: &Mat, rois: &[Rect]) -> Result<Vec<TagDetection>> {
        let full = Rect::new(0, 0, gray.cols(), gray.rows());
        let rois: Vec<Rect> = rois.iter().map(|r| *r & full).filter(|r| r.width >= 8 && r.height >= 8).collect();
        if self.cfg.backend != Backend::AprilTag || rois.len() <= 1 {
            let mut out = Vec::new();
            for r in &rois {
                out.extend(self.detect(gray, Some(*r))?);
            }
            return Ok(out);
        }
        const GAP: usize = 6;
        let w: usize = rois.iter().map(|r| r.width as usize + GAP).sum::<usize>() + GAP;
        let h: usize = rois.iter().map(|r| r.height as usize).max().unwrap_or(0) + 2 * GAP;
        let img = scratch(&mut self.scratch, w, h)?;
        let stride = img.stride();
        let dst = img.as_slice_mut();
        dst.fill(128);
        let mut offsets = Vec::with_capacity(rois.len());
        let mut x0 = GAP;
        for r in &rois {
            for y in 0..r.height as usize {
                let row = gray.at_row::<u8>(r.y + y as i32)?;
                let d = (y + GAP) * stride + x0;
                copy_row(&mut dst[d..d + r.width as usize], &row[r.x as usize..(r.x + r.width) as usize], self.table.as_deref());
            }
            offsets.push((x0, *r));
            x0 += r.width as usize + GAP;
        }
        let det = self.april.as_mut().ok_or_else(|| other("no AprilTag detector"))?;
        let mut out = Vec::new();
        for d in det.detect(img).iter() {
            // which crop the tag's centre lies in
            let cx = d.center()[0];
            let Some(&(mx, r)) = offsets.iter().find(|(mx, r)| cx >= *mx as f64 && cx < (*mx + r.width as usize) as f64) else { continue };
            out.push(from_apriltag(d, r.x as f64 - mx as f64, r.y as f64 - GAP as f64));
        }
        Ok(out)
    }

    fn detect_april(&mut self, view: &impl MatTraitConst, ox: f64, oy: f64) -> Result<Vec<TagDetection>> {
        let (w, h) = (view.cols() as usize, view.rows() as usize);
        let img = scratch(&mut self.scratch, w, h)?;
        let stride = img.stride();
        let dst = img.as_slice_mut();
        for y in 0..h {
            let row = view.at_row::<u8>(y as i32)?;
            copy_row(&mut dst[y * stride..y * stride + w], &row[..w], self.table.as_deref());
        }
        let det = self.april.as_mut().ok_or_else(|| other("no AprilTag detector"))?;
        let dets = det.detect(img);
        Ok(dets.iter().map(|d| from_apriltag(d, ox, oy)).collect())
    }

    fn detect_aruco(&mut self, view: &impl opencv::core::ToInputArray, ox: f64, oy: f64) -> Result<Vec<TagDetection>> {
        let (dict, params) = self.aruco.as_ref().ok_or_else(|| other("no aruco detector"))?;
        let mut corners = Vector::<Vector<opencv::core::Point2f>>::new();
        let mut ids = Vector::<i32>::new();
        let mut rejected = Vector::<Vector<opencv::core::Point2f>>::new();
        opencv::aruco::detect_markers(view, dict, &mut corners, &mut ids, params, &mut rejected)?;
        let mut out = Vec::with_capacity(ids.len());
        for (id, c) in ids.iter().zip(corners.iter()) {
            // aruco draws tag36h11 rotated 180° from AprilTag's images: its
            // TL, TR, BR, BL are the upright tag's BR, BL, TL, TR
            let p = |k: usize| -> Result<Point2<f64>> {
                let q = c.get(k)?;
                Ok(Point2::new(q.x as f64 - ARUCO_APRILTAG_REFINE_OFFSET + ox, q.y as f64 - ARUCO_APRILTAG_REFINE_OFFSET + oy))
            };
            out.push(TagDetection { id: id as u32, corners_px: [p(1)?, p(0)?, p(3)?, p(2)?], margin: 0.0 });
        }
        Ok(out)
    }
}

/// One row of pixels into the detector's image, mapped through `table` when set.
#[inline]
fn copy_row(dst: &mut [u8], src: &[u8], table: Option<&[u8; 256]>) {
    match table {
        None => dst.copy_from_slice(src),
        Some(t) => dst.iter_mut().zip(src).for_each(|(d, &s)| *d = t[usize::from(s)]),
    }
}

/// The detector's scratch image, reallocated only when the size changes.
fn scratch(slot: &mut Option<Image>, w: usize, h: usize) -> Result<&mut Image> {
    if !matches!(slot, Some(img) if img.width() == w && img.height() == h) {
        *slot = Some(Image::zeros_with_alignment(w, h, 96).map_err(other)?);
    }
    slot.as_mut().ok_or_else(|| other("scratch image"))
}

/// An AprilTag detection in OpenCV pixels of the full frame: the library's
/// +0.5 px removed, the crop's origin (ox, oy) added.
fn from_apriltag(d: &apriltag::Detection, ox: f64, oy: f64) -> TagDetection {
    let c = d.corners();
    let p = |k: usize| Point2::new(c[k][0] - APRILTAG_PIXEL_OFFSET + ox, c[k][1] - APRILTAG_PIXEL_OFFSET + oy);
    TagDetection { id: d.id() as u32, corners_px: [p(0), p(1), p(2), p(3)], margin: d.decision_margin() as f64 }
}

/// Keeps detections whose id is in `ids`, drops every id seen twice (we
/// cannot tell which is real) and quads that are degenerate or mirrored.
pub fn filter_detections(dets: Vec<TagDetection>, ids: &[u32]) -> Vec<TagDetection> {
    let mut counts = std::collections::HashMap::new();
    for d in &dets {
        *counts.entry(d.id).or_insert(0) += 1;
    }
    dets.into_iter()
        .filter(|d| ids.contains(&d.id) && counts[&d.id] == 1 && plausible_quad(&d.corners_px))
        .collect()
}

/// A convex quad with the upright tag's winding (BL→BR→TR→TL is
/// counter-clockwise on screen, i.e. negative signed area with y down) and
/// at least 4 px² of area.
pub fn plausible_quad(c: &[Point2<f64>; 4]) -> bool {
    let cross = |a: Point2<f64>, b: Point2<f64>, o: Point2<f64>| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let turns: Vec<f64> = (0..4).map(|k| cross(c[(k + 1) % 4], c[(k + 2) % 4], c[k])).collect();
    let area: f64 = (0..4).map(|k| c[k].x * c[(k + 1) % 4].y - c[(k + 1) % 4].x * c[k].y).sum::<f64>() * 0.5;
    turns.iter().all(|t| *t < 0.0) && area < -4.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(id: u32, x0: f64, s: f64) -> TagDetection {
        // BL, BR, TR, TL of an upright tag (y down in the image)
        let c = [Point2::new(x0, 100.0 + s), Point2::new(x0 + s, 100.0 + s), Point2::new(x0 + s, 100.0), Point2::new(x0, 100.0)];
        TagDetection { id, corners_px: c, margin: 50.0 }
    }

    #[test]
    fn stray_duplicate_and_impossible_tags_are_dropped() {
        let mut mirrored = quad(1, 300.0, 20.0);
        mirrored.corners_px.swap(0, 1);
        let dets = vec![quad(0, 10.0, 20.0), quad(7, 50.0, 20.0), quad(1, 100.0, 20.0), quad(1, 200.0, 20.0), quad(2, 400.0, 1.0), mirrored.clone()];
        let kept = filter_detections(dets, &[0, 1, 2]);
        // 7: not in the rig; 1: seen twice, cannot tell which is real; 2: 1 px², degenerate
        assert_eq!(kept.iter().map(|d| d.id).collect::<Vec<_>>(), vec![0]);
        assert!(plausible_quad(&quad(3, 0.0, 10.0).corners_px));
        assert!(!plausible_quad(&mirrored.corners_px));
    }
}
