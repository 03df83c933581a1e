//! The pivot and the zero angle, from the rod tags' paths.
//!
//! With the extrinsics known, each rod tag's centre (the intersection of its
//! undistorted diagonals) is back-projected onto the rod plane
//! y = −rod_thickness/2. Swinging, every tag traces a circle about the
//! pivot: one common centre and a radius per tag are fitted by
//! Gauss–Newton. When the cart moves, the frame's cart position (from its
//! cart tags) is subtracted first, so the circles are about the pivot in
//! the cart's frame. The zero angle comes from a recording of the rod at rest,
//! hanging: the mean direction from the pivot to the tags is θ = π.

use nalgebra::{DMatrix, DVector, Point2, Point3, Rotation3, Vector3};
use pendulum_vision::detect::TagDetection;
use pendulum_vision::rig::Rig;

use crate::error::{CalibError, Result};

/// Result of the swing fit.
#[derive(Debug, Clone, PartialEq)]
pub struct PivotFit {
    /// Pivot in the rig's current world frame, (x, z), m.
    pub pivot_xz_m: (f64, f64),
    /// Fitted radius of each tag's circle, m, with its id.
    pub radii_m: Vec<(u32, f64)>,
    /// RMS distance of the points from their circles, m.
    pub rms_m: f64,
    /// Points used.
    pub points: usize,
}

/// The shortest swing `calibrate pivot` takes, rad: a shorter arc leaves the
/// circles' centre loose along the rod.
pub const MIN_SWING_ARC_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// How near the bottom a swing's arc must reach, rad: the rig's zero angle
/// may be a few degrees off before this calibration.
pub const BOTTOM_MARGIN_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// A tag whose fitted circle is this far from the rig's `s` is refused, m: a
/// ruler gives `s` to a millimetre or two, so the swing did not fix the pivot
/// (or `s` is wrong). From half of it, a warning.
pub const MAX_RADIUS_ERROR_M: f64 = 0.010;

/// The largest zero-angle correction taken from a rest recording, rad.
pub const MAX_ZERO_CORRECTION_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// Relative disagreement between a tag's measured and stated size that
/// earns a warning: the back-projected size is good to ~0.5 % on clean frames.
pub const TAG_SIZE_TOLERANCE: f64 = 0.02;

/// The rod tags seen over a recording, frame by frame: each tag's centre on
/// the rod plane (in the cart's frame when the rig has cart tags; a frame
/// without them counts but gives no point), and each tag's measured size.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TagPoints {
    /// (tag id, centre (x, z) m).
    pub points: Vec<(u32, (f64, f64))>,
    /// Frames seen.
    pub frames: usize,
    /// Frames that gave at least one point.
    pub frames_with_rod: usize,
    /// Each rod tag's measured sizes: (sum, count), m.
    pub sizes: std::collections::BTreeMap<u32, (f64, usize)>,
}

impl TagPoints {
    /// One frame's detections (of the rig's tags only).
    pub fn add_frame(&mut self, rig: &Rig, dets: &[TagDetection]) {
        self.frames += 1;
        // the pivot moves with the cart: measure in the cart's frame when its tags are seen
        let (x_cart, moving) = match cart_x(rig, dets) {
            Some(x) => (x, true),
            None => (0.0, false),
        };
        if !rig.cart_tags.is_empty() && !moving {
            return;
        }
        let before = self.points.len();
        for d in dets.iter().filter(|d| rig.tags.iter().any(|t| t.id == d.id)) {
            if let Some(p) = tag_centre_on_plane(rig, d) {
                self.points.push((d.id, (p.0 - x_cart, p.1)));
            }
            if let Some(size) = tag_size_on_plane(rig, d) {
                let e = self.sizes.entry(d.id).or_insert((0.0, 0));
                e.0 += size;
                e.1 += 1;
            }
        }
        self.frames_with_rod += usize::from(self.points.len() > before);
    }

    /// The tags whose mean measured size is off the rig's by more than
    /// [`TAG_SIZE_TOLERANCE`]: (id, measured m, stated m).
    pub fn size_mismatches(&self, rig: &Rig) -> Vec<(u32, f64, f64)> {
        self.sizes
            .iter()
            .filter_map(|(id, (sum, n))| {
                let t = rig.tags.iter().find(|t| t.id == *id)?;
                let measured = sum / *n as f64;
                ((measured / t.size - 1.0).abs() > TAG_SIZE_TOLERANCE).then_some((*id, measured, t.size))
            })
            .collect()
    }

