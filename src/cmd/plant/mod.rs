//! `pendulum calibrate plant`: the plant from `live --mcap` recordings of
//! the rod swinging while it hangs and of the cart driven by `--excite`,
//! written to the rig's `[plant]` with the `[gains]` designed for it.

mod breakaway;
mod read;
mod report;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use pendulum_calib::plant::{fit_cart, fit_rod, split, CartFit, Delay, Given, Recording, Windows};
use pendulum_control::plant::Params;

use crate::io::{plant_from_spec, spec_of, write_output, PlantModel};
use read::{read, round_spec};

/// Gravity when the rig's [plant] gives none, m/s².
const GRAVITY: f64 = 9.81;
/// A dry friction off the rig's by more than this (and three standard
/// errors) is warned of, N.
const DRY_FRICTION_WARN_N: f64 = 0.1;
/// What the user measured or asked for beside the recordings.
pub struct Weighed {
    /// `--rod-mass`, kg.
    pub rod_mass: f64,
    /// `--rod-com`, m.
    pub rod_com: Option<f64>,
    /// `--cart-mass`, kg.
    pub cart_mass: Option<f64>,
    /// `--force-delay-ms`.
    pub force_delay_ms: Option<f64>,
    /// `--dry-friction`: fit the cart's dry friction.
    pub dry_friction: bool,
}

