//! The tracking pipeline: `Frame → TagDetection → AngleMeasurement →
//! StateEstimate`, with region-of-interest detection around the predicted
//! tags and full-frame fallback, the angle fit, and the Kalman filter with
//! an optional fixed-lag RTS smoother.
//!
//! The tracker is a state machine fed frames by its caller; it never reads
//! a clock, so a replay gives the same numbers every time.

use std::collections::VecDeque;

use nalgebra::Point2;
use opencv::core::Rect;
use opencv::prelude::*;

use crate::camera::CameraModel;
use crate::detect::{filter_detections, Detector, DetectorConfig, TagDetection};
use crate::error::{check, Result};
use crate::estimate::{rts_front, AxisFilter, MotionModel, Step};
use crate::cart_offset::CartOffsetFilter;
use crate::fit::{fit_cart_x, fit_rig, AngleMeasurement, CartOffset, FitConfig, FitFailure, FitFailureCounts, HeldPivot};
use crate::rig::Rig;
use crate::source::Frame;
use crate::refine::{track_tag, GrayView, RefineConfig};
use crate::tags::{TagBitmap, TAG36H11_BLACK_CELLS, TAG36H11_TOTAL_CELLS};

mod measure;
mod search;
mod smooth;

use search::LinearLight;
use smooth::{Chain, Pending, ThetaObs};

