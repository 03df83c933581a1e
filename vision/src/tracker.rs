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
    /// the tracker has locked on: the widened crops and the full frame (the
    /// first lock uses `detector.decimate`). Default 2.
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
    /// while constant jerk keeps fast swings. None: the first model alone.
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

/// A rolling shutter's fit: corners deskewed at the causal filter's
/// predicted ω and v, and the fit's offsets in time
/// ([`crate::rolling::time_offsets`]). Each filter is updated with the fit
/// as a measurement τ after the frame's time (its own axis's τ), that is
/// with the first-order shift the deskewing took out put back: the
/// deskewed corners are the linearisation, the filter's gain the model.
#[derive(Debug, Clone, Copy)]
struct RollingFit {
    omega: f64,
    v: f64,
    offsets: [[f64; 2]; 2],
}

impl RollingFit {
    /// θ's measurement and offset for the θ filter.
    fn theta(&self, theta: f64) -> (f64, f64) {
        let tau = self.offsets[0][0];
        (theta + tau * self.omega, tau)
    }

    /// x's measurement and offset for the x filter.
    fn x(&self, x: f64) -> (f64, f64) {
        let tau = self.offsets[1][1];
        (x + tau * self.v, tau)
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

/// θ's filter run over the smoother's window: each entry's step and the
/// log-likelihood of its innovation, and the filter after the last.
struct Chain {
    steps: VecDeque<Step>,
    lls: VecDeque<f64>,
    end: AxisFilter,
}

impl Chain {
    fn pop_front(&mut self) {
        self.steps.pop_front();
        self.lls.pop_front();
    }
}

struct Pending {
    est: StateEstimate,
    steps: Option<(Step, Step)>,
    /// The frame's θ measurement as the smoother's filter takes it.
    theta_obs: Option<ThetaObs>,
}

/// One θ measurement waiting in the smoother's window.
struct ThetaObs {
    theta_rad: f64,
    var_rad2: f64,
    /// Set when θ leant on the cart tags' offsets (one rod tag): redone
    /// with the offsets known when the frame leaves the window.
    held: Option<HeldPivot>,
}

impl ThetaObs {
    /// (θ, variance) with the cart tags' offsets `offsets`.
    fn with_offsets(&self, offsets: &[CartOffset]) -> (f64, f64) {
        match &self.held {
            Some(h) => {
                let (theta, _, cov) = h.redo(self.theta_rad, offsets);
                (theta, cov[(0, 0)])
            }
            None => (self.theta_rad, self.var_rad2),
        }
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

/// A gamma-encoded camera's pixel values in linear light, 255·(v/255)^gamma:
/// exact, and rounded to 8 bits.
struct LinearLight {
    exact: [f64; 256],
    rounded: [u8; 256],
}

impl LinearLight {
    fn new(gamma: f64) -> Self {
        let exact: [f64; 256] = std::array::from_fn(|v| 255.0 * (v as f64 / 255.0).powf(gamma));
        let rounded = exact.map(|l| l.round().clamp(0.0, 255.0) as u8);
        Self { exact, rounded }
    }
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

    /// The state predicted to `t_s` (latency compensation): (θ, ω, x, v).
    pub fn predict(&self, t_s: f64) -> Option<(f64, f64, f64, f64)> {
        if !self.theta_causal.initialised() {
            return None;
        }
        let (th, w) = self.theta_causal.predicted(t_s);
        let (x, v) = self.x_causal.predicted(t_s);
        Some((th, w, x, v))
    }

    /// The x at which the rig's `dx` places cart tag `i` when the pivot is
    /// at `x`: its offset (learned so far, else 0) away.
    fn cart_tag_x(&self, i: usize, x: f64) -> f64 {
        x - self.cart_offsets[i].estimate().map_or(0.0, |o| o.offset_m)
    }

    /// Crops around each predicted tag (printed area plus padding), merged
    /// where they overlap, clipped to the image.
    fn rois(&self, theta: f64, x: f64, padding: f64) -> (Vec<Rect>, f64) {
        let mut smallest = f64::INFINITY;
        for t in &self.rig.tags {
            let c: Vec<_> = self.rig.rod_tag_corners(t, theta, x).iter().filter_map(|w| self.cam.project(w)).collect();
            if c.len() == 4 {
                smallest = smallest.min((c[1] - c[0]).norm().min((c[3] - c[0]).norm()));
            }
        }
        let margin = TAG36H11_TOTAL_CELLS as f64 / TAG36H11_BLACK_CELLS as f64;
        let mut quads: Vec<[Point2<f64>; 4]> = Vec::new();
        let mut push = |world: [nalgebra::Point3<f64>; 4]| {
            let px: Vec<_> = world.iter().filter_map(|w| self.cam.project(w)).collect();
            if px.len() == 4 {
                quads.push([px[0], px[1], px[2], px[3]]);
            }
        };
        for t in &self.rig.tags {
            push(self.rig.rod_tag_corners(&crate::rig::RodTag { size: t.size * margin, ..t.clone() }, theta, x));
        }
        // each cart tag is its offset away from where the rig puts it relative to the pivot
        for (i, t) in self.rig.cart_tags.iter().enumerate() {
            push(self.rig.cart_tag_corners(&crate::rig::CartTag { size: t.size * margin, ..t.clone() }, self.cart_tag_x(i, x)));
        }
        let (w, h) = (self.cam.width as f64, self.cam.height as f64);
        let mut boxes: Vec<[f64; 4]> = quads
            .iter()
            .map(|q| {
                let (x0, x1) = q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
                let (y0, y1) = q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
                let pad = padding * (x1 - x0).max(y1 - y0) + 2.0;
                [(x0 - pad).max(0.0), (y0 - pad).max(0.0), (x1 + pad).min(w), (y1 + pad).min(h)]
            })
            .filter(|b| b[2] > b[0] && b[3] > b[1])
            .collect();
        // merge overlapping boxes until none overlap
        let mut merged = true;
        while merged {
            merged = false;
            'outer: for i in 0..boxes.len() {
                for j in i + 1..boxes.len() {
                    let (a, b) = (boxes[i], boxes[j]);
                    if a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3] {
                        boxes[i] = [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])];
                        boxes.remove(j);
                        merged = true;
                        break 'outer;
                    }
                }
            }
        }
        (boxes.iter().map(|b| Rect::new(b[0] as i32, b[1] as i32, (b[2] - b[0]).ceil() as i32, (b[3] - b[1]).ceil() as i32)).collect(), smallest)
    }

