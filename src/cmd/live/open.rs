//! Opening a run, motors off throughout: the camera and its first frame,
//! the cart, the simulated rig, and the prediction before any motor moves.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use opencv::prelude::*;
use pendulum_control::cart::Cart;
use pendulum_control::plant::{Plant, State};
use pendulum_sim::live_rig::LiveRig;
use pendulum_vision::prefetch::Prefetch;
use pendulum_vision::front_end::VisionFrontEnd;
use pendulum_vision::tracker::{Tracker, TrackerConfig};

use super::capture::{first_frame, measured_link, start_capture, Captured};
use super::plan::Plan;
use super::settings::sim_camera;
use crate::cli::LiveArgs;

/// What a run has open once the cart has answered (with the frame it
/// starts on, beside it).
pub(super) struct Opened {
    /// The tracker, with each frame's arrival put back to its mid-exposure.
    pub front: VisionFrontEnd,
    /// Set by Ctrl-C or SIGTERM.
    pub interrupted: Arc<AtomicBool>,
    pub sim_rig: Option<LiveRig>,
    pub cap: Prefetch,
    pub cart: Box<dyn Cart>,
}

pub(super) fn open(a: &LiveArgs, plan: &mut Plan) -> Result<(Opened, Captured)> {
    let rig = &plan.rig;
    let tracker = Tracker::new(rig, TrackerConfig { smoother_lag: 0, ..TrackerConfig::default() })?;
    let front = VisionFrontEnd::new(tracker, plan.settings.latency_s);
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)).context("cannot install the Ctrl-C/SIGTERM handler")?;
    }
    let sim_rig = match plan.simulated {
        true => Some(LiveRig::start(Plant::new(plan.truth.params)?, State::at_angle(a.sim_theta0), std::mem::take(&mut plan.disturbances), a.sim_hold_rod)),
        false => None,
    };
    // 1. the camera, on its own thread
    let sim_cam = match &sim_rig {
        Some(r) => Some((r, rig, sim_camera(a, plan.settings.latency_s)?)),
        None => None,
    };
    let camera = a.camera.to_string();
    let mut cap = start_capture(&camera, a.fps, sim_cam)?;
    // 2. the first frame must match the rig, before any motor moves
    let mut first = first_frame(&mut cap, &camera, "the stream ended before its first frame")?;
    if first.0.gray.cols() as u32 != rig.camera.width || first.0.gray.rows() as u32 != rig.camera.height {
        bail!("rig mismatch: the camera gives {}x{} frames but {} says {}x{}", first.0.gray.cols(), first.0.gray.rows(), plan.rig_name, rig.camera.width, rig.camera.height);
    }
    // 3. the cart must answer, motors still off
    let mut cart: Box<dyn Cart> = match &sim_rig {
        Some(r) => crate::carts::open_on_rig(&a.cart, r, &plan.plant, &plan.truth)?,
        None => crate::carts::open(&a.cart, &plan.plant)?,
    };
    cart.connect().with_context(|| format!("cart {} does not answer", a.cart))?;
    for w in &plan.warnings {
        tracing::warn!("{w}");
    }
    // what the step compensates (none under a ramp, which measures it)
    let (coulomb, stiction) = (plan.plant_model.params.cart_coulomb_n, plan.plant_model.params.cart_stiction_n);
    if (coulomb > 0.0 || stiction > 0.0) && !plan.motors_off {
        let curve = match stiction > coulomb {
            true => format!(" (rising to the static {stiction:.2} N near rest, over {:.0} mm/s)", pendulum_control::plant::STRIBECK_M_S * 1e3),
            false => String::new(),
        };
        eprintln!(
            "live: the plant's {coulomb:.2} N of dry friction (`coulomb`){curve} is compensated in each command: added at the velocity the command meets, turning over ±{:.0} mm/s",
            pendulum_control::step::COULOMB_COMPENSATION_M_S * 1e3
        );
    }
    // what the motors can do at this battery: a push past it is not driven back
    if let Some(d) = cart.drive().filter(|_| !plan.motors_off) {
        let (volts, m) = (d.battery.open_v, d.motor);
        eprintln!(
            "live: the motors at {volts:.2} V push the cart with up to {:.1} N from rest and reach {:.2} m/s, past which no command speeds it (`/cart/command` records `delivered` where they fall short)",
            m.force_n(volts, 0.0),
            m.top_speed_m_s(volts)
        );
    }
    if plan.settings.dither.amplitude_n > 0.0 && cart.compensates_back_emf() {
        tracing::warn!("--dither through {}'s motor driver: the learnt gain is recorded, but it still drifts low there (docs/results.md); the motor model is scaled by the battery's reading, and `calibrate plant` measures the gain", a.cart.name());
    }
    if let Some(setup) = plan.predict.as_mut() {
        setup.link = measured_link(&*cart);
        setup.camera.encoder_step_m = cart.encoder_step_m();
        match super::super::predict::predict(setup) {
            Ok(p) if p.balanced => eprintln!("{}", p.line(setup)),
            Ok(p) => bail!("{}, so no motor moves: measure the plant and design its gains (`calibrate plant`), check the latency, or start anyway with --no-predict", p.line(setup)),
            Err(e) => tracing::warn!("no prediction: {e:#}"),
        }
        // that took seconds: the run starts on a frame that arrives after it
        // (the one queued arrived during it), and what the cart read
        // meanwhile is not the run's
        let ended = "the stream ended while the prediction ran (a recording plays on meanwhile): give --no-predict";
        first_frame(&mut cap, &camera, ended)?;
        first = first_frame(&mut cap, &camera, ended)?;
        cart.readings()?;
    }
    // a recording lets the simulated rod go; a check holds it where it is,
    // as a hand would
    if let (true, false, Some(r)) = (plan.motors_off, a.check, &sim_rig) {
        r.release();
    }
    if let Some(r) = &sim_rig {
        r.start_run_at(first.0.t_s);
    }
    Ok((Opened { front, interrupted, sim_rig, cap, cart }, first))
}
