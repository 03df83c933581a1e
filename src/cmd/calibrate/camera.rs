//! `calibrate camera`: intrinsics from a folder of images, a video or a
//! live camera.

use std::path::Path;

use anyhow::{bail, Context, Result};
use opencv::prelude::*;
use pendulum_calib::camera::{calibrate, detect, Board, CalibOptions, View, SAME_POSE_PX};
use pendulum_calib::intrinsics::{opencv_yaml, ros_yaml};
use pendulum_calib::views::{pick_views, sharpness, Candidate};
use super::images::{folder_images, images};

pub(super) fn camera(input: &Path, board: &Board, output: &Path, ros: Option<&Path>, opts: &CalibOptions, max_views: usize) -> Result<()> {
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
            Some(view) => candidates.push(Candidate { name: name.clone(), view, sharpness: sharpness(m)? }),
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
    out.bytes(output, opencv_yaml(&cal.intrinsics)?.as_bytes())?;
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

