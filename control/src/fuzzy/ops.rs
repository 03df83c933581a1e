//! Comparisons, T-norms, S-norms and hedges with fuzzylite 6 semantics.

/// fuzzylite's default tolerance for comparisons (`fuzzylite::macheps`).
/// Its terms and operators treat numbers closer than this as equal; we do
/// the same so that values at vertices and shoulders agree exactly.
pub const MACHEPS: f64 = 1e-6;

/// `Op::isEq`: equal within [`MACHEPS`] (NaN equals NaN).
#[inline]
pub fn is_eq(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() < MACHEPS || (a.is_nan() && b.is_nan())
}
/// `Op::isLt`: a < b and not [`is_eq`].
#[inline]
pub fn is_lt(a: f64, b: f64) -> bool {
    !is_eq(a, b) && a < b
}
/// `Op::isLE`: a < b or [`is_eq`].
#[inline]
pub fn is_le(a: f64, b: f64) -> bool {
    is_eq(a, b) || a < b
}
/// `Op::isGt`: a > b and not [`is_eq`].
#[inline]
pub fn is_gt(a: f64, b: f64) -> bool {
    !is_eq(a, b) && a > b
}
/// `Op::isGE`: a > b or [`is_eq`].
#[inline]
pub fn is_ge(a: f64, b: f64) -> bool {
    is_eq(a, b) || a > b
}

/// Triangular norms (fuzzy AND, and Mamdani implication).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TNorm {
    /// min(a, b)
    Minimum,
    /// a·b
    AlgebraicProduct,
    /// max(0, a + b − 1)
    BoundedDifference,
    /// min(a, b) if max(a, b) = 1, else 0
    DrasticProduct,
    /// a·b / (2 − (a + b − a·b))
    EinsteinProduct,
    /// a·b / (a + b − a·b), 0 when a + b ≈ 0
    HamacherProduct,
    /// min(a, b) if a + b > 1, else 0
    NilpotentMinimum,
}

/// Triangular co-norms (fuzzy OR, and Mamdani aggregation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SNorm {
    /// max(a, b)
    Maximum,
    /// a + b − a·b
    AlgebraicSum,
    /// min(1, a + b)
    BoundedSum,
    /// max(a, b) if min(a, b) = 0, else 1
    DrasticSum,
    /// (a + b) / (1 + a·b)
    EinsteinSum,
    /// (a + b − 2ab) / (1 − ab), 1 when ab ≈ 1
    HamacherSum,
    /// max(a, b) if a + b < 1, else 1
    NilpotentMaximum,
    /// (a + b) / max(1, a + b) (fuzzylite 6's definition)
    NormalizedSum,
    /// a + b
    UnboundedSum,
}

impl TNorm {
    /// Every T-norm, in the order of the issue and fuzzylite's factory.
    pub const ALL: [TNorm; 7] = [
        TNorm::Minimum,
        TNorm::AlgebraicProduct,
        TNorm::BoundedDifference,
        TNorm::DrasticProduct,
        TNorm::EinsteinProduct,
        TNorm::HamacherProduct,
        TNorm::NilpotentMinimum,
    ];

    /// Applies the norm.
    #[inline]
    pub fn compute(self, a: f64, b: f64) -> f64 {
        match self {
            TNorm::Minimum => a.min(b),
            TNorm::AlgebraicProduct => a * b,
            TNorm::BoundedDifference => 0.0f64.max(a + b - 1.0),
            TNorm::DrasticProduct => {
                if is_eq(a.max(b), 1.0) {
                    a.min(b)
                } else {
                    0.0
                }
            }
            TNorm::EinsteinProduct => (a * b) / (2.0 - (a + b - a * b)),
            TNorm::HamacherProduct => {
                if is_eq(a + b, 0.0) {
                    0.0
                } else {
                    (a * b) / (a + b - a * b)
                }
            }
            TNorm::NilpotentMinimum => {
                if is_gt(a + b, 1.0) {
                    a.min(b)
                } else {
                    0.0
                }
            }
        }
    }

