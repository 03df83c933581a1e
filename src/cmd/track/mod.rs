//! `pendulum track`: angle, angular velocity and cart position from video.

mod output;
mod report;

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;
use pendulum_recordings::messages::{seconds_to_ns, Estimate};
use pendulum_recordings::recorder::Recorder;
use pendulum_vision::prefetch::{Prefetch, Queue};
use pendulum_vision::source::FrameSource;
use pendulum_vision::front_end::{Arrival, VisionFrontEnd};
use pendulum_vision::tracker::{StateEstimate, Tracker};

pub use output::annotate;
use output::{open_video, row};
use crate::rows::{CsvWriter, TrackRow};

use crate::cli::TrackArgs;

/// Frames decoded ahead of the tracker (the memory of `track` is that of
/// these few frames, however long the input).
const DECODE_AHEAD: usize = 4;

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
    // a file's frames are stamped: at mid-exposure once shifted below
    let mut front = VisionFrontEnd::new(Tracker::new(&rig, cfg)?, 0.0);
    // every output to a temporary; renamed into place only when all are complete
    let mut out = crate::io::Outputs::default();
    // rows go to their temporary as they come (memory stays flat however long the input)
    let csv_tmp = out.stage(&a.csv)?;
    let csv_err = |e: std::io::Error| anyhow::anyhow!("cannot write {}: {e}", a.csv.display());
    let mut csv = CsvWriter::new::<TrackRow>(std::io::BufWriter::new(std::fs::File::create(&csv_tmp).map_err(csv_err)?)).with_context(|| format!("cannot write {}", a.csv.display()))?;
    let mut rec = match &a.mcap {
        Some(p) => Some(Recorder::create(&out.stage(p)?).with_context(|| format!("cannot write {}", p.display()))?),
        None => None,
    };
    let mut writer = None;
    let mut frames: std::collections::VecDeque<Mat> = Default::default();
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "tracking");
    let (mut n, mut valid) = (0usize, 0usize);
    let mut emit = |ests: Vec<StateEstimate>, latency: &mut std::collections::VecDeque<f64>, frames: &mut std::collections::VecDeque<Mat>, writer: &mut Option<videoio::VideoWriter>, csv: &mut CsvWriter<std::io::BufWriter<std::fs::File>>, rec: &mut Option<Recorder>| -> Result<()> {
        for e in ests {
            csv.row(&row(&e)).with_context(|| format!("cannot write {}", a.csv.display()))?;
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
        let index = frame.index;
        let ests = front.frame(frame, Arrival::Stamped).with_context(|| format!("{}: frame {index}", a.video))?.estimates;
        latency.push_back(start.elapsed().as_secs_f64() * 1e3);
        emit(ests, &mut latency, &mut frames, &mut writer, &mut csv, &mut rec)?;
        n += 1;
        bar.set_position(n as u64);
    }
    emit(front.flush(), &mut latency, &mut frames, &mut writer, &mut csv, &mut rec)?;
    bar.finish_and_clear();
    if n == 0 {
        anyhow::bail!("{}: no frames could be read", a.video);
    }
    csv.finish().and_then(|mut f| Ok(f.flush()?)).with_context(|| format!("cannot write {}", a.csv.display()))?;
    if let (Some(r), Some(p)) = (rec, &a.mcap) {
        r.finish().with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(mut w) = writer {
        w.release()?;
    }
    out.commit()?;
    report::report(a, &mut src, front.tracker(), n, valid, &rig_name);
    Ok(())
}
