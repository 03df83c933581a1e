//! Rolling shutter: a camera that reads its rows one after another sees
//! each row at its own time. Row `y` (OpenCV pixel rows, centres at whole
//! numbers) is seen `(y − h/2) · readout / h` after the frame's time, which
//! is the middle row's (the rig's `readout_ms` is the top-to-bottom span).
//!
//! [`deskew`] moves each detected corner to where it was at the frame's
//! time: back along its own image velocity, predicted from the tracker's
//! state ([`Prediction`]: θ, ω, x, v) through the rig's geometry and the camera model, by
//! its row's time offset. The fit then sees one instant, so a fast swing is
//! neither sheared nor stamped late.

use nalgebra::Point2;

use crate::camera::CameraModel;
use crate::detect::TagDetection;
use crate::rig::Rig;
use crate::tracker::Prediction;

/// Half the time step of the image velocity's central difference, s.
const VELOCITY_STEP_S: f64 = 1e-3;

/// The detections moved to the frame's time: each corner back along its
/// image velocity at `state` (θ, ω, x, v) by its row's offset from the
/// middle row, `readout_s` being the camera's top-to-bottom readout. A tag
/// the rig does not name, or whose corners do not project, is kept as it is.
pub fn deskew(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], state: Prediction, readout_s: f64) -> Vec<TagDetection> {
    let Prediction { theta_rad: theta, omega_rad_s: omega, x_m: x, v_m_s: v } = state;
    let row_s = readout_s / cam.height as f64;
    let middle = 0.5 * cam.height as f64;
    let h = VELOCITY_STEP_S;
    dets.iter()
        .map(|d| {
            let corners_at = |dt: f64| {
                let (th, xx) = (theta + omega * dt, x + v * dt);
                if let Some(t) = rig.tags.iter().find(|t| t.id == d.id) {
                    Some(rig.rod_tag_corners(t, th, xx))
                } else {
                    rig.cart_tags.iter().find(|t| t.id == d.id).map(|t| rig.cart_tag_corners(t, xx))
                }
            };
            let (Some(ahead), Some(behind)) = (corners_at(h), corners_at(-h)) else { return d.clone() };
            let mut out = d.clone();
            for ((c, a), b) in out.corners_px.iter_mut().zip(&ahead).zip(&behind) {
                let (Some(pa), Some(pb)) = (cam.project(a), cam.project(b)) else { return d.clone() };
                let velocity = (pa - pb) / (2.0 * h);
                let dt = (c.y - middle) * row_s;
                *c = Point2::from(c.coords - velocity * dt);
            }
            out
        })
        .collect()
}

