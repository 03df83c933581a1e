//! `pendulum track`: angle, angular velocity and cart position from video.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use opencv::core::{Mat, Point, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use pendulum_recordings::messages::{seconds_to_ns, Estimate};
use pendulum_recordings::recorder::Recorder;
use pendulum_vision::rig::Rig;
use pendulum_vision::prefetch::{Prefetch, Queue};
use pendulum_vision::source::FrameSource;
use pendulum_vision::tracker::{StateEstimate, Tracker};

use crate::cli::TrackArgs;
use crate::io::csv_f64;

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

/// Frames decoded ahead of the tracker (the memory of `track` is that of
/// these few frames, however long the input).
const DECODE_AHEAD: usize = 4;

/// A cart offset beyond this (and beyond 3σ) is reported: half a millimetre
/// is a millimetre-scale ruler's reading error, and shifts x visibly.
const CART_OFFSET_WARN_M: f64 = 0.5e-3;

fn row(e: &StateEstimate) -> String {
    let (std, rms, tags) = match &e.measurement {
        Some(m) => (m.covariance[(0, 0)].sqrt(), m.rms_px, m.rod_tags + m.cart_tags),
        None => (f64::NAN, f64::NAN, 0),
    };
    format!(
        "{},{},{},{},{},{},{},{},{},{}\n",
        e.frame,
        csv_f64(e.t_s),
        csv_f64(e.theta_rad),
        csv_f64(e.omega_rad_s),
        csv_f64(e.x_m),
        e.valid as u8,
        csv_f64(std),
        csv_f64(rms),
        tags,
        e.full_frame as u8
    )
}