/// Tracker settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Detector settings.
    pub detector: DetectorConfig,
    /// Fit settings.
    pub fit: FitConfig,
    /// Detect in crops around the predicted tags (fast), falling back to the
    /// full frame when a predicted tag is missed. Default true.
    pub roi: bool,
    /// Crop margin around a predicted tag, as a fraction of its size in
    /// pixels, plus 2 px. Larger tolerates worse predictions, costs time.
    /// Default 0 (the printed tag's white margin is in the crop already).
    pub roi_padding: f64,
    /// AprilTag decimation inside the crops when every predicted tag's black
    /// square is at least `roi_decimate_min_px` wide: faster, and edge
    /// refinement keeps the corners accurate. Default 1.5.
    pub roi_decimate: f32,
    /// Smallest predicted tag side (black square, px) for `roi_decimate`;
    /// smaller tags are searched at full resolution. Default 24.
    pub roi_decimate_min_px: f64,
    /// While the rod tags are not all found (hidden, or the prediction
    /// drifted), the crops widen by this fraction of a tag's size per missed
    /// frame, up to `roi_widen_max`. Default 0.25.
    pub roi_widen_step: f64,
    /// Largest crop widening, as a fraction of a tag's size. Default 1.5.
    pub roi_widen_max: f64,
    /// While the rod tags are not all found, the whole frame is searched on
    /// the first such frame and then once every this many frames (the crops
    /// alone in between): a bounded cost while the tags are hidden. Until
    /// two frames have given a measurement, every frame whose crops miss is
    /// searched whole. 1 = every frame.
    /// Default 4.
    pub lost_search_every: usize,
    /// AprilTag decimation of the searches while a rod tag is missed, once
    /// the tracker has locked on: the widened crops and the full frame after
    /// the first (the first lock, and the first whole-frame search of each
    /// loss, use `detector.decimate`: a push on the cart blurs the tags for
    /// a frame or two, and at 2 the search missed them there, costing 2–4
    /// frames after one push in five in `sim`). Default 2.
    pub lost_search_decimate: f32,
    /// Motion model of the θ filter behind the smoother. Default constant
    /// jerk: it follows a ±45° swing at 2 Hz (`fast`) without the lag of
    /// constant acceleration, and smooths the slow presets at least as well
    /// (swept on `clean`, `blur` and `fast`).
    pub model: MotionModel,
    /// θ process noise density of the filter behind the smoother, rad²/s⁷
    /// (CJ), rad²/s⁵ (CA) or rad²/s³ (CV). Smaller smooths more. Default
    /// 10⁴ (CJ; 100 is the best CA value, 0.05 the best CV one).
    pub q_theta: f64,
    /// A second model (and its density) for the smoother's θ, run beside
    /// the first over the same window; each frame's θ and ω are the two
    /// smoothed estimates averaged by the likelihood of each model's
    /// innovations over the window. Default constant acceleration at 100:
    /// it keeps the steps in ω of a push, which constant jerk rounds off
    /// (`stress` θ 0.039° with constant jerk alone, 0.030° with both),
    /// while constant jerk keeps fast swings. The average starts once both
    /// filters have shrunk from their loose start to their base noise:
    /// before, a likelihood says how loose a filter still is, not how well
    /// its model fits (mixed from the first frame, the start of a fast
    /// blurred swing at 60 fps took the constant-acceleration model's lag:
    /// `whip60` ω 0.62 → 0.47°/s). None: the first model alone.
    pub second_model: Option<(MotionModel, f64)>,
    /// Motion model of the causal filter (live mode, the `causal` fields, ROI
    /// prediction). Default constant velocity.
    pub causal_model: MotionModel,
    /// θ process noise density of the causal filter. Larger follows fast
    /// motion with less lag and more noise. Default 3 (CV; best causal θ on `blur`).
    pub q_theta_causal: f64,
    /// x process noise density, m²/s³ (both x filters are CV). Default 2.
    pub q_x: f64,
    /// Frames of fixed-lag smoothing; 0 = causal (what live mode produces).
    /// Default 30.
    pub smoother_lag: usize,
    /// After this long without a measurement the estimate is NaN rather
    /// than a prediction, s. Default 0.5.
    pub max_coast_s: f64,
    /// Prior standard deviation of the cart offset (the pivot's x minus the
    /// cart tags' x as the rig places them), m. Smaller trusts the rig's
    /// cart-tag `dx` longer; it only matters until a few frames with two rod
    /// tags and a cart tag have measured the offset. Default 0.005.
    pub cart_offset_sigma_m: f64,
    /// Random-walk density of the cart offset, m²/s. Larger follows a tag
    /// that slips; smaller averages more frames. Default 1e-10 (10 µm/√s:
    /// the offset of a rig is a constant, but let it drift over minutes).
    pub cart_offset_q_m2_s: f64,
    /// Exposure time, s, for blur-aware detection; None: the rig's
    /// `exposure_ms`. A rod tag the crops miss whose predicted motion over
    /// the exposure is at least `deblur_min_px` is looked for again in its
    /// own crop with that motion blur undone ([`crate::deblur`]).
    pub exposure_s: Option<f64>,
    /// The smallest predicted blur, px, worth undoing. Default 3.
    pub deblur_min_px: f64,
    /// Track the tags from their predicted corners without the detector
    /// while every rod tag was found on the last frame ([`crate::refine`]):
    /// each edge is found near its prediction and the tag's bitmap checked
    /// through the fitted corners. A frame where any tag in view fails a
    /// check, or whose predicted blur is too long, goes to the detector's
    /// crops as before, and the detector's corners are then refined the
    /// same way where the edges' steps are sharp. None: the detector's
    /// corners on every frame.
    pub edge_tracking: Option<RefineConfig>,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            detector: DetectorConfig::default(),
            fit: FitConfig::default(),
            roi: true,
            roi_padding: 0.0,
            roi_decimate: 1.5,
            roi_decimate_min_px: 24.0,
            roi_widen_step: 0.25,
            roi_widen_max: 1.5,
            lost_search_every: 4,
            lost_search_decimate: 2.0,
            model: MotionModel::ConstantJerk,
            q_theta: 1e4,
            second_model: Some((MotionModel::ConstantAcceleration, 100.0)),
            causal_model: MotionModel::ConstantVelocity,
            q_theta_causal: 3.0,
            q_x: 2.0,
            smoother_lag: 30,
            max_coast_s: 0.5,
            cart_offset_sigma_m: 0.005,
            cart_offset_q_m2_s: 1e-10,
            exposure_s: None,
            deblur_min_px: 3.0,
            edge_tracking: Some(RefineConfig::default()),
        }
    }
}

