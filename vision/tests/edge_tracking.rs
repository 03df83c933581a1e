//! Edge tracking (`pendulum_vision::refine`) on rendered frames: the corners
//! it finds from a prediction that is off by a pixel or more, against the
//! true corners (the rig projected at the frame's true state) and against
//! the AprilTag detector's; and everything it must refuse: another tag, a
//! tag painted over, a prediction too far off, a frame with no tag at all.
use nalgebra::Point2;
use opencv::core::{Mat, Rect, Scalar};
use opencv::prelude::*;
use pendulum_datasets::dataset::{render_frame, FrameTruth};
use pendulum_datasets::presets::Preset;
use pendulum_datasets::render::Renderer;
use pendulum_datasets::rng::Rng;
use pendulum_vision::detect::{Detector, DetectorConfig};
use pendulum_vision::refine::{track_tag, view, RefineConfig};
use pendulum_vision::source::Frame;
use pendulum_vision::tags::tag36h11;
use pendulum_vision::tracker::{Tracker, TrackerConfig};

fn frames(preset: &str, seed: u64, n: usize) -> (Preset, Vec<(Mat, FrameTruth)>) {
    let preset = Preset::by_name(preset).unwrap();
    let traj = preset.motion.trajectory(seed, n as f64 / preset.fps + 1.0).unwrap();
    let r = Renderer::new(&preset.rig, preset.render.clone()).unwrap();
    let mut rng = Rng::new(seed, 1);
    let h = preset.rig.camera.height as i32;
    let out = (0..n)
        .map(|k| {
            let (px, truth) = render_frame(&r, &preset, traj.as_ref(), k, &mut rng);
            (Mat::from_slice(&px).unwrap().reshape(1, h).unwrap().try_clone().unwrap(), truth)
        })
        .collect();
    (preset, out)
}

/// Each rod tag's true corners (OpenCV pixels) at the frame's true state.
fn true_corners(preset: &Preset, truth: &FrameTruth) -> Vec<(u32, [Point2<f64>; 4])> {
    let cam = preset.rig.camera_model();
    preset
        .rig
        .tags
        .iter()
        .map(|t| {
            let w = preset.rig.rod_tag_corners(t, truth.state.theta_rad, truth.state.x_m);
            (t.id, [0, 1, 2, 3].map(|i| cam.project(&w[i]).unwrap()))
        })
        .collect()
}

/// `c` moved by (dx, dy) px and turned by `turn` rad about its centre.
fn off(c: &[Point2<f64>; 4], dx: f64, dy: f64, turn: f64) -> [Point2<f64>; 4] {
    let m = c.iter().fold(nalgebra::Vector2::zeros(), |a, p| a + p.coords) / 4.0;
    let r = nalgebra::Rotation2::new(turn);
    c.map(|p| Point2::from(m + r * (p.coords - m) + nalgebra::Vector2::new(dx, dy)))
}

fn rms(pairs: &[(Point2<f64>, Point2<f64>)]) -> f64 {
    (pairs.iter().map(|(a, b)| (a - b).norm_squared()).sum::<f64>() / pairs.len() as f64).sqrt()
}

#[test]
fn corners_from_a_prediction_a_pixel_off_are_closer_to_the_truth_than_the_detectors() {
    let cfg = RefineConfig::default();
    for (name, limit_px) in [("clean", 0.05), ("noisy", 0.08), ("blur", 0.10)] {
        let (preset, frames) = frames(name, 3, 12);
        let mut det = Detector::new(DetectorConfig::default()).unwrap();
        let (mut ours, mut april) = (Vec::new(), Vec::new());
        for (k, (m, truth)) in frames.iter().enumerate() {
            let img = view(m).unwrap();
            let found = det.detect(m, None).unwrap();
            for (id, c) in true_corners(&preset, truth) {
                let bits = tag36h11(id).unwrap();
                // a prediction 1.2 px and 1° off, alternating in sign
                let s = if k % 2 == 0 { 1.0 } else { -1.0 };
                let d = track_tag(&img, &off(&c, 1.2 * s, -0.7 * s, 0.017 * s), &bits, &cfg).unwrap_or_else(|| panic!("{name} frame {k}: tag {id} not tracked"));
                assert_eq!(d.id, id);
                ours.extend(d.corners_px.iter().copied().zip(c));
                if let Some(a) = found.iter().find(|a| a.id == id) {
                    april.extend(a.corners_px.iter().copied().zip(c));
                }
            }
        }
        let (e_ours, e_april) = (rms(&ours), rms(&april));
        eprintln!("{name}: corner RMS against the truth, edge tracking {e_ours:.4} px ({} corners), AprilTag {e_april:.4} px ({})", ours.len(), april.len());
        assert!(e_ours < limit_px, "{name}: edge tracking {e_ours:.4} px");
        assert!(april.len() * 2 >= ours.len() && e_ours < e_april, "{name}: edge tracking {e_ours:.4} px against AprilTag's {e_april:.4} px");
    }
}

