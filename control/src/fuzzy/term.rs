//! Membership functions, with fuzzylite 6's formulas and edge cases (and
//! MATLAB's, where both define a shape: they agree on every shape we share).
//!
//! Every term except [`Term::Constant`], [`Term::Linear`] and
//! [`Term::Function`] takes an optional trailing `height` parameter
//! (default 1) that scales it.
//!
//! [`Term::tsukamoto`] inverts the monotonic terms (Ramp, Sigmoid, SShape,
//! ZShape, Concave) for Tsukamoto engines, with fuzzylite 6's formulas.
//!
//! [`Term::Arc`] and [`Term::SemiEllipse`] are pyfuzzylite 8's, which
//! fuzzylite 6 lacks: they follow pyfuzzylite's formulas and its plain
//! comparisons (no tolerance), Arc's Tsukamoto inverse too.

use super::function::Function;
use super::ops::{is_eq, is_ge, is_gt, is_le, is_lt};

/// A membership function. Field names are fuzzylite's parameter names, in
/// FLL order; `height` scales the whole shape.
#[allow(missing_docs)]
#[derive(Debug, Clone, PartialEq)]
pub enum Term {
    /// Vertices a ≤ b ≤ c; 1 at b. a = −∞ or c = +∞ make a shoulder.
    Triangle { a: f64, b: f64, c: f64, height: f64 },
    /// Vertices a ≤ b ≤ c ≤ d; 1 on [b, c].
    Trapezoid { a: f64, b: f64, c: f64, d: f64, height: f64 },
    /// 1 on [start, end], 0 elsewhere.
    Rectangle { start: f64, end: f64, height: f64 },
    /// exp(−(x − mean)² / (2 sd²)).
    Gaussian { mean: f64, sd: f64, height: f64 },
    /// Left half of Gaussian A, 1 between the means, right half of Gaussian B.
    GaussianProduct { mean_a: f64, sd_a: f64, mean_b: f64, sd_b: f64, height: f64 },
    /// 1 / (1 + |(x − center)/width|^(2 slope)).
    Bell { center: f64, width: f64, slope: f64, height: f64 },
    /// 1 / (1 + exp(−slope (x − inflection))).
    Sigmoid { inflection: f64, slope: f64, height: f64 },
    /// |sigmoid(left, rising) − sigmoid(right, falling)|.
    SigmoidDifference { left: f64, rising: f64, falling: f64, right: f64, height: f64 },
    /// sigmoid(left, rising) · sigmoid(right, falling).
    SigmoidProduct { left: f64, rising: f64, falling: f64, right: f64, height: f64 },
    /// Linear from 0 at start to 1 at end (either direction).
    Ramp { start: f64, end: f64, height: f64 },
    /// Smooth step from 0 at start to 1 at end (MATLAB smf).
    SShape { start: f64, end: f64, height: f64 },
    /// Smooth step from 1 at start to 0 at end (MATLAB zmf).
    ZShape { start: f64, end: f64, height: f64 },
    /// SShape(bottom_left, top_left) · ZShape(top_right, bottom_right) (MATLAB pimf).
    PiShape { bottom_left: f64, top_left: f64, top_right: f64, bottom_right: f64, height: f64 },
    /// Raised cosine of the given width centred on center.
    Cosine { center: f64, width: f64, height: f64 },
    /// exp(−|10 (x − center) / width|).
    Spike { center: f64, width: f64, height: f64 },
    /// Concave curve through (inflection, 0.5) reaching 1 at end.
    Concave { inflection: f64, end: f64, height: f64 },
    /// pyfuzzylite's quarter circle of radius |end − start| about `end`:
    /// 0 at start, 1 at end and beyond (an edge, falling when start > end).
    Arc { start: f64, end: f64, height: f64 },
    /// pyfuzzylite's half ellipse over [start, end]: 1 at its middle.
    SemiEllipse { start: f64, end: f64, height: f64 },
    /// height if x ≥ start (direction > start) or x ≤ start (direction < start), else 0.
    Binary { start: f64, direction: f64, height: f64 },
    /// Piecewise linear through (x, y) points sorted by x; constant beyond the ends.
    Discrete { xy: Vec<(f64, f64)>, height: f64 },
    /// A constant (Takagi–Sugeno consequent).
    Constant { value: f64 },
    /// c₀·in₀ + c₁·in₁ + … + constant (first-order Takagi–Sugeno consequent).
    /// Has one coefficient per input variable, plus an optional constant.
    Linear { coefficients: Vec<f64> },
    /// A formula of `x` and the engine's variables (see [`Function`]).
    Function(Box<Function>),
}

