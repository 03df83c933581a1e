//! # pendulum-limits
//!
//! The one error every crate's `validate()` gives for a value outside its
//! range, [`OutOfRange`], so that a caller can tell which field of which
//! config was wrong whatever crate checked it, and the command line can
//! name the flag the user typed instead ([`OutOfRange::field`] is the
//! config's field name; the binary maps it to its flag).
#![deny(missing_docs)]

use std::borrow::Cow;

/// A value outside its allowed range: `{what}: `{field}` = {value} is
/// outside {allowed}`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what}: `{field}` = {value} is outside {allowed}")]
pub struct OutOfRange {
    /// Which config or file (`TrackerConfig`, `observer`, a file's name).
    pub what: Cow<'static, str>,
    /// The field, as the config names it.
    pub field: &'static str,
    /// The value given.
    pub value: f64,
    /// The allowed range, as text (`[1, 8]`, `(0, 1000] Hz`).
    pub allowed: &'static str,
}

impl OutOfRange {
    /// `field` of `what` is `value`, outside `allowed`.
    pub fn new(what: impl Into<Cow<'static, str>>, field: &'static str, value: f64, allowed: &'static str) -> Self {
        Self { what: what.into(), field, value, allowed }
    }

    /// The same error told with the flag the user typed for the field (a
    /// command line's `--gain-walk` for `gain_walk_per_s`), when `flags`
    /// maps it: (field, flag, the flag's value per the field's). In the
    /// field's own units: `--gain-walk = NaN is outside [0, ∞)`; in others,
    /// both: `--sim-exposure-ms = 50 gives `exposure_s` = 0.05, outside [0, 0.02] s`.
    pub fn as_flag(&self, flags: &[(&str, &str, f64)]) -> Option<String> {
        let &(_, flag, scale) = flags.iter().find(|(field, _, _)| *field == self.field)?;
        Some(match scale {
            1.0 => format!("{flag} = {} is outside {}", short(self.value), self.allowed),
            _ => format!("{flag} = {} gives `{}` = {}, outside {}", short(self.value * scale), self.field, short(self.value), self.allowed),
        })
    }
}

/// `v` to six significant figures, without trailing zeros (a degree turned
/// into radians is 3.49066, not 3.490658503988659).
fn short(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (5 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    match s.contains('.') {
        true => s.trim_end_matches('0').trim_end_matches('.').to_string(),
        false => s,
    }
}

/// `Ok` when `ok`, else the [`OutOfRange`] of `field` of `what`.
pub fn check(what: &'static str, field: &'static str, value: f64, allowed: &'static str, ok: bool) -> Result<(), OutOfRange> {
    if ok {
        Ok(())
    } else {
        Err(OutOfRange::new(what, field, value, allowed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_says_the_field_and_the_flag_it_was_given_as() {
        let e = check("observer", "gain_walk_per_s", f64::NAN, "[0, ∞)", false).unwrap_err();
        assert_eq!(e.to_string(), "observer: `gain_walk_per_s` = NaN is outside [0, ∞)");
        assert_eq!(e.as_flag(&[("gate_sigma", "--gate-sigma", 1.0), ("gain_walk_per_s", "--gain-walk", 1.0)]).as_deref(), Some("--gain-walk = NaN is outside [0, ∞)"));
        assert_eq!(e.as_flag(&[("gate_sigma", "--gate-sigma", 1.0)]), None);
        let e = OutOfRange::new("simulated camera", "exposure_s", 0.05, "[0, the frame interval] s");
        assert_eq!(e.as_flag(&[("exposure_s", "--sim-exposure-ms", 1e3)]).as_deref(), Some("--sim-exposure-ms = 50 gives `exposure_s` = 0.05, outside [0, the frame interval] s"));
        assert!(check("observer", "gate_sigma", 5.0, "(0, ∞]", true).is_ok());
        let e = OutOfRange::new("safety limits", "theta_limit_rad", 200f64.to_radians(), "(0, π] rad");
        assert_eq!(e.as_flag(&[("theta_limit_rad", "--theta-limit-deg", 180.0 / std::f64::consts::PI)]).as_deref(), Some("--theta-limit-deg = 200 gives `theta_limit_rad` = 3.49066, outside (0, π] rad"));
        assert_eq!([short(1e-9), short(-0.005), short(1e6), short(f64::NAN), short(-2.5)], ["0.000000001", "-0.005", "1000000", "NaN", "-2.5"]);
    }
}
