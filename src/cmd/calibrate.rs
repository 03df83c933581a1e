//! `pendulum calibrate camera | rig`.

use std::path::Path;

use anyhow::{bail, Context, Result};
use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;
use pendulum_calib::camera::{calibrate, detect, distinct_poses, Board, CalibOptions, View, SAME_POSE_PX};
use pendulum_calib::intrinsics::{opencv_yaml, read_yaml, ros_yaml};
use pendulum_vision::source::{FrameSource, VideoSource};

use crate::cli::CalibrateCommand;
use crate::io::write_output;

pub fn run(c: &CalibrateCommand) -> Result<()> {
    match c {
        CalibrateCommand::Camera { input, board, output, ros, fix_principal_point, fix_k3, zero_tangent, max_views } => {
            let board = Board::parse(board)?;
            let opts = CalibOptions { fix_principal_point: *fix_principal_point, fix_k3: *fix_k3, zero_tangent: *zero_tangent };
            camera(input, &board, output, ros.as_deref(), &opts, *max_views)
        }
        CalibrateCommand::Rig { input, calib, rig_template, board, board_origin, board_offset, output } => rig(input, calib, rig_template, board, board_origin, *board_offset, output),
        CalibrateCommand::Pivot { swing, rest, rig, output } => pivot(swing, rest.as_deref(), rig, output),
        CalibrateCommand::Latency { recording, rig, output } => latency(recording, rig.as_deref(), output),
        CalibrateCommand::Plant { recordings, rig, rod_mass, rod_com, cart_mass, force_delay_ms, poles, output } => super::plant::run(recordings, rig.as_deref(), *rod_mass, *rod_com, *cart_mass, *force_delay_ms, poles, output),
    }
}

/// Whether INPUT names a live camera: a device index, a /dev/video path or a GStreamer pipeline.
fn is_camera(input: &Path) -> bool {
    let s = input.to_string_lossy();
    s.parse::<u32>().is_ok() || s.starts_with("/dev/video") || s.contains('!')
}

/// Sharpness of a view: the variance of its Laplacian.
fn sharpness(m: &Mat) -> Result<f64> {
    let mut lap = Mat::default();
    opencv::imgproc::laplacian(m, &mut lap, opencv::core::CV_64F, 1, 1.0, 0.0, opencv::core::BORDER_DEFAULT)?;
    let (mut mean, mut std) = (Mat::default(), Mat::default());
    opencv::core::mean_std_dev(&lap, &mut mean, &mut std, &opencv::core::no_array())?;
    Ok(std.at::<f64>(0).map(|s| s * s).unwrap_or(0.0))
}

/// What view selection kept and dropped.
struct Picked {
    views: Vec<(String, View)>,
    blurry: usize,
    same_pose: usize,
}

/// From candidate views with a board: drops the blurry ones (sharpness under
/// half the median; only with `drop_blurry`), then the views of a pose
/// already seen (the sharpest view of each pose stays: a board held still
/// for many frames is one view, not many), and keeps up to `max` of the
/// rest spread over the image: greedy farthest-point selection on the
/// board's centre and apparent size.
fn pick_views(mut views: Vec<(String, View, f64)>, max: usize, w: u32, h: u32, drop_blurry: bool) -> Picked {
    if views.is_empty() {
        return Picked { views: Vec::new(), blurry: 0, same_pose: 0 };
    }
    let before = views.len();
    if drop_blurry {
        let mut sharp: Vec<f64> = views.iter().map(|v| v.2).collect();
        sharp.sort_by(f64::total_cmp);
        let median = sharp[sharp.len() / 2];
        views.retain(|v| v.2 >= 0.5 * median);
    }
    let blurry = before - views.len();
    // the sharpest first, so that each pose keeps its sharpest view; then
    // back in input order
    let mut order: Vec<usize> = (0..views.len()).collect();
    order.sort_by(|&a, &b| views[b].2.total_cmp(&views[a].2));
    let by_sharpness: Vec<&View> = order.iter().map(|&i| &views[i].1).collect();
    let mut keep: Vec<usize> = distinct_poses(&by_sharpness, SAME_POSE_PX).into_iter().map(|k| order[k]).collect();
    keep.sort();
    let same_pose = views.len() - keep.len();
    let views: Vec<(String, View, f64)> = keep.into_iter().map(|i| views[i].clone()).collect();
    let feature = |c: &Vector<Point2f>| {
        let n = c.len().max(1) as f64;
        let (mx, my) = c.iter().fold((0.0, 0.0), |a, p| (a.0 + p.x as f64 / n, a.1 + p.y as f64 / n));
        let spread = c.iter().map(|p| ((p.x as f64 - mx).powi(2) + (p.y as f64 - my).powi(2)).sqrt()).sum::<f64>() / n;
        [mx / w as f64, my / h as f64, spread / w as f64]
    };
    let feats: Vec<[f64; 3]> = views.iter().map(|v| feature(&v.1 .1)).collect();
    let mut chosen = vec![0usize];
    while chosen.len() < max.min(views.len()) {
        let next = (0..views.len())
            .filter(|i| !chosen.contains(i))
            .max_by(|&a, &b| {
                let d = |i: usize| chosen.iter().map(|&j| (0..3).map(|k| (feats[i][k] - feats[j][k]).powi(2)).sum::<f64>()).fold(f64::INFINITY, f64::min);
                d(a).total_cmp(&d(b))
            });
        match next {
            Some(i) => chosen.push(i),
            None => break,
        }
    }
    chosen.sort();
    Picked { views: chosen.into_iter().map(|i| (views[i].0.clone(), views[i].1.clone())).collect(), blurry, same_pose }
}