/// Smooth step used by SShape and PiShape (fuzzylite's SShape body).
#[inline]
fn s_shape(x: f64, start: f64, end: f64) -> f64 {
    if is_le(x, start) {
        0.0
    } else if is_le(x, 0.5 * (start + end)) {
        2.0 * ((x - start) / (end - start)).powi(2)
    } else if is_lt(x, end) {
        1.0 - 2.0 * ((x - end) / (end - start)).powi(2)
    } else {
        1.0
    }
}

#[inline]
fn z_shape(x: f64, start: f64, end: f64) -> f64 {
    if is_le(x, start) {
        1.0
    } else if is_le(x, 0.5 * (start + end)) {
        1.0 - 2.0 * ((x - start) / (end - start)).powi(2)
    } else if is_lt(x, end) {
        2.0 * ((x - end) / (end - start)).powi(2)
    } else {
        0.0
    }
}

impl Term {
    /// The fuzzylite class name, as written in FLL.
    pub fn class_name(&self) -> &'static str {
        match self {
            Term::Triangle { .. } => "Triangle",
            Term::Trapezoid { .. } => "Trapezoid",
            Term::Rectangle { .. } => "Rectangle",
            Term::Gaussian { .. } => "Gaussian",
            Term::GaussianProduct { .. } => "GaussianProduct",
            Term::Bell { .. } => "Bell",
            Term::Sigmoid { .. } => "Sigmoid",
            Term::SigmoidDifference { .. } => "SigmoidDifference",
            Term::SigmoidProduct { .. } => "SigmoidProduct",
            Term::Ramp { .. } => "Ramp",
            Term::SShape { .. } => "SShape",
            Term::ZShape { .. } => "ZShape",
            Term::PiShape { .. } => "PiShape",
            Term::Cosine { .. } => "Cosine",
            Term::Spike { .. } => "Spike",
            Term::Concave { .. } => "Concave",
            Term::Arc { .. } => "Arc",
            Term::SemiEllipse { .. } => "SemiEllipse",
            Term::Discrete { .. } => "Discrete",
            Term::Constant { .. } => "Constant",
            Term::Linear { .. } => "Linear",
            Term::Binary { .. } => "Binary",
            Term::Function(_) => "Function",
        }
    }

    /// How many shape parameters a class takes before its optional height;
    /// None for the classes with a variable count (Discrete, Linear, Function)
    /// or an unknown class.
    pub fn required_parameters(class: &str) -> Option<usize> {
        Some(match class {
            "Constant" => 1,
            "Rectangle" | "Gaussian" | "Sigmoid" | "Ramp" | "SShape" | "ZShape" | "Cosine" | "Spike" | "Concave" | "Binary" | "Arc" | "SemiEllipse" => 2,
            "Triangle" | "Bell" => 3,
            "Trapezoid" | "GaussianProduct" | "SigmoidDifference" | "SigmoidProduct" | "PiShape" => 4,
            _ => return None,
        })
    }

    /// Whether the membership depends on the engine's variable values
    /// (Linear and Function), so it cannot be sampled ahead of time.
    pub fn is_dynamic(&self) -> bool {
        matches!(self, Term::Linear { .. } | Term::Function(_))
    }

    /// The parameters as FLL writes them after the class name.
    pub fn parameter_text(&self) -> String {
        match self {
            Term::Function(f) => f.formula().to_string(),
            _ => self.parameters().into_iter().map(super::fll::format_number).collect::<Vec<_>>().join(" "),
        }
    }

    /// Builds a term from its class name and parameters, as FLL lists them.
    /// Returns a message naming the expected parameters on a wrong count.
    pub fn from_parameters(class: &str, p: &[f64]) -> Result<Term, String> {
        let shape = |n: usize, names: &str| -> Result<f64, String> {
            match p.len() {
                k if k == n => Ok(1.0),
                k if k == n + 1 => Ok(p[n]),
                k => Err(format!("{class} takes {n} parameters ({names}) and an optional height, got {k}")),
            }
        };
        Ok(match class {
            "Triangle" => Term::Triangle { height: shape(3, "a b c")?, a: p[0], b: p[1], c: p[2] },
            "Trapezoid" => Term::Trapezoid { height: shape(4, "a b c d")?, a: p[0], b: p[1], c: p[2], d: p[3] },
            "Rectangle" => Term::Rectangle { height: shape(2, "start end")?, start: p[0], end: p[1] },
            "Gaussian" => Term::Gaussian { height: shape(2, "mean standardDeviation")?, mean: p[0], sd: p[1] },
            "GaussianProduct" => Term::GaussianProduct {
                height: shape(4, "meanA standardDeviationA meanB standardDeviationB")?,
                mean_a: p[0],
                sd_a: p[1],
                mean_b: p[2],
                sd_b: p[3],
            },
            "Bell" => Term::Bell { height: shape(3, "center width slope")?, center: p[0], width: p[1], slope: p[2] },
            "Sigmoid" => Term::Sigmoid { height: shape(2, "inflection slope")?, inflection: p[0], slope: p[1] },
            "SigmoidDifference" => Term::SigmoidDifference {
                height: shape(4, "left rising falling right")?,
                left: p[0],
                rising: p[1],
                falling: p[2],
                right: p[3],
            },
            "SigmoidProduct" => Term::SigmoidProduct {
                height: shape(4, "left rising falling right")?,
                left: p[0],
                rising: p[1],
                falling: p[2],
                right: p[3],
            },
            "Ramp" => Term::Ramp { height: shape(2, "start end")?, start: p[0], end: p[1] },
            "SShape" => Term::SShape { height: shape(2, "start end")?, start: p[0], end: p[1] },
            "ZShape" => Term::ZShape { height: shape(2, "start end")?, start: p[0], end: p[1] },
            "PiShape" => Term::PiShape {
                height: shape(4, "bottomLeft topLeft topRight bottomRight")?,
                bottom_left: p[0],
                top_left: p[1],
                top_right: p[2],
                bottom_right: p[3],
            },
            "Cosine" => Term::Cosine { height: shape(2, "center width")?, center: p[0], width: p[1] },
            "Spike" => Term::Spike { height: shape(2, "center width")?, center: p[0], width: p[1] },
            "Concave" => Term::Concave { height: shape(2, "inflection end")?, inflection: p[0], end: p[1] },
            "Arc" => Term::Arc { height: shape(2, "start end")?, start: p[0], end: p[1] },
            "SemiEllipse" => Term::SemiEllipse { height: shape(2, "start end")?, start: p[0], end: p[1] },
            "Discrete" => {
                if p.len() < 2 {
                    return Err(format!("Discrete takes pairs x y (at least one), got {} values", p.len()));
                }
                let (pairs, height) = if p.len() % 2 == 1 { (&p[..p.len() - 1], p[p.len() - 1]) } else { (p, 1.0) };
                let xy: Vec<(f64, f64)> = pairs.chunks(2).map(|c| (c[0], c[1])).collect();
                if xy.windows(2).any(|w| w[1].0 < w[0].0) {
                    return Err("Discrete points must be sorted by x".into());
                }
                Term::Discrete { xy, height }
            }
            "Constant" => {
                if p.len() != 1 {
                    return Err(format!("Constant takes 1 parameter (value), got {}", p.len()));
                }
                Term::Constant { value: p[0] }
            }
            "Linear" => Term::Linear { coefficients: p.to_vec() },
            "Binary" => Term::Binary { height: shape(2, "start direction")?, start: p[0], direction: p[1] },
            "Function" => return Err("Function takes a formula, not numbers".into()),
            _ => return Err(format!("unknown term `{class}`")),
        })
    }

    /// The parameters in FLL order (inverse of [`Self::from_parameters`]);
    /// the height is listed only when it is not 1.
    pub fn parameters(&self) -> Vec<f64> {
        let with_h = |mut v: Vec<f64>, h: f64| {
            if h != 1.0 {
                v.push(h);
            }
            v
        };
        match self {
            Term::Triangle { a, b, c, height } => with_h(vec![*a, *b, *c], *height),
            Term::Trapezoid { a, b, c, d, height } => with_h(vec![*a, *b, *c, *d], *height),
            Term::Rectangle { start, end, height } => with_h(vec![*start, *end], *height),
            Term::Gaussian { mean, sd, height } => with_h(vec![*mean, *sd], *height),
            Term::GaussianProduct { mean_a, sd_a, mean_b, sd_b, height } => with_h(vec![*mean_a, *sd_a, *mean_b, *sd_b], *height),
            Term::Bell { center, width, slope, height } => with_h(vec![*center, *width, *slope], *height),
            Term::Sigmoid { inflection, slope, height } => with_h(vec![*inflection, *slope], *height),
            Term::SigmoidDifference { left, rising, falling, right, height }
            | Term::SigmoidProduct { left, rising, falling, right, height } => with_h(vec![*left, *rising, *falling, *right], *height),
            Term::Ramp { start, end, height } | Term::SShape { start, end, height } | Term::ZShape { start, end, height } => {
                with_h(vec![*start, *end], *height)
            }
            Term::PiShape { bottom_left, top_left, top_right, bottom_right, height } => {
                with_h(vec![*bottom_left, *top_left, *top_right, *bottom_right], *height)
            }
            Term::Cosine { center, width, height } | Term::Spike { center, width, height } => with_h(vec![*center, *width], *height),
            Term::Concave { inflection, end, height } => with_h(vec![*inflection, *end], *height),
            Term::Arc { start, end, height } | Term::SemiEllipse { start, end, height } => with_h(vec![*start, *end], *height),
            Term::Discrete { xy, height } => with_h(xy.iter().flat_map(|(x, y)| [*x, *y]).collect(), *height),
            Term::Constant { value } => vec![*value],
            Term::Linear { coefficients } => coefficients.clone(),
            Term::Binary { start, direction, height } => with_h(vec![*start, *direction], *height),
            Term::Function(_) => Vec::new(),
        }
    }

    /// Membership degree of `x`. `inputs` are the engine's input values, used
    /// only by [`Term::Linear`] and [`Term::Function`]. NaN in gives NaN out.
    pub fn membership(&self, x: f64, inputs: &[f64]) -> f64 {
        self.membership_in(x, inputs, &[])
    }

    /// [`Self::membership`] with the engine's output values too, which a
    /// [`Term::Function`] may read.
    pub fn membership_in(&self, x: f64, inputs: &[f64], outputs: &[f64]) -> f64 {
        if x.is_nan() && !matches!(self, Term::Constant { .. } | Term::Linear { .. } | Term::Function(_)) {
            return f64::NAN;
        }
        match *self {
            Term::Triangle { a, b, c, height } => {
                height
                    * if is_lt(x, a) || is_gt(x, c) {
                        0.0
                    } else if is_eq(x, b) {
                        1.0
                    } else if is_lt(x, b) {
                        if a == f64::NEG_INFINITY {
                            1.0
                        } else {
                            (x - a) / (b - a)
                        }
                    } else if c == f64::INFINITY {
                        1.0
                    } else {
                        (c - x) / (c - b)
                    }
            }
            Term::Trapezoid { a, b, c, d, height } => {
                height
                    * if is_lt(x, a) || is_gt(x, d) {
                        0.0
                    } else if is_lt(x, b) {
                        if a == f64::NEG_INFINITY {
                            1.0
                        } else {
                            1.0f64.min((x - a) / (b - a))
                        }
                    } else if is_le(x, c) {
                        1.0
                    } else if is_lt(x, d) {
                        if d == f64::INFINITY {
                            1.0
                        } else {
                            (d - x) / (d - c)
                        }
                    } else if d == f64::INFINITY {
                        1.0
                    } else {
                        0.0
                    }
            }
            Term::Rectangle { start, end, height } => height * if is_ge(x, start) && is_le(x, end) { 1.0 } else { 0.0 },
            Term::Gaussian { mean, sd, height } => height * ((-(x - mean) * (x - mean)) / (2.0 * sd * sd)).exp(),
            Term::GaussianProduct { mean_a, sd_a, mean_b, sd_b, height } => {
                let a = if x < mean_a { ((-(x - mean_a) * (x - mean_a)) / (2.0 * sd_a * sd_a)).exp() } else { 1.0 };
                let b = if x > mean_b { ((-(x - mean_b) * (x - mean_b)) / (2.0 * sd_b * sd_b)).exp() } else { 1.0 };
                height * a * b
            }
            Term::Bell { center, width, slope, height } => height * (1.0 / (1.0 + ((x - center) / width).abs().powf(2.0 * slope))),
            Term::Sigmoid { inflection, slope, height } => height * 1.0 / (1.0 + (-slope * (x - inflection)).exp()),
            Term::SigmoidDifference { left, rising, falling, right, height } => {
                let a = 1.0 / (1.0 + (-rising * (x - left)).exp());
                let b = 1.0 / (1.0 + (-falling * (x - right)).exp());
                height * (a - b).abs()
            }
            Term::SigmoidProduct { left, rising, falling, right, height } => {
                let a = 1.0 + (-rising * (x - left)).exp();
                let b = 1.0 + (-falling * (x - right)).exp();
                height * 1.0 / (a * b)
            }
            Term::Ramp { start, end, height } => {
                height
                    * if is_eq(start, end) {
                        0.0
                    } else if is_lt(start, end) {
                        if is_le(x, start) {
                            0.0
                        } else if is_ge(x, end) {
                            1.0
                        } else {
                            (x - start) / (end - start)
                        }
                    } else if is_ge(x, start) {
                        0.0
                    } else if is_le(x, end) {
                        1.0
                    } else {
                        (start - x) / (start - end)
                    }
            }
            Term::SShape { start, end, height } => height * s_shape(x, start, end),
            Term::ZShape { start, end, height } => height * z_shape(x, start, end),
            Term::PiShape { bottom_left, top_left, top_right, bottom_right, height } => {
                height * s_shape(x, bottom_left, top_left) * z_shape(x, top_right, bottom_right)
            }
            Term::Cosine { center, width, height } => {
                if is_lt(x, center - 0.5 * width) || is_gt(x, center + 0.5 * width) {
                    height * 0.0
                } else {
                    height * (0.5 * (1.0 + (2.0 / width * std::f64::consts::PI * (x - center)).cos()))
                }
            }
            Term::Spike { center, width, height } => height * (-(10.0 / width * (x - center)).abs()).exp(),
            Term::Concave { inflection, end, height } => {
                height
                    * if is_le(inflection, end) {
                        if is_lt(x, end) {
                            (end - inflection) / (2.0 * end - inflection - x)
                        } else {
                            1.0
                        }
                    } else if is_gt(x, end) {
                        (inflection - end) / (inflection - 2.0 * end + x)
                    } else {
                        1.0
                    }
            }
            Term::Arc { start, end, height } => {
                // pyfuzzylite: r = e − s and the centre c = s + r (the end)
                let r = end - start;
                let c = start + r;
                let (left, right) = (start > end, start < end);
                let y = if (left && c <= x && x <= start) || (right && start <= x && x <= c) {
                    (r * r - (x - c) * (x - c)).sqrt() / r.abs()
                } else if (left && x < end) || (right && x > end) {
                    1.0
                } else {
                    0.0
                };
                height * y
            }
            Term::SemiEllipse { start, end, height } => {
                let (s, e) = (start.min(end), start.max(end));
                let r = (e - s) / 2.0;
                let c = s + r;
                height * if x >= s && x <= e { (r * r - (x - c) * (x - c)).sqrt() / r } else { 0.0 }
            }
            Term::Discrete { ref xy, height } => height * discrete(xy, x),
            Term::Constant { value } => value,
            Term::Linear { ref coefficients } => {
                // fuzzylite: Σ cᵢ·inᵢ over the inputs that have a coefficient,
                // plus the last coefficient when there are more than inputs
                let mut y: f64 = coefficients.iter().zip(inputs).map(|(c, v)| c * v).sum();
                if coefficients.len() > inputs.len() {
                    y += coefficients[coefficients.len() - 1];
                }
                y
            }
            Term::Binary { start, direction, height } => {
                if (direction > start && is_ge(x, start)) || (direction < start && is_le(x, start)) {
                    height
                } else {
                    0.0
                }
            }
            Term::Function(ref f) => f.evaluate(x, inputs, outputs),
        }
    }

    /// The value z this term gives an activation degree w in a Tsukamoto
    /// engine (fuzzylite's `Term::tsukamoto`): the inverse of the monotonic
    /// terms, and the membership of w for every other term.
    pub fn tsukamoto(&self, w: f64, min: f64, max: f64, inputs: &[f64], outputs: &[f64]) -> f64 {
        let mu = |x: f64| self.membership_in(x, inputs, outputs);
        match *self {
            Term::Ramp { start, end, .. } => (end - start) * w + start,
            Term::Sigmoid { inflection, slope, .. } => {
                if is_eq(w, 1.0) {
                    if is_ge(slope, 0.0) {
                        max
                    } else {
                        min
                    }
                } else if is_eq(w, 0.0) {
                    if is_ge(slope, 0.0) {
                        min
                    } else {
                        max
                    }
                } else {
                    inflection + (1.0 / w - 1.0).ln() / -slope
                }
            }
            Term::SShape { start, end, .. } | Term::ZShape { start, end, .. } => {
                let d2 = (end - start) * (end - start);
                let (a, b) = if matches!(self, Term::SShape { .. }) {
                    (start + (0.5 * w * d2).sqrt(), end + (-0.5 * (w - 1.0) * d2).sqrt())
                } else {
                    (start + (-0.5 * (w - 1.0) * d2).sqrt(), end + (0.5 * w * d2).sqrt())
                };
                if (w - mu(a)).abs() < (w - mu(b)).abs() {
                    a
                } else {
                    b
                }
            }
            Term::Concave { inflection, end, .. } => (inflection - end) / mu(w) + 2.0 * end - inflection,
            Term::Arc { start, end, height } => {
                // pyfuzzylite: x = c ∓ √(r² − (w·r/h)²), toward the start
                let r = end - start;
                let sign = if start < end { -1.0 } else { 1.0 };
                (start + r) + sign * (r * r - (w * r / height) * (w * r / height)).sqrt()
            }
            _ => mu(w),
        }
    }
}

