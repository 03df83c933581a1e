//! The angle fit: (θ, x) of the rig model that best reprojects every
//! detected corner of every rod and cart tag through the calibrated camera.
//!
//! Gauss–Newton with Levenberg–Marquardt damping, from the prediction (or a
//! coarse search over θ when there is none). Per-tag PnP is never used: a
//! planar tag's pose flips by tens of degrees under noise, but the rig model
//! has only two unknowns and no such ambiguity. The covariance is
//! σ²·(JᵀJ)⁻¹ with σ² from the residuals; fits whose RMS residual exceeds
//! `max_rms_px` are rejected.

use nalgebra::{Matrix2, Point2, Vector2};

use crate::camera::CameraModel;
use crate::detect::TagDetection;
use crate::rig::Rig;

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

/// One frame's measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleMeasurement {
    /// θ, rad.
    pub theta_rad: f64,
    /// x, m (NaN when unobservable: fixed pivot without cart tags is not that case).
    pub x_m: f64,
    /// Covariance of (θ, x).
    pub covariance: Matrix2<f64>,
    /// RMS reprojection residual, px.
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

struct Obs<'a> {
    rig: &'a Rig,
    cam: &'a CameraModel,
    corners: Vec<(Kind, [Point2<f64>; 4])>,
}

#[derive(Clone, Copy)]
enum Kind {
    Rod(usize),
    Cart(usize),
}

impl Obs<'_> {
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
}

fn sum_sq(v: &[f64]) -> f64 {
    v.iter().map(|r| r * r).sum()
}