impl TrackerConfig {
    /// Checks every field (and the detector's and fit's) against its range.
    pub fn validate(&self) -> Result<()> {
        let w = "TrackerConfig";
        let pos = |v: f64| v > 0.0 && v.is_finite();
        self.detector.validate()?;
        self.fit.validate()?;
        check(w, "roi_padding", self.roi_padding, "[0, 10]", (0.0..=10.0).contains(&self.roi_padding))?;
        check(w, "roi_decimate", self.roi_decimate as f64, "[1, 8]", (1.0..=crate::detect::MAX_DECIMATE).contains(&self.roi_decimate))?;
        check(w, "roi_decimate_min_px", self.roi_decimate_min_px, "[0, 10000] px", (0.0..=10_000.0).contains(&self.roi_decimate_min_px))?;
        check(w, "q_theta", self.q_theta, "(0, ∞), finite", pos(self.q_theta))?;
        if let Some((_, q)) = self.second_model {
            check(w, "second_model", q, "(0, ∞), finite", pos(q))?;
        }
        check(w, "q_theta_causal", self.q_theta_causal, "(0, ∞), finite", pos(self.q_theta_causal))?;
        check(w, "q_x", self.q_x, "(0, ∞), finite", pos(self.q_x))?;
        check(w, "smoother_lag", self.smoother_lag as f64, "[0, 10000] frames", self.smoother_lag <= 10_000)?;
        check(w, "max_coast_s", self.max_coast_s, "(0, 3600] s", self.max_coast_s > 0.0 && self.max_coast_s <= 3600.0)?;
        check(w, "cart_offset_sigma_m", self.cart_offset_sigma_m, "(0, 1] m", self.cart_offset_sigma_m > 0.0 && self.cart_offset_sigma_m <= 1.0)?;
        check(w, "cart_offset_q_m2_s", self.cart_offset_q_m2_s, "[0, 1] m²/s", (0.0..=1.0).contains(&self.cart_offset_q_m2_s))?;
        if let Some(e) = self.exposure_s {
            check(w, "exposure_s", e, "[0, 1] s", (0.0..=1.0).contains(&e))?;
        }
        check(w, "deblur_min_px", self.deblur_min_px, "(0, 1000] px", self.deblur_min_px > 0.0 && self.deblur_min_px <= 1000.0)?;
        if let Some(e) = &self.edge_tracking {
            e.validate()?;
        }
        Ok(())
    }
}

/// The state the causal filters predict for a time ([`Tracker::predict`]):
/// where the crops go, what deskews a rolling shutter and deblurs a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Angle from upright, rad.
    pub theta_rad: f64,
    /// Angular velocity, rad/s.
    pub omega_rad_s: f64,
    /// Cart (pivot) position, m.
    pub x_m: f64,
    /// Cart velocity, m/s.
    pub v_m_s: f64,
}

/// One frame's output.
#[derive(Debug, Clone, PartialEq)]
pub struct StateEstimate {
    /// Frame index in the input.
    pub frame: usize,
    /// Frame time, s.
    pub t_s: f64,
    /// θ, rad (NaN when nothing could be estimated).
    pub theta_rad: f64,
    /// ω, rad/s.
    pub omega_rad_s: f64,
    /// x, m (NaN when the rig cannot observe it).
    pub x_m: f64,
    /// v, m/s.
    pub v_m_s: f64,
    /// This frame's image produced a measurement.
    pub valid: bool,
    /// The raw fit of this frame, if any.
    pub measurement: Option<AngleMeasurement>,
    /// Tags accepted in this frame.
    pub detections: Vec<TagDetection>,
    /// Whether the ROI missed and the full frame was searched.
    pub full_frame: bool,
    /// The causal (filter) θ and ω of this frame, whatever the smoothing.
    pub causal: (f64, f64),
    /// With a rolling shutter, how the fit relates to the frame's time:
    /// see [`StateEstimate::camera_measurement`].
    pub rolling: Option<RollingShift>,
}

/// A rolling-shutter fit's offset in time and the causal velocities its
/// corners were deskewed with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollingShift {
    /// θ's offset from the frame's time, s (`rolling::time_offsets`' τ_θω).
    pub offset_s: f64,
    /// The causal ω the corners were moved back with, rad/s.
    pub omega_rad_s: f64,
    /// The causal v the corners were moved back with, m/s.
    pub v_m_s: f64,
}

impl StateEstimate {
    /// The fit as a measurement for a loop's observer, and the time it
    /// describes. With a global shutter, the fit at the frame's time. With
    /// a rolling one the corners were deskewed with the causal filter's
    /// predicted ω and v, which would carry that filter's noise into the
    /// observer (τ·δω on θ); the first-order shift is put back instead and
    /// the fit stamped at the frame's time plus θ's offset, where it
    /// measures θ without the causal ω (x is moved there along the causal
    /// v: its own offset differs).
    pub fn camera_measurement(&self) -> Option<(f64, AngleMeasurement)> {
        let m = self.measurement?;
        Some(match self.rolling {
            None => (self.t_s, m),
            Some(r) => (self.t_s + r.offset_s, AngleMeasurement { theta_rad: m.theta_rad + r.offset_s * r.omega_rad_s, x_m: m.x_m + r.offset_s * r.v_m_s, ..m }),
        })
    }
}