    /// The share of frames that gave a point.
    pub fn tracked_share(&self) -> f64 {
        self.frames_with_rod as f64 / self.frames.max(1) as f64
    }
}

/// A tag's centre on the plane y = `plane_y`, in world (x, z).
pub fn tag_centre_on(rig: &Rig, d: &TagDetection, plane_y: f64) -> Option<(f64, f64)> {
    let cam = rig.camera_model();
    let c: Vec<Point2<f64>> = d.corners_px.iter().map(|p| {
        let u = cam.undistort_pixel(*p);
        Point2::new(u.x, u.y)
    }).collect();
    // intersection of the diagonals BL–TR and BR–TL (exact under perspective)
    let (p, r) = (c[0], c[2] - c[0]);
    let (q, s) = (c[1], c[3] - c[1]);
    let den = r.x * s.y - r.y * s.x;
    if den.abs() < 1e-15 {
        return None;
    }
    let t = ((q.x - p.x) * s.y - (q.y - p.y) * s.x) / den;
    let m = p + r * t;
    let dir = cam.r_cam_world.inverse() * Vector3::new(m.x, m.y, 1.0);
    let o = cam.centre_world();
    let lambda = (plane_y - o.y) / dir.y;
    (lambda > 0.0).then(|| (o.x + lambda * dir.x, o.z + lambda * dir.z))
}

/// The side of a rod tag's black square measured on the rod plane, m (mean
/// of its four edges, each corner back-projected through the camera model).
pub fn tag_size_on_plane(rig: &Rig, d: &TagDetection) -> Option<f64> {
    let cam = rig.camera_model();
    let o = cam.centre_world();
    let y = -0.5 * rig.pendulum.rod_thickness;
    let pts: Option<Vec<(f64, f64)>> = d
        .corners_px
        .iter()
        .map(|p| {
            let (_, dir) = cam.ray_world(*p);
            let lambda = (y - o.y) / dir.y;
            (lambda > 0.0).then(|| (o.x + lambda * dir.x, o.z + lambda * dir.z))
        })
        .collect();
    let pts = pts?;
    let edge = |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
    Some((0..4).map(|k| edge(pts[k], pts[(k + 1) % 4])).sum::<f64>() / 4.0)
}

/// A rod tag's centre on the rod plane, in world (x, z).
pub fn tag_centre_on_plane(rig: &Rig, d: &TagDetection) -> Option<(f64, f64)> {
    tag_centre_on(rig, d, -0.5 * rig.pendulum.rod_thickness)
}

/// The cart's x in a frame, from its cart tags (mean over those seen).
pub fn cart_x(rig: &Rig, dets: &[TagDetection]) -> Option<f64> {
    let xs: Vec<f64> = dets
        .iter()
        .filter_map(|d| {
            let t = rig.cart_tags.iter().find(|t| t.id == d.id)?;
            tag_centre_on(rig, d, -t.dy).map(|(x, _)| x - t.dx)
        })
        .collect();
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Fits the pivot to per-tag point sets.
pub fn fit_pivot(points: &[(u32, (f64, f64))]) -> Result<PivotFit> {
    let mut ids: Vec<u32> = points.iter().map(|p| p.0).collect();
    ids.sort();
    ids.dedup();
    if points.len() < 10 {
        return Err(CalibError::TooFewViews { found: points.len(), needed: 10 });
    }
    // start: the centroid shifted down by a typical radius
    let n = points.len() as f64;
    let (mx, mz) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p.1 .0 / n, a.1 + p.1 .1 / n));
    let mut x = DVector::from_element(2 + ids.len(), 0.0);
    x[0] = mx;
    x[1] = mz;
    for (k, id) in ids.iter().enumerate() {
        let pts: Vec<_> = points.iter().filter(|p| p.0 == *id).collect();
        x[2 + k] = pts.iter().map(|p| ((p.1 .0 - mx).powi(2) + (p.1 .1 - mz).powi(2)).sqrt()).sum::<f64>() / pts.len() as f64;
    }
    for _ in 0..50 {
        let mut j = DMatrix::zeros(points.len(), x.len());
        let mut r = DVector::zeros(points.len());
        for (i, (id, (px, pz))) in points.iter().enumerate() {
            let k = ids.iter().position(|v| v == id).unwrap_or(0);
            let (dx, dz) = (px - x[0], pz - x[1]);
            let d = (dx * dx + dz * dz).sqrt().max(1e-12);
            r[i] = d - x[2 + k];
            j[(i, 0)] = -dx / d;
            j[(i, 1)] = -dz / d;
            j[(i, 2 + k)] = -1.0;
        }
        let step = (j.transpose() * &j).try_inverse().ok_or_else(|| CalibError::Degenerate("the tag paths do not constrain a circle: swing the pendulum through a wider arc".into()))? * (j.transpose() * &r);
        x -= &step;
        if step.norm() < 1e-12 {
            break;
        }
    }
    let mut sq = 0.0;
    for (id, (px, pz)) in points {
        let k = ids.iter().position(|v| v == id).unwrap_or(0);
        sq += (((px - x[0]).powi(2) + (pz - x[1]).powi(2)).sqrt() - x[2 + k]).powi(2);
    }
    Ok(PivotFit { pivot_xz_m: (x[0], x[1]), radii_m: ids.iter().enumerate().map(|(k, id)| (*id, x[2 + k])).collect(), rms_m: (sq / n).sqrt(), points: points.len() })
}

