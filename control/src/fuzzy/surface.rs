//! A precomputed control surface: one output of a 2-input engine sampled on
//! a grid and read back by bilinear interpolation, for real-time loops.
//!
//! The error bound is measured, not assumed: after building, the exact
//! engine is evaluated at the centre and edge midpoints of every cell, with
//! 4 × 4 extra points inside each, and the largest gap to the interpolation
//! is stored as [`Surface::max_error`]. Mamdani surfaces are piecewise smooth,
//! so the gap is largest at kinks; a finer grid shrinks it roughly as h².

use super::engine::Engine;
use crate::error::{ControlError, Result};

/// A sampled 2-input surface.
#[derive(Debug, Clone)]
pub struct Surface {
    x_range: (f64, f64),
    y_range: (f64, f64),
    n: usize,
    values: Vec<f64>,
    max_error: f64,
}

impl Surface {
    /// Samples output `output` of a 2-input engine on an `n × n` grid (n ≥ 2)
    /// spanning both inputs' ranges, then measures the interpolation error.
    pub fn build(engine: &mut Engine, output: usize, n: usize) -> Result<Self> {
        let spec = engine.spec();
        if spec.inputs.len() != 2 || output >= spec.outputs.len() || n < 2 {
            return Err(ControlError::Fuzzy("a surface needs a 2-input engine, a valid output and n ≥ 2".into()));
        }
        let x_range = (spec.inputs[0].min, spec.inputs[0].max);
        let y_range = (spec.inputs[1].min, spec.inputs[1].max);
        if ![x_range.0, x_range.1, y_range.0, y_range.1].iter().all(|v| v.is_finite()) {
            return Err(ControlError::Fuzzy("a surface needs finite input ranges".into()));
        }
        let at = |r: (f64, f64), i: usize, n: usize| r.0 + (r.1 - r.0) * i as f64 / (n - 1) as f64;
        let mut values = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                values.push(engine.process(&[at(x_range, i, n), at(y_range, j, n)])?[output]);
            }
        }
        let mut s = Self { x_range, y_range, n, values, max_error: 0.0 };
        let m = (n - 1) * 6 + 1;
        let mut worst = 0.0f64;
        for j in 0..m {
            for i in 0..m {
                let (x, y) = (at(x_range, i, m), at(y_range, j, m));
                let exact = engine.process(&[x, y])?[output];
                let gap = (exact - s.eval(x, y)).abs();
                if gap.is_nan() != exact.is_nan() {
                    worst = f64::INFINITY;
                } else if gap.is_finite() {
                    worst = worst.max(gap);
                }
            }
        }
        s.max_error = worst;
        Ok(s)
    }

    /// Largest measured |exact − interpolated| over the check grid.
    pub fn max_error(&self) -> f64 {
        self.max_error
    }

    /// Grid points per axis.
    pub fn size(&self) -> usize {
        self.n
    }

    /// Bilinear interpolation; inputs are clamped to the ranges, as an engine
    /// with `lock-range` would.
    #[inline]
    pub fn eval(&self, x: f64, y: f64) -> f64 {
        let n1 = (self.n - 1) as f64;
        let fx = ((x - self.x_range.0) / (self.x_range.1 - self.x_range.0) * n1).clamp(0.0, n1);
        let fy = ((y - self.y_range.0) / (self.y_range.1 - self.y_range.0) * n1).clamp(0.0, n1);
        let (i, j) = ((fx as usize).min(self.n - 2), (fy as usize).min(self.n - 2));
        let (tx, ty) = (fx - i as f64, fy - j as f64);
        let v = |i: usize, j: usize| self.values[j * self.n + i];
        let a = v(i, j) + (v(i + 1, j) - v(i, j)) * tx;
        let b = v(i, j + 1) + (v(i + 1, j + 1) - v(i, j + 1)) * tx;
        a + (b - a) * ty
    }
}