    /// The rig's tags in the frame, and whether the whole frame was
    /// searched. Tags followed by their edges when they can be
    /// ([`Tracker::edge_tracked`]); otherwise the detector's
    /// ([`Tracker::detected`]), their corners then refined by their edges.
    fn detect(&mut self, frame: &Frame, prediction: Option<(f64, f64)>) -> Result<(Vec<TagDetection>, bool)> {
        if self.cfg.roi && self.misses == 0 {
            if let Some(dets) = self.edge_tracked(frame) {
                self.edge_tracked_count += 1;
                return Ok((dets, false));
            }
        }
        let (dets, full_frame) = self.detected(frame, prediction)?;
        Ok((self.refined(frame, dets), full_frame))
    }

    /// The detector's tags, and whether the whole frame was searched.
    /// Crops around the predicted tags first; while they do not give every
    /// rod tag, the crops widen frame by frame and the whole frame
    /// (decimated) is searched on the first such frame and then every
    /// `lost_search_every` frames, so hidden tags cost a bounded time.
    fn detected(&mut self, frame: &Frame, prediction: Option<(f64, f64)>) -> Result<(Vec<TagDetection>, bool)> {
        let expected = self.rig.tags.len();
        let rod_tags = |dets: &[TagDetection], rig: &Rig| dets.iter().filter(|d| rig.tags.iter().any(|t| t.id == d.id)).count();
        let mut in_crops = Vec::new();
        let every = self.cfg.lost_search_every.max(1);
        // a frame whose full-frame search is due skips the widened crops:
        // the decimated whole frame holds all they would find
        let full_due = self.locked && self.misses > 0 && self.misses % every == 0;
        if self.cfg.roi && !full_due {
            if let Some((theta, x)) = prediction {
                let widen = (self.cfg.roi_widen_step * self.misses as f64).min(self.cfg.roi_widen_max);
                let (rois, smallest_px) = self.rois(theta, x, self.cfg.roi_padding + widen);
                if !rois.is_empty() {
                    let decimate = if smallest_px < self.cfg.roi_decimate_min_px {
                        1.0
                    } else if self.misses > 0 && self.locked {
                        self.cfg.lost_search_decimate
                    } else {
                        self.cfg.roi_decimate
                    };
                    self.detector.set_decimation(decimate.max(self.cfg.detector.decimate));
                    let dets = self.detector.detect_rois(&frame.gray, &rois);
                    self.detector.set_decimation(self.cfg.detector.decimate);
                    let mut dets = filter_detections(dets?, &self.ids);
                    if rod_tags(&dets, &self.rig) < expected {
                        let found = self.deblurred(frame, &dets)?;
                        dets.extend(found);
                    }
                    // every rod tag predicted inside the image must be found
                    if rod_tags(&dets, &self.rig) == expected {
                        self.misses = 0;
                        return Ok((dets, false));
                    }
                    in_crops = dets;
                }
            }
        }
        self.misses += 1;
        if self.locked && (self.misses - 1) % every != 0 {
            return Ok((in_crops, false));
        }
        self.full_frame_count += 1;
        let decimate = if self.locked { self.cfg.lost_search_decimate.max(self.cfg.detector.decimate) } else { self.cfg.detector.decimate };
        self.detector.set_decimation(decimate);
        let dets = self.detector.detect(&frame.gray, None);
        self.detector.set_decimation(self.cfg.detector.decimate);
        let dets = filter_detections(dets?, &self.ids);
        if rod_tags(&dets, &self.rig) == expected {
            self.misses = 0;
        }
        // the decimated search may miss a tag the crops found
        Ok((if rod_tags(&in_crops, &self.rig) > rod_tags(&dets, &self.rig) { in_crops } else { dets }, true))
    }

