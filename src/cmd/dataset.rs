//! `pendulum dataset generate | export | preview`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use opencv::core::{Mat, Point, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};
use pendulum_datasets::write::generate;
use pendulum_recordings::dataset::DatasetReader;
use pendulum_datasets::presets::{Motion, Preset};

use crate::cli::DatasetCommand;
use crate::io::{csv_f64, write_output};

pub fn run(c: &DatasetCommand) -> Result<()> {
    match c {
        DatasetCommand::Generate { preset, seed, frames, motion, fps, rig, output } => {
            let mut p = Preset::by_name(preset)?;
            if let Some(r) = rig {
                p.rig = super::load_rig(r)?;
                // the rendered camera's readout and gamma are the preset's, whatever the file says
                p.describe_camera()?;
            }
            if let Some(m) = motion {
                p.motion = Motion::by_name(m)?;
            }
            if let Some(f) = fps {
                if !(*f > 0.0 && f.is_finite()) || 1.0 / f < p.effects.exposure_s {
                    bail!("--fps {f} must be positive and leave room for the {} ms exposure", p.effects.exposure_s * 1e3);
                }
                p.fps = *f;
            }
            if *frames == 0 {
                bail!("--frames must be at least 1");
            }
            if !(p.fps >= 1.0 && p.fps <= 1000.0) {
                bail!("--fps must be in [1, 1000] Hz, got {}", crate::io::csv_f64(p.fps));
            }
            crate::io::refuse_overwrite(&rig.iter().map(|r| ("--rig", r.as_path())).collect::<Vec<_>>(), &[("-o", output.as_path())])?;
            crate::io::check_output_dir(output)?;
            let bar = crate::progress::bar(*frames as u64, "rendering");
            let s = generate(&p, *seed, *frames, output, &mut |k| bar.set_position(k as u64)).map_err(|e| match e {
                pendulum_datasets::DatasetError::Recording(pendulum_recordings::RecordingError::Output(e)) => crate::io::write_error(output, e),
                e => anyhow::Error::new(e).context(format!("cannot write {}", output.display())),
            })?;
            bar.finish_and_clear();
            println!("{}: {} frames ({} with every rod tag visible), {} sensor readings", output.display(), s.frames, s.visible_frames, s.readings);
            Ok(())
        }
        DatasetCommand::Export { dataset, video } => export(dataset, video),
        DatasetCommand::Preview { dataset, output, count } => preview(dataset, output, *count),
    }
}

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