/// The images of a folder, sorted by name.
fn folder_images(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|e| e.to_str()).is_some_and(|e| ["png", "jpg", "jpeg", "bmp", "tif", "tiff"].contains(&e.to_ascii_lowercase().as_str())))
        .collect();
    files.sort();
    Ok(files)
}

fn images(input: &Path, max_views: usize) -> Result<(Vec<(String, Mat)>, usize)> {
    if is_camera(input) {
        // a live camera: one candidate every 0.5 s for up to 60 s, while the user moves the board
        let spec = input.to_string_lossy().to_string();
        let mut src = VideoSource::open_camera(&spec, None)?;
        let start = std::time::Instant::now();
        let mut next = 0.0;
        let mut out = Vec::new();
        eprintln!("calibrating from {spec}: move the board through the view (up to 60 s, {} candidates)", 3 * max_views);
        while let Some(f) = src.next_frame() {
            let f = f?;
            let t = start.elapsed().as_secs_f64();
            if t >= next {
                out.push((format!("frame {}", f.index), f.gray));
                next = t + 0.5;
            }
            if t > 60.0 || out.len() >= 3 * max_views {
                break;
            }
        }
        let n = out.len();
        if n == 0 {
            bail!("{spec}: no frame from the camera");
        }
        return Ok((out, n));
    }
    if input.is_dir() {
        let files = folder_images(input)?;
        if files.is_empty() {
            bail!("{}: no images (.png, .jpg, …) in this folder", input.display());
        }
        let mut out = Vec::new();
        for f in files {
            let m = crate::io::read_gray_image(&f)?;
            out.push((f.display().to_string(), m));
        }
        let n = out.len();
        return Ok((out, n));
    }
    // a video: take frames evenly over the sequence (a spread of poses)
    let mut src = VideoSource::open_file(&input.to_string_lossy(), None)?;
    let total = src.len_hint().unwrap_or(0).max(1);
    let step = (total / (3 * max_views).max(1)).max(1);
    let mut out = Vec::new();
    let mut seen = 0;
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "reading the video");
    while let Some(f) = src.next_frame() {
        let f = f?;
        seen += 1;
        if f.index % step == 0 {
            out.push((format!("frame {}", f.index), f.gray));
        }
        bar.set_position(seen as u64);
    }
    bar.finish_and_clear();
    if out.is_empty() {
        bail!("{}: no frame could be read", input.display());
    }
    Ok((out, seen))
}

