//! `pendulum live`: I/O around the control crate's `ControlStep`. Capture
//! runs on its own thread (the newest frame wins); each frame is tracked and
//! handed to the step as a camera reading stamped at its mid-exposure
//! (arrival − the rig's latency); the step's command goes to the cart.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use opencv::prelude::*;
use pendulum_control::cart::{Cart, EncoderLink, LinkModel, ReadingKind};
use pendulum_control::controller::{Controller, Idle};
use pendulum_control::observer::{ObserverConfig, Reading, SensorReading};
use pendulum_control::plant::{Plant, State};
use pendulum_control::safety::{SafetyConfig, StopReason};
use pendulum_control::step::{ControlStep, StepConfig, Tick};
use pendulum_sim::live_rig::{LiveCameraConfig, LiveRig};
use pendulum_recordings::messages::{self as msg, seconds_to_ns};
use pendulum_recordings::recorder::Recorder;
use pendulum_recordings::view::LiveView;
use pendulum_sim::vision_loop::camera_reading;
use pendulum_vision::prefetch::{Fetch, Prefetch, Queue};
use pendulum_vision::source::{Frame, FrameSource, VideoSource};
use pendulum_vision::tracker::{Tracker, TrackerConfig};

use crate::cli::{ControllerKind, LiveArgs};
use crate::io::csv_f64;

/// A captured frame: the frame, when it arrived, and whether its `t_s` is
/// the camera's capture stamp.
type Captured = (Frame, Instant, bool);

/// Opens the camera on its own thread (OpenCV captures stay on the thread
/// that opened them), which captures into a one-frame queue that keeps the
/// newest: the loop never works on a stale frame, and each one it skips is
/// counted ([`Prefetch::dropped`]).
fn start_capture(a: &LiveArgs, sim: Option<(&LiveRig, &pendulum_vision::rig::Rig, LiveCameraConfig)>) -> Result<Prefetch> {
    let open: Box<dyn FnOnce() -> pendulum_vision::error::Result<Box<dyn FrameSource>> + Send> = match sim {
        Some((rig, r, cfg)) => {
            let cam = rig.camera(r, cfg)?;
            Box::new(move || Ok(Box::new(cam) as Box<dyn FrameSource>))
        }
        None => {
            let (spec, fps) = (a.camera.clone(), a.fps);
            Box::new(move || VideoSource::open_camera(&spec, fps).map(|c| Box::new(c) as Box<dyn FrameSource>))
        }
    };
    // the opening itself may hang (a device that never answers): give it 10 s
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(Prefetch::spawn(open, 1, Queue::Newest));
    });
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(Ok(p)) => Ok(p),
        Ok(Err(e)) => bail!("{e}"),
        Err(_) => bail!("{}: the camera did not open within 10 s", a.camera),
    }
}

/// The next frame within `timeout`; Err(None) at the end of the stream,
/// Err(Some(why)) when the camera failed.
fn wait_frame(src: &mut Prefetch, timeout: Duration) -> std::result::Result<Option<Captured>, Option<String>> {
    let fetched = src.next_within(timeout);
    // the camera's warnings (stamps out of order…), printed as they come
    for w in src.take_warnings() {
        eprintln!("warning: {w}");
    }
    match fetched {
        Fetch::Frame { frame, arrived, capture_stamped } => Ok(Some((frame, arrived, capture_stamped))),
        Fetch::Timeout => Ok(None),
        Fetch::Ended => Err(None),
        Fetch::Failed(e) => Err(Some(e.to_string())),
    }
}

/// The next frame, within 5 s; `ended` says what a stream's end means here.
fn first_frame(cap: &mut Prefetch, camera: &str, ended: &str) -> Result<Captured> {
    match wait_frame(cap, Duration::from_secs(5)) {
        Ok(Some(f)) => Ok(f),
        Ok(None) => bail!("{camera}: no frame within 5 s"),
        Err(None) => bail!("{camera}: {ended}"),
        Err(Some(e)) => bail!("the camera failed: {e}"),
    }
}