/// How far in time the fit's θ and x sit from the frame's time, s, for a
/// rolling shutter: `[[τ_θω, τ_θv], [τ_xω, τ_xv]]`, so that the fit of the
/// sheared corners measures θ + τ_θω·ω + τ_θv·v and x + τ_xω·ω + τ_xv·v.
///
/// Each corner is seen at its row's offset d from the middle row, and so
/// moves by d·(ω ∂c/∂θ + v ∂c/∂x); the fit maps those moves through its
/// least-squares solution (AᵀA)⁻¹Aᵀ, A the corners' image Jacobian in (θ,
/// x) at `state`, every corner weighted alike. With no rod tag among
/// `dets` θ is not fitted: its row is 0 and x comes from the cart tags.
/// None when nothing the rig names projects.
pub fn time_offsets(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], state: Prediction, readout_s: f64) -> Option<[[f64; 2]; 2]> {
    let Prediction { theta_rad: theta, x_m: x, .. } = state;
    let row_s = readout_s / cam.height as f64;
    let middle = 0.5 * cam.height as f64;
    let h = VELOCITY_STEP_S;
    // per corner: ∂c/∂θ, ∂c/∂x and its row's offset
    let mut rows: Vec<(nalgebra::Vector2<f64>, nalgebra::Vector2<f64>, f64)> = Vec::new();
    let mut rod = false;
    for d in dets {
        let corners = |th: f64, xx: f64| {
            if let Some(t) = rig.tags.iter().find(|t| t.id == d.id) {
                Some(rig.rod_tag_corners(t, th, xx))
            } else {
                rig.cart_tags.iter().find(|t| t.id == d.id).map(|t| rig.cart_tag_corners(t, xx))
            }
        };
        let (Some(tp), Some(tm), Some(xp), Some(xm)) = (corners(theta + h, x), corners(theta - h, x), corners(theta, x + h), corners(theta, x - h)) else { continue };
        rod |= rig.tags.iter().any(|t| t.id == d.id);
        for (k, c) in d.corners_px.iter().enumerate() {
            let (Some(a), Some(b), Some(p), Some(q)) = (cam.project(&tp[k]), cam.project(&tm[k]), cam.project(&xp[k]), cam.project(&xm[k])) else { continue };
            rows.push(((a - b) / (2.0 * h), (p - q) / (2.0 * h), (c.y - middle) * row_s));
        }
    }
    if rows.is_empty() {
        return None;
    }
    if !rod {
        // x alone: (JxᵀJx)⁻¹ Jxᵀ D Jx
        let (num, den) = rows.iter().fold((0.0, 0.0), |(n, d), (_, jx, dt)| (n + dt * jx.norm_squared(), d + jx.norm_squared()));
        return (den > 0.0).then(|| [[0.0, 0.0], [0.0, num / den]]);
    }
    let (mut ata, mut atd) = (nalgebra::Matrix2::<f64>::zeros(), nalgebra::Matrix2::<f64>::zeros());
    for (jt, jx, dt) in &rows {
        let a = nalgebra::Matrix2::from_columns(&[*jt, *jx]);
        ata += a.transpose() * a;
        atd += a.transpose() * a * *dt;
    }
    let t = ata.try_inverse()? * atd;
    Some([[t[(0, 0)], t[(0, 1)]], [t[(1, 0)], t[(1, 1)]]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::EXAMPLE_RIG;

    /// Corners of every tag of the example rig as a rolling shutter sees
    /// them while the rod swings at `omega` and the cart moves at `v`: each
    /// corner found by iterating on its own row's time.
    fn rolling_view(rig: &Rig, cam: &CameraModel, state: Prediction, readout_s: f64) -> (Vec<TagDetection>, Vec<TagDetection>) {
        let Prediction { theta_rad: theta, omega_rad_s: omega, x_m: x, v_m_s: v } = state;
        let row_s = readout_s / cam.height as f64;
        let mut rolling = Vec::new();
        let mut still = Vec::new();
        let world = |id: u32, dt: f64| {
            let (th, xx) = (theta + omega * dt, x + v * dt);
            match rig.tags.iter().find(|t| t.id == id) {
                Some(t) => rig.rod_tag_corners(t, th, xx),
                None => rig.cart_tag_corners(rig.cart_tags.iter().find(|t| t.id == id).unwrap(), xx),
            }
        };
        for id in rig.tags.iter().map(|t| t.id).chain(rig.cart_tags.iter().map(|t| t.id)) {
            let at0 = world(id, 0.0).map(|p| cam.project(&p).unwrap());
            let mut seen = at0;
            for (k, c) in seen.iter_mut().enumerate() {
                // the row a corner is seen at depends on when it is seen
                for _ in 0..20 {
                    let dt = (c.y - 0.5 * cam.height as f64) * row_s;
                    *c = cam.project(&world(id, dt)[k]).unwrap();
                }
            }
            rolling.push(TagDetection { id, corners_px: seen, margin: 50.0 });
            still.push(TagDetection { id, corners_px: at0, margin: 50.0 });
        }
        (rolling, still)
    }

    /// The fit's offsets in time, by hand, on the example rig (rod tags at
    /// s = 0.20 and 0.45 m, rows 275 and 100 of 480) with a 25 ms readout:
    /// the tags are seen d₁ = +1.82 ms and d₂ = −7.29 ms from the middle
    /// row. From two tag positions xₖ = x + v·dₖ + sₖ(θ + ω·dₖ), with x and
    /// θ both fitted: θ = (x₂ − x₁)/Δs, so τ_θv = (d₂ − d₁)/Δs (a cart at
    /// 0.08 m/s tilts the rod by −0.167°) and τ_θω = (s₂d₂ − s₁d₁)/Δs; x =
    /// x₁ − s₁θ, so τ_xv = d₁ − s₁(d₂ − d₁)/Δs. A cart tag alone is seen at
    /// its own row's offset.
    #[test]
    fn the_fits_offsets_in_time_are_the_hand_computed_ones() {
        let rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap();
        let cam = rig.camera_model();
        let readout = 0.025;
        let state = Prediction { theta_rad: 0.0, omega_rad_s: 0.0, x_m: 0.0, v_m_s: 0.0 };
        let (_, still) = rolling_view(&rig, &cam, state, readout);
        let rod: Vec<_> = still.iter().filter(|d| rig.tags.iter().any(|t| t.id == d.id)).cloned().collect();
        let centre_row = |d: &TagDetection| d.corners_px.iter().map(|c| c.y).sum::<f64>() / 4.0;
        let offset = |d: &TagDetection| (centre_row(d) - 240.0) * readout / 480.0;
        let (d1, d2) = (offset(&rod[0]), offset(&rod[1]));
        assert!((d1 - 1.82e-3).abs() < 0.05e-3 && (d2 + 7.29e-3).abs() < 0.05e-3, "{d1} {d2}");
        let (s1, s2) = (rig.tags[0].s, rig.tags[1].s);
        let ds = s2 - s1;
        let t = time_offsets(&rig, &cam, &rod, state, readout).unwrap();
        // the hand figures take each tag at its centre; the fit also reads
        // each tag's corners, 28 rows apart, so within 5 %
        let close = |got: f64, want: f64, what: &str| assert!((got - want).abs() < 0.05 * want.abs(), "{what}: {got} against {want} by hand");
        close(t[0][1], (d2 - d1) / ds, "τ_θv");
        close(t[0][1] * 0.08, -0.167f64.to_radians(), "the tilt at 0.08 m/s");
        close(t[0][0], (s2 * d2 - s1 * d1) / ds, "τ_θω");
        close(t[1][1], d1 - s1 * (d2 - d1) / ds, "τ_xv");
        let cart: Vec<_> = still.iter().filter(|d| rig.cart_tags.iter().any(|t| t.id == d.id)).cloned().collect();
        let t = time_offsets(&rig, &cam, &cart, state, readout).unwrap();
        close(t[1][1], offset(&cart[0]), "a cart tag's τ_xv");
        assert_eq!(t[0], [0.0, 0.0], "no θ without a rod tag");
        assert!(time_offsets(&rig, &cam, &[], state, readout).is_none());
    }

    #[test]
    fn deskewed_corners_are_where_the_frame_time_puts_them() {
        let rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap();
        let cam = rig.camera_model();
        // a fast swing (about 340°/s) and a moving cart, 10 ms of readout
        let state = Prediction { theta_rad: 0.3, omega_rad_s: 6.0, x_m: 0.05, v_m_s: 0.8 };
        let (rolling, still) = rolling_view(&rig, &cam, state, 0.010);
        let worst = |a: &[TagDetection]| {
            a.iter().zip(&still).flat_map(|(p, q)| p.corners_px.iter().zip(&q.corners_px).map(|(u, w)| (u - w).norm())).fold(0.0f64, f64::max)
        };
        let skewed = worst(&rolling);
        let fixed = worst(&deskew(&rig, &cam, &rolling, state, 0.010));
        assert!(skewed > 2.0, "the swing should shear the tags by pixels, got {skewed} px");
        assert!(fixed < 0.05 * skewed && fixed < 0.1, "deskewed corners are {fixed} px off (skewed {skewed} px)");
        // a global shutter is left alone
        assert_eq!(deskew(&rig, &cam, &rolling, state, 0.0), rolling);
    }
}
