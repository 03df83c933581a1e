//! What `track` writes for each frame: its CSV row, and for `--annotate`
//! the frame drawn over, into a video.

use std::path::Path;

use anyhow::{Context, Result};
use opencv::core::{Mat, Point, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use pendulum_vision::rig::Rig;
use pendulum_vision::tracker::StateEstimate;

use crate::rows::TrackRow;

/// Draws the tags, the fitted rod and the angle on a grey frame.
pub fn annotate(rig: &Rig, gray: &Mat, est: &StateEstimate) -> Result<Mat> {
    let mut img = Mat::default();
    imgproc::cvt_color_def(gray, &mut img, imgproc::COLOR_GRAY2BGR)?;
    let pt = |p: nalgebra::Point2<f64>| Point::new(p.x.round() as i32, p.y.round() as i32);
    for d in &est.detections {
        for k in 0..4 {
            imgproc::line(&mut img, pt(d.corners_px[k]), pt(d.corners_px[(k + 1) % 4]), Scalar::new(0.0, 200.0, 255.0, 0.0), 1, imgproc::LINE_AA, 0)?;
        }
        imgproc::put_text(&mut img, &d.id.to_string(), pt(d.corners_px[0]), imgproc::FONT_HERSHEY_SIMPLEX, 0.4, Scalar::new(0.0, 200.0, 255.0, 0.0), 1, imgproc::LINE_AA, false)?;
    }
    let cam = rig.camera_model();
    if est.theta_rad.is_finite() {
        let x = if est.x_m.is_finite() { est.x_m } else { 0.0 };
        let (s, c) = est.theta_rad.sin_cos();
        let y = -0.5 * rig.pendulum.rod_thickness;
        let (a, b) = (nalgebra::Point3::new(x, y, 0.0), nalgebra::Point3::new(x + rig.pendulum.length * s, y, rig.pendulum.length * c));
        if let (Some(pa), Some(pb)) = (cam.project(&a), cam.project(&b)) {
            let color = if est.valid { Scalar::new(60.0, 220.0, 60.0, 0.0) } else { Scalar::new(60.0, 60.0, 230.0, 0.0) };
            imgproc::line(&mut img, pt(pa), pt(pb), color, 2, imgproc::LINE_AA, 0)?;
        }
    }
    let label = format!("#{} t={:.3}s theta={:.3} deg{}", est.frame, est.t_s, est.theta_rad.to_degrees(), if est.valid { "" } else { " (no measurement)" });
    imgproc::put_text(&mut img, &label, Point::new(8, 20), imgproc::FONT_HERSHEY_SIMPLEX, 0.55, Scalar::new(255.0, 255.0, 255.0, 0.0), 1, imgproc::LINE_AA, false)?;
    Ok(img)
}

/// The frame's CSV row.
pub(super) fn row(e: &StateEstimate) -> TrackRow {
    let (theta_std, rms_px, tags) = match &e.measurement {
        Some(m) => (m.covariance[(0, 0)].sqrt(), m.rms_px, m.rod_tags + m.cart_tags),
        None => (f64::NAN, f64::NAN, 0),
    };
    TrackRow { frame: e.frame as u64, t: e.t_s, theta: e.theta_rad, omega: e.omega_rad_s, x: e.x_m, valid: e.valid as u8, theta_std, rms_px, tags, full_frame: e.full_frame as u8 }
}

/// A video writer for `path` (FFV1 for .mkv, MJPG for .avi, mp4v for .mp4),
/// writing into `staged`, the temporary that becomes it.
pub(super) fn open_video(path: &Path, staged: &Path, w: i32, h: i32, fps: f64) -> Result<videoio::VideoWriter> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let cc = match ext.as_str() {
        "mkv" => videoio::VideoWriter::fourcc('F', 'F', 'V', '1')?,
        "avi" => videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')?,
        "mp4" => videoio::VideoWriter::fourcc('m', 'p', '4', 'v')?,
        e => anyhow::bail!("--annotate {} must end in .mkv, .avi or .mp4, not .{e}", path.display()),
    };
    let vw = videoio::VideoWriter::new(staged.to_str().context("a UTF-8 path")?, cc, fps, Size::new(w, h), true)?;
    if !vw.is_opened()? {
        anyhow::bail!("OpenCV cannot open a video writer for {}", path.display());
    }
    Ok(vw)
}
