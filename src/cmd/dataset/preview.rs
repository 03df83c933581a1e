//! `dataset preview`: a contact sheet of a dataset's frames, each labelled
//! with its time, θ and visibility.

use std::path::Path;

use anyhow::{bail, Context, Result};
use opencv::core::{Mat, Point, Scalar, Size, Vector};
use opencv::{imgcodecs, imgproc};
use pendulum_recordings::dataset::DatasetReader;

use crate::io::write_output;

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

pub(super) fn preview(dataset: &Path, out: &Path, count: usize) -> Result<()> {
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
}
