//! `calibrate pivot`: the pivot from a swing, the zero angle from the rod
//! at rest (the fits in `pendulum_calib::pivot`).

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_calib::pivot::{TagPoints, BOTTOM_MARGIN_RAD, MAX_RADIUS_ERROR_M, MAX_ZERO_CORRECTION_RAD, MIN_SWING_ARC_RAD};

use crate::io::write_output;

/// Rod-tag centres over a whole recording, with a warning for each tag whose
/// measured size (mean over the frames) is not the rig's.
fn tag_points(input: &str, rig: &pendulum_vision::rig::Rig) -> Result<TagPoints> {
    let mut src = pendulum_recordings::open(input, None, None)?;
    let mut det = pendulum_vision::detect::Detector::new(pendulum_vision::detect::DetectorConfig::default())?;
    let ids: Vec<u32> = rig.tags.iter().map(|t| t.id).chain(rig.cart_tags.iter().map(|t| t.id)).collect();
    let mut out = TagPoints::default();
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "finding the rod tags");
    while let Some(f) = src.next_frame() {
        let f = f?;
        bar.inc(1);
        out.add_frame(rig, &pendulum_vision::detect::filter_detections(det.detect(&f.gray, None)?, &ids));
    }
    bar.finish_and_clear();
    for (id, measured, stated) in out.size_mismatches(rig) {
        eprintln!("warning: tag {id} measures {:.2} mm in the images but the rig says size = {:.2} mm", measured * 1e3, stated * 1e3);
    }
    Ok(out)
}

/// What to do again when a swing recording cannot give the pivot.
const REDO_SWING: &str = "record the swing again (docs/guide.md, \"The pivot\"): the camera sees the whole rod upright and hanging, and the rod, lifted 20–30° off the bottom, swings freely through it";

pub(super) fn pivot(swing: &str, rest: Option<&str>, rig_path: &Path, output: &Path) -> Result<()> {
    let mut inputs = vec![("SWING", Path::new(swing))];
    inputs.extend(rest.map(|r| ("--rest", Path::new(r))));
    inputs.push(("--rig", rig_path));
    crate::io::refuse_overwrite(&inputs, &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    let rig = super::super::load_rig(rig_path)?;
    let seen = tag_points(swing, &rig)?;
    let share = seen.tracked_share();
    if share < super::super::verify::MIN_TRACKED {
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
    super::super::verify::verify(swing, &out, REDO_SWING)?;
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