    /// Every tag in view tracked from its predicted corners
    /// ([`crate::refine::track_tag`]), or None when edge tracking is off,
    /// there is no prediction, the θ filter has not yet had the two
    /// measurements that give a speed, a rod tag is not wholly in view, a
    /// tag's predicted blur exceeds [`RefineConfig::max_blur_cells`], or any
    /// tag in view fails.
    /// A prediction too far off needs no check of its own: the edge search
    /// then finds nothing, or the bitmap check fails.
    fn edge_tracked(&self, frame: &Frame) -> Option<Vec<TagDetection>> {
        let cfg = self.cfg.edge_tracking.as_ref()?;
        if frame.t_s - self.last_measurement_s > self.cfg.max_coast_s {
            return None;
        }
        // one measurement gives no speed, so neither the tags' positions nor
        // their blur can be predicted from it
        if self.theta_causal.updates() < 2 {
            return None;
        }
        let (theta, omega, x, v) = self.predict(frame.t_s)?;
        let img = GrayView::new(&frame.gray)?.with_table(self.linear.as_ref().map(|l| &l.exact));
        let exposure_s = self.cfg.exposure_s.unwrap_or(self.rig.camera.exposure_ms * 1e-3);
        let project = |w: [nalgebra::Point3<f64>; 4]| -> Option<[Point2<f64>; 4]> {
            let mut c = [Point2::origin(); 4];
            for (p, q) in c.iter_mut().zip(&w) {
                *p = self.cam.project(q)?;
            }
            Some(c)
        };
        let (iw, ih) = (f64::from(frame.gray.cols()), f64::from(frame.gray.rows()));
        let n_rod = self.rig.tags.len();
        let mut out = Vec::with_capacity(self.ids.len());
        for (k, bits) in self.bitmaps.iter().enumerate() {
            let corners_at = |theta: f64, x: f64| {
                if k < n_rod {
                    project(self.rig.rod_tag_corners(&self.rig.tags[k], theta, x))
                } else {
                    project(self.rig.cart_tag_corners(&self.rig.cart_tags[k - n_rod], self.cart_tag_x(k - n_rod, x)))
                }
            };
            let now = corners_at(theta, x);
            // the printed tag (white margin and all) wholly in view
            let in_view = now.is_some_and(|c| {
                let m = 0.25 * (0..4).map(|e| (c[(e + 1) % 4] - c[e]).norm()).sum::<f64>() / TAG36H11_BLACK_CELLS as f64 + 1.0;
                c.iter().all(|p| p.x >= m && p.y >= m && p.x <= iw - 1.0 - m && p.y <= ih - 1.0 - m)
            });
            let Some(now) = now.filter(|_| in_view) else {
                if k < n_rod {
                    return None;
                }
                continue;
            };
            let max_blur = cfg.max_blur_cells * (now[1] - now[0]).norm().min((now[3] - now[0]).norm()) / TAG36H11_BLACK_CELLS as f64;
            let moved = |c: [Point2<f64>; 4]| now.iter().zip(&c).map(|(a, b)| (b - a).norm()).fold(0.0, f64::max);
            if exposure_s > 0.0 {
                if !(moved(corners_at(theta + omega * exposure_s, x + v * exposure_s)?) <= max_blur) {
                    return None;
                }
            }
            out.push(track_tag(&img, &now, bits, cfg)?);
        }
        Some(out)
    }

