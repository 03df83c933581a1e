//! Defuzzifiers, with fuzzylite 6's sampling: the aggregated output is
//! sampled at `x_i = min + (i + ½)·dx`, `dx = (max − min)/resolution`.

use super::ops::{is_eq, is_ge, is_gt, is_le, is_lt};

/// fuzzylite's default resolution of integral defuzzifiers.
pub const DEFAULT_RESOLUTION: usize = 100;
/// Largest integral-defuzzifier resolution an engine may ask for: each
/// output keeps a sampled grid per term, and a million samples (8 MB a term)
/// is already 10,000× fuzzylite's default of 100.
pub const MAX_RESOLUTION: usize = 1_000_000;

/// How a weighted defuzzifier turns an activated term into a value z
/// (fuzzylite's `WeightedDefuzzifier::Type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weighting {
    /// z = the term's membership at the activation degree w (Constant,
    /// Linear, Function; any other term is evaluated at w too).
    TakagiSugeno,
    /// z = [`Term::tsukamoto`](super::term::Term::tsukamoto): the monotonic
    /// terms inverted at w, every other term's membership at w.
    Tsukamoto,
    /// fuzzylite 6's default. It means to infer the type from the terms,
    /// but fuzzylite 6.0 always takes the Tsukamoto path (its inference
    /// inspects the activated wrapper, never the term), which is
    /// TakagiSugeno for Constant, Linear and Function terms; we do the same.
    Automatic,
}

impl Weighting {
    /// The FLL name.
    pub fn name(self) -> &'static str {
        match self {
            Weighting::TakagiSugeno => "TakagiSugeno",
            Weighting::Tsukamoto => "Tsukamoto",
            Weighting::Automatic => "Automatic",
        }
    }
}

/// How an output's fuzzy set becomes a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Defuzzifier {
    /// Centre of gravity.
    Centroid(usize),
    /// The x that splits the area in two halves.
    Bisector(usize),
    /// Smallest x of the maximum membership.
    SmallestOfMaximum(usize),
    /// Largest x of the maximum membership.
    LargestOfMaximum(usize),
    /// Mean of the first plateau of maximum membership.
    MeanOfMaximum(usize),
    /// Σ wᵢ zᵢ / Σ wᵢ over fired rules (Takagi–Sugeno or Tsukamoto).
    WeightedAverage(Weighting),
    /// Σ wᵢ zᵢ over fired rules (Takagi–Sugeno or Tsukamoto).
    WeightedSum(Weighting),
}

impl Defuzzifier {
    /// The fuzzylite class name.
    pub fn name(&self) -> &'static str {
        match self {
            Defuzzifier::Centroid(_) => "Centroid",
            Defuzzifier::Bisector(_) => "Bisector",
            Defuzzifier::SmallestOfMaximum(_) => "SmallestOfMaximum",
            Defuzzifier::LargestOfMaximum(_) => "LargestOfMaximum",
            Defuzzifier::MeanOfMaximum(_) => "MeanOfMaximum",
            Defuzzifier::WeightedAverage(_) => "WeightedAverage",
            Defuzzifier::WeightedSum(_) => "WeightedSum",
        }
    }

    /// Samples for an integral defuzzifier, None for a weighted one.
    pub fn resolution(&self) -> Option<usize> {
        match *self {
            Defuzzifier::Centroid(r)
            | Defuzzifier::Bisector(r)
            | Defuzzifier::SmallestOfMaximum(r)
            | Defuzzifier::LargestOfMaximum(r)
            | Defuzzifier::MeanOfMaximum(r) => Some(r),
            _ => None,
        }
    }

    /// The weighting of a weighted defuzzifier, None for an integral one.
    pub fn weighting(&self) -> Option<Weighting> {
        match *self {
            Defuzzifier::WeightedAverage(w) | Defuzzifier::WeightedSum(w) => Some(w),
            _ => None,
        }
    }

    /// Parses `Centroid 200`, `WeightedAverage`, `WeightedAverage TakagiSugeno`.
    pub fn parse(name: &str, arg: Option<&str>) -> Result<Self, String> {
        let res = || -> Result<usize, String> {
            match arg {
                None => Ok(DEFAULT_RESOLUTION),
                Some(a) => a
                    .parse::<usize>()
                    .ok()
                    .filter(|&r| r > 0 && r <= MAX_RESOLUTION)
                    .ok_or_else(|| format!("{name} resolution must be an integer in [1, {MAX_RESOLUTION}], got `{a}`")),
            }
        };
        Ok(match name {
            "Centroid" => Defuzzifier::Centroid(res()?),
            "Bisector" => Defuzzifier::Bisector(res()?),
            "SmallestOfMaximum" => Defuzzifier::SmallestOfMaximum(res()?),
            "LargestOfMaximum" => Defuzzifier::LargestOfMaximum(res()?),
            "MeanOfMaximum" => Defuzzifier::MeanOfMaximum(res()?),
            "WeightedAverage" | "WeightedSum" => {
                let w = match arg {
                    None | Some("Automatic") => Weighting::Automatic,
                    Some("TakagiSugeno") => Weighting::TakagiSugeno,
                    Some("Tsukamoto") => Weighting::Tsukamoto,
                    Some(t) => return Err(format!("{name} {t}: expected Automatic, TakagiSugeno or Tsukamoto")),
                };
                if name == "WeightedAverage" {
                    Defuzzifier::WeightedAverage(w)
                } else {
                    Defuzzifier::WeightedSum(w)
                }
            }
            _ => return Err(format!("unknown defuzzifier `{name}`")),
        })
    }
}

