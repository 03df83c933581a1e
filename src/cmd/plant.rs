//! `pendulum calibrate plant`: the plant from `live --mcap` recordings of
//! the rod swinging while it hangs and of the cart driven by `--excite`,
//! written to the rig's `[plant]` with the `[gains]` designed for it.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use pendulum_calib::plant::{fit_cart, fit_rod, split, Delay, Recording, Windows};
use pendulum_control::plant::{MotorModel, Params};
use pendulum_recordings::mcap_stream::{McapItem, McapStream};
use pendulum_recordings::messages::{decode, Battery, Command, Encoder, JsonMessage, IMAGE_TOPIC};
use pendulum_vision::rig::Rig;
use pendulum_vision::tracker::{Tracker, TrackerConfig};

use crate::io::{plant_from_spec, spec_of, write_output, PlantModel};

/// Gravity when the rig's [plant] gives none, m/s².
const GRAVITY: f64 = 9.81;
/// The largest lag of an encoder's counts behind their stamps searched, s.
const MAX_ENCODER_LAG_S: f64 = 0.1;
/// The least lag the counts are restamped by, s: below the delay fit's own
/// error (0.5 ms).
const MIN_ENCODER_LAG_S: f64 = 1e-3;

pub fn run(recs: &[PathBuf], rig_path: Option<&Path>, rod_mass: f64, rod_com: Option<f64>, cart_mass: Option<f64>, force_delay_ms: Option<f64>, poles: &[f64], output: &Path) -> Result<()> {
    let mut inputs: Vec<(&str, &Path)> = recs.iter().map(|r| ("REC", r.as_path())).collect();
    inputs.extend(rig_path.map(|p| ("--rig", p)));
    crate::io::refuse_overwrite(&inputs, &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    if !(rod_mass.is_finite() && rod_mass > 0.0) {
        bail!("--rod-mass must be a finite number of kg > 0, got {rod_mass}");
    }
    if let Some(l) = rod_com {
        if !(l.is_finite() && l > 0.0) {
            bail!("--rod-com must be a finite distance in m > 0, got {l}");
        }
    }
    if let Some(m) = cart_mass {
        if !(m.is_finite() && m > 0.0) {
            bail!("--cart-mass must be a finite number of kg > 0, got {m}");
        }
    }
    if let Some(d) = force_delay_ms.filter(|d| !(d.is_finite() && d.abs() <= 500.0)) {
        bail!("--force-delay-ms must be a finite number of ms within ±500, got {d}");
    }
    let delay = force_delay_ms.map_or(Delay::Search, |d| Delay::Given(d * 1e-3));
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
    let cart = fit_cart(&pushed, ml_given, cart_mass.map(|m| m + rod_mass), &Windows::default(), delay).map_err(|e| anyhow::anyhow!("the driven cart: {e}"))?;
    let id = split(&rod, &cart, rod_mass)?;
    let mut params = Params::new(id.cart_mass, id.pend_mass, id.cart_friction, id.inertia, id.com_length, gravity);
    params.pivot_friction_n_m_s = id.pivot_friction;
    params.track_half_length_m = given.params.track_half_length_m;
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

    println!(
        "rod     ml/J = {:.4} ± {:.4} 1/m (equivalent length {:.4} m), pivot damping c/J = {:.4} ± {:.4} 1/s; {} spans of {:.1} s, swing {:.1}° RMS, residual {:.4} rad/s",
        rod.ml_over_j,
        rod.ml_over_j_std,
        1.0 / rod.ml_over_j,
        rod.c_over_j,
        rod.c_over_j_std,
        rod.samples,
        pendulum_calib::plant::SPAN_S,
        rod.swing_rms_rad.to_degrees(),
        rod.residual_rad_s
    );
    println!(
        "cart    M + m = {}, b = {:.4} ± {:.4} N·s/m, ml = {} kg·m; {}; force delay {}; {} spans of {:.1} s, {:.2} m/s² RMS, residual {:.4} N·s",
        match cart_mass {
            Some(_) => format!("{:.4} kg (given: --cart-mass + --rod-mass)", cart.total_mass),
            None => format!("{:.4} ± {:.4} kg", cart.total_mass, cart.total_mass_std),
        },
        cart.friction,
        cart.friction_std,
        match ml_given {
            Some(ml) => format!("{ml:.5} (given: --rod-mass × --rod-com)"),
            None => format!("{:.5} ± {:.5}", cart.ml, cart.ml_std),
        },
        if gain_fitted {
            format!("actuator gain {:.3} ± {:.3} (the force delivered per force modelled)", cart.gain, cart.gain_std)
        } else {
            "actuator gain 1 (taken: --cart-mass with --rod-com would measure it)".to_string()
        },
        match (cart.delay_searched, force_delay_ms, gain_fitted) {
            (true, _, true) => format!("{:.1} ± {:.1} ms (fitted with the gain: the cart's mass given)", cart.delay_s * 1e3, cart.delay_std_s * 1e3),
            (true, _, false) => format!("{:.1} ± {:.1} ms (fitted: the cart's mass given)", cart.delay_s * 1e3, cart.delay_std_s * 1e3),
            (false, Some(_), _) => format!("{:.1} ms (--force-delay-ms)", cart.delay_s * 1e3),
            (false, None, _) => "0 ms (taken: --cart-mass would fit it)".to_string(),
        },
        cart.samples,
        pendulum_calib::plant::SPAN_S,
        cart.accel_rms,
        cart.residual_n_s
    );
    let p = &params;
    println!(
        "params  M = {:.4} kg, m = {} kg (given), b = {:.4} N·s/m, I = {:.6} kg·m², l = {:.4} m, g = {} m/s², pivot friction {:.5} N·m·s/rad",
        p.cart_mass_kg, p.pend_mass_kg, p.cart_friction_n_s_m, p.inertia_kg_m2, p.com_length_m, p.gravity_m_s2, p.pivot_friction_n_m_s
    );
    super::model::print_poles_zeros(p)?;
    super::tune::print_design(p, &tuning, &poles)?;
    let drive = if rig.plant.is_some() { rig_name.as_str() } else { "the NXT pair" };
    match (motor_drive, gain_fitted) {
        (true, true) => println!(
            "wrote {} ([plant] and [gains]; the drive's keys are {drive}'s, motor_kt {:.4} → {:.4} N·m/A by the gain)",
            output.display(),
            given.motor.torque_constant_n_m_a,
            motor.torque_constant_n_m_a
        ),
        _ => println!("wrote {} ([plant] and [gains]; the drive's keys are {drive}'s)", output.display()),
    }
    if cart.delay_searched && cart.delay_s >= 1e-3 {
        println!("give `live --actuator-delay-ms {:.0}` so that the observer predicts each command from when it acts", cart.delay_s * 1e3);
    }
    if gain_fitted && motor_drive && !(0.5..=2.0).contains(&cart.gain) {
        tracing::warn!("the motors delivered {:.3} of the force their model gives: check --cart-mass (the cart without the rod) and the [plant]'s motor keys", cart.gain);
    }
    if gain_fitted && !motor_drive && (cart.gain - 1.0).abs() > (0.05f64).max(3.0 * cart.gain_std) {
        tracing::warn!(
            "the cart delivered {:.3} of the forces commanded; it takes forces, so the rig has no motor constant to hold that: scale the cart's own force, or check --cart-mass",
            cart.gain
        );
    }
    Ok(())
}

/// Five significant figures: what the recordings can support.
fn round_spec(mut s: pendulum_vision::rig::PlantSpec) -> pendulum_vision::rig::PlantSpec {
    let r = |v: f64| crate::io::significant(v, 5);
    s.M = r(s.M);
    s.m = r(s.m);
    s.l = r(s.l);
    s.I = r(s.I);
    s.b = r(s.b);
    s.pivot_friction = r(s.pivot_friction);
    s.motor_kt = s.motor_kt.map(r);
    s
}

/// One recording's θ (tracked from its frames), cart x (its encoder, else
/// the camera's cart tags) and commanded forces, with how late a driven
/// cart's encoder counts were sampled after their stamps when the camera's
/// cart tags could tell it (the counts restamped by it).
fn read(path: &Path, rig: &Rig, motor: &MotorModel) -> Result<(Recording, usize, Option<f64>)> {
    let mut encoder = Vec::new();
    let mut force = Vec::new();
    let mut hold = Vec::new();
    let mut battery = Vec::new();
    let mut stream = McapStream::open(path)?;
    while let Some(item) = stream.next_item() {
        if let McapItem::Message { channel, log_time_ns, data } = item? {
            if channel.topic == Encoder::TOPIC.topic {
                let e: Encoder = decode(path, log_time_ns, &data)?;
                if e.t.is_finite() && e.x.is_finite() {
                    encoder.push((e.t, e.x));
                }
            } else if channel.topic == Battery::TOPIC.topic {
                let b: Battery = decode(path, log_time_ns, &data)?;
                if b.t.is_finite() && b.volts > 0.0 {
                    battery.push((b.t, b.volts));
                }
            } else if channel.topic == Command::TOPIC.topic {
                let c: Command = decode(path, log_time_ns, &data)?;
                if c.stop.is_none() && c.t.is_finite() && c.force.is_finite() {
                    force.push((c.t, c.force));
                    hold.push((c.t, c.hold_velocity.unwrap_or(f64::NAN)));
                }
            }
        }
    }
    // a recording whose every command was 0 N pushed nothing
    if force.iter().all(|f| f.1 == 0.0) {
        force.clear();
        hold.clear();
    }
    let mut src = pendulum_recordings::open(&path.to_string_lossy(), None, Some(IMAGE_TOPIC)).with_context(|| format!("{}: its camera frames", path.display()))?;
    let mut tracker = Tracker::new(rig, TrackerConfig { smoother_lag: 0, ..TrackerConfig::default() })?;
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "tracking the rod");
    let (mut theta, mut camera_x, mut frames) = (Vec::new(), Vec::new(), 0usize);
    while let Some(f) = src.next_frame() {
        let f = f?;
        frames += 1;
        for e in tracker.process(&f)? {
            if let Some((t, m)) = e.camera_measurement().filter(|_| e.valid) {
                theta.push((t, m.theta_rad));
                if m.cart_tags > 0 {
                    camera_x.push((t, m.x_m));
                }
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if frames == 0 {
        bail!("{}: no camera frames on {IMAGE_TOPIC}", path.display());
    }
    if (theta.len() as f64) < super::verify::MIN_TRACKED * frames as f64 {
        bail!(
            "{}: the rig tracks the rod in {} of its {frames} frames ({:.1} %, {:.0} % needed): the camera must see the rod's tags hanging as well as upright, so move it back and record again (docs/guide.md, \"The plant\")",
            path.display(),
            theta.len(),
            100.0 * theta.len() as f64 / frames as f64,
            100.0 * super::verify::MIN_TRACKED
        );
    }
    let by_time = |v: &mut Vec<(f64, f64)>| v.sort_by(|a, b| a.0.total_cmp(&b.0));
    by_time(&mut theta);
    by_time(&mut encoder);
    by_time(&mut camera_x);
    force.sort_by(|a, b| a.0.total_cmp(&b.0));
    hold.sort_by(|a, b| a.0.total_cmp(&b.0));
    // a cart that takes forces records no velocity (a span with a command
    // that lacks one is left out of the fit)
    if hold.iter().all(|h| !h.1.is_finite()) {
        hold.clear();
    }
    // a driven cart's counts restamped to when they were sampled, against
    // the camera's cart x (stamped at its exposures, as θ is), when they lag
    // by a millisecond or more and by three times its error
    let lag = pendulum_calib::plant::lag_s(&encoder, &camera_x, MAX_ENCODER_LAG_S)
        .filter(|&(l, std)| !force.is_empty() && l.abs() >= MIN_ENCODER_LAG_S.max(3.0 * std))
        .map(|(l, _)| l);
    if let Some(l) = lag {
        encoder.iter_mut().for_each(|e| e.0 += l);
    }
    let x = if !encoder.is_empty() { encoder } else { camera_x };
    if x.is_empty() && !force.is_empty() {
        bail!("{}: forces but no cart position: record with a cart that reports its encoder, or a rig with cart tags", path.display());
    }
    // a motor drive: what each command's voltage pushes with at standstill
    // (the driver's voltage for it at the velocity it compensated, clipped
    // to the battery in whole percent), and the back-EMF to take off at the
    // cart's velocity
    let back_emf_n_s_m = if hold.is_empty() {
        0.0
    } else {
        battery.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (f, h) in force.iter_mut().zip(&hold) {
            let volts = battery.iter().take_while(|b| b.0 <= f.0).last().or(battery.first()).map_or(f64::NAN, |b| b.1);
            let duty = (motor.voltage_v(f.1, h.1) / volts).clamp(-1.0, 1.0);
            f.1 = motor.force_n((duty * 100.0).round() / 100.0 * volts, 0.0);
        }
        -motor.force_n(0.0, 1.0)
    };
    Ok((Recording { theta, x, force, back_emf_n_s_m }, frames, lag))
}