fn discrete(xy: &[(f64, f64)], x: f64) -> f64 {
    match xy {
        [] => f64::NAN,
        [only] => only.1,
        _ => {
            let (first, last) = (xy[0], xy[xy.len() - 1]);
            if is_le(x, first.0) {
                return first.1;
            }
            if is_ge(x, last.0) {
                return last.1;
            }
            let upper = xy.partition_point(|p| p.0 <= x).min(xy.len() - 1);
            let (lo, hi) = (xy[upper - 1], xy[upper]);
            (hi.1 - lo.1) / (hi.0 - lo.0) * (x - lo.0) + lo.1
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(class: &str, p: &[f64]) -> Term {
        Term::from_parameters(class, p).unwrap()
    }
    fn mu(term: &Term, x: f64) -> f64 {
        term.membership(x, &[])
    }
    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn triangle_vertices_shoulders_and_degenerate_widths() {
        let tri = t("Triangle", &[0.0, 1.0, 3.0]);
        assert_eq!(mu(&tri, 1.0), 1.0);
        assert!(close(mu(&tri, 0.5), 0.5));
        assert!(close(mu(&tri, 2.0), 0.5));
        assert_eq!(mu(&tri, 0.0), 0.0);
        assert_eq!(mu(&tri, 3.0), 0.0);
        assert_eq!(mu(&tri, -1.0), 0.0);
        // a == b: a left shoulder at the vertex (MATLAB trimf gives 1 at x == a == b too)
        let left = t("Triangle", &[1.0, 1.0, 2.0]);
        assert_eq!(mu(&left, 1.0), 1.0);
        assert!(close(mu(&left, 1.5), 0.5));
        let inf = t("Triangle", &[f64::NEG_INFINITY, 0.0, 1.0]);
        assert_eq!(mu(&inf, -1e9), 1.0);
        let h = t("Triangle", &[0.0, 1.0, 2.0, 0.5]);
        assert!(close(mu(&h, 1.0), 0.5));
        assert!(mu(&tri, f64::NAN).is_nan());
    }

    #[test]
    fn trapezoid_and_rectangle() {
        let tr = t("Trapezoid", &[0.0, 1.0, 2.0, 4.0]);
        assert!(close(mu(&tr, 0.5), 0.5));
        assert_eq!(mu(&tr, 1.0), 1.0);
        assert_eq!(mu(&tr, 2.0), 1.0);
        assert!(close(mu(&tr, 3.0), 0.5));
        assert_eq!(mu(&tr, 4.0), 0.0);
        let sh = t("Trapezoid", &[0.0, 1.0, 2.0, f64::INFINITY]);
        assert_eq!(mu(&sh, 1e6), 1.0);
        let r = t("Rectangle", &[0.0, 1.0]);
        assert_eq!(mu(&r, 0.0), 1.0);
        assert_eq!(mu(&r, 1.0), 1.0);
        assert_eq!(mu(&r, 1.1), 0.0);
    }

    #[test]
    fn smooth_shapes() {
        let g = t("Gaussian", &[0.0, 2.0]);
        assert!(close(mu(&g, 2.0), (-0.5f64).exp()));
        let gp = t("GaussianProduct", &[0.0, 1.0, 2.0, 1.0]);
        assert_eq!(mu(&gp, 1.0), 1.0);
        assert!(close(mu(&gp, -1.0), (-0.5f64).exp()));
        assert!(close(mu(&gp, 3.0), (-0.5f64).exp()));
        let b = t("Bell", &[0.0, 2.0, 3.0]);
        assert_eq!(mu(&b, 0.0), 1.0);
        assert!(close(mu(&b, 2.0), 0.5), "the half point is at ±width");
        let s = t("Sigmoid", &[1.0, 4.0]);
        assert!(close(mu(&s, 1.0), 0.5));
        assert!(close(mu(&s, 2.0), 1.0 / (1.0 + (-4.0f64).exp())));
        let sd = t("SigmoidDifference", &[-1.0, 10.0, 10.0, 1.0]);
        assert!(close(mu(&sd, 0.0), (1.0 / (1.0 + (-10.0f64).exp()) - 1.0 / (1.0 + 10.0f64.exp())).abs()));
        let sp = t("SigmoidProduct", &[-1.0, 10.0, -10.0, 1.0]);
        let a = 1.0 / (1.0 + (-10.0f64).exp());
        assert!(close(mu(&sp, 0.0), a * a));
        let c = t("Cosine", &[0.0, 2.0]);
        assert_eq!(mu(&c, 0.0), 1.0);
        assert!(close(mu(&c, 0.5), 0.5));
        assert_eq!(mu(&c, 1.5), 0.0);
        let sp = t("Spike", &[0.0, 10.0]);
        assert!(close(mu(&sp, 1.0), (-1.0f64).exp()));
    }

    #[test]
    fn ramps_and_s_curves() {
        let up = t("Ramp", &[0.0, 2.0]);
        assert_eq!(mu(&up, 0.0), 0.0);
        assert!(close(mu(&up, 0.5), 0.25));
        assert_eq!(mu(&up, 2.0), 1.0);
        let down = t("Ramp", &[2.0, 0.0]);
        assert!(close(mu(&down, 0.5), 0.75));
        assert_eq!(mu(&down, 3.0), 0.0);
        assert_eq!(mu(&t("Ramp", &[1.0, 1.0]), 1.0), 0.0, "degenerate ramp is 0 (fuzzylite)");
        let s = t("SShape", &[0.0, 2.0]);
        assert_eq!(mu(&s, 0.0), 0.0);
        assert!(close(mu(&s, 0.5), 2.0 * 0.0625));
        assert!(close(mu(&s, 1.0), 0.5));
        assert!(close(mu(&s, 1.5), 1.0 - 2.0 * 0.0625));
        assert_eq!(mu(&s, 2.0), 1.0);
        let z = t("ZShape", &[0.0, 2.0]);
        for x in [-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0] {
            assert!(close(mu(&z, x), 1.0 - mu(&s, x)), "z = 1 - s at {x}");
        }
        let pi = t("PiShape", &[0.0, 1.0, 2.0, 3.0]);
        assert_eq!(mu(&pi, 1.5), 1.0);
        assert!(close(mu(&pi, 0.5), 0.5));
        assert!(close(mu(&pi, 2.5), 0.5));
        let cv = t("Concave", &[0.5, 1.0]);
        assert!(close(mu(&cv, 0.5), 0.5));
        assert_eq!(mu(&cv, 1.0), 1.0);
        assert!(close(mu(&cv, 0.0), 0.5 / 1.5), "(e − i)/(2e − i − x)");
        let cd = t("Concave", &[1.0, 0.5]);
        assert!(close(mu(&cd, 1.0), 0.5));
        assert_eq!(mu(&cd, 0.5), 1.0);
    }

    #[test]
    fn discrete_constant_linear() {
        let d = t("Discrete", &[0.0, 0.0, 1.0, 1.0, 3.0, 0.0]);
        assert!(close(mu(&d, 0.5), 0.5));
        assert!(close(mu(&d, 2.0), 0.5));
        assert_eq!(mu(&d, -5.0), 0.0);
        assert_eq!(mu(&d, 1.0), 1.0);
        let dh = t("Discrete", &[0.0, 0.0, 1.0, 1.0, 0.5]);
        assert!(close(mu(&dh, 1.0), 0.5), "an odd count ends with the height");
        assert_eq!(t("Constant", &[4.2]).membership(f64::NAN, &[]), 4.2);
        let lin = t("Linear", &[2.0, -1.0, 0.5]);
        assert!(close(lin.membership(0.0, &[3.0, 4.0]), 2.0 * 3.0 - 4.0 + 0.5));
        assert!(close(t("Linear", &[2.0, -1.0]).membership(0.0, &[3.0, 4.0]), 2.0));
    }

    #[test]
    fn wrong_parameter_counts_name_the_expected_ones() {
        let e = Term::from_parameters("Triangle", &[0.0, 1.0]).unwrap_err();
        assert!(e.contains("a b c"), "{e}");
        assert!(Term::from_parameters("Blob", &[]).unwrap_err().contains("unknown term"));
        assert!(Term::from_parameters("Discrete", &[1.0, 0.0, 0.0, 1.0]).is_err(), "unsorted");
    }

    #[test]
    fn arc_and_semi_ellipse_as_pyfuzzylite_defines_them() {
        // a rising quarter circle about its end: 0 at start, 1 from end on
        let up = t("Arc", &[2.0, 6.0]);
        assert_eq!((mu(&up, 1.0), mu(&up, 2.0), mu(&up, 6.0), mu(&up, 9.0)), (0.0, 0.0, 1.0, 1.0));
        assert!(close(mu(&up, 4.0), (16.0f64 - 4.0).sqrt() / 4.0));
        // falling, with a height: 0.8 up to its end, 0 past its start
        let down = t("Arc", &[8.0, 4.0, 0.8]);
        assert_eq!((mu(&down, 3.0), mu(&down, 4.0), mu(&down, 8.0), mu(&down, 8.5)), (0.8, 0.8, 0.0, 0.0));
        // Tsukamoto: the inverse lands on the arc, toward its start
        let z = up.tsukamoto(0.6, 0.0, 10.0, &[], &[]);
        assert!(z > 2.0 && z < 6.0 && close(mu(&up, z), 0.6), "{z}");
        // a half ellipse, written either way round; 0/0 at a zero width, as pyfuzzylite gives
        let e = t("SemiEllipse", &[7.0, 3.0]);
        assert_eq!((mu(&e, 5.0), mu(&e, 3.0), mu(&e, 7.5)), (1.0, 0.0, 0.0));
        assert!(close(mu(&e, 4.0), 3f64.sqrt() / 2.0));
        assert!(mu(&t("SemiEllipse", &[1.0, 1.0]), 1.0).is_nan());
        assert!(mu(&up, f64::NAN).is_nan());
    }

    #[test]
    fn parameters_round_trip() {
        for (c, p) in [("Triangle", vec![0.0, 1.0, 2.0]), ("Bell", vec![0.0, 1.0, 2.0, 0.5]), ("Discrete", vec![0.0, 1.0, 2.0, 0.0]), ("Arc", vec![1.0, 0.0, 0.5]), ("SemiEllipse", vec![2.0, 4.0])] {
            let term = t(c, &p);
            assert_eq!(term.parameters(), p);
            assert_eq!(term.class_name(), c);
        }
    }
}
