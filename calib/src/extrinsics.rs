//! The rig's extrinsics from one view of a chessboard laid on the rod's
//! front plane (what `pendulum calibrate rig` solves).
//!
//! The board's first inner corner sits at world (x0, −offset, z0); its
//! columns run along +X and its rows along −Z, in the plane y = −offset
//! (toward the camera from the pivot axis). OpenCV's iterative solvePnP
//! gives `X_c = R(rvec)·X_w + tvec`.

use nalgebra::Point3;
use opencv::core::{Mat, Point2f, Point3f, Vector};
use opencv::prelude::*;
use pendulum_vision::camera::CameraModel;

use crate::error::{CalibError, Result};
use crate::intrinsics::Intrinsics;

/// A chessboard on the front plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontPlaneBoard {
    /// Inner corners along a row.
    pub cols: usize,
    /// Inner corners along a column.
    pub rows: usize,
    /// Square edge, m.
    pub square_m: f64,
    /// World (x, z) of the first inner corner, m.
    pub origin_xz_m: (f64, f64),
    /// Distance of the board plane in front of the pivot axis, toward the camera, m.
    pub offset_m: f64,
}

impl FrontPlaneBoard {
    /// World positions of the inner corners, row by row (OpenCV's corner order).
    pub fn world_points(&self) -> Vector<Point3f> {
        let (x0, z0) = self.origin_xz_m;
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (r, c)))
            .map(|(r, c)| Point3f::new((x0 + c as f64 * self.square_m) as f32, (-self.offset_m) as f32, (z0 - r as f64 * self.square_m) as f32))
            .collect()
    }
}

/// The solved extrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigExtrinsics {
    /// Rotation world → camera, Rodrigues vector.
    pub rvec: [f64; 3],
    /// Translation world → camera, m.
    pub tvec: [f64; 3],
    /// Largest distance between a detected corner and its reprojection through the solved camera, px.
    pub max_reprojection_px: f64,
}

