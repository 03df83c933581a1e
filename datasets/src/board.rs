//! Calibration boards rendered through the full camera model: a chessboard
//! at any pose, for camera-calibration sequences with known truth.

use nalgebra::{Point2, Rotation3, Vector3};
use pendulum_vision::camera::CameraModel;

use crate::error::{DatasetError, Result};
use crate::render::sample_offsets;

/// A chessboard: `cols × rows` inner corners (OpenCV's patternSize) of
/// squares `square_m` wide, with a white border one square wide.
#[derive(Debug, Clone, PartialEq)]
pub struct Chessboard {
    /// Inner corners along x.
    pub cols: usize,
    /// Inner corners along y.
    pub rows: usize,
    /// Square edge, m.
    pub square_m: f64,
}

impl Chessboard {
    /// The inner corners in the board frame (z = 0), row by row, as OpenCV
    /// orders `findChessboardCorners` output for an unrotated view.
    pub fn object_points(&self) -> Vec<Vector3<f64>> {
        let mut v = Vec::new();
        for r in 0..self.rows {
            for c in 0..self.cols {
                v.push(Vector3::new((c + 1) as f64 * self.square_m, (r + 1) as f64 * self.square_m, 0.0));
            }
        }
        v
    }

    /// Shade at board coordinates (x, y) in metres: squares, white border, grey outside.
    fn shade(&self, x: f64, y: f64) -> (u32, f32) {
        let (w, h) = ((self.cols + 1) as f64 * self.square_m, (self.rows + 1) as f64 * self.square_m);
        let b = self.square_m;
        if x < -b || y < -b || x > w + b || y > h + b {
            return (0, 0.35);
        }
        if x < 0.0 || y < 0.0 || x > w || y > h {
            return (1, 0.95);
        }
        let (i, j) = ((x / self.square_m) as usize, (y / self.square_m) as usize);
        let black = (i + j) % 2 == 0;
        (2 + (j * (self.cols + 1) + i) as u32, if black { 0.05 } else { 0.95 })
    }
}

/// Renders a board whose frame maps to the camera frame by `X_c = R·X_b + t`.
pub fn render_board(cam: &CameraModel, board: &Chessboard, r_cam_board: &Rotation3<f64>, t_cam_board: &Vector3<f64>, supersample: usize) -> Result<Vec<u8>> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    if w == 0 || h == 0 {
        return Err(DatasetError::Invalid("zero-size image".into()));
    }
    let n = r_cam_board * Vector3::z();
    let c = n.dot(t_cam_board);
    let inv = r_cam_board.inverse();
    // ray through each pixel corner, in the camera frame (z = 1)
    let stride = w + 1;
    let mut rays = Vec::with_capacity(stride * (h + 1));
    for j in 0..=h {
        for i in 0..=w {
            let u = cam.undistort_pixel(Point2::new(i as f64 - 0.5, j as f64 - 0.5));
            rays.push(Vector3::new(u.x, u.y, 1.0));
        }
    }
    let hit = |d: &Vector3<f64>| -> (u32, f32) {
        let den = n.dot(d);
        if den.abs() < 1e-12 || c / den <= 0.0 {
            return (0, 0.35);
        }
        let p = inv * (d * (c / den) - t_cam_board);
        board.shade(p.x, p.y)
    };
    let corners: Vec<(u32, f32)> = rays.iter().map(hit).collect();
    let offsets = sample_offsets(supersample.max(1));
    let mut out = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let k = j * stride + i;
            let q = [corners[k], corners[k + 1], corners[k + stride], corners[k + stride + 1]];
            let v = if q.iter().all(|c| c.0 == q[0].0) {
                0.25 * q.iter().map(|c| c.1).sum::<f32>()
            } else {
                let (r00, r10, r01, r11) = (rays[k], rays[k + 1], rays[k + stride], rays[k + stride + 1]);
                offsets
                    .iter()
                    .map(|&(fx, fy)| {
                        let top = r00 + (r10 - r00) * fx;
                        let bot = r01 + (r11 - r01) * fx;
                        hit(&(top + (bot - top) * fy)).1
                    })
                    .sum::<f32>()
                    / offsets.len() as f32
            };
            out.push((v.clamp(0.0, 1.0) * 255.0).round() as u8);
        }
    }
    Ok(out)
}