/// The cart's link as its driver has timed it: waits up to 1 s for the
/// encoder's first readings.
fn measured_link(cart: &dyn Cart) -> LinkModel {
    let until = Instant::now() + Duration::from_secs(1);
    loop {
        let link = cart.link_model();
        if link.encoder != EncoderLink::Unmeasured || Instant::now() >= until {
            return link;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The checked settings of a run, before anything opens.
struct Settings {
    safety: SafetyConfig,
    observer: ObserverConfig,
    latency_s: f64,
    duration_s: Option<f64>,
}

fn settings(a: &LiveArgs, rig_latency_ms: f64) -> Result<Settings> {
    let finite_non_negative = |flag: &str, v: f64| -> Result<f64> {
        if !(v >= 0.0 && v.is_finite()) {
            bail!("{flag} must be a finite number ≥ 0, got {v}");
        }
        Ok(v)
    };
    if !(a.theta_limit_deg > 0.0 && a.theta_limit_deg <= 180.0) {
        bail!("--theta-limit-deg must be in (0, 180], got {}", crate::io::csv_f64(a.theta_limit_deg));
    }
    if !(a.track_limit_m > 0.0 && a.track_limit_m.is_finite()) {
        bail!("--track-limit-m must be a finite number > 0, got {}", crate::io::csv_f64(a.track_limit_m));
    }
    if !(a.watchdog_ms > 0.0 && a.watchdog_ms.is_finite()) {
        bail!("--watchdog-ms must be a finite number > 0, got {}", crate::io::csv_f64(a.watchdog_ms));
    }
    let safety = SafetyConfig { theta_limit_rad: a.theta_limit_deg.to_radians(), track_limit_m: a.track_limit_m, watchdog_s: a.watchdog_ms * 1e-3 };
    safety.validate()?;
    let latency_ms = finite_non_negative("--latency-ms", a.latency_ms.unwrap_or(rig_latency_ms))?;
    let actuator_ms = finite_non_negative("--actuator-delay-ms", a.actuator_delay_ms)?;
    let gain_walk = finite_non_negative("--gain-walk", a.gain_walk)?;
    let observer = ObserverConfig { actuator_delay_s: actuator_ms * 1e-3, gain_walk_per_s: gain_walk, ..ObserverConfig::default() };
    observer.validate()?;
    let source = if a.latency_ms.is_some() { "--latency-ms" } else { "the rig's latency_ms" };
    if latency_ms * 1e-3 >= observer.history_s.min(TIME_LEAD_S) {
        bail!("the camera latency ({source}) {latency_ms} ms is beyond the observer's {} ms history", observer.history_s.min(TIME_LEAD_S) * 1e3);
    }
    let duration_s = match a.duration {
        Some(d) if !(d > 0.0 && d.is_finite()) => bail!("--duration must be a positive number of seconds, got {d}"),
        // a check looks for 5 s
        None if a.check => Some(CHECK_S),
        d => d,
    };
    Ok(Settings { safety, observer, latency_s: latency_ms * 1e-3, duration_s })
}

/// A frame's own estimate (the tracker's, as in `--csv`), stamped with the
/// frame's mid-exposure: what `/pendulum/estimate` carries beside the image
/// in a recording and in the view.
fn frame_estimate(t_s: f64, est: Option<&pendulum_vision::tracker::StateEstimate>, latency_ms: f64) -> msg::Estimate {
    let (theta, omega, x, valid) = est.map_or((f64::NAN, f64::NAN, f64::NAN, false), |e| (e.theta_rad, e.omega_rad_s, e.x_m, e.valid));
    msg::Estimate { t: t_s, theta, omega, x, valid, latency_ms, horizon_ms: None, v: None, actuator_gain: None }
}

/// How long `--check` looks unless --duration says, s.
const CHECK_S: f64 = 5.0;

/// The run's clock reads this when the first frame arrives, s: every
/// frame's mid-exposure (its arrival less a latency under a second) stays
/// positive, as an MCAP log time and a header stamp must. The CSV, the
/// recording and the view share this clock.
pub const TIME_LEAD_S: f64 = 1.0;

/// The built-in simulated camera's latency, ms: a USB webcam's.
const SIM_LATENCY_MS: f64 = 40.0;

/// The simulated camera's settings from the `--sim-*` flags; its latency is
/// the one the loop assumes unless `--sim-latency-ms` says otherwise (and
/// never less than half the exposure).
fn sim_camera(a: &LiveArgs, latency_s: f64) -> Result<LiveCameraConfig> {
    let latency_s = a.sim_latency_ms.map_or(latency_s.max(0.5e-3 * a.sim_exposure_ms), |l| l * 1e-3);
    let cfg = LiveCameraConfig { fps: a.sim_fps, exposure_s: a.sim_exposure_ms * 1e-3, latency_s, drop_rate: a.sim_drop_rate, freeze_after_s: a.sim_freeze_s, seed: a.seed };
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(a: &LiveArgs) -> Result<()> {
    let simulated = a.camera == "sim";
    let sim_brick = ["nxt:sim", "ev3:sim"].iter().any(|k| a.cart == *k || a.cart.starts_with(&format!("{k}?")));
    if simulated && a.cart != "sim" && !sim_brick {
        bail!("--camera sim renders the simulated rig: it needs --cart sim, --cart nxt:sim[?link=…&battery=…] (a simulated brick) or --cart ev3:sim[?battery=…] (a simulated sysfs tree)");
    }
    if sim_brick && !simulated {
        bail!("--cart {} is the simulated rig's cart: it needs --camera sim", a.cart.split('?').next().unwrap_or_default());
    }
    let rig = match &a.rig {
        Some(p) => super::load_rig(p)?,
        None if simulated => {
            // a webcam-like camera: 40 ms from mid-exposure to arrival
            let mut r = pendulum_datasets::presets::loop_rig();
            r.camera.latency_ms = SIM_LATENCY_MS;
            r
        }
        None => bail!("--rig RIG.toml is required with a real camera"),
    };
    let rig_name = a.rig.as_ref().map_or("the built-in rig".to_string(), |p| p.display().to_string());
    // the plant the observer predicts with, the simulated rig runs and the
    // drivers turn forces into motor power through
    let (plant, plant_warning) = match (&a.params, &a.rig) {
        (Some(p), _) => (crate::io::read_params(p)?, None),
        (None, Some(r)) => crate::io::rig_plant(&rig, r)?,
        (None, None) => (crate::io::PlantModel::paper(), None),
    };
    // a plant that is not the paper's on the paper's gains, said when they balance
    let gains_source = a.params.as_ref().or(a.rig.as_ref()).map(|p| p.display().to_string());
    let gains_warning = gains_source.and_then(|s| plant.gains_warning(&s)).filter(|_| a.controller != ControllerKind::None && a.excite.is_none());
    let plant_model = Plant::new(plant.params)?;
    // the simulated rig's own physics: the loop's plant, unless told otherwise
    let truth = match &a.sim_params {
        Some(_) if !simulated => bail!("--sim-params is the simulated rig's plant: it needs --camera sim"),
        Some(p) => crate::io::read_params(p)?,
        None => plant,
    };
    let s = settings(a, rig.camera.latency_ms)?;
    // a real camera's frames stamped as if they had no delay: said once the
    // cart answers (a simulated camera delivers after the latency assumed)
    let unmeasured_latency = (a.latency_ms.is_none() && rig.camera.latency_ms == 0.0 && (!simulated || a.sim_latency_ms.is_some()))
        .then(|| format!("{rig_name} gives no camera latency (`[camera] latency_ms` is 0): frames are stamped as if they arrived at mid-exposure; measure it with `pendulum calibrate latency`, or give --latency-ms"));
    if !(a.rate > 0.0 && a.rate.is_finite()) {
        bail!("--rate must be a positive number of Hz, got {}", crate::io::csv_f64(a.rate));
    }
    let mut inputs = Vec::new();
    inputs.extend(a.rig.as_deref().map(|p| ("--rig", p)));
    inputs.extend(a.params.as_deref().map(|p| ("--params", p)));
    inputs.extend(a.sim_params.as_deref().map(|p| ("--sim-params", p)));
    inputs.extend(a.engine.as_deref().map(|p| ("--engine", p)));
    let outputs: Vec<(&str, &std::path::Path)> = [("--csv", &a.csv), ("--mcap", &a.mcap)].into_iter().filter_map(|(f, p)| p.as_deref().map(|p| (f, p))).collect();
    crate::io::refuse_overwrite(&inputs, &outputs)?;
    for (_, out) in &outputs {
        crate::io::check_output_dir(out)?;
    }
    let mut disturbances = Vec::new();
    for d in &a.sim_disturbance {
        disturbances.push(super::sim::parse_disturbance(d, "--sim-disturbance")?);
    }
    // --controller none records only: the motors stay off and no limit stops
    // the run (a free swing passes 180°), unless --excite drives the cart
    if a.check && a.excite.is_some() {
        bail!("--check moves no motor: it cannot --excite");
    }
    let motors_off = (a.controller == ControllerKind::None && a.excite.is_none()) || a.check;
    let controller: Box<dyn Controller> = super::sim::build_controller(a.controller, &plant.tuning(), true, a.engine.as_deref())?.unwrap_or_else(|| Box::new(Idle));
    // what the simulator predicts for this plant, controller, camera and the
    // cart's link: worked out once the cart has answered and its driver has
    // timed its link, printed before any motor moves
    let predict_setup = (!a.no_predict && !motors_off && a.controller != ControllerKind::None && a.excite.is_none()).then(|| {
        let (fps, exposure_ms, drop_rate) = if simulated { (a.sim_fps, a.sim_exposure_ms, a.sim_drop_rate) } else { (60.0, if rig.camera.exposure_ms > 0.0 { rig.camera.exposure_ms } else { 2.0 }, 0.0) };
        let camera = super::sim::CameraArgs {
            fps,
            exposure_ms,
            transfer_ms: (s.latency_s * 1e3 - 0.5 * exposure_ms).max(0.0),
            readout_ms: rig.camera.readout_ms,
            drop_rate,
            seed: a.seed,
            record: false,
            encoder: !a.no_encoder,
            encoder_step_m: plant.motor.m_per_motor_degree(),
            encoder_slip: None,
            encoder_link: EncoderLink::EachTick,
        };
        let link = LinkModel { encoder: EncoderLink::Unmeasured, battery_v: None };
        super::predict::Setup { params: plant.params, tuning: plant.tuning(), controller: a.controller, engine: a.engine.clone(), camera, observer: s.observer.clone(), link, motor: plant.motor }
    });
    let mut tracker = Tracker::new(&rig, TrackerConfig { smoother_lag: 0, ..TrackerConfig::default() })?;
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)).context("cannot install the Ctrl-C/SIGTERM handler")?;
    }
    let sim_rig = if simulated {
        if !(a.sim_theta0.is_finite() && a.sim_theta0.abs() <= std::f64::consts::PI) {
            bail!("--sim-theta0 must be a finite angle within ±π rad (π hangs), got {}", crate::io::csv_f64(a.sim_theta0));
        }
        Some(LiveRig::start(Plant::new(truth.params)?, State::at_angle(a.sim_theta0), disturbances, a.sim_hold_rod))
    } else {
        None
    };
    // 1. the camera, on its own thread
    let sim_cam = match &sim_rig {
        Some(r) => Some((r, &rig, sim_camera(a, s.latency_s)?)),
        None => None,
    };
    let mut cap = start_capture(a, sim_cam)?;
    // 2. the first frame must match the rig, before any motor moves
    let mut first = first_frame(&mut cap, &a.camera, "the stream ended before its first frame")?;
    if first.0.gray.cols() as u32 != rig.camera.width || first.0.gray.rows() as u32 != rig.camera.height {
        bail!("rig mismatch: the camera gives {}x{} frames but {} says {}x{}", first.0.gray.cols(), first.0.gray.rows(), rig_name, rig.camera.width, rig.camera.height);
    }
    // 3. the cart must answer, motors still off
    let mut cart: Box<dyn Cart> = match &sim_rig {
        Some(r) if a.cart == "sim" => Box::new(r.cart()),
        Some(r) => crate::carts::open_on_rig(&a.cart, r, &plant, &truth)?,
        None => crate::carts::open(&a.cart, &plant)?,
    };
    cart.connect().with_context(|| format!("cart {} does not answer", a.cart))?;
    for w in [plant_warning, gains_warning].into_iter().flatten() {
        tracing::warn!("{w}");
    }
    if let Some(w) = unmeasured_latency {
        tracing::warn!("{w}");
    }
    if let Some(mut setup) = predict_setup {
        setup.link = measured_link(&*cart);
        setup.camera.encoder_step_m = cart.encoder_step_m();
        match super::predict::predict(&setup) {
            Ok(p) if p.balanced => eprintln!("{}", p.line(&setup)),
            Ok(p) => bail!("{}, so no motor moves: measure the plant and design its gains (`calibrate plant`), check the latency, or start anyway with --no-predict", p.line(&setup)),
            Err(e) => tracing::warn!("no prediction: {e:#}"),
        }
        // that took seconds: the run starts on a frame that arrives after it
        // (the one queued arrived during it), and what the cart read
        // meanwhile is not the run's
        let ended = "the stream ended while the prediction ran (a recording plays on meanwhile): give --no-predict";
        first_frame(&mut cap, &a.camera, ended)?;
        first = first_frame(&mut cap, &a.camera, ended)?;
        cart.readings()?;
    }
    // a recording lets the simulated rod go; a check holds it where it is,
    // as a hand would
    if let (true, false, Some(r)) = (motors_off, a.check, &sim_rig) {
        r.release();
    }
    if let Some(r) = &sim_rig {
        r.start_run_at(first.0.t_s);
    }
    let start = first.1;
    let stamps = first.2;
    // the run's clock: the first frame arrived at t = TIME_LEAD_S
    let since = |i: Instant| TIME_LEAD_S + i.saturating_duration_since(start).as_secs_f64() - start.saturating_duration_since(i).as_secs_f64();
    let clock = || TIME_LEAD_S + start.elapsed().as_secs_f64();
    let excite = a.excite.as_deref().map(parse_excite).transpose()?;
    let mut safety = s.safety.clone();
    if excite.is_some() {
        // the rod is held or hanging: only the track limit and the watchdog apply
        safety.theta_limit_rad = std::f64::consts::PI;
    }
    if motors_off {
        // nothing moves the cart: no limit has anything to stop
        safety = SafetyConfig { theta_limit_rad: std::f64::consts::PI, track_limit_m: f64::MAX, watchdog_s: f64::MAX };
    }
    let mut step = ControlStep::new(plant_model, controller, &StepConfig { observer: s.observer.clone(), safety }, TIME_LEAD_S)?;
    // the outputs go to temporaries, renamed into place together at the end
    let mut out = crate::io::Outputs::default();
    let mut rec = match &a.mcap {
        Some(p) => Some(Recorder::create(&out.stage(p)?)?),
        None => None,
    };
    if let Some(r) = rec.as_mut() {
        let mut used = rig.clone();
        used.camera.latency_ms = s.latency_s * 1e3;
        used.plant = Some(crate::io::spec_of(&plant));
        r.attach(pendulum_recordings::dataset::RIG_ATTACHMENT, "application/toml", used.to_toml().as_bytes())?;
        if simulated {
            r.metadata(pendulum_recordings::dataset::METADATA_NAME, pendulum_recordings::dataset::live_metadata(a.sim_exposure_ms * 1e-3))?;
        }
    }
    // the view's clock: the run's t = 0 (the first frame's arrival) as Unix time
    let view = if a.view { Some(LiveView::start(a.view_port, std::time::SystemTime::now() - start.elapsed() - Duration::from_secs_f64(TIME_LEAD_S))?) } else { None };
    if let Some(v) = &view {
        eprintln!("live view: open Foxglove and connect to ws://127.0.0.1:{}", v.port());
    }
    let mut csv = String::from("source_frame,t,theta,omega,x,valid,force,latency_ms\n");
    // the frames the loop skipped, not those before it
    let dropped_before = cap.dropped();
    let mut pending = Some(first);
    let mut frames = 0usize;
    // a status line a second, on a terminal: what the loop sees and does
    let status = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut next_status = TIME_LEAD_S + 1.0;
    let (mut status_frames, mut status_valid) = (0usize, 0usize);
    let mut status_tags: std::collections::BTreeSet<u32> = Default::default();
    // --check: a report a second whether or not on a terminal, and a verdict
    let latency_source = match (a.latency_ms, simulated && a.rig.is_none()) {
        (Some(l), _) => format!("{l} ms (--latency-ms)"),
        (None, true) => format!("{:.0} ms (the built-in rig's)", rig.camera.latency_ms),
        (None, false) if rig.camera.latency_ms > 0.0 => format!("{} ms ({rig_name}'s latency_ms)", rig.camera.latency_ms),
        (None, false) => format!("0 ms ({rig_name} gives none: never measured)"),
    };
    let latency_measured = a.latency_ms.is_some() || rig.camera.latency_ms > 0.0;
    let mut check = a.check.then(|| super::check::Check::new(&rig, latency_source, latency_measured));
    // when each of the rig's tags was last seen, s: a watchdog's stop names the missing
    let mut last_seen: std::collections::BTreeMap<u32, f64> = Default::default();
    let mut latencies = Vec::new();
    // the dense truth from the first frame's exposure on: the rod held
    // before it (while the prediction ran) is not the run's
    let mut truth_until = match (&sim_rig, &pending) {
        (Some(sim), Some(f)) => f.0.t_s + since(sim.t0()),
        _ => f64::NEG_INFINITY,
    };
    let mut fastest = f64::INFINITY;
    let tick_s = 1.0 / a.rate;
    let fuse_encoder = !a.no_encoder;
    let mut next_tick = 0.0;
    let result: Result<StopReason> = (|| {
        loop {
            if interrupted.load(Ordering::SeqCst) {
                return Ok(StopReason::Signal);
            }
            let now_s = clock();
            if s.duration_s.is_some_and(|d| now_s - TIME_LEAD_S >= d) {
                return Ok(StopReason::Done);
            }
            let wait = Duration::from_secs_f64((next_tick - now_s).clamp(0.0, tick_s));
            let next = match pending.take() {
                Some(f) => Some(f),
                None => match wait_frame(&mut cap, wait) {
                    Ok(f) => f,
                    Err(Some(e)) => bail!("the camera failed: {e}"),
                    Err(None) => return Ok(StopReason::EndOfStream),
                },
            };
            let mut row = None;
            if let Some((frame, captured, stamped)) = next {
                let arrived = since(captured);
                // with capture stamps, the frame that came soonest after its
                // stamp fixes the clock offset, and every later one is put back
                // by its extra delivery delay
                let jitter = if stamped {
                    let d = arrived - frame.t_s;
                    fastest = fastest.min(d);
                    d - fastest
                } else {
                    0.0
                };
                let t_mid = arrived - jitter - s.latency_s;
                // the simulated camera's stamp is the true mid-exposure on its rig's clock
                let capture_s = frame.t_s;
                let frame = Frame { t_s: t_mid, ..frame };
                let est = tracker.process(&frame)?.pop();
                if let Some(e) = &est {
                    for d in &e.detections {
                        last_seen.insert(d.id, arrived);
                    }
                }
                // stamped at mid-exposure, or where a rolling shutter's fit sits
                if let Some((t, m)) = est.as_ref().filter(|e| e.valid).and_then(|e| e.camera_measurement()) {
                    if let Some(r) = camera_reading(t, &m) {
                        step.on_measurement(r, arrived)?;
                    }
                }
                row = Some((frame, captured, est, capture_s));
            }
            let now = clock();
            if row.is_none() && now < next_tick {
                continue;
            }
            // the cart's own sensors, stamped by its driver. The encoder sees a
            // push at once, long before the camera's frame of it arrives; the
            // 1° angle sensor is recorded beside the camera, not fused with it.
            for reading in cart.readings()? {
                let t = since(reading.t);
                if let Some(c) = check.as_mut() {
                    c.reading(&reading.kind);
                }
                match reading.kind {
                    ReadingKind::Encoder { x_m } => {
                        if fuse_encoder {
                            step.on_measurement(SensorReading::within(t, reading.t_std_s(), Reading::Encoder { x_m, step_m: cart.encoder_step_m() }), now)?;
                        }
                        if let Some(r) = rec.as_mut() {
                            r.write(seconds_to_ns(t), &msg::Encoder { t, x: x_m })?;
                        }
                    }
                    ReadingKind::AngleSensor { theta_rad } => {
                        if let Some(r) = rec.as_mut() {
                            r.write(seconds_to_ns(t), &msg::AngleSensor { t, theta: theta_rad })?;
                        }
                    }
                    ReadingKind::Battery { volts } => {
                        if let Some(r) = rec.as_mut() {
                            r.write(seconds_to_ns(t), &msg::Battery { t, volts })?;
                        }
                    }
                }
            }
            // what the observer made of them: one line per sensor dropped
            // or taken back, and every test in the recording
            for f in step.observer_mut().take_events() {
                tracing::warn!("t = {:.2} s: {}: {}", f.t_s, f.sensor.name(), f.reason);
                if let Some(r) = rec.as_mut() {
                    r.write(seconds_to_ns(f.t_s), &msg::Fault::from(&f))?;
                }
            }
            // unrecorded, they wait in the observer's bounded queue
            if let Some(r) = rec.as_mut() {
                for i in step.observer_mut().take_innovations() {
                    r.write(seconds_to_ns(i.t_s), &msg::Innovation::from(&i))?;
                }
            }
            next_tick = now + tick_s;
            let out = match step.on_tick(now) {
                Tick::Stop(reason) => return Ok(reason),
                Tick::Command(out) => out,
            };
            let (force, hold_v) = match (&excite, out.estimate) {
                // a position servo on the estimate follows x_ref = A·sin(2πft);
                // the observer is told the force the cart is sent
                (Some((amp, tones)), Some(e)) => {
                    // the amplitude shared among the tones
                    let a = amp / tones.len() as f64;
                    // every tone starts at 0 with the run (live's clock reads TIME_LEAD_S then)
                    let te = now - TIME_LEAD_S;
                    let (mut x_ref, mut v_ref) = (0.0, 0.0);
                    for hz in tones {
                        let w = 2.0 * std::f64::consts::PI * hz;
                        x_ref += a * (w * te).sin();
                        v_ref += a * w * (w * te).cos();
                    }
                    let f = (EXCITE_KP_N_M * (x_ref - e.state.x_m) + EXCITE_KD_N_S_M * (v_ref - e.state.v_m_s)).clamp(-EXCITE_MAX_N, EXCITE_MAX_N);
                    (f, step.replace_command(now, f))
                }
                (Some(_), None) => (0.0, step.replace_command(now, 0.0)),
                (None, _) => (out.command.force_n, out.hold_velocity_m_s),
            };
            // a motor's back-EMF compensated at the observer's velocity over the
            // tick, not the encoder's lagging difference (issue #27)
            match hold_v {
                _ if motors_off => {}
                Some(v) => cart.command_at_velocity(force, v)?,
                None => cart.command(force)?,
            }
            let command = msg::Command {
                hold_velocity: hold_v.filter(|_| cart.compensates_back_emf()),
                ..msg::Command::force(now, force, out.command.gains.map(msg::Gains::from))
            };
            let estimate = out.estimate.map(|e| msg::Estimate {
                t: now,
                theta: e.state.theta_rad,
                omega: e.state.omega_rad_s,
                x: e.state.x_m,
                valid: true,
                latency_ms: s.latency_s * 1e3,
                horizon_ms: Some(e.horizon_s * 1e3),
                v: Some(e.state.v_m_s),
                actuator_gain: Some(e.actuator_gain),
            });
            if let Some(r) = rec.as_mut() {
                if let Some(e) = &estimate {
                    r.write(seconds_to_ns(now), &msg::LoopState(*e))?;
                }
                if !motors_off {
                    r.write(seconds_to_ns(now), &command)?;
                }
                if let Some(sim) = &sim_rig {
                    let offset = since(sim.t0());
                    for (t, st) in sim.truth_since(truth_until - offset) {
                        let tl = t + offset;
                        truth_until = tl;
                        r.write(seconds_to_ns(tl), &msg::Truth { t: tl, theta: st.theta_rad, omega: st.omega_rad_s, x: st.x_m, v: st.v_m_s, frame: None, visible: None })?;
                    }
                }
            }
            let Some((frame, captured, est, capture_s)) = row else { continue };
            let latency_ms = captured.elapsed().as_secs_f64() * 1e3;
            latencies.push(latency_ms);
            // the frame is recorded after its command went out: a JPEG costs ~1 ms
            if let Some(r) = rec.as_mut() {
                // a simulated frame's own truth, at its true mid-exposure: what
                // `eval` pairs it with (the dense truth above is for plots)
                if let Some(sim) = &sim_rig {
                    let (t, st) = (capture_s + since(sim.t0()), sim.truth_at(capture_s));
                    let visible = pendulum_calib::extrinsics::rod_tags_visible(&rig, st.theta_rad, st.x_m);
                    r.write(seconds_to_ns(t), &msg::Truth { t, theta: st.theta_rad, omega: st.omega_rad_s, x: st.x_m, v: st.v_m_s, frame: Some(frames as u64), visible: Some(visible) })?;
                }
                let mut buf = opencv::core::Vector::<u8>::new();
                opencv::imgcodecs::imencode(".jpg", &frame.gray, &mut buf, &opencv::core::Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 90]))?;
                r.write_jpeg(seconds_to_ns(frame.t_s), buf.to_vec())?;
                // the frame's own estimate, with the frame's stamp
                r.write(seconds_to_ns(frame.t_s), &frame_estimate(frame.t_s, est.as_ref(), latency_ms))?;
            }
            frames += 1;
            let valid = est.as_ref().is_some_and(|e| e.valid);
            if let Some(c) = check.as_mut() {
                c.frame(est.as_ref());
                if now >= next_status {
                    eprintln!("{}", c.line(now - TIME_LEAD_S));
                    next_status += 1.0;
                }
            } else if status {
                status_frames += 1;
                status_valid += usize::from(valid);
                status_tags.extend(est.iter().flat_map(|e| e.detections.iter().map(|d| d.id)));
                if now >= next_status {
                    let e = out.estimate.map(|e| e.state);
                    let seen = if status_tags.is_empty() { "none".to_string() } else { status_tags.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(",") };
                    eprintln!(
                        "t {:5.1} s  θ {}  x {}  F {force:+6.2} N  {status_frames} fps ({status_valid} valid)  tags {seen}  latency {:.0} ms",
                        now - TIME_LEAD_S,
                        e.map_or("—".to_string(), |e| format!("{:+6.2}°", e.theta_rad.to_degrees())),
                        e.map_or("—".to_string(), |e| format!("{:+.3} m", e.x_m)),
                        s.latency_s * 1e3,
                    );
                    (status_frames, status_valid) = (0, 0);
                    status_tags.clear();
                    next_status += 1.0;
                }
            }
            let (th, w, x) = est.as_ref().map_or((f64::NAN, f64::NAN, f64::NAN), |e| (e.theta_rad, e.omega_rad_s, e.x_m));
            csv += &format!("{},{},{},{},{},{},{},{}\n", frame.index, csv_f64(frame.t_s), csv_f64(th), csv_f64(w), csv_f64(x), valid as u8, csv_f64(force), csv_f64(latency_ms));
            if let Some(v) = &view {
                let mut buf = opencv::core::Vector::<u8>::new();
                if let Some(e) = est.as_ref() {
                    let annotated = super::track::annotate(&rig, &frame.gray, e)?;
                    opencv::imgcodecs::imencode(".jpg", &annotated, &mut buf, &opencv::core::Vector::new())?;
                }
                v.publish(frame.t_s, buf.to_vec(), &frame_estimate(frame.t_s, est.as_ref(), latency_ms), &command);
            }
            tracing::debug!("frame {} θ={:.3}° F={force:.2} N latency {latency_ms:.2} ms", frame.index, th.to_degrees());
        }
    })();
    // whatever happened: motors off first
    let stopped = cart.stop();
    let reason = match result {
        Ok(r) => step.trip(r).clone(),
        Err(e) => step.trip(StopReason::Error(format!("{e:#}"))).clone(),
    };
    // the capture thread stops at its next frame
    let skipped = cap.dropped() - dropped_before;
    drop(cap);
    let stats = step.observer().stats();
    if let Some(p) = &a.csv {
        out.bytes(p, csv.as_bytes())?;
    }
    if let Some(mut r) = rec {
        // the stop, as the cart confirmed it
        let t = clock();
        r.write(seconds_to_ns(t), &msg::Command { stop: Some(stopped.is_ok()), reason: Some(reason.to_string()), ..msg::Command::force(t, 0.0, None) })?;
        r.finish()?;
    }
    out.commit()?;
    // a watchdog's stop in words: which tags went unseen
    let detail = match &reason {
        StopReason::Watchdog { silent_s } => {
            let now = clock();
            let recent: std::collections::BTreeSet<u32> = last_seen.iter().filter(|(_, t)| now - **t <= *silent_s).map(|(i, _)| *i).collect();
            super::check::unseen_tags(&rig, &recent).map(|w| format!(": {w} for {:.0} ms", silent_s * 1e3)).unwrap_or_default()
        }
        _ => String::new(),
    };
    let written: Vec<String> = [&a.csv, &a.mcap].into_iter().flatten().map(|p| p.display().to_string()).collect();
    let written = if written.is_empty() { String::new() } else { format!("; wrote {}", written.join(" and ")) };
    latencies.sort_by(f64::total_cmp);
    let p50 = latencies.get(latencies.len() / 2).copied().unwrap_or(f64::NAN);
    // the stop's reason once: here when normal, in the error line when not
    eprintln!(
        "live: {frames} frames ({}), {} stale frames dropped, frame-to-command latency p50 {p50:.2} ms, {} late readings replayed{written}{}",
        if stamps { "capture-stamped" } else { "stamped on arrival" },
        skipped,
        stats.replayed,
        match (motors_off, reason.is_normal()) {
            (true, true) => format!("; recorded with the motors off: {reason}"),
            (false, true) => format!("; motors stopped: {reason}"),
            (true, false) => "; recorded with the motors off".to_string(),
            (false, false) => String::new(),
        },
    );
    if let Some(s) = cart.link_summary() {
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
    let rig_arg = match &a.rig {
        Some(p) => format!(" --rig {}", p.display()),
        None => String::new(),
    };
    let next = format!("`pendulum live --camera {}{rig_arg} --cart {}`: the motors start at once, so hold the rod upright, start it, and let go", a.camera, a.cart);
    match check.map(|c| c.verdict(&next)) {
        Some(Ok(v)) => {
            println!("{v}");
            Ok(())
        }
        Some(Err(e)) => bail!("{e}"),
        None => Ok(()),
    }
}

