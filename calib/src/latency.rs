//! The camera's latency from a recording of the cart moving.
//!
//! The camera sees the cart's x through its cart tags, stamped with the
//! latency the recording assumed; the encoder reads x with (almost) no
//! delay. If the camera's true latency is longer by δ, its x trails the
//! encoder's by δ. [`fit_latency`] finds the shift δ (and the encoder's
//! zero offset) that best aligns the two, by least squares on a grid of
//! shifts refined by a parabola through the best three.

use crate::error::{CalibError, Result};

/// What a recording of the cart moving gives the fit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LatencyInputs {
    /// The latency its frames were stamped with, ms.
    pub stamped_ms: f64,
    /// The encoder's (t, x), s and m, in time order.
    pub encoder: Vec<(f64, f64)>,
    /// The camera's cart x at each frame's stamp that gave one, (t, x).
    pub camera: Vec<(f64, f64)>,
    /// Frames in the recording.
    pub frames: usize,
}

impl LatencyInputs {
    /// The share of frames whose cart tags gave the cart's x.
    pub fn tracked_share(&self) -> f64 {
        self.camera.len() as f64 / self.frames.max(1) as f64
    }
}

/// What the fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencyFit {
    /// How much later the camera really is than its stamps say, s.
    pub shift_s: f64,
    /// World x minus encoder x, m.
    pub offset_m: f64,
    /// RMS of camera x − shifted encoder x at the best shift, m.
    pub residual_rms_m: f64,
    /// Camera samples used.
    pub samples: usize,
    /// Standard deviation of the encoder's x over the recording, m.
    pub motion_std_m: f64,
}

/// Settings of the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencySearch {
    /// Shifts tried, s: from `min_s` to `max_s`.
    pub min_s: f64,
    /// Largest shift tried, s.
    pub max_s: f64,
    /// Grid step, s (the parabola refines below it).
    pub step_s: f64,
    /// Least standard deviation of the encoder's x, m: below it the cart
    /// did not move enough to time anything.
    pub min_motion_m: f64,
}

impl Default for LatencySearch {
    fn default() -> Self {
        Self { min_s: -0.2, max_s: 0.3, step_s: 5e-4, min_motion_m: 0.005 }
    }
}

/// x at `t` by linear interpolation in a time-sorted series; None outside it.
fn interp(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let k = series.partition_point(|p| p.0 < t);
    if k == 0 || k >= series.len() {
        return (k < series.len() && series[k].0 == t).then(|| series[k].1);
    }
    let (a, b) = (series[k - 1], series[k]);
    let u = (t - a.0) / (b.0 - a.0);
    Some(a.1 + (b.1 - a.1) * u)
}

/// Sum of squared residuals and offset at one shift (None: too little overlap).
fn cost(camera: &[(f64, f64)], encoder: &[(f64, f64)], shift: f64) -> Option<(f64, f64, usize)> {
    let pairs: Vec<(f64, f64)> = camera.iter().filter_map(|&(t, x)| interp(encoder, t - shift).map(|e| (x, e))).collect();
    if pairs.len() < camera.len() / 2 || pairs.len() < 10 {
        return None;
    }
    let offset = pairs.iter().map(|(x, e)| x - e).sum::<f64>() / pairs.len() as f64;
    let sse = pairs.iter().map(|(x, e)| (x - e - offset).powi(2)).sum::<f64>();
    Some((sse, offset, pairs.len()))
}

