//! The cart-to-pivot offset, estimated online.
//!
//! The cart tags give the cart's x through the rig's `dx` of each tag; the
//! rod tags give the pivot's x. Their difference should be zero, and is not
//! when a cart tag sits a fraction of a millimetre from where the rig puts
//! it. This scalar Kalman filter follows that difference as a slowly
//! varying state (a random walk), fed one observation per frame in which
//! both are measured ([`crate::fit::AngleMeasurement::cart_offset_observed`]).
//! The tracker adds it to the cart tags' x, so x stays the pivot's; θ never
//! depends on it when two rod tags are seen. [`CartOffsetFilter::disagrees_with_rig`]
//! is the check against the rig behind `track`'s warning.

use crate::fit::CartOffset;

/// Observations further than this many σ from the estimate are ignored once
/// the estimate has settled (a misdetected tag, not a moved one).
const GATE_SIGMA: f64 = 5.0;
/// Observations before the gate applies: the prior may be far off.
const GATE_AFTER_UPDATES: usize = 10;

/// The offset filter.
#[derive(Debug, Clone)]
pub struct CartOffsetFilter {
    offset_m: f64,
    var_m2: f64,
    q_m2_s: f64,
    t_s: Option<f64>,
    updates: usize,
}

impl CartOffsetFilter {
    /// A filter that starts at the rig's word (offset 0) with standard
    /// deviation `prior_sigma_m`, and lets the offset wander with density
    /// `q_m2_s` (m²/s).
    pub fn new(prior_sigma_m: f64, q_m2_s: f64) -> Self {
        Self { offset_m: 0.0, var_m2: prior_sigma_m * prior_sigma_m, q_m2_s, t_s: None, updates: 0 }
    }

    /// The estimate at `t_s` (its variance grown by the random walk).
    pub fn at(&self, t_s: f64) -> CartOffset {
        let dt = self.t_s.map_or(0.0, |t0| (t_s - t0).max(0.0));
        CartOffset { offset_m: self.offset_m, var_m2: self.var_m2 + self.q_m2_s * dt }
    }

    /// Folds in one observation made at `t_s`; returns whether it was used.
    pub fn update(&mut self, seen: CartOffset, t_s: f64) -> bool {
        if !(seen.offset_m.is_finite() && seen.var_m2.is_finite() && seen.var_m2 > 0.0) {
            return false;
        }
        let prior = self.at(t_s);
        let innovation = seen.offset_m - prior.offset_m;
        let s = prior.var_m2 + seen.var_m2;
        if self.updates >= GATE_AFTER_UPDATES && innovation * innovation > GATE_SIGMA * GATE_SIGMA * s {
            return false;
        }
        let gain = prior.var_m2 / s;
        self.offset_m = prior.offset_m + gain * innovation;
        self.var_m2 = (1.0 - gain) * prior.var_m2;
        self.t_s = Some(self.t_s.map_or(t_s, |t0| t0.max(t_s)));
        self.updates += 1;
        true
    }

    /// Observations folded in so far.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// The estimate, when at least one observation has been folded in.
    pub fn estimate(&self) -> Option<CartOffset> {
        (self.updates > 0).then_some(CartOffset { offset_m: self.offset_m, var_m2: self.var_m2 })
    }

    /// True when the offset is both larger than `tolerance_m` and more than
    /// three standard deviations from zero: the rig's cart-tag `dx` (or the
    /// pivot's position on the cart) is off.
    pub fn disagrees_with_rig(&self, tolerance_m: f64) -> bool {
        self.updates > 0 && self.offset_m.abs() > tolerance_m && self.offset_m.abs() > 3.0 * self.var_m2.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_to_a_constant_offset_and_ignores_a_wild_observation() {
        let mut f = CartOffsetFilter::new(0.005, 1e-10);
        assert!(f.estimate().is_none() && !f.disagrees_with_rig(5e-4));
        // 0.1 mm of noise per frame around a 1 mm offset, at 60 fps
        for k in 0..600 {
            let noise = 1e-4 * (((k * 7919) % 101) as f64 / 50.0 - 1.0);
            assert!(f.update(CartOffset { offset_m: 0.001 + noise, var_m2: 1e-8 }, k as f64 / 60.0));
        }
        let e = f.estimate().unwrap();
        assert!((e.offset_m - 0.001).abs() < 2e-5 && e.var_m2 < 1e-9, "{e:?}");
        assert!(f.disagrees_with_rig(5e-4) && !f.disagrees_with_rig(2e-3));
        assert!(!f.update(CartOffset { offset_m: 0.02, var_m2: 1e-8 }, 10.1));
        assert!(!f.update(CartOffset { offset_m: f64::NAN, var_m2: 1e-8 }, 10.2));
        assert_eq!(f.estimate().unwrap().offset_m, e.offset_m);
        // the variance grows with time since the last observation
        assert!(f.at(1000.0).var_m2 > f.at(10.0).var_m2);
    }
}
