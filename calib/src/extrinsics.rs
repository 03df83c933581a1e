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
