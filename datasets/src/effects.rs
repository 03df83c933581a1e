//! Camera effects applied to a rendered frame, in the order a sensor applies
//! them: exposure (motion blur and rolling shutter are done by the
//! renderer's sub-frame states), vignetting, gain, shot and read noise,
//! gamma, 8-bit quantisation, then optional JPEG compression.

use crate::error::{DatasetError, Result};
use crate::rng::Rng;

/// Effects of one camera. Every knob is off by default except a 2 ms exposure.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEffects {
    /// Exposure time, s. The frame's timestamp is its centre. Longer blurs
    /// more (with `blur_subframes` > 1). Default 0.002.
    pub exposure_s: f64,
    /// States integrated over the exposure; 1 = no motion blur. Render cost
    /// scales with it. Default 1.
    pub blur_subframes: usize,
    /// Row-to-row time offset of a rolling shutter, s; 0 = global shutter.
    /// Default 0.
    pub rolling_shutter_row_s: f64,
    /// Darkening at the image corners, fraction (cos⁴-like falloff). Default 0.
    pub vignetting: f32,
    /// Multiplies the signal before noise (low light < 1). Default 1.
    pub gain: f32,
    /// Electrons at full white: shot noise σ = √(signal·full_well)/full_well.
    /// 0 disables shot noise. Fewer electrons are noisier. Default 0.
    pub full_well_e: f32,
    /// Read noise σ in 8-bit grey levels. Default 0.
    pub read_noise: f32,
    /// Output = input^(1/gamma). Default 1.
    pub gamma: f32,
    /// JPEG quality 1–100 when the camera compresses; None keeps raw pixels. Default None.
    pub jpeg_quality: Option<i32>,
}

impl Default for ImageEffects {
    fn default() -> Self {
        Self {
            exposure_s: 0.002,
            blur_subframes: 1,
            rolling_shutter_row_s: 0.0,
            vignetting: 0.0,
            gain: 1.0,
            full_well_e: 0.0,
            read_noise: 0.0,
            gamma: 1.0,
            jpeg_quality: None,
        }
    }
}

impl ImageEffects {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let ok = self.exposure_s >= 0.0
            && self.blur_subframes >= 1
            && self.rolling_shutter_row_s >= 0.0
            && (0.0..1.0).contains(&self.vignetting)
            && self.gain > 0.0
            && self.full_well_e >= 0.0
            && self.read_noise >= 0.0
            && self.gamma > 0.0
            && self.jpeg_quality.is_none_or(|q| (1..=100).contains(&q));
        if !ok {
            return Err(DatasetError::Invalid(format!("invalid image effects {self:?}")));
        }
        Ok(())
    }

    /// Applies the pixel effects to a 0..1 image and quantises to 8 bits.
    pub fn apply(&self, img: &[f32], width: usize, height: usize, rng: &mut Rng) -> Vec<u8> {
        let at = PixelGeometry::new(width, height);
        img.iter().enumerate().map(|(k, &v)| self.pixel(&at, k, v, rng)).collect()
    }

    /// True when every pixel's output depends only on its value and
    /// position (no shot or read noise): then a pixel that did not change
    /// keeps its output.
    pub fn is_deterministic(&self) -> bool {
        self.full_well_e == 0.0 && self.read_noise == 0.0
    }

    /// [`ImageEffects::apply`] on the pixels `first..first + values.len()`
    /// of a `width × height` image, into `out` (the same pixels). Only for
    /// [`ImageEffects::is_deterministic`] effects: noise would need the whole
    /// image's random draws in order.
    pub fn apply_span(&self, values: &[f32], first: usize, width: usize, height: usize, out: &mut [u8]) {
        debug_assert!(self.is_deterministic());
        let at = PixelGeometry::new(width, height);
        let mut no_noise = Rng::new(0, 0);
        for (k, (v, o)) in values.iter().zip(out.iter_mut()).enumerate() {
            *o = self.pixel(&at, first + k, *v, &mut no_noise);
        }
    }

    #[inline]
    fn pixel(&self, at: &PixelGeometry, k: usize, v0: f32, rng: &mut Rng) -> u8 {
        let mut v = v0;
        if self.vignetting > 0.0 {
            let (x, y) = ((k % at.width) as f32 - at.cx, (k / at.width) as f32 - at.cy);
            v *= 1.0 - self.vignetting * (x * x + y * y) / at.r2max;
        }
        v *= self.gain;
        if self.full_well_e > 0.0 || self.read_noise > 0.0 {
            let mut sigma2 = 0.0;
            if self.full_well_e > 0.0 {
                sigma2 += v.max(0.0) / self.full_well_e;
            }
            let rn = self.read_noise / 255.0;
            sigma2 += rn * rn;
            v += sigma2.sqrt() * rng.gaussian() as f32;
        }
        if self.gamma != 1.0 {
            v = v.max(0.0).powf(1.0 / self.gamma);
        }
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    }
}

/// The image geometry the vignetting needs.
struct PixelGeometry {
    width: usize,
    cx: f32,
    cy: f32,
    r2max: f32,
}

impl PixelGeometry {
    fn new(width: usize, height: usize) -> Self {
        let (cx, cy) = ((width as f32 - 1.0) * 0.5, (height as f32 - 1.0) * 0.5);
        Self { width, cx, cy, r2max: cx * cx + cy * cy }
    }
}

/// Encodes an 8-bit grey image with OpenCV (".jpg" with quality, or ".png").
pub fn encode(pixels: &[u8], width: usize, height: usize, ext: &str, jpeg_quality: i32) -> Result<Vec<u8>> {
    use opencv::core::{Mat, Vector};
    use opencv::prelude::*;
    let flat = Mat::from_slice(pixels)?;
    let img = flat.reshape(1, height as i32)?;
    debug_assert_eq!(img.cols() as usize, width);
    let mut params = Vector::<i32>::new();
    if ext == ".jpg" {
        params.push(opencv::imgcodecs::IMWRITE_JPEG_QUALITY);
        params.push(jpeg_quality);
    }
    let mut buf = Vector::<u8>::new();
    opencv::imgcodecs::imencode(ext, &img, &mut buf, &params)?;
    Ok(buf.to_vec())
}
