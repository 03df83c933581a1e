//! `pendulum live`: a driver around the control crate's `LoopSession`.
//! The run is planned and checked before anything opens ([`plan`]), opened
//! with the motors off ([`open`]: the camera on its own thread, the cart,
//! the prediction), driven ([`driver`]) into its sinks ([`sinks`]: CSV,
//! MCAP, the view) and reported ([`status`] as it goes, then one line).

mod capture;
mod check;
mod driver;
mod events;
mod open;
mod pace;
mod plan;
mod record;
mod settings;
mod sinks;
mod status;

use anyhow::{bail, Context, Result};
use pendulum_control::safety::{SafetyConfig, StopReason};
use pendulum_control::session::LoopSession;
use pendulum_control::step::StepConfig;

use crate::cli::LiveArgs;

/// The run's clock reads this when the first frame arrives, s: every
/// frame's mid-exposure (its arrival less a latency under a second) stays
/// positive, as an MCAP log time and a header stamp must. The CSV, the
/// recording and the view share this clock.
pub const TIME_LEAD_S: f64 = 1.0;

pub fn run(a: &LiveArgs) -> Result<()> {
    let (mut plan, controller) = plan::plan(a)?;
    let (mut o, first) = open::open(a, &mut plan)?;
    let clock = capture::Clock { start: first.1 };
    let stamps = first.2;
    let mut safety = plan.settings.safety.clone();
    if a.excite.is_some() {
        // the rod is held or hanging: only the track limit and the watchdog apply
        safety.theta_limit_rad = std::f64::consts::PI;
    }
    if plan.motors_off {
        // nothing moves the cart: no limit has anything to stop
        safety = SafetyConfig { theta_limit_rad: std::f64::consts::PI, track_limit_m: f64::MAX, watchdog_s: f64::MAX };
    }
    let step_cfg = StepConfig { observer: plan.settings.observer.clone(), safety, dither: plan.settings.dither };
    let mut step = LoopSession::new(plan.plant_model, controller, &step_cfg, TIME_LEAD_S)?;
    if !a.no_encoder {
        step = step.fuse_encoder(o.cart.encoder_step_m());
    }
    let mut sinks = sinks::Sinks::create(a, &plan, clock, o.sim_rig.as_ref(), first.0.t_s)?;
    let mut status = status::Status::new(a, &plan);
    // the frames the loop skipped, not those before it
    let dropped_before = o.cap.dropped();
    let s = &plan.settings;
    let mut driver = driver::Driver::new(clock, s.latency_s, s.duration_s, a.rate, plan.motors_off, first);
    let result = driver.run(&mut o, &mut step, &mut sinks, &mut status);
    // whatever happened: motors off first
    let stopped = o.cart.stop();
    let reason = match result {
        Ok(r) => step.trip(r).clone(),
        Err(e) => step.trip(StopReason::Error(format!("{e:#}"))).clone(),
    };
    // the capture thread stops at its next frame
    let skipped = o.cap.dropped() - dropped_before;
    drop(o.cap);
    let frames = sinks.frames;
    sinks.finish(clock.now(), stopped.is_ok(), &reason.to_string())?;
    // a watchdog's stop in words: which tags went unseen
    let detail = match &reason {
        StopReason::Watchdog { silent_s } => {
            let now = clock.now();
            let recent = driver.last_seen.iter().filter(|(_, t)| now - **t <= *silent_s).map(|(i, _)| *i).collect();
            unseen_tags(&plan.rig, &recent).map(|w| format!(": {w} for {:.0} ms", silent_s * 1e3)).unwrap_or_default()
        }
        _ => String::new(),
    };
    let written: Vec<String> = [&a.csv, &a.mcap].into_iter().flatten().map(|p| p.display().to_string()).collect();
    let written = if written.is_empty() { String::new() } else { format!("; wrote {}", written.join(" and ")) };
    driver.latencies.sort_by(f64::total_cmp);
    let p50 = driver.latencies.get(driver.latencies.len() / 2).copied().unwrap_or(f64::NAN);
    // the stop's reason once: here when normal, in the error line when not
    eprintln!(
        "live: {frames} frames ({}), {skipped} stale frames dropped, frame-to-command latency p50 {p50:.2} ms, {} late readings replayed{written}{}",
        if stamps { "capture-stamped" } else { "stamped on arrival" },
        step.observer().stats().replayed,
        match (plan.motors_off, reason.is_normal()) {
            (true, true) => format!("; recorded with the motors off: {reason}"),
            (false, true) => format!("; motors stopped: {reason}"),
            (true, false) => "; recorded with the motors off".to_string(),
            (false, false) => String::new(),
        },
    );
    if let Some(s) = o.cart.link_summary() {
        eprintln!("{s}");
    }
    let cause = (!reason.is_normal()).then(|| format!("motors stopped: {reason}{detail}"));
    if let Err(e) = stopped {
        match cause {
            Some(c) => bail!("{c}; and the cart did not confirm the stop: {e:#}"),
            None => return Err(e).context("the cart did not confirm the stop"),
        }
    }
    if let Some(c) = cause {
        bail!("{c}");
    }
    let rig_arg = a.rig.as_ref().map_or(String::new(), |p| format!(" --rig {}", p.display()));
    let next = format!("`pendulum live --camera {}{rig_arg} --cart {}`: the motors start at once, so hold the rod upright, start it, and let go", a.camera, a.cart);
    match status.verdict(&next) {
        Some(Ok(v)) => {
            println!("{v}");
            Ok(())
        }
        Some(Err(e)) => bail!("{e}"),
        None => Ok(()),
    }
}

/// The rig's tags not among `seen`, in words, for a watchdog's stop:
/// "tags 0 and 1 not seen" (None when every tag was).
fn unseen_tags(rig: &pendulum_vision::rig::Rig, seen: &std::collections::BTreeSet<u32>) -> Option<String> {
    let missing: Vec<String> = rig.tags.iter().map(|t| t.id).chain(rig.cart_tags.iter().map(|t| t.id)).filter(|i| !seen.contains(i)).map(|i| i.to_string()).collect();
    match missing.len() {
        0 => None,
        1 => Some(format!("tag {} not seen", missing[0])),
        n => Some(format!("tags {} and {} not seen", missing[..n - 1].join(", "), missing[n - 1])),
    }
}
