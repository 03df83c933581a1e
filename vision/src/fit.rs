//! The angle fit: θ of the rod and x of the pivot, from the detected corners
//! of the rig's tags through the calibrated camera.
//!
//! θ comes from the rod whenever the rod tags fix the rod's line (two or
//! more rod tags in view): Gauss–Newton with Levenberg–Marquardt damping
//! fits (θ, x) of the rod model to their corners, with the pivot's x a free
//! nuisance parameter. Each cart tag gives the cart's x by its own fit,
//! shifted by that tag's offset to the pivot, which the caller estimates
//! online ([`CartOffset`], [`crate::cart_offset`]) from earlier frames'
//! rod-minus-tag differences; this frame's differences are returned as the
//! next observations. The pivot's x so obtained is fused into the rod fit as a prior on x
//! (a Kalman update), which narrows θ through the rod fit's θ–x
//! correlation. The rig's cart-tag `dx` never enters θ: a cart tag glued a
//! millimetre from where the rig puts it moves its x and its offset by the
//! same millimetre, and the prior is unchanged (its residuals too: each tag
//! is fitted alone, so tags that disagree with each other do not inflate σ). With the offset's
//! variance large (no observation yet) the prior is void and θ is the rod's
//! alone.
//!
//! With one rod tag in view, its four corners fix θ poorly against the
//! pivot's x, so x comes from the cart tags and θ is fitted with x held
//! there; x's uncertainty is carried into θ's variance and into the θ–x
//! covariance (θ̂ moves by k·δx, k = −(J_θᵀJ_x)/(J_θᵀJ_θ)). With one rod tag
//! and no cart tag, that tag alone gives both.
//!
//! Per-tag PnP is never used: a planar tag's pose flips by tens of degrees
//! under noise, but the rig model has only two unknowns and no such
//! ambiguity. The covariance is σ²·(JᵀJ)⁻¹ with σ² from the residuals; fits
//! whose RMS residual exceeds `max_rms_px` are rejected.

use nalgebra::{Matrix2, Point2, Vector2};

use crate::camera::CameraModel;
use crate::detect::TagDetection;
use crate::rig::Rig;
use crate::error::check;

/// Fit settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FitConfig {
    /// Largest accepted RMS reprojection residual, px. Larger accepts blurrier
    /// frames and more outliers. Default 1.5.
    pub max_rms_px: f64,
    /// Gauss–Newton iterations at most. Default 12 (it converges in 3–5).
    pub max_iterations: usize,
    /// Keep x fixed at `fixed_x_m` (a pivot that does not move). Default None.
    pub fixed_x_m: Option<f64>,
    /// Floor on the per-corner noise σ used for the covariance, px: the
    /// residuals of a perfect fit would otherwise claim infinite precision.
    /// Default 0.05.
    pub min_sigma_px: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self { max_rms_px: 1.5, max_iterations: 12, fixed_x_m: None, min_sigma_px: 0.05 }
    }
}

impl FitConfig {
    /// Checks every field against its range.
    pub fn validate(&self) -> crate::error::Result<()> {
        let w = "FitConfig";
        check(w, "max_rms_px", self.max_rms_px, "(0, 100] px", self.max_rms_px > 0.0 && self.max_rms_px <= 100.0)?;
        check(w, "max_iterations", self.max_iterations as f64, "[1, 1000]", (1..=1000).contains(&self.max_iterations))?;
        if let Some(x) = self.fixed_x_m {
            check(w, "fixed_x_m", x, "finite metres", x.is_finite())?;
        }
        check(w, "min_sigma_px", self.min_sigma_px, "(0, 10] px", self.min_sigma_px > 0.0 && self.min_sigma_px <= 10.0)
    }
}

/// One cart tag's offset: the pivot's x minus the x at which the rig's
/// `dx` of that tag reprojects it, with its variance. Zero when the tag's
/// `dx` is exact.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CartOffset {
    /// Offset, m.
    pub offset_m: f64,
    /// Its variance, m².
    pub var_m2: f64,
}

/// One frame's measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleMeasurement {
    /// θ, rad.
    pub theta_rad: f64,
    /// The pivot's x, m: the cart tags' (plus the offset) fused with the rod
    /// tags' when both are seen, else whichever is.
    pub x_m: f64,
    /// Covariance of (θ, x), off-diagonal included (θ and the pivot's x are
    /// correlated through the rod's geometry).
    pub covariance: Matrix2<f64>,
    /// RMS reprojection residual of the corners θ was fitted to, px.
    pub rms_px: f64,
    /// Rod tags used.
    pub rod_tags: usize,
    /// Cart tags used.
    pub cart_tags: usize,
}