    /// The detector's tags with their corners refined by their edges
    /// ([`crate::refine::track_tag`] from the detector's corners): each tag
    /// that passes the checks; the others (a step too wide: blurred) keep
    /// the detector's corners.
    fn refined(&self, frame: &Frame, dets: Vec<TagDetection>) -> Vec<TagDetection> {
        let (Some(cfg), Some(img)) = (&self.cfg.edge_tracking, GrayView::new(&frame.gray)) else { return dets };
        let img = img.with_table(self.linear.as_ref().map(|l| &l.exact));
        dets.into_iter()
            .map(|d| {
                let bits = self.ids.iter().position(|&id| id == d.id).map(|k| &self.bitmaps[k]);
                bits.and_then(|b| track_tag(&img, &d.corners_px, b, cfg)).unwrap_or(d)
            })
            .collect()
    }

    /// The rod tags missing from `found` whose predicted motion over the
    /// exposure smears them by `deblur_min_px` or more, each looked for in
    /// its own crop with that blur undone (the line centred on the tag's
    /// mid-exposure position, so its corners are the frame's).
    fn deblurred(&mut self, frame: &Frame, found: &[TagDetection]) -> Result<Vec<TagDetection>> {
        let exposure_s = self.cfg.exposure_s.unwrap_or(self.rig.camera.exposure_ms * 1e-3);
        let Some((theta, omega, x, v)) = self.predict(frame.t_s).filter(|_| exposure_s > 0.0) else {
            return Ok(Vec::new());
        };
        let margin = TAG36H11_TOTAL_CELLS as f64 / TAG36H11_BLACK_CELLS as f64;
        let (w, h) = (frame.gray.cols(), frame.gray.rows());
        let mut out = Vec::new();
        for t in self.rig.tags.iter().filter(|t| !found.iter().any(|d| d.id == t.id)) {
            let project = |theta: f64, x: f64| -> Option<Vec<Point2<f64>>> {
                let c: Vec<_> = self.rig.rod_tag_corners(&crate::rig::RodTag { size: t.size * margin, ..t.clone() }, theta, x).iter().filter_map(|p| self.cam.project(p)).collect();
                (c.len() == 4).then_some(c)
            };
            let (Some(now), Some(later)) = (project(theta, x), project(theta + omega * exposure_s, x + v * exposure_s)) else { continue };
            let centre = |c: &[Point2<f64>]| c.iter().fold(nalgebra::Vector2::zeros(), |a, p| a + p.coords) / 4.0;
            let blur = centre(&later) - centre(&now);
            let (x0, x1) = now.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
            let (y0, y1) = now.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
            // too little to matter, or more than twice the tag's size (a wild
            // prediction: nothing of the tag would be left to restore)
            if !(blur.norm() >= self.cfg.deblur_min_px && blur.norm() <= 2.0 * (x1 - x0).max(y1 - y0)) {
                continue;
            }
            let pad = blur.norm() + 4.0;
            let (bx0, by0) = (((x0 - pad).floor() as i32).max(0), ((y0 - pad).floor() as i32).max(0));
            let (bx1, by1) = (((x1 + pad).ceil() as i32).min(w), ((y1 + pad).ceil() as i32).min(h));
            // a crop the image edge cut to less than the blur holds too little of the tag
            if bx1 - bx0 < 16 || by1 - by0 < 16 || f64::from((bx1 - bx0).max(by1 - by0)) < blur.norm() {
                continue;
            }
            // the crop copied out, in linear light for a gamma-encoded camera
            let view = Mat::roi(&frame.gray, Rect::new(bx0, by0, bx1 - bx0, by1 - by0))?;
            let crop = match &self.linear {
                None => view.try_clone()?,
                Some(l) => {
                    let mut mapped = Mat::default();
                    opencv::core::lut(&view, &Mat::from_slice(&l.rounded)?, &mut mapped)?;
                    mapped
                }
            };
            let sharp = crate::deblur::wiener_motion(&crop, blur.x, blur.y)?;
            // the restored crop is in linear light already: the detector reads it as it is
            let table = self.detector.table();
            self.detector.set_table(None);
            let found = self.detector.detect(&sharp, None);
            self.detector.set_table(table);
            // one detection of this tag, a plausible quad, or none
            for mut d in filter_detections(found?, &[t.id]) {
                for c in d.corners_px.iter_mut() {
                    *c = Point2::new(c.x + bx0 as f64, c.y + by0 as f64);
                }
                out.push(d);
            }
        }
        Ok(out)
    }