fn camera(input: &Path, board: &Board, output: &Path, ros: Option<&Path>, opts: &CalibOptions, max_views: usize) -> Result<()> {
    let mut outputs = vec![("-o", output)];
    outputs.extend(ros.map(|r| ("--ros", r)));
    // a folder's images are inputs too
    let files = if input.is_dir() { folder_images(input)? } else { Vec::new() };
    let mut inputs = vec![("INPUT", input)];
    inputs.extend(files.iter().map(|f| ("INPUT", f.as_path())));
    crate::io::refuse_overwrite(&inputs, &outputs)?;
    for (_, o) in &outputs {
        crate::io::check_output_dir(o)?;
    }
    let (imgs, _) = images(input, max_views)?;
    let (w, h) = (imgs[0].1.cols() as u32, imgs[0].1.rows() as u32);
    let bar = crate::progress::bar(imgs.len() as u64, "finding the board");
    let mut candidates = Vec::new();
    let mut skipped = Vec::new();
    for (name, m) in &imgs {
        if (m.cols() as u32, m.rows() as u32) != (w, h) {
            bail!("{name} is {}x{} but the first image is {w}x{h}", m.cols(), m.rows());
        }
        match detect(m, board)? {
            Some(c) => candidates.push((name.clone(), c, sharpness(m)?)),
            None => skipped.push(name.clone()),
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    // no board anywhere: most often a chessboard counted by its squares
    if candidates.is_empty() {
        if let Board::Chess { cols, rows, .. } = board {
            bail!(
                "no chess:{cols}x{rows} board in any of the {} images: COLSxROWS counts inner corners, one fewer than squares each way (a board of {cols}×{rows} squares is chess:{}x{})",
                imgs.len(),
                cols.saturating_sub(1),
                rows.saturating_sub(1)
            );
        }
    }
    // from a folder every distinct pose counts; from a video or camera, the
    // sharp and well-spread ones
    let found = candidates.len();
    let folder = input.is_dir();
    let picked = pick_views(candidates, if folder { usize::MAX } else { max_views }, w, h, !folder);
    let views = &picked.views;
    let corners: Vec<View> = views.iter().map(|v| v.1.clone()).collect();
    let cal = calibrate(&corners, w, h, opts).with_context(|| format!("{found} images with a board ({} of the same pose as another, {} blurry), {} without", picked.same_pose, picked.blurry, skipped.len()))?;
    // both files or neither
    let mut out = crate::io::Outputs::default();
    out.bytes(output, opencv_yaml(&cal.intrinsics).as_bytes())?;
    if let Some(r) = ros {
        out.bytes(r, ros_yaml(&cal.intrinsics, "pendulum_camera").as_bytes())?;
    }
    out.commit()?;
    let k = cal.intrinsics.k;
    let d = cal.intrinsics.dist;
    let s = cal.std_dev;
    println!(
        "{} views used: {found} images with a board, {} of them showing a pose already seen (within {SAME_POSE_PX} px RMS), {} blurry; {} images without a board skipped",
        views.len(),
        picked.same_pose,
        picked.blurry,
        skipped.len()
    );
    println!("RMS reprojection error {:.4} px", cal.rms_px);
    println!("fx {:.3} ± {:.3}  fy {:.3} ± {:.3}  cx {:.3} ± {:.3}  cy {:.3} ± {:.3} (px)", k[0], s[0], k[1], s[1], k[2], s[2], k[3], s[3]);
    println!("k1 {:.5} ± {:.5}  k2 {:.5} ± {:.5}  p1 {:.5}  p2 {:.5}  k3 {:.5}", d[0], s[4], d[1], s[5], d[2], d[3], d[4]);
    for ((name, _), e) in views.iter().zip(&cal.per_view_rms_px) {
        println!("  {name}: {e:.4} px");
    }
    if !cal.missing_regions.is_empty() {
        eprintln!("warning: no board corner reached the {} of the image: distortion there is extrapolated; add views with the board there", cal.missing_regions.join(", "));
    }
    Ok(())
}

fn rig(input: &Path, calib: &Path, template: &Path, board: &str, origin: &[f64], offset: f64, output: &Path) -> Result<()> {
    crate::io::refuse_overwrite(&[("INPUT", input), ("--calib", calib), ("--rig-template", template)], &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    let board = Board::parse(board)?;
    let Board::Chess { cols, rows, square_m } = board else {
        bail!("calibrate rig takes a chessboard (chess:COLSxROWS:SQUARE_M)");
    };
    if origin.len() != 2 || !origin.iter().all(|v| v.is_finite() && v.abs() <= 100.0) {
        bail!("--board-origin takes X,Z in metres, each finite and within ±100 m, got {}", origin.iter().map(|v| crate::io::csv_f64(*v)).collect::<Vec<_>>().join(","));
    }
    if !(offset.is_finite() && offset.abs() <= 100.0) {
        bail!("--board-offset must be a finite distance within ±100 m, got {}", crate::io::csv_f64(offset));
    }
    let intr = read_yaml(calib)?;
    let mut rig = pendulum_vision::rig::Rig::load(template).or_else(|_| -> Result<_> {
        // a template may name no valid camera yet: read it without validation
        let text = std::fs::read_to_string(template).with_context(|| format!("cannot read {}", template.display()))?;
        Ok(toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {}", template.display(), crate::io::one_line(&e.to_string())))?)
    })?;
    intr.apply_to(&mut rig.camera);
    rig.camera.calibration = None;
    let img = crate::io::read_gray_image(input)?;
    let corners = detect(&img, &board)?.with_context(|| format!("{}: no {cols}x{rows} chessboard found", input.display()))?.1;
    let plane = pendulum_calib::extrinsics::FrontPlaneBoard { cols, rows, square_m, origin_xz_m: (origin[0], origin[1]), offset_m: offset };
    let ext = pendulum_calib::extrinsics::solve_settled(&intr, &plane, &img, &corners).with_context(|| format!("{}", input.display()))?;
    let (r, t, worst) = (ext.rvec, ext.tvec, ext.max_reprojection_px);
    rig.camera.rvec = r;
    rig.camera.tvec = t;
    rig.validate()?;
    // the rig this pose makes must see its own tags
    let unseen = pendulum_calib::extrinsics::tags_out_of_view(&rig, false);
    if !unseen.is_empty() {
        bail!(
            "{}: with this camera pose the rig's {} would be outside the image: check --board-origin ({}) and --board-offset against where the board really hung, or move the camera so it sees the whole rod (docs/rig.md)",
            input.display(),
            unseen.join(", "),
            origin.iter().map(|v| crate::io::csv_f64(*v)).collect::<Vec<_>>().join(",")
        );
    }
    write_output(output, rig.to_toml().as_bytes())?;
    let orientation = if (cols + rows) % 2 == 1 { "first corner by the board's black corner square" } else { "a symmetric board: first corner chosen with the camera upright" };
    println!(
        "rvec [{:.6}, {:.6}, {:.6}] tvec [{:.5}, {:.5}, {:.5}]; board reprojection error ≤ {worst:.3} px ({orientation}); every rig tag projects into the image; wrote {}",
        r[0],
        r[1],
        r[2],
        t[0],
        t[1],
        t[2],
        output.display()
    );
    Ok(())
}

/// The rod tags seen over a recording: each tag's centre on the rod plane
/// (in the cart's frame when the cart tags are seen), and how many frames
/// showed one.
struct TagPoints {
    points: Vec<(u32, (f64, f64))>,
    frames: usize,
    frames_with_rod: usize,
}

/// Rod-tag centres over a whole recording, with a warning for each tag whose
/// measured size (mean over the frames) is not the rig's.
fn tag_points(input: &str, rig: &pendulum_vision::rig::Rig) -> Result<TagPoints> {
    let mut sizes = std::collections::BTreeMap::<u32, (f64, usize)>::new();
    let points = tag_points_and_sizes(input, rig, &mut sizes)?;
    for (id, (sum, n)) in sizes {
        if let Some(t) = rig.tags.iter().find(|t| t.id == id) {
            let measured = sum / n as f64;
            if (measured / t.size - 1.0).abs() > TAG_SIZE_TOLERANCE {
                eprintln!("warning: tag {id} measures {:.2} mm in the images but the rig says size = {:.2} mm", measured * 1e3, t.size * 1e3);
            }
        }
    }
    Ok(points)
}

/// Relative disagreement between a tag's measured and stated size that
/// earns a warning: the back-projected size is good to ~0.5 % on clean frames.
const TAG_SIZE_TOLERANCE: f64 = 0.02;

fn tag_points_and_sizes(input: &str, rig: &pendulum_vision::rig::Rig, sizes: &mut std::collections::BTreeMap<u32, (f64, usize)>) -> Result<TagPoints> {
    let mut src = pendulum_recordings::open(input, None, None)?;
    let mut det = pendulum_vision::detect::Detector::new(pendulum_vision::detect::DetectorConfig::default())?;
    let ids: Vec<u32> = rig.tags.iter().map(|t| t.id).chain(rig.cart_tags.iter().map(|t| t.id)).collect();
    let mut out = TagPoints { points: Vec::new(), frames: 0, frames_with_rod: 0 };
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "finding the rod tags");
    while let Some(f) = src.next_frame() {
        let f = f?;
        out.frames += 1;
        bar.inc(1);
        let dets = pendulum_vision::detect::filter_detections(det.detect(&f.gray, None)?, &ids);
        // the pivot moves with the cart: measure in the cart's frame when its tags are seen
        let (x_cart, moving) = match pendulum_calib::pivot::cart_x(rig, &dets) {
            Some(x) => (x, true),
            None => (0.0, false),
        };
        if !rig.cart_tags.is_empty() && !moving {
            continue;
        }
        let before = out.points.len();
        for d in dets.iter().filter(|d| rig.tags.iter().any(|t| t.id == d.id)) {
            if let Some(p) = pendulum_calib::pivot::tag_centre_on_plane(rig, d) {
                out.points.push((d.id, (p.0 - x_cart, p.1)));
            }
            if let Some(size) = pendulum_calib::pivot::tag_size_on_plane(rig, d) {
                let e = sizes.entry(d.id).or_insert((0.0, 0));
                e.0 += size;
                e.1 += 1;
            }
        }
        out.frames_with_rod += usize::from(out.points.len() > before);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// The shortest swing `calibrate pivot` takes, rad: a shorter arc leaves the
/// circles' centre loose along the rod.
const MIN_SWING_ARC_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// How near the bottom a swing's arc must reach, rad: the rig's zero angle
/// may be a few degrees off before this calibration.
const BOTTOM_MARGIN_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// A tag whose fitted circle is this far from the rig's `s` is refused, m: a
/// ruler gives `s` to a millimetre or two, so the swing did not fix the pivot
/// (or `s` is wrong). From half of it, a warning.
const MAX_RADIUS_ERROR_M: f64 = 0.010;

/// The largest zero-angle correction taken from a rest recording, rad.
const MAX_ZERO_CORRECTION_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// What to do again when a swing recording cannot give the pivot.
const REDO_SWING: &str = "record the swing again (docs/guide.md, \"The pivot\"): the camera sees the whole rod upright and hanging, and the rod, lifted 20–30° off the bottom, swings freely through it";

fn pivot(swing: &str, rest: Option<&str>, rig_path: &Path, output: &Path) -> Result<()> {
    let mut inputs = vec![("SWING", Path::new(swing))];
    inputs.extend(rest.map(|r| ("--rest", Path::new(r))));
    inputs.push(("--rig", rig_path));
    crate::io::refuse_overwrite(&inputs, &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    let rig = super::load_rig(rig_path)?;
    let seen = tag_points(swing, &rig)?;
    let share = seen.frames_with_rod as f64 / seen.frames.max(1) as f64;
    if share < super::verify::MIN_TRACKED {
        bail!(
            "{swing}: the rod's tags were found in {} of its {} frames ({:.1} %): the rod leaves the camera's view (or the rig's tag ids and sizes are wrong){}; {REDO_SWING}",
            seen.frames_with_rod,
            seen.frames,
            100.0 * share,
            if rig.cart_tags.is_empty() { "" } else { ", or the cart's tags are out of view" }
        );
    }
    // where the swing went, about the rig's pivot as it stands
    let xz: Vec<(f64, f64)> = seen.points.iter().map(|p| p.1).collect();
    let arc = pendulum_calib::pivot::swing_arc((0.0, 0.0), &xz).with_context(|| format!("{swing}: no rod tag found"))?;
    let deg = |r: f64| r.to_degrees();
    if !arc.reaches(std::f64::consts::PI, BOTTOM_MARGIN_RAD) {
        bail!("{swing}: the swing does not pass through the bottom: the rod's tags cover θ {:.1}° to {:.1}° only, and hanging is 180°; {REDO_SWING}", deg(arc.from_rad), deg(arc.to_rad()));
    }
    if arc.span_rad < MIN_SWING_ARC_RAD {
        bail!("{swing}: the rod hardly swung: its tags cover {:.1}° of arc (θ {:.1}° to {:.1}°), {:.0}° needed; {REDO_SWING}", deg(arc.span_rad), deg(arc.from_rad), deg(arc.to_rad()), deg(MIN_SWING_ARC_RAD));
    }
    let fit = pendulum_calib::pivot::fit_pivot(&seen.points).with_context(|| format!("{swing}: rod-tag positions"))?;
    for (id, r) in &fit.radii_m {
        if let Some(t) = rig.tags.iter().find(|t| t.id == *id) {
            let off = (t.s - r).abs();
            if off > MAX_RADIUS_ERROR_M {
                bail!(
                    "{swing}: tag {id} circles the fitted pivot at {r:.4} m, but the rig says s = {:.4} m: the circles disagree with the rig (pivot moved by {:.1} mm); measure the tag's s along the rod again, or {REDO_SWING}",
                    t.s,
                    (fit.pivot_xz_m.0.powi(2) + fit.pivot_xz_m.1.powi(2)).sqrt() * 1e3
                );
            } else if off > 0.5 * MAX_RADIUS_ERROR_M {
                eprintln!("warning: tag {id} circles the pivot at {r:.4} m but the rig says s = {:.4} m", t.s);
            }
        }
    }
    let delta = match rest {
        Some(r) => {
            let seen = tag_points(r, &rig)?;
            let pts: Vec<(f64, f64)> = seen.points.into_iter().map(|p| p.1).collect();
            let d = pendulum_calib::pivot::zero_offset(fit.pivot_xz_m, &pts).with_context(|| format!("{r}: no rod tag seen at rest: the camera must see the rod hanging"))?;
            if d.abs() > MAX_ZERO_CORRECTION_RAD {
                bail!("{r}: the rod at rest points {:.1}° from straight down, more than the {:.0}° a zero-angle correction may take: --rest must be the rod hanging still (or the camera's extrinsics are off: `calibrate rig`)", deg(d), deg(MAX_ZERO_CORRECTION_RAD));
            }
            d
        }
        None => 0.0,
    };
    let out = pendulum_calib::pivot::apply_pivot(&rig, &fit, delta);
    super::verify::verify(swing, &out, REDO_SWING)?;
    write_output(output, out.to_toml().as_bytes())?;
    println!(
        "pivot at x = {:.2} mm, z = {:.2} mm of the old origin ({}; {} points, RMS {:.2} mm, a swing over {:.0}° of arc); zero angle {}; wrote {}",
        fit.pivot_xz_m.0 * 1e3,
        fit.pivot_xz_m.1 * 1e3,
        if rig.cart_tags.is_empty() { "fixed pivot: world origin moved onto it" } else { "in the cart's frame: cart tags' dx and the world height corrected" },
        fit.points,
        fit.rms_m * 1e3,
        deg(arc.span_rad),
        if rest.is_some() { format!("corrected by {:.4}°", delta.to_degrees()) } else { "unchanged (no --rest recording)".into() },
        output.display()
    );
    Ok(())
}

/// The latency its frames were stamped with, the encoder's (t, x), and the
/// camera's cart x at each frame's stamp, from a `live --mcap` recording.
fn latency_inputs(rec: &Path, rig: &pendulum_vision::rig::Rig) -> Result<(f64, Vec<(f64, f64)>, Vec<(f64, f64)>, usize)> {
    use pendulum_recordings::dataset::RIG_ATTACHMENT;
    use pendulum_recordings::mcap_stream::{McapItem, McapStream};
    use pendulum_recordings::messages::{decode, Encoder, JsonMessage, IMAGE_TOPIC};
    let mut stream = McapStream::open(rec)?;
    let mut stamped_ms = None;
    let mut encoder = Vec::new();
    while let Some(item) = stream.next_item() {
        match item? {
            McapItem::Attachment { name, data, .. } if name == RIG_ATTACHMENT => {
                let text = String::from_utf8(data).map_err(|_| anyhow::anyhow!("{}: the rig.toml attachment is not UTF-8", rec.display()))?;
                stamped_ms = Some(pendulum_vision::rig::Rig::from_toml(&text, rec)?.camera.latency_ms);
            }
            McapItem::Message { channel, log_time_ns, data } if channel.topic == Encoder::TOPIC.topic => {
                let e: Encoder = decode(rec, log_time_ns, &data)?;
                if e.t.is_finite() && e.x.is_finite() {
                    encoder.push((e.t, e.x));
                }
            }
            _ => {}
        }
    }
    let stamped_ms = stamped_ms.with_context(|| format!("{}: no rig.toml attachment, so the latency its frames were stamped with is unknown (record it with `pendulum live --mcap`)", rec.display()))?;
    if encoder.is_empty() {
        bail!("{}: no /cart/encoder messages: the recording needs the cart's encoder (record with a cart that has one)", rec.display());
    }
    if rig.cart_tags.is_empty() {
        bail!("the rig has no cart tags: the camera cannot see the cart's x to time it against the encoder");
    }
    encoder.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut src = pendulum_recordings::open(&rec.to_string_lossy(), None, Some(IMAGE_TOPIC))?;
    let mut det = pendulum_vision::detect::Detector::new(pendulum_vision::detect::DetectorConfig::default())?;
    let ids: Vec<u32> = rig.cart_tags.iter().map(|t| t.id).collect();
    let mut camera = Vec::new();
    let mut frames = 0;
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "finding the cart tags");
    while let Some(f) = src.next_frame() {
        let f = f?;
        frames += 1;
        let dets = pendulum_vision::detect::filter_detections(det.detect(&f.gray, None)?, &ids);
        if let Some(x) = pendulum_calib::pivot::cart_x(rig, &dets) {
            camera.push((f.t_s, x));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((stamped_ms, encoder, camera, frames))
}

fn latency(rec: &Path, rig_path: Option<&Path>, output: &Path) -> Result<()> {
    let mut inputs = vec![("RECORDING", rec)];
    inputs.extend(rig_path.map(|p| ("--rig", p)));
    crate::io::refuse_overwrite(&inputs, &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    let (rig, _) = super::rig_for_input(rig_path, &rec.to_string_lossy())?;
    let (stamped_ms, encoder, camera, frames) = latency_inputs(rec, &rig)?;
    // what the fit rests on: the cart's x in the frames (a new latency
    // changes no fit, so tracking again would check nothing)
    let share = camera.len() as f64 / frames.max(1) as f64;
    if share < super::verify::MIN_TRACKED {
        bail!(
            "{}: the cart's tags give its x in {} of the {frames} frames ({:.1} %, {:.0} % needed): the camera must see the cart over its whole travel; record it again (docs/guide.md, \"The latency\")",
            rec.display(),
            camera.len(),
            100.0 * share,
            100.0 * super::verify::MIN_TRACKED
        );
    }
    println!("check: the cart's tags give its x in {} of the {frames} frames of {} ({:.1} %)", camera.len(), rec.display(), 100.0 * share);
    let fit = pendulum_calib::latency::fit_latency(&camera, &encoder, &pendulum_calib::latency::LatencySearch::default()).map_err(|e| anyhow::anyhow!("{}: {e}", rec.display()))?;
    let latency_ms = stamped_ms + fit.shift_s * 1e3;
    if !(latency_ms >= 0.0) {
        bail!("{}: the fit puts the camera {:.1} ms ahead of the encoder, which no camera is: check the encoder's timestamps", rec.display(), -latency_ms);
    }
    let mut out = rig.clone();
    out.camera.latency_ms = (latency_ms * 100.0).round() / 100.0;
    write_output(output, out.to_toml().as_bytes())?;
    println!(
        "camera latency {:.2} ms (frames were stamped with {:.2} ms; shift {:+.2} ms), from {} frames against {} encoder readings; residual {:.2} mm RMS, cart motion {:.1} mm RMS; wrote {}",
        out.camera.latency_ms,
        stamped_ms,
        fit.shift_s * 1e3,
        fit.samples,
        encoder.len(),
        fit.residual_rms_m * 1e3,
        fit.motion_std_m * 1e3,
        output.display()
    );
    Ok(())
}