/// The sample points of an integral defuzzifier over [min, max].
pub fn sample_x(min: f64, max: f64, resolution: usize) -> impl Iterator<Item = f64> {
    let dx = (max - min) / resolution as f64;
    (0..resolution).map(move |i| min + (i as f64 + 0.5) * dx)
}

/// Integral defuzzification of samples `y` (taken at [`sample_x`]).
pub fn integral(kind: Defuzzifier, y: &[f64], min: f64, max: f64) -> f64 {
    if !(min + max).is_finite() {
        return f64::NAN;
    }
    let n = y.len();
    let dx = (max - min) / n as f64;
    let x = |i: usize| min + (i as f64 + 0.5) * dx;
    match kind {
        Defuzzifier::Centroid(_) => {
            let (mut area, mut xc) = (0.0, 0.0);
            for (i, &yi) in y.iter().enumerate() {
                xc += yi * x(i);
                area += yi;
            }
            xc / area
        }
        Defuzzifier::Bisector(_) => {
            let (mut left, mut right) = (0usize, 0usize);
            let (mut left_area, mut right_area) = (0.0, 0.0);
            let (mut x_left, mut x_right) = (min, max);
            for _ in 0..n {
                if is_le(left_area, right_area) {
                    x_left = min + (left as f64 + 0.5) * dx;
                    left_area += y[left];
                    left += 1;
                } else {
                    x_right = max - (right as f64 + 0.5) * dx;
                    right_area += y[n - 1 - right];
                    right += 1;
                }
            }
            (left_area * x_right + right_area * x_left) / (left_area + right_area)
        }
        Defuzzifier::SmallestOfMaximum(_) => {
            let (mut ymax, mut xs) = (-1.0, min);
            for (i, &yi) in y.iter().enumerate() {
                if is_gt(yi, ymax) {
                    ymax = yi;
                    xs = x(i);
                }
            }
            xs
        }
        Defuzzifier::LargestOfMaximum(_) => {
            let (mut ymax, mut xl) = (-1.0, max);
            for (i, &yi) in y.iter().enumerate() {
                if is_ge(yi, ymax) {
                    ymax = yi;
                    xl = x(i);
                }
            }
            xl
        }
        Defuzzifier::MeanOfMaximum(_) => {
            let (mut ymax, mut xs, mut xl, mut same) = (-1.0, min, max, false);
            for (i, &yi) in y.iter().enumerate() {
                if is_gt(yi, ymax) {
                    ymax = yi;
                    xs = x(i);
                    xl = x(i);
                    same = true;
                } else if is_eq(yi, ymax) && same {
                    xl = x(i);
                } else if is_lt(yi, ymax) {
                    same = false;
                }
            }
            (xl + xs) / 2.0
        }
        Defuzzifier::WeightedAverage(_) | Defuzzifier::WeightedSum(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(f: impl Fn(f64) -> f64, min: f64, max: f64, n: usize) -> Vec<f64> {
        sample_x(min, max, n).map(f).collect()
    }

    #[test]
    fn centroid_of_a_symmetric_triangle_is_its_apex() {
        let y = samples(|x| (1.0 - (x - 0.3).abs() / 0.2).max(0.0), 0.0, 1.0, 1000);
        assert!((integral(Defuzzifier::Centroid(1000), &y, 0.0, 1.0) - 0.3).abs() < 1e-9);
    }

    #[test]
    fn centroid_by_hand_on_four_samples() {
        // x = 0.125, 0.375, 0.625, 0.875 with y = 0, 1, 1, 0.5
        let y = [0.0, 1.0, 1.0, 0.5];
        let want = (0.375 + 0.625 + 0.4375) / 2.5;
        assert!((integral(Defuzzifier::Centroid(4), &y, 0.0, 1.0) - want).abs() < 1e-12);
    }

    #[test]
    fn bisector_by_hand() {
        // uniform y: the two sweeps meet in the middle
        let y = [1.0; 4];
        // left takes 0.125 (area 1), right 0.875 (1), left 0.375 (2), right 0.625 (2)
        // → (2·0.625 + 2·0.375)/4 = 0.5
        assert!((integral(Defuzzifier::Bisector(4), &y, 0.0, 1.0) - 0.5).abs() < 1e-12);
        let y = [1.0, 0.0, 0.0, 0.0];
        // left 0.125 (1); right 0.875 (0); right 0.625 (0) [1 > 0 → right]; right 0.375 (0)
        // → (1·0.375 + 0)/1 = 0.375
        assert!((integral(Defuzzifier::Bisector(4), &y, 0.0, 1.0) - 0.375).abs() < 1e-12);
    }

    #[test]
    fn maxima_by_hand() {
        // plateau at 0.375 and 0.625, a later equal peak at 0.875 after a dip
        let y = [0.2, 1.0, 1.0, 0.5, 1.0];
        let (lo, hi) = (0.0, 1.25);
        assert!((integral(Defuzzifier::SmallestOfMaximum(5), &y, lo, hi) - 0.375).abs() < 1e-12);
        assert!((integral(Defuzzifier::LargestOfMaximum(5), &y, lo, hi) - 1.125).abs() < 1e-12);
        // mean of the first plateau only (fuzzylite): (0.375 + 0.625)/2
        assert!((integral(Defuzzifier::MeanOfMaximum(5), &y, lo, hi) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn empty_set_and_infinite_range() {
        assert!(integral(Defuzzifier::Centroid(4), &[0.0; 4], 0.0, 1.0).is_nan());
        assert!(integral(Defuzzifier::Centroid(4), &[1.0; 4], 0.0, f64::INFINITY).is_nan());
    }

    #[test]
    fn parse_names_and_resolutions() {
        assert_eq!(Defuzzifier::parse("Centroid", Some("200")).unwrap(), Defuzzifier::Centroid(200));
        assert_eq!(Defuzzifier::parse("Bisector", None).unwrap(), Defuzzifier::Bisector(100));
        assert!(Defuzzifier::parse("Centroid", Some("x")).is_err());
        // a resolution no memory holds is refused at load, not aborted at evaluation
        assert!(Defuzzifier::parse("Centroid", Some("100000000000")).unwrap_err().contains("1000000"));
        assert_eq!(Defuzzifier::parse("Centroid", Some("1000000")).unwrap(), Defuzzifier::Centroid(1_000_000));
        assert!(Defuzzifier::parse("Middle", None).is_err());
        assert_eq!(Defuzzifier::parse("WeightedSum", Some("Tsukamoto")).unwrap(), Defuzzifier::WeightedSum(Weighting::Tsukamoto));
        assert_eq!(Defuzzifier::parse("WeightedAverage", None).unwrap(), Defuzzifier::WeightedAverage(Weighting::Automatic));
        assert!(Defuzzifier::parse("WeightedAverage", Some("Inverse")).is_err());
    }
}