#[test]
fn another_tag_a_covered_tag_and_a_prediction_too_far_off_are_refused() {
    let cfg = RefineConfig::default();
    let (preset, frames) = frames("clean", 4, 1);
    let (m, truth) = &frames[0];
    let img = view(m).unwrap();
    for (id, c) in true_corners(&preset, truth) {
        let side = (c[1] - c[0]).norm();
        let cell = side / 8.0;
        assert!(track_tag(&img, &c, &tag36h11(id).unwrap(), &cfg).is_some(), "tag {id} tracked from its true corners");
        // the same quad is not another tag
        assert!(track_tag(&img, &c, &tag36h11(id + 7).unwrap(), &cfg).is_none(), "tag {id} taken for tag {}", id + 7);
        // two cells off: the edge search never reaches the tag's own edges,
        // and whatever it finds instead fails the bitmap
        let far = track_tag(&img, &off(&c, 2.0 * cell, 0.0, 0.0), &tag36h11(id).unwrap(), &cfg);
        assert!(far.is_none(), "tag {id} found two cells from where it is: {:?}", far.map(|d| d.corners_px));
        // a tenth of the tag painted over (a finger, a cable): refused, not bent
        let mut covered = m.try_clone().unwrap();
        let (x0, y0) = (c.iter().map(|p| p.x).fold(f64::INFINITY, f64::min), c.iter().map(|p| p.y).fold(f64::INFINITY, f64::min));
        let bar = Rect::new((x0 + 0.45 * side) as i32, (y0 - cell) as i32, (0.1 * side).ceil() as i32, (side + 2.0 * cell) as i32);
        opencv::imgproc::rectangle(&mut covered, bar, Scalar::all(20.0), -1, opencv::imgproc::LINE_8, 0).unwrap();
        assert!(track_tag(&view(&covered).unwrap(), &c, &tag36h11(id).unwrap(), &cfg).is_none(), "tag {id} tracked under a bar");
    }
    // a frame without any tag
    let blank = Mat::new_rows_cols_with_default(m.rows(), m.cols(), opencv::core::CV_8UC1, Scalar::all(128.0)).unwrap();
    for (id, c) in true_corners(&preset, truth) {
        assert!(track_tag(&view(&blank).unwrap(), &c, &tag36h11(id).unwrap(), &cfg).is_none());
    }
}

#[test]
fn the_tracker_follows_edges_and_a_frame_whose_tags_vanish_gives_no_angle() {
    let (preset, frames) = frames("clean", 5, 40);
    let run = |edge_tracking: Option<RefineConfig>, hide: &[usize]| {
        let mut t = Tracker::new(&preset.rig, TrackerConfig { smoother_lag: 0, edge_tracking, ..TrackerConfig::default() }).unwrap();
        let mut out = Vec::new();
        for (k, (m, truth)) in frames.iter().enumerate() {
            let gray = if hide.contains(&k) { Mat::new_rows_cols_with_default(m.rows(), m.cols(), opencv::core::CV_8UC1, Scalar::all(128.0)).unwrap() } else { m.clone() };
            for e in t.process(&Frame { index: k, t_s: truth.t_s, gray }).unwrap() {
                out.push((e.valid, e.theta_rad - frames[e.frame].1.state.theta_rad));
            }
        }
        (out, t.edge_tracked_frames())
    };
    let (with, tracked) = run(Some(RefineConfig::default()), &[20, 21]);
    let (without, none) = run(None, &[20, 21]);
    assert_eq!(none, 0);
    // every frame after the first lock is tracked from its edges, but the
    // hidden ones and the one after them (which the detector re-acquires)
    assert!(tracked >= 34, "{tracked} of 40 frames tracked from their edges");
    for k in [20, 21] {
        assert!(!with[k].0 && !without[k].0, "frame {k} has no tag: valid must be 0");
    }
    let err = |o: &[(bool, f64)]| (o.iter().filter(|e| e.0).map(|e| e.1 * e.1).sum::<f64>() / o.iter().filter(|e| e.0).count() as f64).sqrt().to_degrees();
    let (a, b) = (err(&with), err(&without));
    eprintln!("causal θ RMS over 38 frames: edge tracking {a:.4}°, detector on every frame {b:.4}°");
    assert!(a < 0.01 && b < 0.02, "{a:.4}° / {b:.4}°");
}