/// Solves the camera pose from the board's detected inner corners (in
/// [`FrontPlaneBoard::world_points`] order) and the camera's intrinsics.
pub fn solve_rig_extrinsics(intr: &Intrinsics, board: &FrontPlaneBoard, corners: &Vector<Point2f>) -> Result<RigExtrinsics> {
    let obj = board.world_points();
    if obj.len() != corners.len() {
        return Err(CalibError::Other(format!("{} corners detected, the board has {}", corners.len(), obj.len())));
    }
    let [fx, fy, cx, cy] = intr.k;
    let k = Mat::from_slice_2d(&[[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])?;
    let dist = Mat::from_slice(&intr.dist)?.try_clone()?;
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    if !opencv::calib3d::solve_pnp(&obj, corners, &k, &dist, &mut rvec, &mut tvec, false, opencv::calib3d::SOLVEPNP_ITERATIVE)? {
        return Err(CalibError::Degenerate("solvePnP failed on the board view".into()));
    }
    let (r, t) = (rvec.data_typed::<f64>()?, tvec.data_typed::<f64>()?);
    if r.len() != 3 || t.len() != 3 || !r.iter().chain(t).all(|v| v.is_finite()) {
        return Err(CalibError::Degenerate("solvePnP gave no finite pose".into()));
    }
    let (rvec, tvec) = ([r[0], r[1], r[2]], [t[0], t[1], t[2]]);
    // reprojection check of the board through the solved camera
    let cam = CameraModel::new(intr.width, intr.height, intr.k, intr.dist, rvec, tvec);
    let mut worst = 0.0f64;
    for (o, p) in obj.iter().zip(corners.iter()) {
        if let Some(q) = cam.project(&Point3::new(o.x as f64, o.y as f64, o.z as f64)) {
            worst = worst.max(((q.x - p.x as f64).powi(2) + (q.y - p.y as f64).powi(2)).sqrt());
        }
    }
    Ok(RigExtrinsics { rvec, tvec, max_reprojection_px: worst })
}

/// The mean shade of a board square: nine samples within its middle half,
/// the square given by its centre and its two edge vectors (px). None when a
/// sample falls outside the image.
fn square_shade(gray: &Mat, centre: (f64, f64), u: (f64, f64), v: (f64, f64)) -> Result<Option<f64>> {
    let mut sum = 0.0;
    for a in [-0.25, 0.0, 0.25] {
        for b in [-0.25, 0.0, 0.25] {
            let (x, y) = (centre.0 + a * u.0 + b * v.0, centre.1 + a * u.1 + b * v.1);
            let (c, r) = (x.round() as i32, y.round() as i32);
            if !(c >= 0 && r >= 0 && c < gray.cols() && r < gray.rows()) {
                return Ok(None);
            }
            sum += *gray.at_2d::<u8>(r, c)? as f64;
        }
    }
    Ok(Some(sum / 9.0))
}

/// A chessboard of COLS × ROWS inner corners with COLS + ROWS odd has a
/// marked corner: its two corner squares at the ends of the corner list are
/// of opposite colours, and the black one is the board's top left (as
/// OpenCV's pattern and `rig print --board` draw it). Returns the corners
/// ordered from that end, or None for a board that looks the same turned
/// 180° (COLS + ROWS even), whose detected order says nothing.
pub fn marked_corner_first(gray: &Mat, cols: usize, rows: usize, corners: &Vector<Point2f>) -> Result<Option<Vector<Point2f>>> {
    if (cols + rows) % 2 == 0 || cols < 2 || rows < 2 || corners.len() != cols * rows {
        return Ok(None);
    }
    let p = |k: usize| -> Result<(f64, f64)> {
        let q = corners.get(k)?;
        Ok((q.x as f64, q.y as f64))
    };
    let n = cols * rows;
    // the corner square beyond corner 0, and the one beyond the last corner
    let (c0, c1, cr) = (p(0)?, p(1)?, p(cols)?);
    let (u0, v0) = ((c1.0 - c0.0, c1.1 - c0.1), (cr.0 - c0.0, cr.1 - c0.1));
    let first = square_shade(gray, (c0.0 - 0.5 * (u0.0 + v0.0), c0.1 - 0.5 * (u0.1 + v0.1)), u0, v0)?;
    let (e0, e1, er) = (p(n - 1)?, p(n - 2)?, p(n - 1 - cols)?);
    let (u1, v1) = ((e0.0 - e1.0, e0.1 - e1.1), (e0.0 - er.0, e0.1 - er.1));
    let last = square_shade(gray, (e0.0 + 0.5 * (u1.0 + v1.0), e0.1 + 0.5 * (u1.1 + v1.1)), u1, v1)?;
    let (Some(first), Some(last)) = (first, last) else {
        return Err(CalibError::Other("the board's corner squares run outside the image: the whole board, its white border too, must be in view".into()));
    };
    if (first - last).abs() < 20.0 {
        return Err(CalibError::Other(format!("the board's two corner squares look alike ({first:.0} and {last:.0} of 255): the picture is too dark, too bright or blurred to tell the board's black corner")));
    }
    Ok(Some(if first < last { corners.clone() } else { corners.iter().rev().collect() }))
}

/// Whether a camera (world → camera rotation `rvec`) stands upright: its
/// image's down direction points down the world's Z.
pub fn camera_upright(rvec: [f64; 3]) -> bool {
    let r = nalgebra::Rotation3::new(nalgebra::Vector3::from(rvec));
    // the camera's y axis in the world: the second row of R
    r.matrix()[(1, 2)] < 0.0
}

/// Solves the extrinsics with the board's orientation settled: a marked board
/// (COLS + ROWS odd) is taken from its black corner; a symmetric one by the
/// camera standing upright. A pose with the camera behind the board, or
/// upside down from a marked board (the board hung turned), is an error.
pub fn solve_settled(intr: &Intrinsics, board: &FrontPlaneBoard, gray: &Mat, corners: &Vector<Point2f>) -> Result<RigExtrinsics> {
    let in_front = |e: &RigExtrinsics| CameraModel::new(intr.width, intr.height, intr.k, intr.dist, e.rvec, e.tvec).centre_world().y < -board.offset_m;
    let behind = || CalibError::Other("the solved camera sits behind the board: the corners were matched mirrored; take the picture again with the whole board in view".into());
    match marked_corner_first(gray, board.cols, board.rows, corners)? {
        Some(ordered) => {
            let e = solve_rig_extrinsics(intr, board, &ordered)?;
            if !in_front(&e) {
                return Err(behind());
            }
            if !camera_upright(e.rvec) {
                return Err(CalibError::Other(
                    "the board hangs turned 180°: its black corner square, which marks the first inner corner, is at the bottom right as the camera sees it, so the camera would be upside down; hang the board with that square top left, where --board-origin puts the first inner corner, and take the picture again".into(),
                ));
            }
            Ok(e)
        }
        None => {
            let reversed: Vector<Point2f> = corners.iter().rev().collect();
            let poses = [solve_rig_extrinsics(intr, board, corners)?, solve_rig_extrinsics(intr, board, &reversed)?];
            let fits: Vec<RigExtrinsics> = poses.into_iter().filter(|e| in_front(e) && camera_upright(e.rvec)).collect();
            fits.into_iter().next().ok_or_else(behind)
        }
    }
}

/// Whether the camera sees every corner of `corners` in front of it and
/// inside its image.
fn in_view(rig: &pendulum_vision::rig::Rig, corners: &[Point3<f64>]) -> bool {
    let cam = rig.camera_model();
    let (w, h) = (rig.camera.width as f64, rig.camera.height as f64);
    corners.iter().all(|c| {
        let in_front = (cam.r_cam_world * c.coords + cam.t_cam_world).z > 0.0;
        in_front && cam.project(c).is_some_and(|q| q.x >= 0.0 && q.y >= 0.0 && q.x < w && q.y < h)
    })
}

/// Whether every rod tag's printed area (its black square and one-cell
/// white border) lies in the image at θ and cart x: a frame's `visible`.
pub fn rod_tags_visible(rig: &pendulum_vision::rig::Rig, theta_rad: f64, x_m: f64) -> bool {
    rig.tags.iter().all(|t| {
        let border = pendulum_vision::rig::RodTag { size: t.size * 10.0 / 8.0, ..t.clone() };
        in_view(rig, &rig.rod_tag_corners(&border, theta_rad, x_m))
    })
}

/// Where the camera cannot see the rig's tags, in words: a rod tag upright
/// and hanging (`each_pose`: each pose it misses, "rod tag 1 hanging";
/// else only a rod tag it sees in neither), and a cart tag at x = 0 (any
/// corner behind the camera or outside the image).
pub fn tags_out_of_view(rig: &pendulum_vision::rig::Rig, each_pose: bool) -> Vec<String> {
    let mut out = Vec::new();
    for t in &rig.tags {
        let (up, down) = (in_view(rig, &rig.rod_tag_corners(t, 0.0, 0.0)), in_view(rig, &rig.rod_tag_corners(t, std::f64::consts::PI, 0.0)));
        match (up, down, each_pose) {
            (false, false, _) => out.push(format!("rod tag {} (upright and hanging)", t.id)),
            (false, true, true) => out.push(format!("rod tag {} upright", t.id)),
            (true, false, true) => out.push(format!("rod tag {} hanging", t.id)),
            _ => {}
        }
    }
    for t in &rig.cart_tags {
        if !in_view(rig, &rig.cart_tag_corners(t, 0.0)) {
            out.push(format!("cart tag {}", t.id));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pose_that_projected_the_corners_is_recovered() {
        let intr = Intrinsics { width: 640, height: 480, k: [700.0, 700.0, 320.0, 240.0], dist: [-0.1, 0.02, 0.0, 0.0, 0.0] };
        let (rvec, tvec) = pendulum_vision::camera::look_at(Point3::new(0.12, -0.95, 0.33), Point3::new(0.0, 0.0, 0.22));
        let truth = CameraModel::new(640, 480, intr.k, intr.dist, rvec, tvec);
        let board = FrontPlaneBoard { cols: 9, rows: 6, square_m: 0.05, origin_xz_m: (-0.2, 0.5), offset_m: 0.02 };
        let corners: Vector<Point2f> = board
            .world_points()
            .iter()
            .map(|o| truth.project(&Point3::new(o.x as f64, o.y as f64, o.z as f64)).map(|q| Point2f::new(q.x as f32, q.y as f32)).unwrap())
            .collect();
        let got = solve_rig_extrinsics(&intr, &board, &corners).unwrap();
        for (a, b) in got.rvec.iter().zip(rvec).chain(got.tvec.iter().zip(tvec)) {
            assert!((a - b).abs() < 1e-3, "{:?} vs {rvec:?} {tvec:?}", (got.rvec, got.tvec));
        }
        // float32 corners: a few thousandths of a pixel
        assert!(got.max_reprojection_px < 0.01, "{}", got.max_reprojection_px);
        let short: Vector<Point2f> = corners.iter().take(10).collect();
        assert!(solve_rig_extrinsics(&intr, &board, &short).is_err());
    }
}
