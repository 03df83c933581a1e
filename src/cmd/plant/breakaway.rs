//! `calibrate plant --breakaway`: the cart's static friction from
//! recordings of `live --excite ramp`, or the rig's kept without them.

use std::path::PathBuf;

use anyhow::{bail, Result};
use pendulum_calib::breakaway::{fit_stiction, Drive, StictionFit, BREAKAWAY_M};
use pendulum_calib::plant::{CartFit, Recording};
use pendulum_control::plant::Params;
use pendulum_vision::rig::Rig;

use crate::io::PlantModel;

/// The rig's stiction (`given`), kept for `params` (the plant identified
/// without ramps) unless it is under the sliding friction found: the
/// servo's counts cannot tell it.
pub(super) fn kept(given: &PlantModel, params: &Params) -> f64 {
    let stated = given.params.cart_stiction_n;
    if stated > 0.0 && stated < params.cart_coulomb_n {
        tracing::warn!("the rig's stiction, {stated} N, is under the {:.2} N of dry friction found: left out", params.cart_coulomb_n);
        return 0.0;
    }
    stated
}

/// The ramps of `--breakaway`'s recordings (none without them).
pub(super) fn read(paths: &[PathBuf], rig: &Rig, given: &PlantModel) -> Result<Vec<Recording>> {
    let mut recs = Vec::new();
    for path in paths {
        let (rec, frames, _) = super::read::read(path, rig, &given.motor)?;
        if rec.force.is_empty() {
            bail!("{}: --breakaway: no forces recorded (record it with `pendulum live --excite ramp --mcap …`, the rod hanging)", path.display());
        }
        println!("{}: ramps (--breakaway), the rig tracks {} of its {frames} frames, {} cart positions, {} commands", path.display(), rec.theta.len(), rec.x.len(), rec.force.len());
        recs.push(rec);
    }
    Ok(recs)
}

/// The static friction of `params`' cart (the plant identified) from the
/// ramps, under the cart's fitted gain and delay.
pub(super) fn fit(recs: &[Recording], params: &Params, cart: &CartFit) -> Result<StictionFit> {
    if params.cart_coulomb_n == 0.0 {
        bail!("--breakaway finds the static friction above the sliding one, and the plant has none: give --dry-friction too (or a rig that states `coulomb`)");
    }
    let drive = Drive { gain: cart.gain, delay_s: cart.delay_s };
    fit_stiction(&recs.iter().collect::<Vec<_>>(), params, &drive).map_err(|e| anyhow::anyhow!("--breakaway: {e}"))
}

/// Says what the ramps gave, and warns where the rig (`given`) stated
/// another stiction.
pub(super) fn print(fit: &StictionFit, params: &Params, given: &PlantModel) {
    let side = |sign: f64, name: &str| fit.direction(sign).map_or(String::new(), |(m, e, n)| format!(", {name} {m:.3} ± {e:.3} N ({n})"));
    let moved: Vec<f64> = fit.breakaways.iter().map(|b| b.force_n.abs()).collect();
    let (lo, hi) = (moved.iter().copied().fold(f64::INFINITY, f64::min), moved.iter().copied().fold(0.0, f64::max));
    println!(
        "static  stiction = {:.3} ± {:.3} N from {} break-aways{}{} (each had moved {:.0} mm under {lo:.2}–{hi:.2} N; {} ramps never moved, {} left out: not from rest or cut off by the end): the plant starts at {:.2} N and slides against {:.3} N",
        fit.stiction_n,
        fit.stiction_std_n,
        fit.breakaways.len(),
        side(1.0, "+X"),
        side(-1.0, "−X"),
        BREAKAWAY_M * 1e3,
        fit.unbroken,
        fit.unusable,
        Params { cart_stiction_n: fit.stiction_n, ..*params }.breakaway_n(),
        params.cart_coulomb_n
    );
    let stated = given.params.cart_stiction_n;
    if stated > 0.0 && (stated - fit.stiction_n).abs() > (0.1f64).max(3.0 * fit.stiction_std_n) {
        tracing::warn!("the rig stated a stiction of {stated} N: the ramps' {:.3} N is written", fit.stiction_n);
    }
}
