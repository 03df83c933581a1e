//! `pendulum live`: capture on its own thread (the newest frame wins),
//! track and control on every frame, command the cart, stop safely.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use opencv::prelude::*;
use pendulum_control::cart::{SafetyConfig, StopReason, Supervisor};
use pendulum_control::controller::{Measurement, PositionLoop};
use pendulum_control::cart::{CartReading, ReadingKind};
use pendulum_datasets::recording::{seconds_to_ns, Recorder, ANGLE_SENSOR, COMMAND, ENCODER, ESTIMATE};
use pendulum_vision::source::{Frame, FrameSource, VideoSource};
use pendulum_vision::tracker::{Tracker, TrackerConfig};
use serde_json::json;

use crate::cli::LiveArgs;
use crate::io::{csv_f64, json_f64, write_output};

/// The newest captured frame, replaced by each new one.
struct Slot {
    frame: Mutex<Option<(Frame, Instant)>>,
    ready: Condvar,
    ended: AtomicBool,
    stale: AtomicUsize,
}

fn capture(spec: String, fps: Option<f64>, slot: Arc<Slot>, stop: Arc<AtomicBool>, opened: std::sync::mpsc::Sender<Result<(), String>>) {
    let mut src = match VideoSource::open_camera(&spec, fps) {
        Ok(s) => {
            let _ = opened.send(Ok(()));
            s
        }
        Err(e) => {
            let _ = opened.send(Err(e.to_string()));
            return;
        }
    };
    while !stop.load(Ordering::Relaxed) {
        match src.next_frame() {
            Some(Ok(f)) => {
                let now = Instant::now();
                let mut g = slot.frame.lock().unwrap_or_else(|p| p.into_inner());
                if g.replace((f, now)).is_some() {
                    slot.stale.fetch_add(1, Ordering::Relaxed);
                }
                slot.ready.notify_one();
            }
            _ => break,
        }
    }
    slot.ended.store(true, Ordering::Relaxed);
    slot.ready.notify_one();
}