    /// The fuzzylite class name.
    pub fn name(self) -> &'static str {
        match self {
            TNorm::Minimum => "Minimum",
            TNorm::AlgebraicProduct => "AlgebraicProduct",
            TNorm::BoundedDifference => "BoundedDifference",
            TNorm::DrasticProduct => "DrasticProduct",
            TNorm::EinsteinProduct => "EinsteinProduct",
            TNorm::HamacherProduct => "HamacherProduct",
            TNorm::NilpotentMinimum => "NilpotentMinimum",
        }
    }

    /// Looks a T-norm up by its fuzzylite class name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == s)
    }
}

impl SNorm {
    /// Every S-norm.
    pub const ALL: [SNorm; 9] = [
        SNorm::Maximum,
        SNorm::AlgebraicSum,
        SNorm::BoundedSum,
        SNorm::DrasticSum,
        SNorm::EinsteinSum,
        SNorm::HamacherSum,
        SNorm::NilpotentMaximum,
        SNorm::NormalizedSum,
        SNorm::UnboundedSum,
    ];

    /// Applies the norm.
    #[inline]
    pub fn compute(self, a: f64, b: f64) -> f64 {
        match self {
            SNorm::Maximum => a.max(b),
            SNorm::AlgebraicSum => a + b - (a * b),
            SNorm::BoundedSum => 1.0f64.min(a + b),
            SNorm::DrasticSum => {
                if is_eq(a.min(b), 0.0) {
                    a.max(b)
                } else {
                    1.0
                }
            }
            SNorm::EinsteinSum => (a + b) / (1.0 + a * b),
            SNorm::HamacherSum => {
                if is_eq(a * b, 1.0) {
                    1.0
                } else {
                    (a + b - 2.0 * a * b) / (1.0 - a * b)
                }
            }
            SNorm::NilpotentMaximum => {
                if is_lt(a + b, 1.0) {
                    a.max(b)
                } else {
                    1.0
                }
            }
            SNorm::NormalizedSum => (a + b) / 1.0f64.max(a + b),
            SNorm::UnboundedSum => a + b,
        }
    }

    /// The fuzzylite class name.
    pub fn name(self) -> &'static str {
        match self {
            SNorm::Maximum => "Maximum",
            SNorm::AlgebraicSum => "AlgebraicSum",
            SNorm::BoundedSum => "BoundedSum",
            SNorm::DrasticSum => "DrasticSum",
            SNorm::EinsteinSum => "EinsteinSum",
            SNorm::HamacherSum => "HamacherSum",
            SNorm::NilpotentMaximum => "NilpotentMaximum",
            SNorm::NormalizedSum => "NormalizedSum",
            SNorm::UnboundedSum => "UnboundedSum",
        }
    }

    /// Looks an S-norm up by its fuzzylite class name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == s)
    }
}

/// Linguistic hedges that modify a membership degree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hedge {
    /// 1 − x
    Not,
    /// x²
    Very,
    /// √x
    Somewhat,
    /// 2x² if x ≤ 0.5, else 1 − 2(1 − x)²
    Extremely,
    /// √(x/2) if x ≤ 0.5, else 1 − √((1 − x)/2)
    Seldom,
    /// 1 regardless of x: the proposition always holds.
    Any,
}

impl Hedge {
    /// Every hedge.
    pub const ALL: [Hedge; 6] = [Hedge::Not, Hedge::Very, Hedge::Somewhat, Hedge::Extremely, Hedge::Seldom, Hedge::Any];