/// A tag drawn by OpenCV rather than by our renderer: the bitmap at 40 px a
/// cell on a textured background, warped by a homography at 4× and reduced
/// by area averaging (`warpPerspective`, `resize` INTER_AREA), defocused
/// (`GaussianBlur`) and saved as JPEG (`imencode`, quality 80). Returns the
/// frame and the black square's true corners (BL, BR, TR, TL).
fn opencv_frame(id: u32, quad: [(f64, f64); 4], seed: u64) -> (Mat, [Point2<f64>; 4]) {
    use opencv::core::{Point2f, Size, Vector};
    use opencv::{imgcodecs, imgproc};
    const S: i32 = 40;
    let bits = tag36h11(id).unwrap();
    let n = bits.size as i32;
    let mut tag = Mat::new_rows_cols_with_default(n * S, n * S, opencv::core::CV_8UC1, Scalar::all(0.0)).unwrap();
    for r in 0..n {
        for c in 0..n {
            let v = if bits.white(r as usize, c as usize) { 235.0 } else { 25.0 };
            imgproc::rectangle(&mut tag, Rect::new(c * S, r * S, S, S), Scalar::all(v), -1, imgproc::LINE_8, 0).unwrap();
        }
    }
    // the black square's corners in the tag image (pixel centres at integers)
    let (lo, hi) = (S as f32 - 0.5, (n - 1) as f32 * S as f32 - 0.5);
    let src: Vector<Point2f> = [(lo, hi), (hi, hi), (hi, lo), (lo, lo)].iter().map(|&(x, y)| Point2f::new(x, y)).collect();
    // the 4× frame's coordinates of the wanted 1× corners
    let dst: Vector<Point2f> = quad.iter().map(|&(x, y)| Point2f::new(((x + 0.5) * 4.0 - 0.5) as f32, ((y + 0.5) * 4.0 - 0.5) as f32)).collect();
    let h = imgproc::get_perspective_transform(&src, &dst, opencv::core::DECOMP_LU).unwrap();
    let (w4, h4) = (640 * 4, 480 * 4);
    let mut bg = Mat::new_rows_cols_with_default(480 / 8, 640 / 8, opencv::core::CV_8UC1, Scalar::all(0.0)).unwrap();
    opencv::core::set_rng_seed(seed as i32).unwrap();
    opencv::core::randu(&mut bg, &Scalar::all(40.0), &Scalar::all(200.0)).unwrap();
    let mut big_bg = Mat::default();
    imgproc::resize(&bg, &mut big_bg, Size::new(w4, h4), 0.0, 0.0, imgproc::INTER_CUBIC).unwrap();
    let mut big = big_bg.clone();
    imgproc::warp_perspective(&tag, &mut big, &h, Size::new(w4, h4), imgproc::INTER_LINEAR, opencv::core::BORDER_TRANSPARENT, Scalar::all(0.0)).unwrap();
    let mut small = Mat::default();
    imgproc::resize(&big, &mut small, Size::new(640, 480), 0.0, 0.0, imgproc::INTER_AREA).unwrap();
    let mut soft = Mat::default();
    imgproc::gaussian_blur(&small, &mut soft, Size::new(0, 0), 0.7, 0.0, opencv::core::BORDER_REPLICATE).unwrap();
    let mut jpeg = Vector::<u8>::new();
    imgcodecs::imencode(".jpg", &soft, &mut jpeg, &Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 80])).unwrap();
    let frame = imgcodecs::imdecode(&jpeg, imgcodecs::IMREAD_GRAYSCALE).unwrap();
    (frame, quad.map(|(x, y)| Point2::new(x, y)))
}