pub fn run(a: &LiveArgs) -> Result<()> {
    let rig = super::load_rig(&a.rig)?;
    let safety = SafetyConfig { theta_limit_rad: a.theta_limit_deg.to_radians(), track_limit_m: a.track_limit_m, watchdog_s: a.watchdog_ms * 1e-3 };
    if !(safety.theta_limit_rad > 0.0 && safety.track_limit_m > 0.0 && safety.watchdog_s > 0.0) {
        bail!("--theta-limit-deg, --track-limit-m and --watchdog-ms must be positive");
    }
    let mut controller = super::sim::build_controller(a.controller, Some(PositionLoop::default()), a.engine.as_deref())?.context("--controller none cannot balance a cart")?;
    let mut tracker = Tracker::new(&rig, TrackerConfig { smoother_lag: 0, ..TrackerConfig::default() })?;
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)).context("cannot install the Ctrl-C/SIGTERM handler")?;
    }
    // 1. the camera, on its own thread
    let slot = Arc::new(Slot { frame: Mutex::new(None), ready: Condvar::new(), ended: AtomicBool::new(false), stale: AtomicUsize::new(0) });
    let stop_capture = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let cap = {
        let (slot, stop, spec, fps) = (slot.clone(), stop_capture.clone(), a.camera.clone(), a.fps);
        std::thread::spawn(move || capture(spec, fps, slot, stop, tx))
    };
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => bail!("{e}"),
        Err(_) => bail!("{}: the camera did not open within 10 s", a.camera),
    }
    // 2. the first frame must match the rig, before any motor moves
    let first = wait_frame(&slot, Duration::from_secs(5)).with_context(|| format!("{}: no frame within 5 s", a.camera))?;
    if first.0.gray.cols() as u32 != rig.camera.width || first.0.gray.rows() as u32 != rig.camera.height {
        stop_capture.store(true, Ordering::Relaxed);
        bail!("rig mismatch: the camera gives {}x{} frames but {} says {}x{}", first.0.gray.cols(), first.0.gray.rows(), a.rig.display(), rig.camera.width, rig.camera.height);
    }
    // 3. the cart must answer, motors still off
    let mut cart = crate::carts::open(&a.cart)?;
    cart.connect().with_context(|| format!("cart {} does not answer", a.cart))?;
    let start = first.1;
    let mut supervisor = Supervisor::new(safety, 0.0);
    let mut rec = a.mcap.as_deref().map(Recorder::create).transpose()?;
    let view = if a.view { Some(crate::view::LiveView::start(a.view_port)?) } else { None };
    let mut csv = String::from("source_frame,t,theta,omega,x,valid,force,latency_ms\n");
    let mut pending = Some(first);
    let mut last_t: Option<f64> = None;
    let mut frames = 0usize;
    let mut latencies = Vec::new();
    let result: Result<StopReason> = (|| {
        loop {
            if interrupted.load(Ordering::SeqCst) {
                return Ok(StopReason::Signal);
            }
            let now_s = start.elapsed().as_secs_f64();
            if a.duration.is_some_and(|d| now_s >= d) {
                return Ok(StopReason::Done);
            }
            let next = pending.take().or_else(|| wait_frame(&slot, Duration::from_millis(20)));
            let Some((frame, captured)) = next else {
                if let Some(r) = supervisor.check(start.elapsed().as_secs_f64(), None) {
                    return Ok(r.clone());
                }
                cart.heartbeat()?;
                continue;
            };
            let t = (captured - start).as_secs_f64();
            let frame = Frame { t_s: t, ..frame };
            let est = tracker.process(&frame)?.pop();
            let valid = est.as_ref().is_some_and(|e| e.valid);
            let now = start.elapsed().as_secs_f64();
            let predicted = tracker.predict(now);
            let verdict = supervisor.check(now, if valid { est.as_ref().map(|e| (e.theta_rad, e.x_m.is_finite().then_some(e.x_m))) } else { None }).cloned();
            if let Some(r) = verdict {
                return Ok(r);
            }
            let dt = last_t.map_or(1.0 / 60.0, |l| (now - l).max(1e-4));
            last_t = Some(now);
            let (force, gains) = match predicted {
                Some((th, w, x, v)) if th.is_finite() => {
                    let m = Measurement { t_s: now, theta_rad: th, omega_rad_s: w.is_finite().then_some(w), x_m: x.is_finite().then_some(x), v_m_s: v.is_finite().then_some(v) };
                    let c = controller.update(&m, dt);
                    (c.force_n, c.gains)
                }
                _ => (0.0, None),
            };
            let mut command = json!({"t": now, "force": force});
            if let Some(g) = gains {
                command["gains"] = json!({"kp": g.kp, "ki": g.ki, "kd": g.kd});
            }
            cart.command(force)?;
            cart.heartbeat()?;
            let latency_ms = captured.elapsed().as_secs_f64() * 1e3;
            latencies.push(latency_ms);
            frames += 1;
            let e = est.as_ref();
            let (th, w, x) = e.map_or((f64::NAN, f64::NAN, f64::NAN), |e| (e.theta_rad, e.omega_rad_s, e.x_m));
            csv += &format!("{},{},{},{},{},{},{},{}\n", frame.index, csv_f64(t), csv_f64(th), csv_f64(w), csv_f64(x), valid as u8, csv_f64(force), csv_f64(latency_ms));
            if let Some(v) = &view {
                let mut buf = opencv::core::Vector::<u8>::new();
                if let Some(e) = est.as_ref() {
                    let annotated = super::track::annotate(&rig, &frame.gray, e)?;
                    opencv::imgcodecs::imencode(".jpg", &annotated, &mut buf, &opencv::core::Vector::new())?;
                }
                v.publish(
                    seconds_to_ns(t),
                    buf.to_vec(),
                    &json!({"t": t, "theta": json_f64(th), "omega": json_f64(w), "x": json_f64(x), "valid": valid, "latency_ms": latency_ms}),
                    &command,
                );
            }
            if let Some(r) = rec.as_mut() {
                let ns = seconds_to_ns(t);
                r.write_json(&ESTIMATE, ns, &json!({"t": t, "theta": json_f64(th), "omega": json_f64(w), "x": json_f64(x), "valid": valid, "latency_ms": latency_ms}))?;
                r.write_json(&COMMAND, seconds_to_ns(now), &command)?;
            }
            record_cart_readings(cart.readings()?, start, rec.as_mut())?;
            tracing::debug!("frame {} θ={:.3}° F={force:.2} N latency {latency_ms:.2} ms", frame.index, th.to_degrees());
        }
    })();
    // whatever happened: motors off first
    let stopped = cart.stop();
    stop_capture.store(true, Ordering::Relaxed);
    let reason = match result {
        Ok(r) => supervisor.trip(r).clone(),
        Err(e) => supervisor.trip(StopReason::Error(format!("{e:#}"))).clone(),
    };
    drop(cap);
    if let Some(p) = &a.csv {
        write_output(p, csv.as_bytes())?;
    }
    if let Some(r) = rec {
        r.finish()?;
    }
    latencies.sort_by(f64::total_cmp);
    let p50 = latencies.get(latencies.len() / 2).copied().unwrap_or(f64::NAN);
    eprintln!(
        "live: {frames} frames, {} stale frames dropped, frame-to-command latency p50 {p50:.2} ms; motors stopped: {reason}",
        slot.stale.load(Ordering::Relaxed)
    );
    if let Some(s) = cart.link_summary() {
        eprintln!("{s}");
    }
    stopped.with_context(|| "the cart did not confirm the stop")?;
    match reason {
        StopReason::Done | StopReason::Signal => Ok(()),
        StopReason::Error(e) => bail!("motors stopped: {e}"),
        r => bail!("motors stopped: {r}"),
    }
}

fn wait_frame(slot: &Slot, timeout: Duration) -> Option<(Frame, Instant)> {
    let g = slot.frame.lock().unwrap_or_else(|p| p.into_inner());
    let (mut g, _) = slot.ready.wait_timeout_while(g, timeout, |f| f.is_none() && !slot.ended.load(Ordering::Relaxed)).unwrap_or_else(|p| p.into_inner());
    g.take()
}

/// The cart's own readings, on the run's clock (seconds from the first
/// frame), to `/cart/encoder` {t, x} and `/pendulum/angle_sensor` {t, theta}.
fn record_cart_readings(readings: Vec<CartReading>, start: Instant, rec: Option<&mut Recorder>) -> Result<()> {
    let Some(rec) = rec else { return Ok(()) };
    for r in readings {
        let t = r.t.checked_duration_since(start).map_or(0.0, |d| d.as_secs_f64());
        match r.kind {
            ReadingKind::Encoder { x_m } => rec.write_json(&ENCODER, seconds_to_ns(t), &json!({"t": t, "x": x_m}))?,
            ReadingKind::AngleSensor { theta_rad } => rec.write_json(&ANGLE_SENSOR, seconds_to_ns(t), &json!({"t": t, "theta": theta_rad}))?,
        }
    }
    Ok(())
}