/// The tracker.
pub struct Tracker {
    rig: Rig,
    cam: CameraModel,
    cfg: TrackerConfig,
    detector: Detector,
    ids: Vec<u32>,
    theta: AxisFilter,
    /// The smoother's θ filter at the front of the window: each frame's θ
    /// enters it as the frame leaves the window, with the cart offsets known
    /// by then (see [`HeldPivot`]).
    theta_front: AxisFilter,
    /// The same for [`TrackerConfig::second_model`].
    theta_front_alt: Option<AxisFilter>,
    /// The chains of the last smoothed frame, less their first entry, for
    /// the next ([`Tracker::chain`]).
    chains: Option<(Chain, Option<Chain>)>,
    x: AxisFilter,
    theta_causal: AxisFilter,
    x_causal: AxisFilter,
    last_measurement_s: f64,
    last_x_measurement_s: f64,
    window: VecDeque<Pending>,
    full_frame_count: usize,
    /// Consecutive frames on which not every rod tag was found.
    misses: usize,
    /// Whether two frames have given a measurement (the filter has a speed,
    /// so the crops follow the rod): until then every frame whose crops
    /// miss is searched whole, at the detector's own decimation.
    locked: bool,
    /// Frames that gave a measurement, up to 2.
    measured_frames: u8,
    /// One per cart tag, indexed like `rig.cart_tags`.
    cart_offsets: Vec<CartOffsetFilter>,
    failures: FitFailureCounts,
    /// Each tag's bitmap, for edge tracking, indexed like `ids`.
    bitmaps: Vec<TagBitmap>,
    edge_tracked_count: usize,
    /// For a gamma-encoded camera (`[camera] gamma` ≠ 1): each pixel
    /// value's linear light, on the same 0–255 scale, as the edges are read
    /// (the detector and the deblurred crops get it rounded to 8 bits).
    /// Pixels are mapped as they are read; nothing is mapped ahead.
    linear: Option<Box<LinearLight>>,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker").field("cfg", &self.cfg).finish()
    }
}

impl Tracker {
    /// A tracker for a rig; the camera model comes from the rig.
    pub fn new(rig: &Rig, cfg: TrackerConfig) -> Result<Self> {
        rig.validate()?;
        cfg.validate()?;
        let ids: Vec<u32> = rig.tags.iter().map(|t| t.id).chain(rig.cart_tags.iter().map(|t| t.id)).collect();
        let bitmaps = ids.iter().map(|&id| crate::tags::tag36h11(id)).collect::<Result<Vec<_>>>()?;
        let linear = (rig.camera.gamma != 1.0).then(|| Box::new(LinearLight::new(rig.camera.gamma)));
        let mut detector = Detector::new(cfg.detector.clone())?;
        detector.set_table(linear.as_ref().map(|l| l.rounded));
        Ok(Self {
            cam: rig.camera_model(),
            rig: rig.clone(),
            detector,
            theta: AxisFilter::new(cfg.model, cfg.q_theta).loose_start(),
            theta_front: AxisFilter::new(cfg.model, cfg.q_theta).loose_start(),
            theta_front_alt: cfg.second_model.map(|(m, q)| AxisFilter::new(m, q).loose_start()),
            chains: None,
            x: AxisFilter::new(MotionModel::ConstantVelocity, cfg.q_x),
            theta_causal: AxisFilter::new(cfg.causal_model, cfg.q_theta_causal).adaptive(),
            x_causal: AxisFilter::new(MotionModel::ConstantVelocity, cfg.q_x),
            cart_offsets: vec![CartOffsetFilter::new(cfg.cart_offset_sigma_m, cfg.cart_offset_q_m2_s); rig.cart_tags.len()],
            cfg,
            ids,
            last_measurement_s: f64::NEG_INFINITY,
            last_x_measurement_s: f64::NEG_INFINITY,
            window: VecDeque::new(),
            full_frame_count: 0,
            misses: 0,
            locked: false,
            measured_frames: 0,
            failures: FitFailureCounts::default(),
            bitmaps,
            edge_tracked_count: 0,
            linear,
        })
    }

