//! Motion deblurring of a tag's crop, for the detector: a tag that moves
//! several pixels during the exposure smears its black border until the
//! quad detector no longer finds it (on `fast`, the top tag at over
//! 400°/s). The blur is a line, the tag's image velocity times the
//! exposure, known from the tracker's prediction; a Wiener filter with that
//! line as its point-spread function restores the edges well enough to
//! detect the tag again. The line is centred, so the corners found are
//! those at mid-exposure, the frame's time.

use opencv::core::{self, Mat, Scalar, CV_32F};
use opencv::prelude::*;

use crate::error::{check, Result};

/// Noise-to-signal ratio of the Wiener filter: larger smooths more, smaller
/// sharpens more and rings more (detection held for 0.005–0.02 on `fast`).
const WIENER_K: f64 = 0.01;
/// Samples per pixel along the blur line.
const SAMPLES_PER_PX: f64 = 8.0;

/// `crop` (8-bit grey) with a motion blur of `(dx, dy)` pixels over the
/// exposure undone; the same size and type. A blur that is not finite, or
/// longer than the crop's larger side, is an error: nothing in the crop
/// could be restored from it.
pub fn wiener_motion(crop: &Mat, dx: f64, dy: f64) -> Result<Mat> {
    let (h, w) = (crop.rows(), crop.cols());
    let len = dx.hypot(dy);
    check("wiener_motion", "blur_px", len, "[0, the crop's larger side]", len.is_finite() && len <= f64::from(w.max(h)))?;
    // padded to a fast DFT size by replication: the filter treats the crop as periodic
    let (ph, pw) = (core::get_optimal_dft_size(h + 8)?, core::get_optimal_dft_size(w + 8)?);
    let mut padded = Mat::default();
    core::copy_make_border(crop, &mut padded, 0, ph - h, 0, pw - w, core::BORDER_REPLICATE, Scalar::all(0.0))?;
    let mut f = Mat::default();
    padded.convert_to(&mut f, CV_32F, 1.0, 0.0)?;
    // the point-spread function: the centred line, splatted bilinearly, wrapped round the origin
    let mut psf = Mat::new_rows_cols_with_default(ph, pw, CV_32F, Scalar::all(0.0))?;
    let n = (len * SAMPLES_PER_PX).ceil().max(1.0) as i32;
    let weight = 1.0 / (n + 1) as f64;
    for i in 0..=n {
        let s = i as f64 / n as f64 - 0.5;
        let (x, y) = (s * dx, s * dy);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        for (ox, oy, wgt) in [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)] {
            let (xi, yi) = ((x0 as i32 + ox).rem_euclid(pw), (y0 as i32 + oy).rem_euclid(ph));
            *psf.at_2d_mut::<f32>(yi, xi)? += (weight * wgt) as f32;
        }
    }
    let (mut fs, mut hs) = (Mat::default(), Mat::default());
    core::dft(&f, &mut fs, core::DFT_COMPLEX_OUTPUT, 0)?;
    core::dft(&psf, &mut hs, core::DFT_COMPLEX_OUTPUT, 0)?;
    // G = F·conj(H) / (|H|² + k)
    let mut num = Mat::default();
    core::mul_spectrums(&fs, &hs, &mut num, 0, true)?;
    let mut h_planes = core::Vector::<Mat>::new();
    core::split(&hs, &mut h_planes)?;
    let (mut power, mut im2) = (Mat::default(), Mat::default());
    core::multiply(&h_planes.get(0)?, &h_planes.get(0)?, &mut power, 1.0, -1)?;
    core::multiply(&h_planes.get(1)?, &h_planes.get(1)?, &mut im2, 1.0, -1)?;
    let mut den = Mat::default();
    core::add_weighted(&power, 1.0, &im2, 1.0, WIENER_K, &mut den, -1)?;
    let mut num_planes = core::Vector::<Mat>::new();
    core::split(&num, &mut num_planes)?;
    let mut out_planes = core::Vector::<Mat>::new();
    for k in 0..2 {
        let mut p = Mat::default();
        core::divide2(&num_planes.get(k)?, &den, &mut p, 1.0, -1)?;
        out_planes.push(p);
    }
    let mut g = Mat::default();
    core::merge(&out_planes, &mut g)?;
    let mut restored = Mat::default();
    core::dft(&g, &mut restored, core::DFT_INVERSE | core::DFT_SCALE | core::DFT_REAL_OUTPUT, 0)?;
    let mut out = Mat::default();
    Mat::roi(&restored, core::Rect::new(0, 0, w, h))?.convert_to(&mut out, core::CV_8U, 1.0, 0.0)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::imgproc;

    /// A black square on white, blurred along (dx, dy) by averaging 64 shifted copies.
    fn blurred_square(dx: f64, dy: f64) -> (Mat, Mat) {
        let mut sharp = Mat::new_rows_cols_with_default(80, 96, core::CV_32F, Scalar::all(230.0)).unwrap();
        imgproc::rectangle(&mut sharp, core::Rect::new(30, 24, 32, 32), Scalar::all(20.0), -1, imgproc::LINE_8, 0).unwrap();
        let mut acc = Mat::new_rows_cols_with_default(80, 96, core::CV_32F, Scalar::all(0.0)).unwrap();
        for i in 0..64 {
            let s = (i as f64 + 0.5) / 64.0 - 0.5;
            let m = Mat::from_slice_2d(&[[1.0f32, 0.0, (s * dx) as f32], [0.0, 1.0, (s * dy) as f32]]).unwrap();
            let mut shifted = Mat::default();
            imgproc::warp_affine(&sharp, &mut shifted, &m, core::Size::new(96, 80), imgproc::INTER_LINEAR, core::BORDER_REPLICATE, Scalar::all(0.0)).unwrap();
            let mut sum = Mat::default();
            core::add_weighted(&acc, 1.0, &shifted, 1.0 / 64.0, 0.0, &mut sum, -1).unwrap();
            acc = sum;
        }
        let (mut a, mut b) = (Mat::default(), Mat::default());
        sharp.convert_to(&mut a, core::CV_8U, 1.0, 0.0).unwrap();
        acc.convert_to(&mut b, core::CV_8U, 1.0, 0.0).unwrap();
        (a, b)
    }

    /// Along a row (or a column): the first falling edge's 50 % crossing
    /// and its 10–90 % width, px (levels 20 and 230).
    fn edge(m: &Mat, row: Option<i32>, col: Option<i32>) -> (f64, f64) {
        let v: Vec<f64> = match (row, col) {
            (Some(r), _) => (0..m.cols()).map(|x| *m.at_2d::<u8>(r, x).unwrap() as f64).collect(),
            (_, Some(c)) => (0..m.rows()).map(|y| *m.at_2d::<u8>(y, c).unwrap() as f64).collect(),
            _ => unreachable!(),
        };
        let cross = |level: f64| v.windows(2).position(|p| p[0] > level && p[1] <= level).map(|i| i as f64 + (v[i] - level) / (v[i] - v[i + 1])).unwrap();
        let (hi, mid, lo) = (20.0 + 0.9 * 210.0, 125.0, 20.0 + 0.1 * 210.0);
        (cross(mid), cross(lo) - cross(hi))
    }

    #[test]
    fn a_blur_that_cannot_be_undone_is_refused() {
        let (_, blurred) = blurred_square(4.0, 0.0);
        for (dx, dy) in [(f64::NAN, 0.0), (f64::INFINITY, 1.0), (97.0, 0.0)] {
            assert!(wiener_motion(&blurred, dx, dy).is_err(), "({dx}, {dy})");
        }
        assert!(wiener_motion(&blurred, 0.0, 0.0).is_ok(), "no blur: nothing to undo, still an image");
    }

    #[test]
    fn a_known_line_blur_is_undone_and_the_edges_stay_where_they_were() {
        // the square's left edge across row 40, its top edge down column 46
        for (dx, dy) in [(10.0, 0.0), (7.0, 5.0)] {
            let (sharp, blurred) = blurred_square(dx, dy);
            let restored = wiener_motion(&blurred, dx, dy).unwrap();
            assert_eq!((restored.rows(), restored.cols(), restored.typ()), (80, 96, core::CV_8U));
            for (row, col, blur) in [(Some(40), None, dx), (None, Some(46), dy)] {
                let ((at0, _), (at_b, width_b), (at_r, width_r)) = (edge(&sharp, row, col), edge(&blurred, row, col), edge(&restored, row, col));
                // the 10–90 % width of a blurred edge is 0.8 of the blur; restored, well under that
                if blur > 0.0 {
                    assert!(width_b > 0.7 * blur, "({dx}, {dy}) {row:?} {col:?}: blurred width {width_b:.1}");
                    assert!(width_r < 0.6 * width_b, "({dx}, {dy}) {row:?} {col:?}: restored width {width_r:.1} (blurred {width_b:.1})");
                } else {
                    assert!(width_r < 2.0, "({dx}, {dy}) {row:?} {col:?}: restored width {width_r:.1} (unblurred {width_b:.1})");
                }
                // a centred line moves no edge
                assert!((at_r - at0).abs() < 0.5 && (at_b - at0).abs() < 0.5, "({dx}, {dy}) {row:?} {col:?}: edge at {at_r:.2}, {at_b:.2} blurred, {at0:.2} sharp");
            }
        }
    }
}