fn export(dataset: &Path, out: &Path) -> Result<()> {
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
    let mut gt = String::from("frame,t,theta,omega,x,visible\n");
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
        gt += &format!("{},{},{},{},{},{}\n", f.frame, csv_f64(f.t_s), csv_f64(s.theta_rad), csv_f64(s.omega_rad_s), csv_f64(s.x_m), truth.visible as u8);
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
    staged.bytes(&side.join("gt.csv"), gt.as_bytes())?;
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
pub fn c_format(pattern: &str, k: usize) -> Result<String> {
    let start = pattern.find('%').context("no % in the pattern")?;
    let rest = &pattern[start + 1..];
    let end = rest.find('d').context("the pattern needs an integer field such as %05d")?;
    let spec = &rest[..end];
    let width: usize = if spec.is_empty() { 0 } else { spec.trim_start_matches('0').parse().context("bad width in the pattern")? };
    let num = if spec.starts_with('0') { format!("{k:0width$}") } else { format!("{k:width$}") };
    Ok(format!("{}{}{}", &pattern[..start], num, &rest[end + 1..]))
}

/// Space around a contact-sheet label inside its strip, px.
const LABEL_PAD_PX: i32 = 4;
/// The label's font scale when it fits (Hershey simplex, ~13 px caps).
const LABEL_SCALE: f64 = 0.45;

/// The largest font scale up to [`LABEL_SCALE`] at which `text` fits in
/// `width` px, with the text's size and baseline at that scale.
fn label_fit(text: &str, width: i32) -> Result<(f64, Size, i32)> {
    let mut scale = LABEL_SCALE;
    loop {
        let mut baseline = 0;
        let size = imgproc::get_text_size(text, imgproc::FONT_HERSHEY_SIMPLEX, scale, 1, &mut baseline)?;
        if size.width <= width || scale <= 0.2 {
            return Ok((scale, size, baseline));
        }
        scale *= 0.95;
    }
}

fn preview(dataset: &Path, out: &Path, count: usize) -> Result<()> {
    crate::io::refuse_overwrite(&[("DATASET", dataset)], &[("-o", out)])?;
    crate::io::check_output_dir(out)?;
    if count == 0 {
        bail!("--count must be at least 1");
    }
    let mut reader = DatasetReader::open(dataset)?;
    let total: usize = reader.metadata.get("frames").and_then(|v| v.parse().ok()).unwrap_or(count);
    let step = (total / count).max(1);
    let (tw, th) = (320, 240);
    let cols = 4usize;
    let mut tiles: Vec<Mat> = Vec::new();
    while let Some(f) = reader.next_frame() {
        let f = f?;
        if f.frame % step != 0 || tiles.len() >= count {
            continue;
        }
        let mut small = Mat::default();
        imgproc::resize(&f.image, &mut small, Size::new(tw, th), 0.0, 0.0, imgproc::INTER_AREA)?;
        let mut bgr = Mat::default();
        imgproc::cvt_color_def(&small, &mut bgr, imgproc::COLOR_GRAY2BGR)?;
        let (label, color) = match f.truth {
            Some(t) => (
                format!("#{} t={:.2}s theta={:.2} deg{}", f.frame, f.t_s, t.state.theta_rad.to_degrees(), if t.visible { "" } else { " HIDDEN" }),
                if t.visible { Scalar::new(40.0, 200.0, 40.0, 0.0) } else { Scalar::new(40.0, 40.0, 230.0, 0.0) },
            ),
            None => (format!("#{} (no truth)", f.frame), Scalar::new(200.0, 200.0, 200.0, 0.0)),
        };
        let (scale, size, baseline) = label_fit(&label, tw - 2 * LABEL_PAD_PX)?;
        let strip = size.height + baseline + 2 * LABEL_PAD_PX;
        imgproc::rectangle(&mut bgr, opencv::core::Rect::new(0, 0, tw, strip), Scalar::all(0.0), imgproc::FILLED, imgproc::LINE_8, 0)?;
        imgproc::put_text(&mut bgr, &label, Point::new(LABEL_PAD_PX, LABEL_PAD_PX + size.height), imgproc::FONT_HERSHEY_SIMPLEX, scale, color, 1, imgproc::LINE_AA, false)?;
        tiles.push(bgr);
    }
    if tiles.is_empty() {
        bail!("{} has no frames", dataset.display());
    }
    while tiles.len() % cols != 0 {
        tiles.push(Mat::new_rows_cols_with_default(th, tw, opencv::core::CV_8UC3, Scalar::all(30.0))?);
    }
    let mut rows = Vector::<Mat>::new();
    for chunk in tiles.chunks(cols) {
        let mut row = Mat::default();
        opencv::core::hconcat(&Vector::<Mat>::from_iter(chunk.iter().cloned()), &mut row)?;
        rows.push(row);
    }
    let mut sheet = Mat::default();
    opencv::core::vconcat(&rows, &mut sheet)?;
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("png").to_ascii_lowercase();
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode(&format!(".{ext}"), &sheet, &mut buf, &Vector::new()).with_context(|| format!("cannot encode .{ext}"))?;
    write_output(out, buf.as_slice())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_longest_preview_label_fits_its_tile() {
        let label = "#12345 t=205.83s theta=-123.45 deg HIDDEN";
        let (_, size, _) = super::label_fit(label, 320 - 2 * super::LABEL_PAD_PX).unwrap();
        assert!(size.width <= 320 - 2 * super::LABEL_PAD_PX, "{size:?}");
        // a short one keeps the full size
        assert_eq!(super::label_fit("#1 t=0.02s theta=1.00 deg", 312).unwrap().0, super::LABEL_SCALE);
    }

    #[test]
    fn printf_patterns() {
        assert_eq!(super::c_format("%05d.png", 7).unwrap(), "00007.png");
        assert_eq!(super::c_format("f%d.jpg", 12).unwrap(), "f12.jpg");
        assert!(super::c_format("nope.png", 1).is_err());
    }
}