/// Aligns the camera's x (stamped times, m) with the encoder's x.
pub fn fit_latency(camera: &[(f64, f64)], encoder: &[(f64, f64)], search: &LatencySearch) -> Result<LatencyFit> {
    if camera.len() < 10 {
        return Err(CalibError::Other(format!("only {} camera frames show the cart's x (its cart tags); at least 10 are needed", camera.len())));
    }
    if encoder.len() < 10 {
        return Err(CalibError::Other(format!("only {} encoder readings; at least 10 are needed", encoder.len())));
    }
    let mean = encoder.iter().map(|p| p.1).sum::<f64>() / encoder.len() as f64;
    let motion_std_m = (encoder.iter().map(|p| (p.1 - mean).powi(2)).sum::<f64>() / encoder.len() as f64).sqrt();
    if motion_std_m < search.min_motion_m {
        return Err(CalibError::Other(format!(
            "the cart hardly moved (encoder x varies by {:.2} mm RMS, at least {:.1} mm needed): command it back and forth while recording",
            motion_std_m * 1e3,
            search.min_motion_m * 1e3
        )));
    }
    let n = ((search.max_s - search.min_s) / search.step_s).round() as usize;
    let grid: Vec<(f64, f64)> = (0..=n)
        .filter_map(|k| {
            let s = search.min_s + k as f64 * search.step_s;
            cost(camera, encoder, s).map(|c| (s, c.0 / c.2 as f64))
        })
        .collect();
    let best = grid.iter().enumerate().min_by(|a, b| a.1 .1.total_cmp(&b.1 .1)).map(|(i, _)| i).ok_or_else(|| CalibError::Other("the camera and encoder recordings do not overlap in time".into()))?;
    let mut shift = grid[best].0;
    if best > 0 && best + 1 < grid.len() {
        let (y0, y1, y2) = (grid[best - 1].1, grid[best].1, grid[best + 1].1);
        let denom = y0 - 2.0 * y1 + y2;
        if denom > 0.0 {
            shift += 0.5 * search.step_s * (y0 - y2) / denom;
        }
    }
    let (sse, offset_m, samples) = cost(camera, encoder, shift).ok_or_else(|| CalibError::Other("the recordings stop overlapping at the best shift".into()))?;
    Ok(LatencyFit { shift_s: shift, offset_m, residual_rms_m: (sse / samples as f64).sqrt(), samples, motion_std_m })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_known_delay_and_offset_are_recovered() {
        // the cart swings ±5 cm at 1.3 Hz; the encoder is exact at 100 Hz with
        // 0.49 mm counts, zeroed 12 mm from the world origin; the camera's x
        // (60 fps, 0.05 mm noise) is really 23.4 ms older than its stamps
        let x = |t: f64| 0.05 * (2.0 * std::f64::consts::PI * 1.3 * t).sin() + 0.02 * (5.1 * t).sin();
        let step = 4.9e-4;
        let encoder: Vec<(f64, f64)> = (0..600).map(|k| k as f64 * 0.01).map(|t| (t, ((x(t) - 0.012) / step).round() * step)).collect();
        let mut seed = 7u64;
        let mut noise = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1.7e-4
        };
        let camera: Vec<(f64, f64)> = (0..340).map(|k| 0.1 + k as f64 / 60.0).map(|t| (t, x(t - 0.0234) + noise())).collect();
        let fit = fit_latency(&camera, &encoder, &LatencySearch::default()).unwrap();
        assert!((fit.shift_s - 0.0234).abs() < 5e-4, "{fit:?}");
        assert!((fit.offset_m - 0.012).abs() < 5e-4, "{fit:?}");
        assert!(fit.residual_rms_m < 5e-4);
    }

    #[test]
    fn no_motion_or_no_data_is_an_error_that_says_so() {
        let still: Vec<(f64, f64)> = (0..100).map(|k| (k as f64 * 0.01, 0.001)).collect();
        let e = fit_latency(&still, &still, &LatencySearch::default()).unwrap_err().to_string();
        assert!(e.contains("hardly moved"), "{e}");
        let e = fit_latency(&still[..3], &still, &LatencySearch::default()).unwrap_err().to_string();
        assert!(e.contains("camera frames"), "{e}");
        let e = fit_latency(&still, &[], &LatencySearch::default()).unwrap_err().to_string();
        assert!(e.contains("encoder"), "{e}");
    }
}