/// The arc a swing covers about a pivot, as θ is measured (0 upright, ±π
/// hanging, positive toward +X).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingArc {
    /// Where the covered arc starts, going toward +θ, rad in (−π, π].
    pub from_rad: f64,
    /// Its length, rad (2π for a rod that went all the way round).
    pub span_rad: f64,
}

impl SwingArc {
    /// Whether the arc contains θ (rad).
    pub fn contains(&self, theta: f64) -> bool {
        self.reaches(theta, 0.0)
    }

    /// Whether the arc, widened by `margin` (rad) at both ends, contains θ.
    pub fn reaches(&self, theta: f64, margin: f64) -> bool {
        (theta - self.from_rad + margin).rem_euclid(std::f64::consts::TAU) <= self.span_rad + 2.0 * margin
    }

    /// Where the arc ends, rad in (−π, π].
    pub fn to_rad(&self) -> f64 {
        let t = (self.from_rad + self.span_rad).rem_euclid(std::f64::consts::TAU);
        if t > std::f64::consts::PI { t - std::f64::consts::TAU } else { t }
    }
}

/// The smallest arc about `pivot_xz_m` that holds every point's direction:
/// the circle less its widest gap.
pub fn swing_arc(pivot_xz_m: (f64, f64), points: &[(f64, f64)]) -> Option<SwingArc> {
    let mut phi: Vec<f64> = points.iter().map(|(x, z)| (x - pivot_xz_m.0).atan2(z - pivot_xz_m.1)).filter(|p| p.is_finite()).collect();
    if phi.is_empty() {
        return None;
    }
    phi.sort_by(f64::total_cmp);
    // the widest gap between neighbours, the wrap-around one included
    let n = phi.len();
    let (mut gap, mut after) = (phi[0] + std::f64::consts::TAU - phi[n - 1], 0);
    for k in 1..n {
        if phi[k] - phi[k - 1] > gap {
            (gap, after) = (phi[k] - phi[k - 1], k);
        }
    }
    Some(SwingArc { from_rad: phi[after], span_rad: std::f64::consts::TAU - gap })
}

