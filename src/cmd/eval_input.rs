//! What `eval` reads: a dataset MCAP, or a folder that `dataset export`
//! wrote (a video file or `frames/` image sequence, with `gt.csv` and
//! `rig.toml`), read the way `track` reads it: its times come from the
//! container through the time base, so `eval` measures their error too.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use pendulum_control::plant::State;
use pendulum_datasets::dataset::FrameTruth;
use pendulum_recordings::dataset::DatasetReader;
use pendulum_vision::rig::Rig;
use pendulum_vision::source::{Frame, FrameSource};

use crate::rows::{CsvFile, TruthRow};

/// Video extensions an exported folder may hold.
const VIDEO_EXTENSIONS: [&str; 4] = ["mkv", "avi", "mp4", "webm"];

/// One frame with its truth and the angle sensor's newest reading.
pub struct EvalFrame {
    pub frame: Frame,
    pub truth: FrameTruth,
    pub angle_sensor: Option<(f64, f64)>,
}

/// A dataset being evaluated.
pub enum EvalInput {
    Mcap(Box<DatasetReader>),
    Export { src: Box<dyn FrameSource>, truths: Vec<FrameTruth>, next: usize, exposure_s: f64, name: String },
}

/// An exported folder: it holds gt.csv and rig.toml.
pub fn is_export(dir: &Path) -> bool {
    dir.join("gt.csv").is_file() && dir.join("rig.toml").is_file()
}

fn read_gt(path: &Path) -> Result<Vec<FrameTruth>> {
    let rows: Vec<TruthRow> = CsvFile::open(path)?.rows()?;
    let mut out = Vec::with_capacity(rows.len());
    for r in rows {
        let frame = r.frame as usize;
        if frame != out.len() {
            bail!("{}: frame {frame} where frame {} was due (one row per frame, in order)", path.display(), out.len());
        }
        let state = State { x_m: r.x, v_m_s: f64::NAN, theta_rad: r.theta, omega_rad_s: r.omega };
        out.push(FrameTruth { frame, t_s: r.t, state, visible: r.visible != 0 });
    }
    Ok(out)
}

/// The video of an exported folder: a video file, or `frames/NNNNN.ext` as a pattern.
fn video_of(dir: &Path) -> Result<String> {
    let mut videos: Vec<PathBuf> = std::fs::read_dir(dir)?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().and_then(|e| e.to_str()).is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))).collect();
    videos.sort();
    if let Some(v) = videos.first() {
        return Ok(v.to_string_lossy().into_owned());
    }
    let frames = dir.join("frames");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&frames).map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
    files.sort();
    let first = files.first().with_context(|| format!("{}: no video file ({}) and no frames/ folder", dir.display(), VIDEO_EXTENSIONS.join(", ")))?;
    let stem = first.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    let ext = first.extension().and_then(|s| s.to_str()).unwrap_or("");
    if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
        bail!("{}: frame names must be numbers, like 00000.png", first.display());
    }
    Ok(format!("{}/%0{}d.{ext}", frames.display(), stem.len()))
}

impl EvalInput {
    /// Opens a dataset MCAP or an exported folder; returns it with its true rig.
    pub fn open(path: &Path, fps: Option<f64>) -> Result<(Self, Rig, Option<String>, u64)> {
        if path.is_dir() {
            let rig = super::load_rig(&path.join("rig.toml"))?;
            let truths = read_gt(&path.join("gt.csv"))?;
            let video = video_of(path)?;
            let src = pendulum_recordings::open(&video, fps, None)?;
            let exposure_s = if src.stamps_at_exposure_start() { rig.camera.exposure_ms * 1e-3 } else { 0.0 };
            let total = truths.len() as u64;
            return Ok((EvalInput::Export { src, truths, next: 0, exposure_s, name: video }, rig, None, total));
        }
        let reader = DatasetReader::open(path).with_context(|| format!("cannot read dataset {}", path.display()))?;
        let rig = reader.rig.clone();
        let preset = reader.metadata.get("preset").cloned();
        let total = reader.metadata.get("frames").and_then(|v| v.parse().ok()).unwrap_or(0u64);
        Ok((EvalInput::Mcap(Box::new(reader)), rig, preset, total))
    }

    /// The exposure the frames were made with, s, when the input says.
    pub fn exposure_s(&self, rig: &Rig) -> Option<f64> {
        match self {
            EvalInput::Mcap(r) => pendulum_recordings::dataset::exposure_s(&r.metadata),
            EvalInput::Export { .. } => (rig.camera.exposure_ms > 0.0).then_some(rig.camera.exposure_ms * 1e-3),
        }
    }

    /// The next frame, its truth and the angle sensor.
    pub fn next(&mut self, path: &Path) -> Option<Result<EvalFrame>> {
        match self {
            EvalInput::Mcap(reader) => reader.next_frame().map(|f| {
                let f = f?;
                let truth = f.truth.with_context(|| format!("{}: frame {} has no ground truth", path.display(), f.frame))?;
                Ok(EvalFrame { frame: Frame { index: f.frame, t_s: f.t_s, gray: f.image }, truth, angle_sensor: f.angle_sensor })
            }),
            EvalInput::Export { src, truths, next, exposure_s, name } => {
                for w in src.take_warnings() {
                    eprintln!("warning: {w}");
                }
                match src.next_frame() {
                    None if *next < truths.len() => Some(Err(anyhow::anyhow!("{name}: {} frames, but gt.csv has {}", next, truths.len()))),
                    None => None,
                    Some(f) => Some((|| {
                        let mut frame = f?;
                        let truth = *truths.get(*next).with_context(|| format!("{name}: more frames than the {} rows of gt.csv", truths.len()))?;
                        *next += 1;
                        frame.t_s += 0.5 * *exposure_s;
                        Ok(EvalFrame { frame, truth, angle_sensor: None })
                    })()),
                }
            }
        }
    }
}