/// Why a fit failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FitFailure {
    /// No rig tag detected.
    NoTags,
    /// Only cart tags: x is known but θ is not.
    NoRodTags,
    /// The best fit's RMS residual was too large.
    Implausible {
        /// The residual, px.
        rms_px: f64,
    },
    /// The normal equations were singular.
    Degenerate,
}

/// Why frames gave no measurement, counted over a run: what a user needs
/// when a rig detects nothing, which check rejected the fits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FitFailureCounts {
    /// Frames where no tag of the rig was detected.
    pub no_tags: usize,
    /// Frames with cart tags only (x is measured, θ is not).
    pub no_rod_tags: usize,
    /// The RMS residual, px, of each fit rejected as implausible (above
    /// [`FitConfig::max_rms_px`]).
    pub implausible_rms_px: Vec<f64>,
    /// Fits whose normal equations were singular.
    pub degenerate: usize,
}

impl FitFailureCounts {
    /// Counts one failure.
    pub fn record(&mut self, failure: FitFailure) {
        match failure {
            FitFailure::NoTags => self.no_tags += 1,
            FitFailure::NoRodTags => self.no_rod_tags += 1,
            FitFailure::Implausible { rms_px } => self.implausible_rms_px.push(rms_px),
            FitFailure::Degenerate => self.degenerate += 1,
        }
    }

    /// Frames that failed, for any reason.
    pub fn total(&self) -> usize {
        self.no_tags + self.no_rod_tags + self.implausible_rms_px.len() + self.degenerate
    }
}

/// The one line a run prints on why its frames without a measurement had
/// none: the count of each reason and, for fits rejected for their
/// residual, the residuals against the limit. Built by
/// [`FitFailureCounts::summary`].
#[derive(Debug, Clone, PartialEq)]
pub struct FitFailureSummary<'a> {
    counts: &'a FitFailureCounts,
    frames: usize,
    max_rms_px: f64,
}

impl FitFailureCounts {
    /// The summary over `frames` frames, with the fit's residual limit
    /// `max_rms_px`; None when no frame failed.
    pub fn summary(&self, frames: usize, max_rms_px: f64) -> Option<FitFailureSummary<'_>> {
        (self.total() > 0).then_some(FitFailureSummary { counts: self, frames, max_rms_px })
    }
}

impl std::fmt::Display for FitFailureSummary<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = self.counts;
        let mut why = Vec::new();
        if !c.implausible_rms_px.is_empty() {
            let mut r = c.implausible_rms_px.clone();
            r.sort_by(f64::total_cmp);
            why.push(format!(
                "{} fits rejected for an RMS residual of {:.2}–{:.2} px (median {:.2}) above the {} px limit: the rig file does not match what the camera sees (check the camera's extrinsics, the pivot, the tags' `s` and the cart tags' offsets; `calibrate pivot` corrects the pivot, the zero angle and the cart tags' offsets)",
                r.len(),
                r[0],
                r[r.len() - 1],
                r[r.len() / 2],
                self.max_rms_px
            ));
        }
        if c.no_tags > 0 {
            why.push(format!("{} with no tag of the rig detected (hidden, out of view, or not the ids and sizes the rig names)", c.no_tags));
        }
        if c.no_rod_tags > 0 {
            why.push(format!("{} with cart tags only (x measured, θ not)", c.no_rod_tags));
        }
        if c.degenerate > 0 {
            why.push(format!("{} with a degenerate fit", c.degenerate));
        }
        write!(f, "{} of {} frames gave no measurement: {}", c.total(), self.frames, why.join("; "))
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Rod(usize),
    Cart(usize),
}

/// Detected corners of some of the rig's tags.
struct Obs<'a> {
    rig: &'a Rig,
    cam: &'a CameraModel,
    corners: Vec<(Kind, [Point2<f64>; 4])>,
}