pub fn run(recs: &[PathBuf], breakaway: &[PathBuf], rig_path: Option<&Path>, weighed: &Weighed, poles: &[f64], output: &Path) -> Result<()> {
    let Weighed { rod_mass, rod_com, cart_mass, force_delay_ms, dry_friction } = *weighed;
    let mut inputs: Vec<(&str, &Path)> = recs.iter().map(|r| ("REC", r.as_path())).chain(breakaway.iter().map(|r| ("--breakaway", r.as_path()))).collect();
    inputs.extend(rig_path.map(|p| ("--rig", p)));
    crate::io::refuse_overwrite(&inputs, &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    if !(rod_mass.is_finite() && rod_mass > 0.0) {
        bail!("--rod-mass must be a finite number of kg > 0, got {rod_mass}");
    }
    if let Some(l) = rod_com.filter(|l| !(l.is_finite() && *l > 0.0)) {
        bail!("--rod-com must be a finite distance in m > 0, got {l}");
    }
    if let Some(m) = cart_mass.filter(|m| !(m.is_finite() && *m > 0.0)) {
        bail!("--cart-mass must be a finite number of kg > 0, got {m}");
    }
    if let Some(d) = force_delay_ms.filter(|d| !(d.is_finite() && d.abs() <= 500.0)) {
        bail!("--force-delay-ms must be a finite number of ms within ±500, got {d}");
    }
    let mut delay = force_delay_ms.map_or(Delay::Search, |d| Delay::Given(d * 1e-3));
    let poles = super::tune::design_poles(poles)?;
    let first = recs[0].to_string_lossy().to_string();
    let (rig, rig_name) = super::rig_for_input(rig_path, &first)?;
    // what the rig already states about the drive and the world is kept
    let given = match &rig.plant {
        Some(spec) => plant_from_spec(spec, &format!("{rig_name} [plant]"))?,
        None => PlantModel::paper(),
    };
    let gravity = rig.plant.as_ref().map_or(GRAVITY, |p| p.g);
    let mut swings = Vec::new();
    let mut driven = Vec::new();
    for path in recs {
        let (rec, frames, lag) = read(path, &rig, &given.motor)?;
        // counts sampled late say the link delays its telegrams, so the
        // commands act late too: a delay only the cart's mass lets be fitted
        if let (Some(l), Delay::Search) = (lag, delay) {
            delay = Delay::Lagged(l);
        }
        let kind = if rec.force.is_empty() { "swing (no forces)" } else { "driven (forces recorded)" };
        let lag = lag.map_or(String::new(), |l| format!(" (the encoder's, sampled {:.1} ms after their stamps by the camera's cart x: restamped)", l * 1e3));
        // the rig written keeps this one's camera and tags: its tracking is the check
        println!("{}: {kind}, the rig tracks {} of its {frames} frames, {} cart positions{lag}, {} commands", path.display(), rec.theta.len(), rec.x.len(), rec.force.len());
        if rec.force.is_empty() {
            swings.push((path, rec));
        } else {
            driven.push((path, rec));
        }
    }
    if driven.is_empty() {
        bail!("no recording has forces: record the cart driven with `pendulum live --excite AMP@HZ --mcap …` (the rod hanging), and give it with the swing");
    }
    let all: Vec<&Recording> = swings.iter().chain(&driven).map(|(_, r)| r).collect();
    let rod = fit_rod(&all, gravity, &Windows::default()).map_err(|e| anyhow::anyhow!("the rod's swing: {e}"))?;
    let pushed: Vec<&Recording> = driven.iter().map(|(_, r)| r).collect();
    let ml_given = rod_com.map(|l| rod_mass * l);
    let stated = given.params.cart_coulomb_n;
    // a static friction the rig states is known to the fit
    let fixed = Given { ml: ml_given, total_mass: cart_mass.map(|m| m + rod_mass), coulomb: Some(stated), stiction: Some(given.params.cart_stiction_n).filter(|s| *s > 0.0) };
    let known = |stiction: Option<f64>| Given { coulomb: (!dry_friction).then_some(stated), stiction: stiction.or(fixed.stiction), ..fixed };
    let cart = fit_cart(&pushed, &known(None), &Windows::default(), delay);
    // a dry friction the recordings show, not asked to be fitted: it may be
    // what spoiled the fit
    let free = if dry_friction { None } else { fit_cart(&pushed, &Given { coulomb: None, ..fixed }, &Windows::default(), delay).ok() };
    let shown = free.filter(|f| (f.coulomb - stated).abs() > DRY_FRICTION_WARN_N.max(3.0 * f.coulomb_std)).map(|f| {
        format!("the driven cart shows {:.2} ± {:.2} N of dry friction where the rig states {stated} N: give --dry-friction to fit it (every loop then compensates it)", f.coulomb, f.coulomb_std)
    });
    let cart = match (cart, &shown) {
        (Ok(c), _) => c,
        (Err(e), Some(hint)) => bail!("the driven cart: {e}; {hint}"),
        (Err(e), None) => bail!("the driven cart: {e}"),
    };
    if let Some(hint) = shown {
        tracing::warn!("{hint}");
    }
    let identified = |cart: &CartFit| -> Result<Params> {
        let id = split(&rod, cart, rod_mass)?;
        let p = Params::new(id.cart_mass, id.pend_mass, id.cart_friction, id.inertia, id.com_length, gravity);
        Ok(Params { pivot_friction_n_m_s: id.pivot_friction, cart_coulomb_n: id.cart_coulomb, track_half_length_m: given.params.track_half_length_m, ..p })
    };
    let (mut cart, mut params) = (cart, identified(&cart)?);
    params.cart_stiction_n = breakaway::kept(&given, &params);
    let ramps = breakaway::read(breakaway, &rig, &given)?;
    if !ramps.is_empty() {
        // the static friction from the ramps, and the cart fitted again
        // knowing it: twice, for each moves the other
        for _ in 0..2 {
            let fs = breakaway::fit(&ramps, &params, &cart)?.stiction_n;
            cart = fit_cart(&pushed, &known(Some(fs)), &Windows::default(), delay).map_err(|e| anyhow::anyhow!("the driven cart, its static friction known: {e}"))?;
            params = identified(&cart)?;
        }
        let fs = breakaway::fit(&ramps, &params, &cart)?;
        breakaway::print(&fs, &params, &given);
        params.cart_stiction_n = fs.stiction_n;
    }
    params.validate().context("the identified plant")?;
    let (tuning, gains) = super::tune::design(&params, &poles)?;
    // the motors deliver the gain fitted of what the drive's model gives: a
    // torque constant that much stronger or weaker scales the force and the
    // back-EMF's drag alike
    let motor_drive = driven.iter().any(|(_, r)| r.back_emf_n_s_m != 0.0);
    let gain_fitted = cart_mass.is_some() && rod_com.is_some();
    let mut motor = given.motor;
    if motor_drive {
        motor.torque_constant_n_m_a *= cart.gain;
    }
    let model = PlantModel { params, motor, gains: Some(tuning) };
    let mut out = rig.clone();
    out.plant = Some(round_spec(spec_of(&model)));
    out.gains = Some(gains);
    write_output(output, out.to_toml().as_bytes())?;

    let report = report::Report { rod: &rod, cart: &cart, cart_mass, ml_given, gain_fitted, dry_friction, force_delay_ms, params: &params, tuning: &tuning, poles: &poles, motor_drive, given_motor: &given.motor, motor: &motor, output };
    report.print(rig.plant.is_some().then_some(rig_name.as_str()))
}