#[test]
fn tags_drawn_by_opencv_defocused_and_jpeg_compressed_are_tracked_as_well_as_detected() {
    let cfg = RefineConfig::default();
    let mut det = Detector::new(DetectorConfig::default()).unwrap();
    let (mut ours, mut april) = (Vec::new(), Vec::new());
    let mut rng = Rng::new(11, 3);
    let mut tracked = 0;
    for k in 0..24 {
        // 24–60 px tags, any rotation, a perspective skew of up to 15 %
        let side = 24.0 + 36.0 * rng.uniform();
        let turn = std::f64::consts::TAU * rng.uniform();
        let (cx, cy) = (160.0 + 320.0 * rng.uniform(), 120.0 + 240.0 * rng.uniform());
        let skew = 0.15 * (rng.uniform() - 0.5);
        let r = nalgebra::Rotation2::new(turn);
        let quad = [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)].map(|(u, v): (f64, f64)| {
            let q = r * nalgebra::Vector2::new(u * (1.0 + skew * v), v) * (0.5 * side);
            (cx + q.x, cy + q.y)
        });
        let id = 3 + k as u32;
        let (m, truth) = opencv_frame(id, quad, 100 + k);
        let img = view(&m).unwrap();
        let predicted = off(&truth, 0.8, -0.6, 0.01);
        if let Some(d) = track_tag(&img, &predicted, &tag36h11(id).unwrap(), &cfg) {
            tracked += 1;
            ours.extend(d.corners_px.iter().copied().zip(truth));
        }
        if let Some(a) = det.detect(&m, None).unwrap().iter().find(|a| a.id == id) {
            april.extend(a.corners_px.iter().copied().zip(truth));
        }
        // never a tag that is not there
        assert!(track_tag(&img, &predicted, &tag36h11(id + 100).unwrap(), &cfg).is_none(), "frame {k}: tag {} taken for {id}", id + 100);
    }
    let (e_ours, e_april) = (rms(&ours), rms(&april));
    eprintln!("OpenCV-drawn, defocused, JPEG: edge tracking {e_ours:.4} px RMS ({tracked} of 24 tags), AprilTag {e_april:.4} px ({} of 24)", april.len() / 4);
    assert!(tracked >= 22, "{tracked} of 24 tracked");
    assert!(e_ours < 0.1 && e_ours <= e_april, "edge tracking {e_ours:.4} px against AprilTag's {e_april:.4} px");
}

#[test]
fn a_frame_with_padded_rows_is_tracked_like_a_continuous_one() {
    let (preset, frames) = frames("clean", 6, 1);
    let (m, truth) = &frames[0];
    // the same pixels in rows of 16 more bytes (a ROS image's row stride)
    let (w, h) = (m.cols() as usize, m.rows() as usize);
    let src = m.data_bytes().unwrap();
    let mut buf = vec![0u8; h * (w + 16)];
    for y in 0..h {
        buf[y * (w + 16)..y * (w + 16) + w].copy_from_slice(&src[y * w..(y + 1) * w]);
    }
    // SAFETY: `buf` holds h rows of w + 16 bytes and outlives `padded`
    let padded = unsafe { Mat::new_rows_cols_with_data_unsafe(h as i32, w as i32, opencv::core::CV_8UC1, buf.as_mut_ptr().cast(), w + 16) }.unwrap();
    assert!(!padded.is_continuous());
    let cfg = RefineConfig::default();
    for (id, c) in true_corners(&preset, truth) {
        let bits = tag36h11(id).unwrap();
        let a = track_tag(&view(m).unwrap(), &off(&c, 0.7, 0.4, 0.0), &bits, &cfg).unwrap();
        let b = track_tag(&view(&padded).unwrap(), &off(&c, 0.7, 0.4, 0.0), &bits, &cfg).unwrap();
        assert_eq!(a.corners_px, b.corners_px, "tag {id}");
    }
}

#[test]
fn a_tag_filling_most_of_the_frame_is_tracked_from_either_side_of_its_edges() {
    // 340 px across, cells of 42 px: the search reaches further than the
    // edge profile holds, and must stay centred on the prediction
    let quad = [(150.0, 410.0), (490.0, 412.0), (488.0, 72.0), (148.0, 70.0)];
    let (m, truth) = opencv_frame(5, quad, 7);
    let bits = tag36h11(5).unwrap();
    for (dx, dy) in [(3.0, -2.0), (-3.0, 2.0)] {
        let d = track_tag(&view(&m).unwrap(), &off(&truth, dx, dy, 0.003), &bits, &RefineConfig::default()).unwrap_or_else(|| panic!("not tracked from ({dx}, {dy}) px off"));
        let e = rms(&d.corners_px.iter().copied().zip(truth).collect::<Vec<_>>());
        assert!(e < 0.1, "{e:.4} px from ({dx}, {dy}) px off");
    }
}