    /// Processes one frame. Returns the estimates now final: the frame
    /// itself in causal mode, the frame `smoother_lag` back otherwise.
    ///
    /// A gamma-encoded camera's pixels are read in linear light (see
    /// [`crate::rig::CameraSpec::gamma`]): blur and defocus average light,
    /// so a blurred edge's centre and the deblurring's model hold there and
    /// not in the encoded values.
    pub fn process(&mut self, frame: &Frame) -> Result<Vec<StateEstimate>> {
        if frame.gray.cols() as u32 != self.cam.width || frame.gray.rows() as u32 != self.cam.height {
            return Err(crate::error::VisionError::BadRig(format!(
                "frame {} is {}x{} but the rig's camera is {}x{}",
                frame.index,
                frame.gray.cols(),
                frame.gray.rows(),
                self.cam.width,
                self.cam.height
            )));
        }
        let t = frame.t_s;
        // a frame older than the filter is out of order: no update, no prediction
        let in_order = self.theta.time().is_none_or(|t0| t >= t0);
        let prediction = if in_order && t - self.last_measurement_s <= self.cfg.max_coast_s { self.predict(t).map(|p| (p.0, p.2)) } else { None };
        let (dets, full_frame) = self.detect(frame, prediction)?;
        // a rolling shutter's corners, moved to the frame's time (the middle row's)
        let readout_s = self.rig.camera.readout_ms * 1e-3;
        // and how far in time the fit then sits from it, for the filters' gains
        let (deskewed, rolling) = match prediction.and_then(|_| self.predict(t)) {
            Some(state) if readout_s > 0.0 => {
                let moved = crate::rolling::deskew(&self.rig, &self.cam, &dets, state, readout_s);
                let offsets = crate::rolling::time_offsets(&self.rig, &self.cam, &moved, state, readout_s);
                (std::borrow::Cow::Owned(moved), offsets.map(|o| RollingFit { omega: state.1, v: state.3, offsets: o }))
            }
            _ => (std::borrow::Cow::Borrowed(&dets), None),
        };
        let offsets = self.offsets_at(t);
        let fitted = fit_rig(&self.rig, &self.cam, &deskewed, prediction, &self.cfg.fit, &offsets);
        let (observed, held) = match &fitted {
            Ok(f) => (f.cart_offsets_observed.clone(), f.held_pivot.clone()),
            Err(_) => (Vec::new(), None),
        };
        let measured = fitted.map(|f| f.measurement);
        if let Err(why) = measured {
            self.failures.record(why);
        }
        let steps = if in_order {
            let pt = self.theta.predict_to(t);
            let px = self.x.predict_to(t);
            self.theta_causal.predict_to(t);
            self.x_causal.predict_to(t);
            if let Ok(m) = &measured {
                let (rt, rx) = (m.covariance[(0, 0)], m.covariance[(1, 1)].max(1e-12));
                let (zt, tau_t) = rolling.as_ref().map_or((m.theta_rad, 0.0), |r| r.theta(m.theta_rad));
                let (zx, tau_x) = rolling.as_ref().map_or((m.x_m, 0.0), |r| r.x(m.x_m));
                self.theta.update_offset(zt, rt, t, tau_t);
                self.x.update_offset(zx, rx, t, tau_x);
                self.theta_causal.update_offset(zt, rt, t, tau_t);
                self.x_causal.update_offset(zx, rx, t, tau_x);
                self.last_measurement_s = t;
                self.last_x_measurement_s = t;
                self.measured_frames = (self.measured_frames + 1).min(2);
                self.locked = self.measured_frames >= 2;
                for (i, seen) in &observed {
                    if let Some(f) = self.cart_offsets.get_mut(*i) {
                        f.update(*seen, t);
                    }
                }
            } else if measured == Err(FitFailure::NoRodTags) {
                // cart tags alone still give x (the pivot's: each tag's plus its offset)
                let guess = if self.x_causal.initialised() { self.x_causal.state().0 } else { 0.0 };
                if let Some((x, var)) = fit_cart_x(&self.rig, &self.cam, &deskewed, guess, &self.cfg.fit, &offsets) {
                    // the cart tags' own offset in time (θ is not fitted)
                    let cart_only = rolling.as_ref().and_then(|r| {
                        let cart: Vec<_> = deskewed.iter().filter(|d| self.rig.cart_tags.iter().any(|c| c.id == d.id)).cloned().collect();
                        let state = self.predict(t)?;
                        crate::rolling::time_offsets(&self.rig, &self.cam, &cart, state, readout_s).map(|offsets| RollingFit { offsets, ..*r })
                    });
                    let (zx, tau_x) = cart_only.as_ref().map_or((x, 0.0), |r| r.x(x));
                    self.x.update_offset(zx, var.max(1e-12), t, tau_x);
                    self.x_causal.update_offset(zx, var.max(1e-12), t, tau_x);
                    self.last_x_measurement_s = t;
                }
            }
            match (pt, px) {
                (Some(a), Some(b)) => Some((self.theta.snapshot(&a), self.x.snapshot(&b))),
                // the frame that initialised the filters starts the smoother's chain
                _ => self.theta.initial_step().zip(self.x.initial_step()),
            }
        } else {
            None
        };
        let fresh = t - self.last_measurement_s <= self.cfg.max_coast_s && self.theta.initialised();
        let x_fresh = t - self.last_x_measurement_s <= self.cfg.max_coast_s && self.x.initialised();
        // live mode reports the causal filter; the smoother refines the other
        let (f_theta, f_x) = if self.cfg.smoother_lag == 0 { (&self.theta_causal, &self.x_causal) } else { (&self.theta, &self.x) };
        let (th, mut w) = f_theta.state();
        let (x, mut v) = f_x.state();
        let (cth, mut cw) = self.theta_causal.state();
        let nan = f64::NAN;
        // one measurement gives no velocity: say so rather than report 0
        if self.theta.updates() < 2 {
            w = nan;
            v = nan;
            cw = nan;
        }
        let valid = measured.is_ok() && in_order;
        let est = StateEstimate {
            frame: frame.index,
            t_s: t,
            theta_rad: if fresh { th } else { nan },
            omega_rad_s: if fresh { w } else { nan },
            x_m: if x_fresh { x } else { nan },
            v_m_s: if x_fresh { v } else { nan },
            valid,
            measurement: measured.ok(),
            detections: dets,
            full_frame,
            causal: (if fresh { cth } else { nan }, if fresh { cw } else { nan }),
            rolling: rolling.filter(|_| valid).map(|r| RollingShift { offset_s: r.offsets[0][0], omega_rad_s: r.omega, v_m_s: r.v }),
        };
        if self.cfg.smoother_lag == 0 {
            return Ok(vec![est]);
        }
        let theta_obs = est.measurement.filter(|_| steps.is_some()).map(|m| ThetaObs { theta_rad: m.theta_rad, var_rad2: m.covariance[(0, 0)], held });
        self.window.push_back(Pending { est, steps, theta_obs });
        let mut out = Vec::new();
        if self.window.len() > self.cfg.smoother_lag {
            out.push(self.smoothed_front());
        }
        Ok(out)
    }

