//! Geometric tests of the renderer against OpenCV's `projectPoints`.

use nalgebra::Point3;
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;
use pendulum_vision::rig::{Rig, EXAMPLE_RIG};

use super::render::{RenderConfig, Renderer, SceneState, Shutter};

/// A close-up rig: the camera 0.5 m in front of the rod, 8 cm tags, so a
/// tag cell is 14 px and an edge profile has room on both sides.
fn close_rig(dist: [f64; 5], rvec: [f64; 3]) -> Rig {
    let mut rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap();
    rig.camera.tvec = [0.0, 0.3, 0.5];
    rig.camera.rvec = rvec;
    rig.camera.dist = dist;
    rig.pendulum.rod_width = 0.1;
    rig.tags = vec![pendulum_vision::rig::RodTag { id: 3, size: 0.08, s: 0.3 }];
    rig.cart_tags.clear();
    rig
}

fn project_cv(rig: &Rig, pts: &[Point3<f64>]) -> Vec<Point2d> {
    let c = &rig.camera;
    let obj: Vector<Point3d> = pts.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let rvec = Mat::from_slice(&c.rvec).unwrap().try_clone().unwrap();
    let tvec = Mat::from_slice(&c.tvec).unwrap().try_clone().unwrap();
    let k = Mat::from_slice_2d(&[[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]]).unwrap();
    let dist = Mat::from_slice(&c.dist).unwrap().try_clone().unwrap();
    let mut out = Vector::<Point2d>::new();
    opencv::calib3d::project_points_def(&obj, &rvec, &tvec, &k, &dist, &mut out).unwrap();
    out.to_vec()
}

/// Sub-pixel position of a near-vertical edge at image row `y`, by area:
/// over a window around `x_guess` the white fraction equals the distance from
/// the window's left edge to the edge (exact for an area-sampled straight edge).
fn edge_x(img: &[f32], w: usize, y: usize, x_guess: f64, white_left: bool, black: f32, white: f32) -> f64 {
    let i0 = (x_guess - 3.0).round() as usize;
    let i1 = (x_guess + 3.0).round() as usize;
    let mut white_area = 0.0;
    for i in i0..=i1 {
        white_area += ((img[y * w + i] - black) / (white - black)) as f64;
    }
    let span = (i1 - i0 + 1) as f64;
    let left = i0 as f64 - 0.5;
    if white_left {
        left + white_area
    } else {
        left + (span - white_area)
    }
}

fn edge_y(img: &[f32], w: usize, x: usize, y_guess: f64, white_above: bool, black: f32, white: f32) -> f64 {
    let j0 = (y_guess - 3.0).round() as usize;
    let j1 = (y_guess + 3.0).round() as usize;
    let mut white_area = 0.0;
    for j in j0..=j1 {
        white_area += ((img[j * w + x] - black) / (white - black)) as f64;
    }
    let span = (j1 - j0 + 1) as f64;
    let top = j0 as f64 - 0.5;
    if white_above {
        top + white_area
    } else {
        top + (span - white_area)
    }
}

/// Least-squares line through points, as (point, unit direction).
fn fit_line(pts: &[(f64, f64)]) -> ((f64, f64), (f64, f64)) {
    let n = pts.len() as f64;
    let (mx, my) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        sxx += (p.0 - mx) * (p.0 - mx);
        sxy += (p.0 - mx) * (p.1 - my);
        syy += (p.1 - my) * (p.1 - my);
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    ((mx, my), (angle.cos(), angle.sin()))
}

fn intersect(a: ((f64, f64), (f64, f64)), b: ((f64, f64), (f64, f64))) -> (f64, f64) {
    let ((px, py), (dx, dy)) = a;
    let ((qx, qy), (ex, ey)) = b;
    let den = dx * ey - dy * ex;
    let t = ((qx - px) * ey - (qy - py) * ex) / den;
    (px + t * dx, py + t * dy)
}