impl Obs<'_> {
    /// Reprojection residuals at (θ, x); false when a corner falls behind the camera.
    fn residuals(&self, theta: f64, x: f64, out: &mut Vec<f64>) -> bool {
        out.clear();
        for (kind, obs) in &self.corners {
            let world = match *kind {
                Kind::Rod(i) => self.rig.rod_tag_corners(&self.rig.tags[i], theta, x),
                Kind::Cart(i) => self.rig.cart_tag_corners(&self.rig.cart_tags[i], x),
            };
            for (w, o) in world.iter().zip(obs) {
                let Some(p) = self.cam.project(w) else { return false };
                out.push(p.x - o.x);
                out.push(p.y - o.y);
            }
        }
        true
    }

    fn cost(&self, theta: f64, x: f64, scratch: &mut Vec<f64>) -> f64 {
        if self.residuals(theta, x, scratch) {
            scratch.iter().map(|r| r * r).sum()
        } else {
            f64::INFINITY
        }
    }

    /// Central-difference Jacobian columns (∂r/∂θ, ∂r/∂x) as JᵀJ and Jᵀr.
    fn normal_equations(&self, theta: f64, x: f64) -> Option<(Matrix2<f64>, Vector2<f64>, usize)> {
        let h = 1e-6;
        let (mut r, mut rp, mut rm) = (Vec::new(), Vec::new(), Vec::new());
        if !self.residuals(theta, x, &mut r) {
            return None;
        }
        let mut column = |dt: f64, dx: f64| -> Option<Vec<f64>> {
            let ok = self.residuals(theta + dt, x + dx, &mut rp) && self.residuals(theta - dt, x - dx, &mut rm);
            ok.then(|| rp.iter().zip(&rm).map(|(p, m)| (p - m) / (2.0 * h)).collect())
        };
        let jt = column(h, 0.0)?;
        let jx = column(0.0, h)?;
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
        let jtj = Matrix2::new(dot(&jt, &jt), dot(&jt, &jx), dot(&jx, &jt), dot(&jx, &jx));
        Some((jtj, Vector2::new(dot(&jt, &r), dot(&jx, &r)), r.len()))
    }
}

/// A converged least-squares fit.
struct Solution {
    theta: f64,
    x: f64,
    /// Sum of squared residuals, px².
    cost: f64,
    /// Number of residuals.
    n: usize,
    /// JᵀJ at the solution, both columns (even when x was held).
    jtj: Matrix2<f64>,
}

/// Which of (θ, x) a fit moves.
#[derive(Clone, Copy, PartialEq)]
enum Free {
    Both,
    Theta,
    X,
}