    /// Frames on which the ROI missed and the whole image was searched.
    pub fn full_frame_searches(&self) -> usize {
        self.full_frame_count
    }

    /// Frames whose tags were all tracked from their predicted edges,
    /// without the detector ([`TrackerConfig::edge_tracking`]).
    pub fn edge_tracked_frames(&self) -> usize {
        self.edge_tracked_count
    }

    /// Each cart tag's offset estimated so far (the pivot's x minus the x at
    /// which the rig's `dx` reprojects the tag), indexed like
    /// `rig.cart_tags`; None for a tag not yet seen beside two rod tags.
    pub fn cart_offsets(&self) -> Vec<Option<CartOffset>> {
        self.cart_offsets.iter().map(|f| f.estimate()).collect()
    }

    /// The cart tags (their ids and offsets) whose offset is larger than
    /// `tolerance_m` and clearly non-zero: their `dx` in the rig disagrees
    /// with the images.
    pub fn cart_tags_off_the_rig(&self, tolerance_m: f64) -> Vec<(u32, CartOffset)> {
        self.rig.cart_tags.iter().zip(&self.cart_offsets).filter(|(_, f)| f.disagrees_with_rig(tolerance_m)).filter_map(|(t, f)| f.estimate().map(|e| (t.id, e))).collect()
    }

    fn offsets_at(&self, t_s: f64) -> Vec<CartOffset> {
        self.cart_offsets.iter().map(|f| f.at(t_s)).collect()
    }

    /// Why the frames so far that gave no measurement gave none.
    pub fn fit_failures(&self) -> &FitFailureCounts {
        &self.failures
    }

    /// The fit's limit on the RMS residual, px.
    pub fn max_rms_px(&self) -> f64 {
        self.cfg.fit.max_rms_px
    }

    /// Why the frames without a measurement had none, over `frames`
    /// frames, as one line (its `Display`); None when every frame had one.
    pub fn fit_failure_summary(&self, frames: usize) -> Option<crate::fit::FitFailureSummary<'_>> {
        self.failures.summary(frames, self.max_rms_px())
    }

    /// The causal filters' state predicted to `t_s` (latency compensation).
    pub fn predict(&self, t_s: f64) -> Option<Prediction> {
        if !self.theta_causal.initialised() {
            return None;
        }
        let (theta_rad, omega_rad_s) = self.theta_causal.predicted(t_s);
        let (x_m, v_m_s) = self.x_causal.predicted(t_s);
        Some(Prediction { theta_rad, omega_rad_s, x_m, v_m_s })
    }

    /// At the end of the input: the estimates still in the smoother window.
    pub fn flush(&mut self) -> Vec<StateEstimate> {
        let mut out = Vec::new();
        while !self.window.is_empty() {
            out.push(self.smoothed_front());
        }
        out
    }
}

#[cfg(test)]
mod config_tests {
    use super::TrackerConfig;
    use crate::VisionError;

    #[test]
    fn configs_name_the_field_the_value_and_the_range() {
        assert!(TrackerConfig::default().validate().is_ok());
        let bad = |c: TrackerConfig| match c.validate() {
            Err(VisionError::OutOfRange(e)) => format!("{}.{} {} {}", e.what, e.field, e.value, e.allowed),
            other => panic!("{other:?}"),
        };
        let mut c = TrackerConfig::default();
        c.q_theta = f64::NAN;
        assert_eq!(bad(c), "TrackerConfig.q_theta NaN (0, ∞), finite");
        let mut c = TrackerConfig::default();
        c.detector.decimate = 1000.0;
        assert_eq!(bad(c), "DetectorConfig.decimate 1000 [1, 8]");
        let mut c = TrackerConfig::default();
        c.fit.max_rms_px = -1.0;
        assert_eq!(bad(c), "FitConfig.max_rms_px -1 (0, 100] px");
        let mut c = TrackerConfig::default();
        c.max_coast_s = f64::INFINITY;
        assert_eq!(bad(c), "TrackerConfig.max_coast_s inf (0, 3600] s");
        let mut c = TrackerConfig::default();
        c.detector.threads = 0;
        assert!(bad(c).contains("threads 0"));
    }
}