/// Fits (θ, x) to the detections of rig tags; `guess` is the prediction.
pub fn fit(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], guess: Option<(f64, f64)>, cfg: &FitConfig) -> Result<AngleMeasurement, FitFailure> {
    let mut corners = Vec::new();
    for d in dets {
        if let Some(i) = rig.tags.iter().position(|t| t.id == d.id) {
            corners.push((Kind::Rod(i), d.corners_px));
        } else if let Some(i) = rig.cart_tags.iter().position(|t| t.id == d.id) {
            corners.push((Kind::Cart(i), d.corners_px));
        }
    }
    let rod_tags = corners.iter().filter(|c| matches!(c.0, Kind::Rod(_))).count();
    let cart_tags = corners.len() - rod_tags;
    if corners.is_empty() {
        return Err(FitFailure::NoTags);
    }
    if rod_tags == 0 {
        return Err(FitFailure::NoRodTags);
    }
    let obs = Obs { rig, cam, corners };
    let fixed = cfg.fixed_x_m;
    let mut r = Vec::new();
    let cost = |theta: f64, x: f64, r: &mut Vec<f64>| if obs.residuals(theta, x, r) { sum_sq(r) } else { f64::INFINITY };
    // start: the prediction, or the best of a coarse θ search
    let (mut theta, mut x) = match guess {
        Some((t, x0)) if t.is_finite() && x0.is_finite() => (t, fixed.unwrap_or(x0)),
        _ => {
            let x0 = fixed.unwrap_or(0.0);
            let mut best = (0.0, f64::INFINITY);
            for k in -36..36 {
                let t = k as f64 * std::f64::consts::PI / 36.0;
                let c = cost(t, x0, &mut r);
                if c < best.1 {
                    best = (t, c);
                }
            }
            (best.0, x0)
        }
    };
    let n_params = if fixed.is_some() { 1 } else { 2 };
    let mut lambda = 1e-3;
    let mut current = cost(theta, x, &mut r);
    let (mut rp, mut rm) = (Vec::new(), Vec::new());
    let mut jtj = Matrix2::zeros();
    for _ in 0..cfg.max_iterations {
        // numerical Jacobian, central differences (smooth, two columns)
        let (ht, hx) = (1e-6, 1e-6);
        obs.residuals(theta, x, &mut r);
        let mut jt = vec![0.0; r.len()];
        let mut jx = vec![0.0; r.len()];
        obs.residuals(theta + ht, x, &mut rp);
        obs.residuals(theta - ht, x, &mut rm);
        for k in 0..r.len() {
            jt[k] = (rp[k] - rm[k]) / (2.0 * ht);
        }
        if fixed.is_none() {
            obs.residuals(theta, x + hx, &mut rp);
            obs.residuals(theta, x - hx, &mut rm);
            for k in 0..r.len() {
                jx[k] = (rp[k] - rm[k]) / (2.0 * hx);
            }
        }
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
        jtj = Matrix2::new(dot(&jt, &jt), dot(&jt, &jx), dot(&jx, &jt), dot(&jx, &jx));
        if fixed.is_some() {
            jtj[(1, 1)] = 1.0;
        }
        let g = Vector2::new(dot(&jt, &r), dot(&jx, &r));
        let mut improved = false;
        for _ in 0..8 {
            let damped = jtj + Matrix2::from_diagonal(&Vector2::new(jtj[(0, 0)], jtj[(1, 1)])) * lambda;
            let Some(step) = damped.try_inverse().map(|inv| -(inv * g)) else { return Err(FitFailure::Degenerate) };
            let (t2, x2) = (theta + step[0], if fixed.is_some() { x } else { x + step[1] });
            let c2 = cost(t2, x2, &mut rp);
            if c2 < current {
                let small = step.norm() < 1e-10;
                theta = t2;
                x = x2;
                current = c2;
                lambda = (lambda * 0.3).max(1e-9);
                improved = !small;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let n = r.len();
    let rms = (current / n as f64).sqrt();
    if !(rms <= cfg.max_rms_px) {
        return Err(FitFailure::Implausible { rms_px: rms });
    }
    let dof = (n.saturating_sub(n_params)).max(1) as f64;
    let sigma2 = (current / dof).max(cfg.min_sigma_px * cfg.min_sigma_px);
    let mut cov = jtj.try_inverse().ok_or(FitFailure::Degenerate)? * sigma2;
    if fixed.is_some() {
        cov[(0, 1)] = 0.0;
        cov[(1, 0)] = 0.0;
        cov[(1, 1)] = 0.0;
    }
    Ok(AngleMeasurement { theta_rad: theta, x_m: x, covariance: cov, rms_px: rms, rod_tags, cart_tags })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::EXAMPLE_RIG;

    fn synth(rig: &Rig, theta: f64, x: f64, noise: f64) -> Vec<TagDetection> {
        let cam = rig.camera_model();
        let mut k = 0u64;
        let mut jitter = || {
            k = k.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            noise * (((k >> 11) as f64 / (1u64 << 53) as f64) - 0.5)
        };
        let mut v = Vec::new();
        for t in &rig.tags {
            let c = rig.rod_tag_corners(t, theta, x).map(|w| cam.project(&w).unwrap());
            v.push(TagDetection { id: t.id, corners_px: c.map(|p| Point2::new(p.x + jitter(), p.y + jitter())), margin: 50.0 });
        }
        for t in &rig.cart_tags {
            let c = rig.cart_tag_corners(t, x).map(|w| cam.project(&w).unwrap());
            v.push(TagDetection { id: t.id, corners_px: c.map(|p| Point2::new(p.x + jitter(), p.y + jitter())), margin: 50.0 });
        }
        v
    }

    #[test]
    fn recovers_theta_and_x_without_a_guess() {
        let rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("r.toml")).unwrap();
        let cam = rig.camera_model();
        for (theta, x) in [(0.0, 0.0), (0.4, 0.05), (-0.7, -0.08), (2.5, 0.0)] {
            let dets = synth(&rig, theta, x, 0.0);
            let m = fit(&rig, &cam, &dets, None, &FitConfig::default()).unwrap();
            assert!((m.theta_rad - theta).abs() < 1e-8, "{theta}: {m:?}");
            assert!((m.x_m - x).abs() < 1e-8);
        }
    }

    #[test]
    fn noise_gives_a_covariance_and_outliers_are_rejected() {
        let rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("r.toml")).unwrap();
        let cam = rig.camera_model();
        let dets = synth(&rig, 0.2, 0.01, 0.5);
        let m = fit(&rig, &cam, &dets, Some((0.19, 0.0)), &FitConfig::default()).unwrap();
        assert!((m.theta_rad - 0.2).abs() < 2e-3 && m.covariance[(0, 0)] > 0.0);
        // one rod tag alone still gives both unknowns
        let one: Vec<_> = dets.iter().filter(|d| d.id == 1).cloned().collect();
        assert!(fit(&rig, &cam, &one, None, &FitConfig::default()).is_ok());
        // cart tag alone gives no θ, but x
        let cart: Vec<_> = dets.iter().filter(|d| d.id == 10).cloned().collect();
        assert_eq!(fit(&rig, &cam, &cart, None, &FitConfig::default()), Err(FitFailure::NoRodTags));
        let (x, var) = fit_cart_x(&rig, &cam, &cart, 0.0, &FitConfig::default()).unwrap();
        assert!((x - 0.01).abs() < 1e-3 && var > 0.0, "{x}");
        // a corrupted tag makes the fit implausible
        let mut bad = dets.clone();
        bad[0].corners_px[2].x += 25.0;
        assert!(matches!(fit(&rig, &cam, &bad, None, &FitConfig::default()), Err(FitFailure::Implausible { .. })));
    }
}

/// x alone from the cart tags, when no rod tag is seen: a 1-D Gauss–Newton
/// on the cart tags' corners. Returns (x, variance) or None.
pub fn fit_cart_x(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], guess_x: f64, cfg: &FitConfig) -> Option<(f64, f64)> {
    let obs: Vec<(usize, [Point2<f64>; 4])> = dets.iter().filter_map(|d| rig.cart_tags.iter().position(|t| t.id == d.id).map(|i| (i, d.corners_px))).collect();
    if obs.is_empty() {
        return None;
    }
    let residuals = |x: f64| -> Option<Vec<f64>> {
        let mut r = Vec::new();
        for (i, c) in &obs {
            for (w, o) in rig.cart_tag_corners(&rig.cart_tags[*i], x).iter().zip(c) {
                let p = cam.project(w)?;
                r.push(p.x - o.x);
                r.push(p.y - o.y);
            }
        }
        Some(r)
    };
    let mut x = if guess_x.is_finite() { guess_x } else { 0.0 };
    let mut jj = 0.0;
    for _ in 0..cfg.max_iterations {
        let (r, rp, rm) = (residuals(x)?, residuals(x + 1e-6)?, residuals(x - 1e-6)?);
        let j: Vec<f64> = rp.iter().zip(&rm).map(|(a, b)| (a - b) / 2e-6).collect();
        jj = j.iter().map(|v| v * v).sum::<f64>();
        let jr: f64 = j.iter().zip(&r).map(|(a, b)| a * b).sum();
        if jj <= 0.0 {
            return None;
        }
        let step = jr / jj;
        x -= step;
        if step.abs() < 1e-12 {
            break;
        }
    }
    let r = residuals(x)?;
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    if !(rms <= cfg.max_rms_px) {
        return None;
    }
    let sigma2 = (rms * rms * r.len() as f64 / (r.len() - 1).max(1) as f64).max(cfg.min_sigma_px * cfg.min_sigma_px);
    Some((x, sigma2 / jj))
}