    /// Smooths the window and pops its oldest estimate. θ's filter is run
    /// again over the window from its front, each measurement taken with the
    /// cart offsets known now, so a θ that leant on an offset not yet
    /// measured (the first frames, with one rod tag) is revisited; so is the
    /// second model's, and the two are averaged by their likelihoods.
    fn smoothed_front(&mut self) -> StateEstimate {
        let offsets = self.offsets_at(self.window.back().map_or(f64::NEG_INFINITY, |p| p.est.t_s));
        // last frame's chains serve again unless a θ in the window leans on
        // the cart offsets, which may have moved since
        let reusable = !self.window.iter().any(|p| p.theta_obs.as_ref().is_some_and(|o| o.held.is_some()));
        let (cached, cached_alt) = self.chains.take().filter(|_| reusable).map_or((None, None), |(a, b)| (Some(a), b));
        let mut main = Self::chain(&self.theta_front, &self.window, &offsets, cached);
        let alt = self.theta_front_alt.as_ref().map(|f| Self::chain(f, &self.window, &offsets, cached_alt));
        // the front's smoothed θ, ω (the two models mixed) and x, v
        let smoothed = (main.steps.len() >= 2)
            .then(|| {
                let mut theta = rts_front(main.steps.iter())?;
                if let Some(c) = alt.as_ref().filter(|c| c.steps.len() >= 2) {
                    theta = mix(theta, rts_front(c.steps.iter())?, main.lls.iter().sum(), c.lls.iter().sum());
                }
                // x's steps: the window's leading run of frames that had them
                let n = self.window.iter().take_while(|p| p.steps.is_some()).count();
                let x = rts_front(self.window.iter().take(n).filter_map(|p| p.steps.as_ref().map(|s| &s.1)))?;
                Some((theta, x))
            })
            .flatten();
        let Some(pending) = self.window.pop_front() else {
            return StateEstimate { frame: 0, t_s: f64::NAN, theta_rad: f64::NAN, omega_rad_s: f64::NAN, x_m: f64::NAN, v_m_s: f64::NAN, valid: false, measurement: None, detections: vec![], full_frame: false, causal: (f64::NAN, f64::NAN), rolling: None };
        };
        if pending.steps.is_some() {
            Self::theta_step(&mut self.theta_front, &pending, &offsets);
            if let Some(f) = self.theta_front_alt.as_mut() {
                Self::theta_step(f, &pending, &offsets);
            }
        }
        // what the next frame can reuse: both chains over the whole window,
        // less the entry just popped
        let whole = |c: &Chain| c.steps.len() == self.window.len() + 1;
        if pending.steps.is_some() && whole(&main) && alt.as_ref().is_none_or(whole) {
            main.pop_front();
            self.chains = Some((main, alt.map(|mut c| {
                c.pop_front();
                c
            })));
        }
        let mut front = pending.est;
        if let Some(((th, w), (x, v))) = smoothed.filter(|_| front.theta_rad.is_finite()) {
            front.theta_rad = th;
            front.omega_rad_s = w;
            front.x_m = x;
            front.v_m_s = v;
        }
        front
    }