/// The zero-angle correction δ, rad: the mean direction from the pivot to
/// the tags of a hanging rod, measured like θ, minus π.
pub fn zero_offset(pivot_xz_m: (f64, f64), rest_points: &[(f64, f64)]) -> Result<f64> {
    if rest_points.is_empty() {
        return Err(CalibError::TooFewViews { found: 0, needed: 1 });
    }
    let (mut s, mut c) = (0.0, 0.0);
    for (x, z) in rest_points {
        let phi = (x - pivot_xz_m.0).atan2(z - pivot_xz_m.1);
        s += phi.sin();
        c += phi.cos();
    }
    let phi = s.atan2(c);
    let d = phi - std::f64::consts::PI;
    Ok((d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI)
}

/// Moves the rig's world frame onto the fitted pivot and turns it by δ about
/// Y, so that θ = 0 is upright: `R' = R·R_y(δ)`, `t' = R·p + t`.
pub fn corrected_rig(rig: &Rig, pivot_xz_m: (f64, f64), delta_rad: f64) -> Rig {
    let cam = rig.camera_model();
    let p = Point3::new(pivot_xz_m.0, 0.0, pivot_xz_m.1);
    let r_new = cam.r_cam_world * Rotation3::from_axis_angle(&Vector3::y_axis(), delta_rad);
    let t_new = cam.r_cam_world * p.coords + cam.t_cam_world;
    let mut out = rig.clone();
    let v = r_new.scaled_axis();
    out.camera.rvec = [v.x, v.y, v.z];
    out.camera.tvec = [t_new.x, t_new.y, t_new.z];
    out
}

/// Applies a fitted pivot and zero angle to a rig. With cart tags the pivot
/// was measured in the cart's frame: its x is a correction of the cart tags'
/// `dx` (x = 0 stays the rig's convention), its z moves the world origin (and
/// the cart tags' `dz` with it, so they stay where they are). Without cart
/// tags the pivot is fixed and the world origin moves onto it.
pub fn apply_pivot(rig: &Rig, fit: &PivotFit, delta_rad: f64) -> Rig {
    let (px, pz) = fit.pivot_xz_m;
    if rig.cart_tags.is_empty() {
        return corrected_rig(rig, (px, pz), delta_rad);
    }
    let mut out = corrected_rig(rig, (0.0, pz), delta_rad);
    for t in &mut out.cart_tags {
        t.dx -= px;
        t.dz -= pz;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn at(theta_deg: &[f64]) -> Vec<(f64, f64)> {
        theta_deg.iter().map(|t| (0.2 * t.to_radians().sin(), 0.2 * t.to_radians().cos())).collect()
    }

    #[test]
    fn tag_points_count_every_frame_and_flag_a_tag_of_the_wrong_size() {
        let rig = pendulum_datasets::presets::loop_rig();
        let (a, b) = (&rig.tags[0], &rig.tags[1]);
        let mut seen = TagPoints::default();
        seen.add_frame(&rig, &[]);
        seen.add_frame(&rig, &[]);
        assert_eq!((seen.frames, seen.frames_with_rod, seen.points.len(), seen.tracked_share()), (2, 0, 0, 0.0));
        // tag a measured 5 % large over two frames, tag b 1 % small
        seen.sizes.insert(a.id, (2.0 * 1.05 * a.size, 2));
        seen.sizes.insert(b.id, (0.99 * b.size, 1));
        let off = seen.size_mismatches(&rig);
        assert_eq!(off.len(), 1, "{off:?}");
        assert_eq!(off[0].0, a.id);
        assert!((off[0].1 - 1.05 * a.size).abs() < 1e-12 && off[0].2 == a.size);
    }

    #[test]
    fn a_swing_through_the_bottom_covers_it_across_the_wrap() {
        // from 150° through 180° to −160° (200°)
        let a = swing_arc((0.0, 0.0), &at(&[150.0, 170.0, 180.0, -170.0, -160.0])).unwrap();
        assert!((a.span_rad.to_degrees() - 50.0).abs() < 1e-9, "{a:?}");
        assert!((a.from_rad.to_degrees() - 150.0).abs() < 1e-9 && (a.to_rad().to_degrees() + 160.0).abs() < 1e-9, "{a:?}");
        assert!(a.contains(PI) && a.contains(-PI) && !a.contains(0.0) && !a.contains(2.0));
    }

    #[test]
    fn a_rocking_rod_near_upright_misses_the_bottom() {
        let a = swing_arc((0.0, 0.0), &at(&[-12.0, -3.0, 4.0, 15.0])).unwrap();
        assert!((a.span_rad.to_degrees() - 27.0).abs() < 1e-9 && !a.contains(PI) && a.contains(0.0), "{a:?}");
        // a full turn covers everything
        let all: Vec<f64> = (0..36).map(|k| k as f64 * 10.0 - 180.0).collect();
        let a = swing_arc((0.0, 0.0), &at(&all)).unwrap();
        assert!(a.span_rad.to_degrees() > 349.0 && a.contains(PI) && a.contains(1.0));
        // a rod at rest just beside the bottom reaches it within a margin
        let a = swing_arc((0.0, 0.0), &at(&[178.0, 178.5])).unwrap();
        assert!(!a.contains(PI) && a.reaches(PI, 3f64.to_radians()) && !a.reaches(PI, 1f64.to_radians()));
        assert!(swing_arc((0.0, 0.0), &[]).is_none());
    }
}
