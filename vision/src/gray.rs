//! Any decoded image (grey, BGR or BGRA) to the 8-bit grey the detector reads.

use opencv::core::Mat;
use opencv::prelude::*;

use crate::error::{Result, VisionError};

/// Converts any decoded image to 8-bit grey.
pub fn to_gray(m: &Mat) -> Result<Mat> {
    let code = match m.channels() {
        1 => return Ok(m.clone()),
        3 => opencv::imgproc::COLOR_BGR2GRAY,
        4 => opencv::imgproc::COLOR_BGRA2GRAY,
        c => return Err(VisionError::Other(format!("{c}-channel images are not supported"))),
    };
    let mut g = Mat::default();
    opencv::imgproc::cvt_color_def(m, &mut g, code)?;
    Ok(g)
}