pub fn run(a: &TrackArgs) -> Result<()> {
    let video = Path::new(&a.video);
    let mut inputs = vec![("VIDEO", video)];
    if let Some(r) = &a.rig {
        inputs.push(("--rig", r.as_path()));
    }
    let mut outputs = vec![("--csv", a.csv.as_path())];
    outputs.extend(a.mcap.as_deref().map(|p| ("--mcap", p)));
    outputs.extend(a.annotate.as_deref().map(|p| ("--annotate", p)));
    crate::io::refuse_overwrite(&inputs, &outputs)?;
    for (_, p) in &outputs {
        crate::io::check_output_dir(p)?;
    }
    if let Some(p) = &a.annotate {
        crate::io::require_extension(p, &["mkv", "avi", "mp4"], "--annotate")?;
    }
    super::check_tracker_args(&a.tracker)?;
    if let Some(e) = a.exposure_ms {
        if !(e >= 0.0 && e <= 1000.0) {
            anyhow::bail!("--exposure-ms must be in [0, 1000], got {e}");
        }
    }
    let (rig, rig_name) = super::rig_for_input(a.rig.as_deref(), &a.video)?;
    // decoded on its own thread, a few frames ahead of the tracker
    let (video, fps, topic) = (a.video.clone(), a.fps, a.topic.clone());
    let open = move || pendulum_recordings::open(&video, fps, topic.as_deref()).map_err(|e| pendulum_vision::error::VisionError::External(Box::new(e)));
    let mut src = Prefetch::spawn(open, DECODE_AHEAD, Queue::All)?;
    let mut cfg = super::tracker_config(&a.tracker);
    if !a.tracker.no_deblur {
        // blur-aware detection: --exposure-ms, else a dataset's own exposure, else the rig's
        cfg.exposure_s = a.exposure_ms.map(|e| e * 1e-3).or_else(|| super::dataset_exposure_s(&a.video));
    }
    let mut tracker = Tracker::new(&rig, cfg)?;
    // every output to a temporary; renamed into place only when all are complete
    let mut out = crate::io::Outputs::default();
    // rows go to their temporary as they come (memory stays flat however long the input)
    let csv_tmp = out.stage(&a.csv)?;
    let csv_err = |e: std::io::Error| anyhow::anyhow!("cannot write {}: {e}", a.csv.display());
    let mut csv = std::io::BufWriter::new(std::fs::File::create(&csv_tmp).map_err(csv_err)?);
    csv.write_all(b"frame,t,theta,omega,x,valid,theta_std,rms_px,tags,full_frame\n").map_err(csv_err)?;
    let mut rec = match &a.mcap {
        Some(p) => Some(Recorder::create(&out.stage(p)?).with_context(|| format!("cannot write {}", p.display()))?),
        None => None,
    };
    let mut writer = None;
    let mut frames: std::collections::VecDeque<Mat> = Default::default();
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "tracking");
    let (mut n, mut valid) = (0usize, 0usize);
    let mut emit = |ests: Vec<StateEstimate>, latency: &mut std::collections::VecDeque<f64>, frames: &mut std::collections::VecDeque<Mat>, writer: &mut Option<videoio::VideoWriter>, csv: &mut std::io::BufWriter<std::fs::File>, rec: &mut Option<Recorder>| -> Result<()> {
        for e in ests {
            csv.write_all(row(&e).as_bytes()).map_err(csv_err)?;
            valid += e.valid as usize;
            let lat = latency.pop_front().unwrap_or(f64::NAN);
            let img = frames.pop_front();
            if let Some(r) = rec.as_mut() {
                let v = Estimate { t: e.t_s, theta: e.theta_rad, omega: e.omega_rad_s, x: e.x_m, valid: e.valid, latency_ms: lat, horizon_ms: None, v: None, actuator_gain: None };
                r.write(seconds_to_ns(e.t_s), &v)?;
            }
            if let (Some(w), Some(img)) = (writer.as_mut(), img) {
                w.write(&annotate(&rig, &img, &e)?)?;
            }
        }
        Ok(())
    };
    let mut latency = std::collections::VecDeque::new();
    let exposure_ms = a.exposure_ms.unwrap_or(if src.stamps_at_exposure_start() { rig.camera.exposure_ms } else { 0.0 });
    if !(exposure_ms >= 0.0 && exposure_ms.is_finite()) {
        anyhow::bail!("--exposure-ms must be a finite number ≥ 0, got {exposure_ms}");
    }
    let exposure_s = exposure_ms * 1e-3;
    while let Some(frame) = src.next_frame() {
        for w in src.take_warnings() {
            eprintln!("warning: {w}");
        }
        let mut frame = frame?;
        frame.t_s += 0.5 * exposure_s;
        if let Some(path) = &a.annotate {
            if writer.is_none() {
                writer = Some(open_video(path, &out.stage(path)?, frame.gray.cols(), frame.gray.rows(), 60.0)?);
            }
            frames.push_back(frame.gray.clone());
        }
        let start = Instant::now();
        let ests = tracker.process(&frame).with_context(|| format!("{}: frame {}", a.video, frame.index))?;
        latency.push_back(start.elapsed().as_secs_f64() * 1e3);
        emit(ests, &mut latency, &mut frames, &mut writer, &mut csv, &mut rec)?;
        n += 1;
        bar.set_position(n as u64);
    }
    emit(tracker.flush(), &mut latency, &mut frames, &mut writer, &mut csv, &mut rec)?;
    bar.finish_and_clear();
    if n == 0 {
        anyhow::bail!("{}: no frames could be read", a.video);
    }
    csv.flush().map_err(csv_err)?;
    drop(csv);
    if let (Some(r), Some(p)) = (rec, &a.mcap) {
        r.finish().with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(mut w) = writer {
        w.release()?;
    }
    out.commit()?;
    // a container that announces more frames than it gave is cut short or
    // damaged: FFmpeg's path stops quietly at the first undecodable packet,
    // GStreamer's (H.264, HEVC) at its decoder's first failure, with a warning
    if let Some(total) = src.len_hint() {
        if n + 1 < total {
            let w = format!("{}: ended after {n} of the {total} frames its container announces ({} missing): the file looks truncated or damaged", a.video, total - n);
            eprintln!("warning: {w}");
        }
    }
    for w in src.take_warnings() {
        eprintln!("warning: {w}");
    }
    // the cart tags checked against the rig: x is corrected either way, θ never used their dx
    for (id, o) in tracker.cart_tags_off_the_rig(CART_OFFSET_WARN_M) {
        let w = format!(
            "cart tag {id} sits {:+.2} mm (± {:.2}) along X from where the rig puts it relative to the pivot; x was corrected by it and θ does not depend on it; check its dx in the rig",
            -o.offset_m * 1e3,
            o.var_m2.sqrt() * 1e3
        );
        eprintln!("warning: {w}");
    }
    if valid == 0 && tracker.fit_failures().no_tags == n {
        eprintln!("warning: no tag of the rig was found in any of the {n} frames; every row has valid = 0 (check the rig's tag ids and sizes)");
    } else if let Some(line) = tracker.fit_failure_summary(n) {
        eprintln!("{}: {line}", if valid == 0 { "warning" } else { "note" });
    }
    let written: Vec<String> = std::iter::once(&a.csv).chain(a.mcap.as_ref()).chain(a.annotate.as_ref()).map(|p| p.display().to_string()).collect();
    println!(
        "{}: {n} frames, {valid} with a measurement, {} tracked from their edges, {} full-frame searches; rig: {rig_name}; wrote {}",
        a.csv.display(),
        tracker.edge_tracked_frames(),
        tracker.full_frame_searches(),
        written.join(", ")
    );
    Ok(())
}

/// A video writer for `path` (FFV1 for .mkv, MJPG for .avi, mp4v for .mp4),
/// writing into `staged`, the temporary that becomes it.
pub fn open_video(path: &Path, staged: &Path, w: i32, h: i32, fps: f64) -> Result<videoio::VideoWriter> {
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