/// The check: projected corners land where the rendered corners
/// appear, within 0.05 px on a clean render. The rendered corner is
/// measured independently of the renderer's geometry: edges located by
/// area along rows and columns, lines fitted, and intersected.
#[test]
fn rendered_tag_corners_match_opencv_projection() {
    const TOLERANCE_PX: f64 = 0.05;
    for theta in [0.0f64, 0.12, -0.2] {
        let rig = close_rig([0.0; 5], [1.5707963, 0.0, 0.0]);
        let cfg = RenderConfig::default();
        let r = Renderer::new(&rig, cfg.clone()).unwrap();
        let img = r.render(&SceneState { x_m: 0.01, theta_rad: theta, occluders: vec![] });
        let w = rig.camera.width as usize;
        let corners3 = rig.rod_tag_corners(&rig.tags[0], theta, 0.01);
        let proj = project_cv(&rig, &corners3);
        let (bl, br, tr, tl) = (proj[0], proj[1], proj[2], proj[3]);
        let edge_pts = |a: Point2d, b: Point2d, vertical: bool, white_first: bool| -> Vec<(f64, f64)> {
            let mut v = Vec::new();
            // interior 60 % of the edge, away from the corners
            for k in 0..40 {
                let t = 0.2 + 0.6 * k as f64 / 39.0;
                let (x, y) = (a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t);
                if vertical {
                    let row = y.round() as usize;
                    // x of the projected edge at this row's centre
                    let tt = (row as f64 - a.y) / (b.y - a.y);
                    let xg = a.x + (b.x - a.x) * tt;
                    v.push((edge_x(&img, w, row, xg, white_first, cfg.tag_black, cfg.tag_white), row as f64));
                } else {
                    let col = x.round() as usize;
                    let tt = (col as f64 - a.x) / (b.x - a.x);
                    let yg = a.y + (b.y - a.y) * tt;
                    v.push((col as f64, edge_y(&img, w, col, yg, white_first, cfg.tag_black, cfg.tag_white)));
                }
            }
            v
        };
        let left = fit_line(&edge_pts(bl, tl, true, true));
        let right = fit_line(&edge_pts(br, tr, true, false));
        let bottom = fit_line(&edge_pts(bl, br, false, false));
        let top = fit_line(&edge_pts(tl, tr, false, true));
        let measured = [intersect(left, bottom), intersect(right, bottom), intersect(right, top), intersect(left, top)];
        for (m, p) in measured.iter().zip(&proj) {
            let err = ((m.0 - p.x).powi(2) + (m.1 - p.y).powi(2)).sqrt();
            assert!(err < TOLERANCE_PX, "θ = {theta}: rendered corner {m:?} vs projectPoints ({}, {}): {err:.4} px", p.x, p.y);
        }
    }
}

/// With lens distortion and an oblique camera, edges are curves: every
/// measured edge point must lie on the projected edge (projected densely
/// with OpenCV) within 0.05 px.
#[test]
fn rendered_edges_follow_the_distorted_projection() {
    let rig = close_rig([-0.28, 0.09, 0.0008, -0.0006, 0.0], [1.35, 0.25, 0.12]);
    let cfg = RenderConfig::default();
    let r = Renderer::new(&rig, cfg.clone()).unwrap();
    let theta = 0.1;
    let img = r.render(&SceneState { x_m: 0.0, theta_rad: theta, occluders: vec![] });
    let w = rig.camera.width as usize;
    let c = rig.rod_tag_corners(&rig.tags[0], theta, 0.0);
    // left edge BL→TL, densely projected
    let dense: Vec<Point3<f64>> = (0..=2000).map(|k| c[0] + (c[3] - c[0]) * (k as f64 / 2000.0)).collect();
    let curve = project_cv(&rig, &dense);
    let mut worst = 0.0f64;
    for row in (curve[400].y.min(curve[1600].y).ceil() as usize)..(curve[400].y.max(curve[1600].y).floor() as usize) {
        // projected edge x at this row: interpolate the dense curve
        let k = curve.windows(2).position(|p| (p[0].y - row as f64) * (p[1].y - row as f64) <= 0.0).unwrap();
        let (p, q) = (curve[k], curve[k + 1]);
        let xp = p.x + (q.x - p.x) * (row as f64 - p.y) / (q.y - p.y);
        let xm = edge_x(&img, w, row, xp, true, cfg.tag_black, cfg.tag_white);
        worst = worst.max((xm - xp).abs());
    }
    // a single row's area estimate carries the supersampling quantisation
    // (1/64 of a pixel at 8×8) and the edge's curvature within the pixel
    assert!(worst < 0.05, "worst row error {worst:.4} px");
}

#[test]
fn the_cached_background_path_matches_a_full_render() {
    // the fast path redraws only what moves, as patches over a cached
    // background; a full render classifies every pixel corner. Same frames,
    // to one grey level: swings, the rod leaving the frame, occluders; and
    // 81 samples a pixel (two words of sample masks, the last one partial).
    let example = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap();
    let oblique = close_rig([-0.22, 0.05, 0.0, 0.0, 0.0], [1.45, 0.12, 0.08]);
    let occluder = |x_m: f64| crate::render::Occluder { y_m: -0.3, x_m, z_m: 0.25, width_m: 0.06, height_m: 0.1 };
    for (rig, supersample) in [(example.clone(), 8), (oblique, 8), (example, 9)] {
        let r = Renderer::new(&rig, RenderConfig { supersample, ..RenderConfig::default() }).unwrap();
        let mut fast = Vec::new();
        for k in 0..14 {
            let occluders = if k >= 12 { vec![occluder(0.02 * k as f64 - 0.25)] } else { vec![] };
            let st = SceneState { x_m: 0.15 * (k as f64 * 0.7).sin(), theta_rad: 0.6 * (k as f64 * 1.3).sin(), occluders };
            r.render_into(&mut fast, Shutter::Global(&st));
            let full = r.render_full(&st);
            let worst = fast.iter().zip(&full).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            let bad: Vec<_> = fast.iter().zip(&full).enumerate().filter(|(_, (a, b))| (*a - *b).abs() * 255.0 > 1.0).map(|(k, _)| (k % r.width(), k / r.width())).take(8).collect();
            assert!(worst * 255.0 <= 1.0, "state {k}: {} grey levels apart, at {bad:?}", worst * 255.0);
            // the state is seen: the frame is not the bare background
            let moved = full.iter().zip(r.background()).filter(|(a, b)| (*a - *b).abs() > 0.05).count();
            assert!(moved > 1000, "state {k}: only {moved} pixels differ from the background");
        }
    }
}
