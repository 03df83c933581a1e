//! The candidate views of `calibrate camera`: a folder's images, frames
//! taken evenly over a video, or a live camera's frames every 0.5 s.

use std::path::Path;

use anyhow::{bail, Context, Result};
use opencv::core::Mat;
use pendulum_vision::source::{FrameSource, VideoSource};

use super::is_camera;

/// The images of a folder, sorted by name.
pub(super) fn folder_images(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|e| e.to_str()).is_some_and(|e| ["png", "jpg", "jpeg", "bmp", "tif", "tiff"].contains(&e.to_ascii_lowercase().as_str())))
        .collect();
    files.sort();
    Ok(files)
}

pub(super) fn images(input: &Path, max_views: usize) -> Result<(Vec<(String, Mat)>, usize)> {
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