    /// θ's filter run from `base` over the window's front run of entries
    /// with steps (a gap ends it). `cached`, last frame's chain less its
    /// first entry, is extended by the newest entry instead when it covers
    /// all the others: the same filter over the same measurements gives the
    /// same steps (the caller passes none while a θ in the window leans on
    /// the cart offsets).
    fn chain(base: &AxisFilter, window: &VecDeque<Pending>, offsets: &[CartOffset], cached: Option<Chain>) -> Chain {
        if let Some(mut c) = cached.filter(|c| c.steps.len() + 1 == window.len()) {
            if let Some(p) = window.back().filter(|p| p.steps.is_some()) {
                if let Some((step, l)) = Self::theta_step(&mut c.end, p, offsets) {
                    c.steps.push_back(step);
                    c.lls.push_back(l);
                }
            }
            return c;
        }
        let mut c = Chain { steps: VecDeque::new(), lls: VecDeque::new(), end: base.clone() };
        for p in window.iter().take_while(|p| p.steps.is_some()) {
            let Some((step, l)) = Self::theta_step(&mut c.end, p, offsets) else { break };
            c.steps.push_back(step);
            c.lls.push_back(l);
        }
        c
    }

    /// Advances `filter` through one window entry (predict, then its θ
    /// with `offsets`); the step for the smoother and the log-likelihood of
    /// its innovation (0 without one), None while no measurement has
    /// initialised it.
    fn theta_step(filter: &mut AxisFilter, p: &Pending, offsets: &[CartOffset]) -> Option<(Step, f64)> {
        let predicted = filter.predict_to(p.est.t_s);
        let mut ll = 0.0;
        if let Some(o) = &p.theta_obs {
            let (z, r) = o.with_offsets(offsets);
            if let Some(a) = &predicted {
                let (nu, s) = (z - a.x_p[0], a.p_p[(0, 0)] + r);
                ll = -0.5 * (nu * nu / s + s.ln());
            }
            filter.update(z, r, p.est.t_s);
        }
        match predicted {
            Some(a) => Some((filter.snapshot(&a), ll)),
            None => filter.initial_step().map(|s| (s, 0.0)),
        }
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

/// Two models' estimates averaged by their posterior probabilities (equal
/// priors) from the log-likelihoods of their innovations; the first alone
/// when the likelihoods say nothing (NaN).
fn mix(a: (f64, f64), b: (f64, f64), ll_a: f64, ll_b: f64) -> (f64, f64) {
    let p = 1.0 / (1.0 + (ll_b - ll_a).exp());
    let p = if p.is_nan() { 1.0 } else { p };
    (p * a.0 + (1.0 - p) * b.0, p * a.1 + (1.0 - p) * b.1)
}

#[cfg(test)]
mod mix_tests {
    use super::mix;

    #[test]
    fn the_likelier_model_wins_and_nothing_overflows() {
        assert_eq!(mix((1.0, 2.0), (3.0, 4.0), -5.0, -5.0), (2.0, 3.0));
        // e² ≈ 7.4 times likelier: 88 % of the weight
        let (t, _) = mix((1.0, 0.0), (0.0, 0.0), 0.0, -2.0);
        assert!((t - 1.0 / (1.0 + (-2.0f64).exp())).abs() < 1e-12 && t > 0.88);
        assert_eq!(mix((1.0, 1.0), (0.0, 0.0), -1e6, 0.0), (0.0, 0.0));
        assert_eq!(mix((1.0, 1.0), (0.0, 0.0), 0.0, -1e6), (1.0, 1.0));
        assert_eq!(mix((1.0, 1.0), (0.0, 0.0), f64::NAN, 0.0), (1.0, 1.0));
    }
}

#[cfg(test)]
mod gamma_tests {
    use super::*;

    #[test]
    fn the_tables_map_encoded_values_to_linear_light() {
        let l = LinearLight::new(2.2);
        assert_eq!((l.rounded[0], l.rounded[255]), (0, 255));
        // 255·(128/255)^2.2 = 55.98; mid-grey in linear light is encoded as 186
        assert!((l.exact[128] - 55.98).abs() < 0.01, "{}", l.exact[128]);
        assert_eq!((l.rounded[128], l.rounded[186]), (56, 127));
        assert!(l.exact.windows(2).all(|w| w[1] > w[0]), "the map is increasing");
    }

    #[test]
    fn only_a_gamma_encoded_camera_is_read_through_them() {
        let rig = Rig::from_toml(crate::rig::EXAMPLE_RIG, std::path::Path::new("r.toml")).unwrap();
        let linear = Tracker::new(&rig, TrackerConfig::default()).unwrap();
        assert!(linear.linear.is_none() && linear.detector.table().is_none());
        let mut encoded_rig = rig.clone();
        encoded_rig.camera.gamma = 2.2;
        let encoded = Tracker::new(&encoded_rig, TrackerConfig::default()).unwrap();
        assert_eq!(encoded.detector.table(), Some(LinearLight::new(2.2).rounded));
        // edges are read through the exact table
        let img = Mat::new_rows_cols_with_default(4, 4, opencv::core::CV_8UC1, opencv::core::Scalar::all(186.0)).unwrap();
        let view = GrayView::new(&img).unwrap().with_table(encoded.linear.as_ref().map(|l| &l.exact));
        assert!((view.sample(1.5, 1.5).unwrap() - 127.4).abs() < 0.1);
        assert_eq!(GrayView::new(&img).unwrap().sample(1.5, 1.5), Some(186.0));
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
            Err(VisionError::OutOfRange { what, field, value, allowed }) => format!("{what}.{field} {value} {allowed}"),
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
