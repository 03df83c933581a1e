//! A `live --mcap` recording as `calibrate plant` fits it: θ tracked from
//! its frames, the cart's x, and the forces commanded.

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_calib::plant::Recording;
use pendulum_control::plant::MotorModel;
use pendulum_recordings::mcap_stream::{McapItem, McapStream};
use pendulum_recordings::messages::{decode, Battery, Command, Encoder, JsonMessage, IMAGE_TOPIC};
use pendulum_vision::rig::Rig;
use pendulum_vision::tracker::{Tracker, TrackerConfig};

/// The largest lag of an encoder's counts behind their stamps searched, s.
const MAX_ENCODER_LAG_S: f64 = 0.1;
/// The least lag the counts are restamped by, s: below the delay fit's own
/// error (0.5 ms).
const MIN_ENCODER_LAG_S: f64 = 1e-3;

/// Five significant figures: what the recordings can support.
pub(super) fn round_spec(mut s: pendulum_vision::rig::PlantSpec) -> pendulum_vision::rig::PlantSpec {
    let r = |v: f64| crate::io::significant(v, 5);
    s.M = r(s.M);
    s.m = r(s.m);
    s.l = r(s.l);
    s.I = r(s.I);
    s.b = r(s.b);
    s.pivot_friction = r(s.pivot_friction);
    s.coulomb = r(s.coulomb);
    s.stiction = r(s.stiction);
    s.motor_kt = s.motor_kt.map(r);
    s
}

/// One recording's θ (tracked from its frames), cart x (its encoder, else
/// the camera's cart tags) and commanded forces, with how late a driven
/// cart's encoder counts were sampled after their stamps when the camera's
/// cart tags could tell it (the counts restamped by it).
pub(super) fn read(path: &Path, rig: &Rig, motor: &MotorModel) -> Result<(Recording, usize, Option<f64>)> {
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
    if (theta.len() as f64) < super::super::verify::MIN_TRACKED * frames as f64 {
        bail!(
            "{}: the rig tracks the rod in {} of its {frames} frames ({:.1} %, {:.0} % needed): the camera must see the rod's tags hanging as well as upright, so move it back and record again (docs/guide.md, \"The plant\")",
            path.display(),
            theta.len(),
            100.0 * theta.len() as f64 / frames as f64,
            100.0 * super::super::verify::MIN_TRACKED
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