/// Levenberg–Marquardt on the `free` parameters of (θ, x).
fn solve(obs: &Obs, start: (f64, f64), free: Free, max_iterations: usize) -> Result<Solution, FitFailure> {
    let (mut theta, mut x) = start;
    let mut scratch = Vec::new();
    let mut current = obs.cost(theta, x, &mut scratch);
    let mut lambda = 1e-3;
    for _ in 0..max_iterations {
        let Some((jtj, g, _)) = obs.normal_equations(theta, x) else { break };
        let mut improved = false;
        for _ in 0..8 {
            let step = if free == Free::Both {
                let damped = jtj + Matrix2::from_diagonal(&Vector2::new(jtj[(0, 0)], jtj[(1, 1)])) * lambda;
                damped.try_inverse().map(|inv| -(inv * g)).ok_or(FitFailure::Degenerate)?
            } else {
                let k = if free == Free::Theta { 0 } else { 1 };
                let d = jtj[(k, k)] * (1.0 + lambda);
                if !(d > 0.0) {
                    return Err(FitFailure::Degenerate);
                }
                let mut v = Vector2::zeros();
                v[k] = -g[k] / d;
                v
            };
            let (t2, x2) = (theta + step[0], x + step[1]);
            let c2 = obs.cost(t2, x2, &mut scratch);
            if c2 < current {
                theta = t2;
                x = x2;
                current = c2;
                lambda = (lambda * 0.3).max(1e-9);
                improved = step.norm() >= 1e-10;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let (jtj, _, n) = obs.normal_equations(theta, x).ok_or(FitFailure::Degenerate)?;
    if !current.is_finite() {
        return Err(FitFailure::Degenerate);
    }
    Ok(Solution { theta, x, cost: current, n, jtj })
}

/// The best θ of a 5° grid at a given x: the start when there is no prediction.
fn coarse_theta(obs: &Obs, x: f64) -> f64 {
    let mut scratch = Vec::new();
    let mut best = (0.0, f64::INFINITY);
    for k in -36..36 {
        let t = k as f64 * std::f64::consts::PI / 36.0;
        let c = obs.cost(t, x, &mut scratch);
        if c < best.1 {
            best = (t, c);
        }
    }
    best.0
}

/// σ² of one residual: the residuals' own, over the degrees of freedom, floored.
fn sigma2(s: &Solution, n_params: usize, cfg: &FitConfig) -> f64 {
    let dof = s.n.saturating_sub(n_params).max(1) as f64;
    (s.cost / dof).max(cfg.min_sigma_px * cfg.min_sigma_px)
}

fn rms_checked(s: &Solution, cfg: &FitConfig) -> Result<f64, FitFailure> {
    let rms = (s.cost / s.n.max(1) as f64).sqrt();
    if rms <= cfg.max_rms_px {
        Ok(rms)
    } else {
        Err(FitFailure::Implausible { rms_px: rms })
    }
}

/// The rig's tags among the detections: rod corners and cart corners.
fn split(rig: &Rig, dets: &[TagDetection]) -> (Vec<(Kind, [Point2<f64>; 4])>, Vec<(Kind, [Point2<f64>; 4])>) {
    let (mut rod, mut cart) = (Vec::new(), Vec::new());
    for d in dets {
        if let Some(i) = rig.tags.iter().position(|t| t.id == d.id) {
            rod.push((Kind::Rod(i), d.corners_px));
        } else if let Some(i) = rig.cart_tags.iter().position(|t| t.id == d.id) {
            cart.push((Kind::Cart(i), d.corners_px));
        }
    }
    (rod, cart)
}

/// A fit of the rig, with what it observed of each cart tag's offset.
#[derive(Debug, Clone, PartialEq)]
pub struct RigFit {
    /// The measurement.
    pub measurement: AngleMeasurement,
    /// For each cart tag seen in a frame where two or more rod tags fixed
    /// the pivot: its index in `rig.cart_tags` and the rod's pivot minus the
    /// x at which that tag reprojects, one observation of its [`CartOffset`].
    pub cart_offsets_observed: Vec<(usize, CartOffset)>,
    /// When one rod tag was seen and the pivot's x came from the cart tags:
    /// what it takes to redo θ once their offsets are better known.
    pub held_pivot: Option<HeldPivot>,
}

/// A θ fitted with the pivot's x held at the cart tags' (one rod tag in
/// view). That x carries each tag's offset as it was known then; on the
/// first frames the offsets are still the rig's word (σ of several mm,
/// about 1° of θ). [`HeldPivot::redo`] moves θ along the fit's own θ–x
/// slope to the x the offsets known later give, so a smoother can revisit
/// those frames instead of trusting a prior that has since been measured.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldPivot {
    /// dθ/dx of the one-tag fit, rad/m.
    pub slope_rad_m: f64,
    /// θ's variance at a known x, rad². From the fit's residuals, which
    /// include the held x's error: redone at a better x it overstates.
    pub var_theta_rad2: f64,
    /// The pivot's x θ was fitted at, m.
    pub x_m: f64,
    /// Each cart tag seen: its index in `rig.cart_tags`, its x before its
    /// offset and that x's variance.
    pub cart_tags: Vec<(usize, f64, f64)>,
}

impl HeldPivot {
    /// θ, x and their covariance with the cart tags' offsets `offsets`
    /// (indexed like `rig.cart_tags`) in place of those the fit used.
    pub fn redo(&self, theta_rad: f64, offsets: &[CartOffset]) -> (f64, f64, Matrix2<f64>) {
        let (x, var_x) = combine_cart_tags(&self.cart_tags, offsets);
        let k = self.slope_rad_m;
        (theta_rad + k * (x - self.x_m), x, Matrix2::new(self.var_theta_rad2 + k * k * var_x, k * var_x, k * var_x, var_x))
    }
}

/// The pivot's (x, variance) from each cart tag's (index, x, variance) plus
/// its offset, by inverse variance.
fn combine_cart_tags(tags: &[(usize, f64, f64)], offsets: &[CartOffset]) -> (f64, f64) {
    let offset = |i: usize| offsets.get(i).copied().unwrap_or_default();
    let (mut wsum, mut wx) = (0.0, 0.0);
    for &(i, x, var) in tags {
        let w = 1.0 / (var + offset(i).var_m2);
        wsum += w;
        wx += w * (x + offset(i).offset_m);
    }
    (wx / wsum, 1.0 / wsum)
}

/// The pivot's x from the cart tags: each tag's own x (a 1-D fit of its
/// corners) plus its offset, combined by inverse variance. Returns the
/// pivot's (x, variance) and each tag's (index, x, variance) before its offset.
fn pivot_from_cart_tags(rig: &Rig, cam: &CameraModel, cart: &[(Kind, [Point2<f64>; 4])], guess_x: f64, cfg: &FitConfig, offsets: &[CartOffset]) -> Option<((f64, f64), Vec<(usize, f64, f64)>)> {
    let offset = |i: usize| offsets.get(i).copied().unwrap_or_default();
    let mut fits = Vec::new();
    let (mut cost, mut n) = (0.0, 0usize);
    for c in cart {
        let Kind::Cart(i) = c.0 else { continue };
        let start = guess_x - offset(i).offset_m;
        let s = solve(&Obs { rig, cam, corners: vec![*c] }, (0.0, if start.is_finite() { start } else { 0.0 }), Free::X, cfg.max_iterations).ok()?;
        if rms_checked(&s, cfg).is_err() || !(s.jtj[(1, 1)] > 0.0) {
            return None;
        }
        cost += s.cost;
        n += s.n;
        fits.push((i, s.x, s.jtj[(1, 1)]));
    }
    if fits.is_empty() {
        return None;
    }
    // one σ² for every cart corner of the frame, over its degrees of freedom
    let sigma2 = (cost / n.saturating_sub(fits.len()).max(1) as f64).max(cfg.min_sigma_px * cfg.min_sigma_px);
    let tags: Vec<(usize, f64, f64)> = fits.iter().map(|&(i, x, jxx)| (i, x, sigma2 / jxx)).collect();
    Some((combine_cart_tags(&tags, offsets), tags))
}

/// Fits θ and the pivot's x to the detections of rig tags; `guess` is the
/// prediction (θ, x), `cart_offsets` the current estimate of each cart
/// tag's offset, indexed like `rig.cart_tags` (missing ones, or
/// `CartOffset::default()`, trust the rig).
pub fn fit_rig(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], guess: Option<(f64, f64)>, cfg: &FitConfig, cart_offsets: &[CartOffset]) -> Result<RigFit, FitFailure> {
    let (rod, cart) = split(rig, dets);
    let (rod_tags, cart_tags) = (rod.len(), cart.len());
    if rod.is_empty() {
        return Err(if cart.is_empty() { FitFailure::NoTags } else { FitFailure::NoRodTags });
    }
    let guess = guess.filter(|(t, x)| t.is_finite() && x.is_finite());
    // the pivot's x from the cart tags, with its variance
    let from_cart = match cfg.fixed_x_m {
        Some(_) => None,
        None => pivot_from_cart_tags(rig, cam, &cart, guess.map_or(0.0, |g| g.1), cfg, cart_offsets),
    };
    let pivot_from_cart = from_cart.as_ref().map(|f| f.0);
    // x is held at a fixed pivot, or at the cart's when one rod tag cannot fix the line
    let held_x = cfg.fixed_x_m.or(if rod_tags < 2 { pivot_from_cart.map(|p| p.0) } else { None });
    let rod_obs = Obs { rig, cam, corners: rod };
    let start_x = held_x.or(pivot_from_cart.map(|p| p.0)).unwrap_or(0.0);
    let start = match guess {
        Some((t, x)) => (t, held_x.unwrap_or(x)),
        None => (coarse_theta(&rod_obs, start_x), start_x),
    };
    let s = solve(&rod_obs, start, if held_x.is_none() { Free::Both } else { Free::Theta }, cfg.max_iterations)?;
    let rms_px = rms_checked(&s, cfg)?;
    let measurement = |theta_rad: f64, x_m: f64, covariance: Matrix2<f64>| AngleMeasurement { theta_rad, x_m, covariance, rms_px, rod_tags, cart_tags };
    let Some(x) = held_x else {
        let p = s.jtj.try_inverse().ok_or(FitFailure::Degenerate)? * sigma2(&s, 2, cfg);
        let Some(((prior_x, prior_var), tags)) = from_cart else {
            return Ok(RigFit { measurement: measurement(s.theta, s.x, p), cart_offsets_observed: Vec::new(), held_pivot: None });
        };
        // the rod's own (θ, x) fused with the cart's x as a prior on x: a
        // Kalman update with H = [0 1], so the cart tags sharpen θ only
        // through the rod fit's θ–x correlation, and only by the
        // offset-corrected x (a wrong `dx` is in its tag's offset)
        let observed = tags.iter().map(|&(i, xc, var_c)| (i, CartOffset { offset_m: s.x - xc, var_m2: p[(1, 1)] + var_c })).collect();
        let gain = Vector2::new(p[(0, 1)], p[(1, 1)]) / (p[(1, 1)] + prior_var);
        let innovation = prior_x - s.x;
        let cov = p - gain * Vector2::new(p[(1, 0)], p[(1, 1)]).transpose();
        let cov = 0.5 * (cov + cov.transpose());
        return Ok(RigFit { measurement: measurement(s.theta + gain[0] * innovation, s.x + gain[1] * innovation, cov), cart_offsets_observed: observed, held_pivot: None });
    };
    let jtt = s.jtj[(0, 0)];
    if !(jtt > 0.0) {
        return Err(FitFailure::Degenerate);
    }
    let var_theta = sigma2(&s, 1, cfg) / jtt;
    let (cov, held_pivot) = match (pivot_from_cart.filter(|_| cfg.fixed_x_m.is_none()), from_cart) {
        (Some((_, var_x)), Some((_, tags))) => {
            // θ̂(x) moves by k per metre of x: carry x's variance into θ's
            let k = -s.jtj[(0, 1)] / jtt;
            (Matrix2::new(var_theta + k * k * var_x, k * var_x, k * var_x, var_x), Some(HeldPivot { slope_rad_m: k, var_theta_rad2: var_theta, x_m: x, cart_tags: tags }))
        }
        _ => (Matrix2::new(var_theta, 0.0, 0.0, 0.0), None),
    };
    Ok(RigFit { measurement: measurement(s.theta, x, cov), cart_offsets_observed: Vec::new(), held_pivot })
}

/// [`fit_rig`] with every cart tag where the rig puts it: the measurement alone.
pub fn fit(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], guess: Option<(f64, f64)>, cfg: &FitConfig) -> Result<AngleMeasurement, FitFailure> {
    fit_rig(rig, cam, dets, guess, cfg, &[]).map(|f| f.measurement)
}