    /// Applies the hedge.
    #[inline]
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Hedge::Not => 1.0 - x,
            Hedge::Very => x * x,
            Hedge::Somewhat => x.sqrt(),
            Hedge::Extremely => {
                if is_le(x, 0.5) {
                    2.0 * x * x
                } else {
                    1.0 - 2.0 * (1.0 - x) * (1.0 - x)
                }
            }
            Hedge::Seldom => {
                if is_le(x, 0.5) {
                    (0.5 * x).sqrt()
                } else {
                    1.0 - (0.5 * (1.0 - x)).sqrt()
                }
            }
            Hedge::Any => 1.0,
        }
    }

    /// The rule keyword.
    pub fn keyword(self) -> &'static str {
        match self {
            Hedge::Not => "not",
            Hedge::Very => "very",
            Hedge::Somewhat => "somewhat",
            Hedge::Extremely => "extremely",
            Hedge::Seldom => "seldom",
            Hedge::Any => "any",
        }
    }

    /// Looks a hedge up by keyword.
    pub fn from_keyword(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|h| h.keyword() == s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed values at (a, b) = (0.3, 0.6) and the edge cases of each
    /// definition; tolerance 1e-12 is float rounding only.
    #[test]
    fn tnorms_match_their_definitions() {
        let (a, b) = (0.3, 0.6);
        let want = [0.3, 0.18, 0.0, 0.0, 0.18 / (2.0 - 0.72), 0.18 / 0.72, 0.0];
        for (t, w) in TNorm::ALL.iter().zip(want) {
            assert!((t.compute(a, b) - w).abs() < 1e-12, "{t:?}");
        }
        assert!((TNorm::BoundedDifference.compute(0.7, 0.6) - 0.3).abs() < 1e-12);
        assert_eq!(TNorm::DrasticProduct.compute(1.0, 0.4), 0.4);
        assert_eq!(TNorm::HamacherProduct.compute(0.0, 0.0), 0.0);
        assert_eq!(TNorm::NilpotentMinimum.compute(0.7, 0.6), 0.6);
        assert_eq!(TNorm::NilpotentMinimum.compute(0.5, 0.5), 0.0, "a + b = 1 is not > 1");
        for t in TNorm::ALL {
            for x in [0.0, 0.25, 1.0] {
                assert!((t.compute(x, 1.0) - x).abs() < 1e-12, "{t:?}: 1 is the identity");
                assert!(t.compute(x, 0.0).abs() < 1e-12, "{t:?}: 0 absorbs");
            }
        }
    }

    #[test]
    fn snorms_match_their_definitions() {
        let (a, b) = (0.3, 0.6);
        let want = [0.6, 0.72, 0.9, 1.0, 0.9 / 1.18, (0.9 - 0.36) / 0.82, 0.6, 0.9, 0.9];
        for (s, w) in SNorm::ALL.iter().zip(want) {
            assert!((s.compute(a, b) - w).abs() < 1e-12, "{s:?}: {}", s.compute(a, b));
        }
        assert_eq!(SNorm::NilpotentMaximum.compute(0.3, 0.8), 1.0);
        assert_eq!(SNorm::DrasticSum.compute(0.0, 0.4), 0.4);
        assert_eq!(SNorm::HamacherSum.compute(1.0, 1.0), 1.0);
        assert!((SNorm::NormalizedSum.compute(0.8, 0.7) - 1.0).abs() < 1e-12);
        assert!((SNorm::NormalizedSum.compute(1.5, 0.5) - 1.0).abs() < 1e-12);
        assert!((SNorm::NormalizedSum.compute(0.2, 0.3) - 0.5).abs() < 1e-12);
        assert!((SNorm::UnboundedSum.compute(0.8, 0.7) - 1.5).abs() < 1e-12);
        for s in SNorm::ALL {
            for x in [0.0, 0.25, 1.0] {
                assert!((s.compute(x, 0.0) - x).abs() < 1e-12, "{s:?}: 0 is the identity");
            }
        }
    }

    #[test]
    fn hedges_match_their_definitions() {
        let x = 0.36;
        assert!((Hedge::Not.apply(x) - 0.64).abs() < 1e-12);
        assert!((Hedge::Very.apply(x) - 0.1296).abs() < 1e-12);
        assert!((Hedge::Somewhat.apply(x) - 0.6).abs() < 1e-12);
        assert!((Hedge::Extremely.apply(x) - 2.0 * 0.1296).abs() < 1e-12);
        assert!((Hedge::Extremely.apply(0.8) - (1.0 - 2.0 * 0.04)).abs() < 1e-12);
        assert!((Hedge::Seldom.apply(0.18) - 0.3).abs() < 1e-12);
        assert!((Hedge::Seldom.apply(0.82) - (1.0 - 0.3)).abs() < 1e-12);
        assert_eq!(Hedge::Any.apply(0.0), 1.0);
        // the 0.5 boundary belongs to the first branch, and both branches meet there
        assert!((Hedge::Extremely.apply(0.5) - 0.5).abs() < 1e-12);
        assert!((Hedge::Seldom.apply(0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn comparisons_use_fuzzylite_tolerance() {
        assert!(is_eq(1.0, 1.0 + 5e-7));
        assert!(!is_lt(1.0, 1.0 + 5e-7));
        assert!(is_le(1.0 + 5e-7, 1.0));
        assert!(is_gt(1.0 + 2e-6, 1.0));
    }
}