/// The excitation servo's stiffness, N/m: a 0.1 m error asks for 4 N.
const EXCITE_KP_N_M: f64 = 40.0;
/// Its damping, N·s/m (about critical for the NXT cart's 0.85 kg).
const EXCITE_KD_N_S_M: f64 = 10.0;
/// Its force limit, N.
const EXCITE_MAX_N: f64 = 10.0;

/// `AMP_M@HZ[+HZ…]`: the cart's x follows AMP_M·sin(2π·HZ·t), or the sum
/// of one sine per HZ, each AMP_M/n (two tones separate the rod's reaction
/// from the cart's mass, for `calibrate plant`).
fn parse_excite(spec: &str) -> Result<(f64, Vec<f64>)> {
    let err = || anyhow::anyhow!("bad --excite `{spec}`: expected AMP_M@HZ[+HZ…] with 0 < AMP_M ≤ 0.3 and each 0 < HZ ≤ 5, e.g. 0.05@1 or 0.06@0.5+1.2");
    let (a, f) = spec.split_once('@').ok_or_else(err)?;
    let amp: f64 = a.trim().parse().map_err(|_| err())?;
    let tones: Vec<f64> = f.split('+').map(|h| h.trim().parse::<f64>()).collect::<std::result::Result<_, _>>().map_err(|_| err())?;
    if !(amp > 0.0 && amp <= 0.3 && tones.iter().all(|hz| *hz > 0.0 && *hz <= 5.0)) {
        return Err(err());
    }
    Ok((amp, tones))
}
