//! Calibration boards rendered through the full camera model: a chessboard
//! at any pose, for camera-calibration sequences with known truth.

use nalgebra::{Point2, Rotation3, Vector3};
use pendulum_vision::camera::CameraModel;

use crate::error::{DatasetError, Result};
use crate::render::sample_offsets;

/// A flat calibration target: what its surface looks like at (x, y), m.
pub trait BoardPattern {
    /// Region id (for edge detection) and shade (0 black … 1 white).
    fn shade(&self, x: f64, y: f64) -> (u32, f32);
}

impl BoardPattern for Chessboard {
    fn shade(&self, x: f64, y: f64) -> (u32, f32) {
        Chessboard::shade(self, x, y)
    }
}

/// A grid of tag36h11 tags (ids 0, 1, … row by row), `tag_m` black squares
/// `gap_m` apart, each with its white margin; board x right, y down, tags
/// upright (their top toward −y).
#[derive(Debug, Clone)]
pub struct TagGrid {
    /// Tags per row.
    pub cols: usize,
    /// Rows.
    pub rows: usize,
    /// Black-square side, m.
    pub tag_m: f64,
    /// Gap between black squares, m (≥ 2 cells for the margins).
    pub gap_m: f64,
    bitmaps: Vec<pendulum_vision::tags::TagBitmap>,
}

impl TagGrid {
    /// A grid; fails when the gap leaves no room for the tags' margins.
    pub fn new(cols: usize, rows: usize, tag_m: f64, gap_m: f64) -> Result<Self> {
        if gap_m < 2.0 * tag_m / 8.0 {
            return Err(DatasetError::Invalid("the gap must leave a one-cell white margin around each tag".into()));
        }
        let bitmaps = (0..cols * rows).map(|id| pendulum_vision::tags::tag36h11(id as u32)).collect::<std::result::Result<_, _>>()?;
        Ok(Self { cols, rows, tag_m, gap_m, bitmaps })
    }
}

impl BoardPattern for TagGrid {
    fn shade(&self, x: f64, y: f64) -> (u32, f32) {
        let pitch = self.tag_m + self.gap_m;
        let cell = self.tag_m / 8.0;
        let (w, h) = (self.cols as f64 * pitch - self.gap_m, self.rows as f64 * pitch - self.gap_m);
        if x < -self.gap_m || y < -self.gap_m || x > w + self.gap_m || y > h + self.gap_m {
            return (0, 0.35);
        }
        let (i, j) = ((x / pitch).floor(), (y / pitch).floor());
        if i >= 0.0 && j >= 0.0 && (i as usize) < self.cols && (j as usize) < self.rows {
            let (lx, ly) = (x - i * pitch, y - j * pitch);
            // the tag image (10 cells) starts one cell before the black square
            let (col, row) = ((lx / cell + 1.0).floor(), (ly / cell + 1.0).floor());
            if (0.0..10.0).contains(&col) && (0.0..10.0).contains(&row) {
                let k = j as usize * self.cols + i as usize;
                let white = self.bitmaps[k].white(row as usize, col as usize);
                return (2 + (k * 100 + row as usize * 10 + col as usize) as u32, if white { 0.95 } else { 0.05 });
            }
        }
        (1, 0.95)
    }
}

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
pub fn render_board(cam: &CameraModel, board: &dyn BoardPattern, r_cam_board: &Rotation3<f64>, t_cam_board: &Vector3<f64>, supersample: usize) -> Result<Vec<u8>> {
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

/// Any board drawn as an image (e.g. OpenCV's `CharucoBoard::draw`): the
/// image's pixel (col, row) covers board (x, y) = ((col, row) + ½)/scale, m.
#[derive(Debug, Clone)]
pub struct ImageBoard {
    /// Grey pixels, row-major.
    pub pixels: Vec<u8>,
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Pixels per metre.
    pub px_per_m: f64,
}

impl BoardPattern for ImageBoard {
    fn shade(&self, x: f64, y: f64) -> (u32, f32) {
        let (c, r) = ((x * self.px_per_m).floor(), (y * self.px_per_m).floor());
        if c < 0.0 || r < 0.0 || c as usize >= self.width || r as usize >= self.height {
            return (0, 0.35);
        }
        let v = self.pixels[r as usize * self.width + c as usize];
        // region: the texel itself, so every texel edge is supersampled
        (1 + (r as usize * self.width + c as usize) as u32, v as f32 / 255.0)
    }
}
