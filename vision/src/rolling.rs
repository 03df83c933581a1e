//! Rolling shutter: a camera that reads its rows one after another sees
//! each row at its own time. Row `y` (OpenCV pixel rows, centres at whole
//! numbers) is seen `(y − h/2) · readout / h` after the frame's time, which
//! is the middle row's (the rig's `readout_ms` is the top-to-bottom span).
//!
//! [`deskew`] moves each detected corner to where it was at the frame's
//! time: back along its own image velocity, predicted from the tracker's
//! state (θ, ω, x, v) through the rig's geometry and the camera model, by
//! its row's time offset. The fit then sees one instant, so a fast swing is
//! neither sheared nor stamped late.

use nalgebra::Point2;

use crate::camera::CameraModel;
use crate::detect::TagDetection;
use crate::rig::Rig;

/// Half the time step of the image velocity's central difference, s.
const VELOCITY_STEP_S: f64 = 1e-3;

/// The detections moved to the frame's time: each corner back along its
/// image velocity at `state` = (θ, ω, x, v) by its row's offset from the
/// middle row, `readout_s` being the camera's top-to-bottom readout. A tag
/// the rig does not name, or whose corners do not project, is kept as it is.
pub fn deskew(rig: &Rig, cam: &CameraModel, dets: &[TagDetection], state: (f64, f64, f64, f64), readout_s: f64) -> Vec<TagDetection> {
    let (theta, omega, x, v) = state;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::EXAMPLE_RIG;

    /// Corners of every tag of the example rig as a rolling shutter sees
    /// them while the rod swings at `omega` and the cart moves at `v`: each
    /// corner found by iterating on its own row's time.
    fn rolling_view(rig: &Rig, cam: &CameraModel, state: (f64, f64, f64, f64), readout_s: f64) -> (Vec<TagDetection>, Vec<TagDetection>) {
        let (theta, omega, x, v) = state;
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

    #[test]
    fn deskewed_corners_are_where_the_frame_time_puts_them() {
        let rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap();
        let cam = rig.camera_model();
        // a fast swing (about 340°/s) and a moving cart, 10 ms of readout
        let state = (0.3, 6.0, 0.05, 0.8);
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