/// The pivot's x from the cart tags alone, when no rod tag is seen: each
/// tag's x plus its offset (`cart_offsets` indexed like `rig.cart_tags`).
/// Returns (x, variance) or None.
pub fn fit_cart_x(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], guess_x: f64, cfg: &FitConfig, cart_offsets: &[CartOffset]) -> Option<(f64, f64)> {
    let (_, cart) = split(rig, dets);
    pivot_from_cart_tags(rig, cam, &cart, guess_x, cfg, cart_offsets).map(|f| f.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_failure_summary_counts_each_reason_in_one_line() {
        let mut c = FitFailureCounts::default();
        assert!(c.summary(10, 1.5).is_none());
        for f in [FitFailure::NoTags, FitFailure::NoTags, FitFailure::NoRodTags, FitFailure::Implausible { rms_px: 3.0 }, FitFailure::Implausible { rms_px: 2.0 }, FitFailure::Degenerate] {
            c.record(f);
        }
        let line = c.summary(40, 1.5).unwrap().to_string();
        assert!(line.starts_with("6 of 40 frames gave no measurement: 2 fits rejected for an RMS residual of 2.00–3.00 px (median 3.00) above the 1.5 px limit"), "{line}");
        assert!(line.contains("; 2 with no tag of the rig detected") && line.contains("; 1 with cart tags only") && line.ends_with("; 1 with a degenerate fit") && !line.contains('\n'), "{line}");
    }

    use super::*;
    use crate::rig::EXAMPLE_RIG;

    fn rig() -> Rig {
        Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("r.toml")).unwrap()
    }

    /// A deterministic noise source: the sum of 4 uniforms (near-Gaussian), σ = `sigma` px.
    struct Noise(u64);
    impl Noise {
        fn next(&mut self, sigma: f64) -> f64 {
            let mut s = 0.0;
            for _ in 0..4 {
                self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                s += ((self.0 >> 11) as f64 / (1u64 << 53) as f64) - 0.5;
            }
            // var of a uniform on [−½, ½] is 1/12; four of them: 1/3
            s * sigma * 3f64.sqrt()
        }
    }

    /// Detections of every tag of `truth` at (θ, x), corners jittered by σ px.
    fn synth(truth: &Rig, theta: f64, x: f64, sigma: f64, seed: u64) -> Vec<TagDetection> {
        let cam = truth.camera_model();
        let mut noise = Noise(seed);
        let mut jitter = |c: [nalgebra::Point3<f64>; 4]| c.map(|w| cam.project(&w).unwrap()).map(|p| Point2::new(p.x + noise.next(sigma), p.y + noise.next(sigma)));
        let mut v = Vec::new();
        for t in &truth.tags {
            v.push(TagDetection { id: t.id, corners_px: jitter(truth.rod_tag_corners(t, theta, x)), margin: 50.0 });
        }
        for t in &truth.cart_tags {
            v.push(TagDetection { id: t.id, corners_px: jitter(truth.cart_tag_corners(t, x)), margin: 50.0 });
        }
        v
    }

    fn fit0(rig: &Rig, dets: &[TagDetection], guess: Option<(f64, f64)>) -> Result<AngleMeasurement, FitFailure> {
        fit(rig, &rig.camera_model(), dets, guess, &FitConfig::default())
    }

    /// The fit with one offset for the (single) cart tag.
    fn fit1(rig: &Rig, dets: &[TagDetection], offset: CartOffset) -> RigFit {
        fit_rig(rig, &rig.camera_model(), dets, None, &FitConfig::default(), &[offset]).unwrap()
    }

    #[test]
    fn recovers_theta_and_x_without_a_guess() {
        let rig = rig();
        for (theta, x) in [(0.0, 0.0), (0.4, 0.05), (-0.7, -0.08), (2.5, 0.0)] {
            let f = fit1(&rig, &synth(&rig, theta, x, 0.0, 1), CartOffset::default());
            let m = f.measurement;
            assert!((m.theta_rad - theta).abs() < 1e-8, "{theta}: {m:?}");
            assert!((m.x_m - x).abs() < 1e-8);
            let (i, seen) = f.cart_offsets_observed[0];
            assert!(i == 0 && seen.offset_m.abs() < 1e-8 && seen.var_m2 > 0.0, "{seen:?}");
        }
    }

    #[test]
    fn noise_gives_a_covariance_and_outliers_are_rejected() {
        let rig = rig();
        let cam = rig.camera_model();
        let dets = synth(&rig, 0.2, 0.01, 0.3, 7);
        let m = fit0(&rig, &dets, Some((0.19, 0.0))).unwrap();
        assert!((m.theta_rad - 0.2).abs() < 2e-3 && m.covariance[(0, 0)] > 0.0);
        // one rod tag alone still gives both unknowns
        let one: Vec<_> = dets.iter().filter(|d| d.id == 1).cloned().collect();
        let m1 = fit_rig(&rig, &cam, &one, None, &FitConfig::default(), &[]).unwrap();
        assert!(m1.measurement.covariance[(1, 1)] > 0.0 && m1.cart_offsets_observed.is_empty());
        // cart tag alone gives no θ, but x
        let cart: Vec<_> = dets.iter().filter(|d| d.id == 10).cloned().collect();
        assert_eq!(fit0(&rig, &cart, None), Err(FitFailure::NoRodTags));
        assert_eq!(fit0(&rig, &[], None), Err(FitFailure::NoTags));
        let (x, var) = fit_cart_x(&rig, &cam, &cart, 0.0, &FitConfig::default(), &[]).unwrap();
        assert!((x - 0.01).abs() < 1e-3 && var > 0.0, "{x}");
        let (x2, var2) = fit_cart_x(&rig, &cam, &cart, 0.0, &FitConfig::default(), &[CartOffset { offset_m: 0.002, var_m2: 1e-8 }]).unwrap();
        assert!((x2 - x - 0.002).abs() < 1e-9 && var2 > var);
        // a corrupted tag makes the fit implausible
        let mut bad = dets.clone();
        bad[0].corners_px[2].x += 25.0;
        assert!(matches!(fit0(&rig, &bad, None), Err(FitFailure::Implausible { .. })));
    }

    #[test]
    fn a_cart_tag_off_by_a_millimetre_leaves_theta_alone_and_shows_as_the_offset() {
        let truth = rig();
        let mut wrong = truth.clone();
        wrong.cart_tags[0].dx += 0.001;
        for (k, (theta, x)) in [(0.0, 0.0), (0.3, 0.04), (-0.5, -0.07)].into_iter().enumerate() {
            let dets = synth(&truth, theta, x, 0.1, k as u64);
            // no offset known yet: the prior on x (σ 5 mm) is nearly void and θ
            // nearly the rod's alone; the goal is 0.002° = 3.5e-5 rad
            let void = CartOffset { offset_m: 0.0, var_m2: 0.005f64.powi(2) };
            let (a, b) = (fit1(&truth, &dets, void), fit1(&wrong, &dets, void));
            let (ma, mb) = (a.measurement, b.measurement);
            assert!((ma.theta_rad - mb.theta_rad).abs() < 1e-5, "{} vs {}", ma.theta_rad, mb.theta_rad);
            // the rig puts the tag 1 mm right, so the tag's x reads 1 mm left of the rod's pivot
            let seen = b.cart_offsets_observed[0].1.offset_m - a.cart_offsets_observed[0].1.offset_m;
            assert!((seen - 0.001).abs() < 1e-6, "{seen}");
            // with the offsets each rig has learned, θ and x are the same to
            // the solver's convergence (goal: 0.002° = 3.5e-5 rad)
            let learned = |o: f64| CartOffset { offset_m: o, var_m2: 1e-10 };
            let (c, d) = (fit1(&truth, &dets, learned(0.0)).measurement, fit1(&wrong, &dets, learned(0.001)).measurement);
            assert!((c.theta_rad - d.theta_rad).abs() < 1e-9 && (c.x_m - d.x_m).abs() < 1e-9, "{c:?} vs {d:?}");
            assert!((c.covariance - d.covariance).norm() < 1e-12 * c.covariance.norm());
            // trusting the wrong rig outright is what biased θ before
            let e = fit1(&wrong, &dets, CartOffset::default()).measurement;
            assert!((e.theta_rad - c.theta_rad).abs() > 1e-4, "{} vs {}", e.theta_rad, c.theta_rad);
        }
    }

    #[test]
    fn one_rod_tag_takes_x_from_the_cart_and_carries_its_variance() {
        let rig = rig();
        let dets: Vec<_> = synth(&rig, 0.25, 0.02, 0.2, 3).into_iter().filter(|d| d.id != 0).collect();
        let base = CartOffset { offset_m: 0.0, var_m2: 1e-8 };
        let f = fit1(&rig, &dets, base);
        let m = f.measurement;
        assert_eq!((m.rod_tags, m.cart_tags), (1, 1));
        assert!(f.cart_offsets_observed.is_empty());
        // x's variance includes the offset's
        assert!(m.covariance[(1, 1)] > 1e-8);
        // the θ–x covariance predicts how θ moves with the offset: dθ = (cov_θx / var_x)·dx
        let dx = 2e-4;
        let shifted = fit1(&rig, &dets, CartOffset { offset_m: dx, ..base }).measurement;
        let k = m.covariance[(0, 1)] / m.covariance[(1, 1)];
        let moved = shifted.theta_rad - m.theta_rad;
        assert!(k.abs() > 0.1, "{k}");
        assert!((moved - k * dx).abs() < 0.02 * (k * dx).abs(), "moved {moved}, predicted {}", k * dx);
        assert!((shifted.x_m - m.x_m - dx).abs() < 1e-12);
        // and θ's variance is more than that of θ at a known x
        let sure = fit0(&rig, &dets, None).unwrap();
        assert!(m.covariance[(0, 0)] > sure.covariance[(0, 0)]);
    }

    #[test]
    fn a_held_pivot_redone_with_later_offsets_matches_a_fit_made_with_them() {
        // one rod tag, the cart tag 1.5 mm from where the rig puts it: fitted
        // first with the rig's word (σ 5 mm), then redone with the offset a
        // smoother learns later; it must equal a fit made with that offset
        let truth = rig();
        let mut wrong = truth.clone();
        wrong.cart_tags[0].dx += 0.0015;
        let dets: Vec<_> = synth(&truth, -0.35, 0.03, 0.1, 11).into_iter().filter(|d| d.id != 0).collect();
        let prior = CartOffset { offset_m: 0.0, var_m2: 0.005f64.powi(2) };
        let first = fit1(&wrong, &dets, prior);
        let held = first.held_pivot.clone().expect("one rod tag holds the pivot at the cart's x");
        let learned = CartOffset { offset_m: 0.0015, var_m2: 1e-9 };
        let (theta, x, cov) = held.redo(first.measurement.theta_rad, &[learned]);
        let direct = fit1(&wrong, &dets, learned).measurement;
        // the prior's θ is off by the offset's share; the redone one is not
        assert!((first.measurement.theta_rad + 0.35).abs() > 1e-3, "{}", first.measurement.theta_rad);
        assert!((theta - direct.theta_rad).abs() < 2e-6 && (x - direct.x_m).abs() < 1e-9, "{theta} vs {}", direct.theta_rad);
        // x's share of the covariance is the direct fit's; θ's own variance
        // keeps the first fit's residuals (the held x's error in them), so it
        // can only overstate
        assert!((cov[(1, 1)] - direct.covariance[(1, 1)]).abs() < 1e-6 * direct.covariance[(1, 1)]);
        assert!((cov[(0, 1)] - direct.covariance[(0, 1)]).abs() < 0.02 * direct.covariance[(0, 1)].abs(), "{cov} vs {}", direct.covariance);
        assert!(cov[(0, 0)] >= direct.covariance[(0, 0)] && cov[(0, 0)] < 0.1 * first.measurement.covariance[(0, 0)], "{cov} vs {} and {}", direct.covariance, first.measurement.covariance);
        // two rod tags never lean on the cart
        assert!(fit1(&wrong, &synth(&truth, -0.35, 0.03, 0.1, 11), prior).held_pivot.is_none());
    }

    #[test]
    fn the_covariance_matches_the_scatter_of_the_estimates() {
        // 400 noisy frames of one pose: the reported variances of θ and x
        // should match their sample variances (within ±30 %: the sampling
        // error of a variance from 400 draws is ±7 % at 1σ, and σ² from the
        // residuals of 8–12 corners each is itself noisy)
        let rig = rig();
        for two_rod_tags in [true, false] {
            let (mut th, mut xs, mut var_th, mut var_x) = (vec![], vec![], 0.0, 0.0);
            let n = 400;
            for k in 0..n {
                let dets: Vec<_> = synth(&rig, 0.1, 0.03, 0.3, 100 + k).into_iter().filter(|d| two_rod_tags || d.id != 0).collect();
                let m = fit0(&rig, &dets, Some((0.1, 0.03))).unwrap();
                th.push(m.theta_rad);
                xs.push(m.x_m);
                var_th += m.covariance[(0, 0)] / n as f64;
                var_x += m.covariance[(1, 1)] / n as f64;
            }
            let sample_var = |v: &[f64]| {
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                v.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / (v.len() - 1) as f64
            };
            let (rt, rx) = (sample_var(&th) / var_th, sample_var(&xs) / var_x);
            assert!((0.7..1.3).contains(&rt) && (0.7..1.3).contains(&rx), "two rod tags {two_rod_tags}: θ ratio {rt}, x ratio {rx}");
        }
    }
}
