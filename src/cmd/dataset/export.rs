//! `dataset export`: a dataset as a video or an image sequence, with its
//! ground truth (gt.csv) and rig beside it.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use opencv::core::{Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, videoio};
use pendulum_recordings::dataset::DatasetReader;

use crate::rows::{CsvWriter, TruthRow};

/// Where gt.csv and rig.toml go: beside a video file, or in the folder above
/// an image sequence's folder.
fn sidecar_dir(out: &Path, pattern: bool) -> PathBuf {
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf();
    if pattern {
        parent.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf()
    } else {
        parent
    }
}

fn fourcc(ext: &str) -> Result<(i32, &'static str)> {
    let f = |c: &str| {
        let b: Vec<char> = c.chars().collect();
        videoio::VideoWriter::fourcc(b[0], b[1], b[2], b[3])
    };
    Ok(match ext {
        "mkv" => (f("FFV1")?, "FFV1 (lossless)"),
        "avi" => (f("MJPG")?, "MJPG (lossy)"),
        "mp4" => (f("mp4v")?, "MPEG-4 part 2 (lossy)"),
        e => bail!("unsupported video extension `.{e}` (use .mkv, .avi, .mp4 or an image pattern like frames/%05d.png)"),
    })
}

pub(super) fn export(dataset: &Path, out: &Path) -> Result<()> {
    let mut reader = DatasetReader::open(dataset)?;
    let fps: f64 = reader.metadata.get("fps").and_then(|v| v.parse().ok()).unwrap_or(60.0);
    let total: u64 = reader.metadata.get("frames").and_then(|v| v.parse().ok()).unwrap_or(0);
    let text = out.to_string_lossy().to_string();
    let pattern = text.contains('%');
    let side = sidecar_dir(out, pattern);
    let (gt, rig_out) = (side.join("gt.csv"), side.join("rig.toml"));
    let mut outputs = vec![("gt.csv", gt.as_path()), ("rig.toml", rig_out.as_path())];
    if !pattern {
        outputs.push(("--video", out));
    }
    crate::io::refuse_overwrite(&[("DATASET", dataset)], &outputs)?;
    if !side.exists() {
        std::fs::create_dir_all(&side).with_context(|| format!("cannot create {}", side.display()))?;
        // made for this export: an interrupted one removes it with what it holds
        pendulum_outputs::track_temporary(&side);
    }
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let (w, h) = (reader.rig.camera.width as i32, reader.rig.camera.height as i32);
    // frames go to a temporary first, renamed into place when complete,
    // with gt.csv and rig.toml
    let mut staged = crate::io::Outputs::default();
    let (tmp_dir, mut writer) = if pattern {
        let frames_dir = out.parent().context("an image pattern needs a folder, e.g. DIR/frames/%05d.png")?;
        if frames_dir.exists() && std::fs::read_dir(frames_dir).map(|mut d| d.next().is_some()).unwrap_or(false) {
            bail!("{} already holds files; export into an empty or new folder", frames_dir.display());
        }
        let parent = frames_dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let tmp = tempfile::Builder::new().prefix(".pendulum-frames-").tempdir_in(parent)?;
        pendulum_outputs::track_temporary(tmp.path());
        (Some(tmp), None)
    } else {
        let (cc, _) = fourcc(&ext)?;
        let tmp = staged.stage(out)?;
        let vw = videoio::VideoWriter::new(tmp.to_str().context("a UTF-8 path")?, cc, fps, Size::new(w, h), false)?;
        if !vw.is_opened()? {
            bail!("OpenCV cannot open a video writer for {} (codec for .{ext})", out.display());
        }
        (None, Some(vw))
    };
    let name = out.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
    let bar = crate::progress::bar(total, "exporting");
    let mut gt = CsvWriter::new::<TruthRow>(Vec::new())?;
    let mut n = 0usize;
    while let Some(f) = reader.next_frame() {
        let f = f.with_context(|| format!("reading {}", dataset.display()))?;
        let truth = f.truth.with_context(|| format!("frame {} has no ground truth", f.frame))?;
        match (&mut writer, &tmp_dir) {
            (Some(vw), _) => vw.write(&f.image)?,
            (None, Some(dir)) => {
                let file = dir.path().join(c_format(&name, f.frame)?);
                if !imgcodecs::imwrite(&file, &f.image, &Vector::new())? {
                    bail!("OpenCV could not write {}", file.display());
                }
            }
            _ => unreachable!(),
        }
        let s = truth.state;
        gt.row(&TruthRow { frame: f.frame as u64, t: f.t_s, theta: s.theta_rad, omega: s.omega_rad_s, x: s.x_m, visible: truth.visible as u8 })?;
        n += 1;
        bar.set_position(n as u64);
    }
    bar.finish_and_clear();
    if n == 0 {
        bail!("{} has no frames", dataset.display());
    }
    if let Some(mut vw) = writer {
        vw.release()?;
    }
    staged.bytes(&side.join("gt.csv"), &gt.finish()?)?;
    // the frames' stamps (and index / fps) mark the exposure start; the rig says how long it lasts
    let mut rig = reader.rig.clone();
    if let Some(e) = pendulum_recordings::dataset::exposure_s(&reader.metadata) {
        rig.camera.exposure_ms = e * 1e3;
    }
    staged.bytes(&side.join("rig.toml"), rig.to_toml().as_bytes())?;
    if let Some(dir) = tmp_dir {
        let frames_dir = out.parent().context("pattern folder")?;
        if frames_dir.exists() {
            std::fs::remove_dir(frames_dir).with_context(|| format!("cannot replace {}", frames_dir.display()))?;
        }
        let kept = dir.keep();
        pendulum_outputs::set_public(&kept)?;
        std::fs::rename(&kept, frames_dir).with_context(|| format!("cannot create {}", frames_dir.display()))?;
    }
    staged.commit()?;
    println!("{}: {n} frames, gt.csv and rig.toml in {}", out.display(), side.display());
    Ok(())
}

/// Expands one printf-style integer field (`%05d`, `%d`) in a file name.
pub(super) fn c_format(pattern: &str, k: usize) -> Result<String> {
    let start = pattern.find('%').context("no % in the pattern")?;
    let rest = &pattern[start + 1..];
    let end = rest.find('d').context("the pattern needs an integer field such as %05d")?;
    let spec = &rest[..end];
    let width: usize = if spec.is_empty() { 0 } else { spec.trim_start_matches('0').parse().context("bad width in the pattern")? };
    let num = if spec.starts_with('0') { format!("{k:0width$}") } else { format!("{k:width$}") };
    Ok(format!("{}{}{}", &pattern[..start], num, &rest[end + 1..]))
}

#[cfg(test)]
mod tests {
    #[test]
    fn printf_patterns() {
        assert_eq!(super::c_format("%05d.png", 7).unwrap(), "00007.png");
        assert_eq!(super::c_format("f%d.jpg", 12).unwrap(), "f12.jpg");
        assert!(super::c_format("nope.png", 1).is_err());
    }
}
