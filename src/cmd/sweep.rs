//! `pendulum sweep` and `pendulum demo`: the camera in the loop.

use std::path::Path;

use anyhow::{bail, Result};
use pendulum_control::metrics::{summarize, StepInfoConfig};
use pendulum_control::observer::ObserverConfig;
use pendulum_control::plant::State;
use pendulum_control::sim::{Disturbance, DisturbanceKind, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_sim::vision_loop::MAX_TRANSFER_S;

use super::sim::{run_loop, CameraArgs, LoopSpec, SensorChoice};
use crate::cli::{ControllerKind, PlantArgs, SensorKind, SimArgs, SweepArgs};
use crate::report::SweepRow;

const CONTROLLERS: [ControllerKind; 5] = [ControllerKind::Pd, ControllerKind::Pid, ControllerKind::Fuzzy, ControllerKind::FuzzyPid, ControllerKind::FuzzyPidPaper];

/// The main job's settings: the `paper` cart-pole, fuzzy-PID, a webcam-like
/// camera in the loop (60 fps, 2 ms exposure, 39 ms transfer: 40 ms from
/// mid-exposure to arrival, 5 % of frames lost), 20 s from 5°, with ±0.5 N·s
/// impulses at 7 s and 14 s.
pub fn demo_args(out: &Path, plant: PlantArgs) -> SimArgs {
    SimArgs {
        plant,
        controller: ControllerKind::FuzzyPid,
        sensor: SensorKind::Vision,
        duration: 20.0,
        theta0: 0.0873,
        disturbance: vec!["impulse:0.5@7".into(), "impulse:-0.5@14".into()],
        rate: 100.0,
        dt: 1e-3,
        camera_fps: 60.0,
        exposure_ms: 2.0,
        transfer_ms: 39.0,
        readout_ms: 0.0,
        drop_rate: 0.05,
        no_encoder: false,
        encoder_slip: None,
        encoder_step_mm: 1e3 * pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT,
        gate_sigma: pendulum_control::observer::DEFAULT_GATE_SIGMA,
        actuator_gain: 1.0,
        battery: None,
        battery_ohm: None,
        gain_walk: 0.0,
        dither: 0.0,
        dither_hold_ms: 1e3 * pendulum_control::step::DEFAULT_DITHER_HOLD_S,
        encoder_walk: pendulum_control::observer::DEFAULT_ENCODER_WALK_M2_S,
        command_delay_ms: 0.0,
        seed: 0,
        sensor_offset_deg: 0.0,
        engine: None,
        no_position_loop: false,
        force_noise: pendulum_control::observer::DEFAULT_FORCE_NOISE_N2_S,
        csv: Some(out.join("run.csv")),
        json: Some(out.join("summary.json")),
        mcap: Some(out.join("run.mcap")),
        plot: Some(out.join("run.svg")),
    }
}

pub fn demo(out: &Path, plant: PlantArgs) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", out.display()))?;
    super::sim::run(&demo_args(out, plant))?;
    println!("wrote {0}/run.mcap (open it in Foxglove), {0}/run.svg, {0}/summary.json, {0}/run.csv", out.display());
    Ok(())
}

pub fn run(a: &SweepArgs) -> Result<()> {
    if a.fps.iter().any(|f| !(*f > 0.0 && *f <= 1000.0)) {
        bail!("--fps must be in (0, 1000] Hz, got {:?}", a.fps);
    }
    if a.transfer_ms.iter().any(|l| !(*l >= 0.0 && *l <= MAX_TRANSFER_S * 1e3)) {
        // clap does not say which of the flag's names was typed: the user's own words name it
        let typed = if std::env::args().any(|x| x == "--latency-ms" || x.starts_with("--latency-ms=")) { "--latency-ms" } else { "--transfer-ms" };
        bail!("{typed} must be in [0, {}] ms (the observer keeps 500 ms of readings), got {:?}", MAX_TRANSFER_S * 1e3, a.transfer_ms);
    }
    if !(a.duration >= 2.0 && a.duration <= 600.0) {
        bail!("--duration must be in [2, 600] s, got {}", crate::io::csv_f64(a.duration));
    }
    if !(0.0..1.0).contains(&a.drop_rate) {
        bail!("--drop-rate must be in [0, 1), got {}", crate::io::csv_f64(a.drop_rate));
    }
    let (_, params, tuning) = super::plant_and_gains(&a.plant)?;
    let mut rows = Vec::new();
    let total = (CONTROLLERS.len() * a.fps.len() * a.transfer_ms.len()) as u64;
    let bar = crate::progress::bar(total, "sweeping");
    for kind in CONTROLLERS {
        for &fps in &a.fps {
            for &lat in &a.transfer_ms {
                // exposure: 2 ms, or the whole frame interval when shorter
                let exposure_ms = (1000.0 / fps).min(2.0);
                let cam = CameraArgs { fps, exposure_ms, transfer_ms: lat, readout_ms: 0.0, drop_rate: a.drop_rate, seed: 0, record: false, encoder: true, encoder_step_m: pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT, encoder_slip: None, encoder_link: pendulum_control::cart::EncoderLink::EachTick };
                let cfg = SimConfig {
                    duration_s: a.duration,
                    initial: State::at_angle(0.0873),
                    disturbances: vec![Disturbance { kind: DisturbanceKind::Impulse { n_s: 0.5 }, at_s: 0.5 * a.duration }],
                    ..SimConfig::default()
                };
                let spec = LoopSpec { params, cfg, controller: kind, engine: None, tuning, position_loop: true, sensor: SensorChoice::Vision(cam), observer: ObserverConfig::default(), dither: Default::default(), safety: None, mcap: None };
                let run = run_loop(&spec, None)?;
                let latency_ms = run.vision.as_ref().map_or(f64::NAN, |v| v.latency_s() * 1e3);
                let s = summarize(&run.samples, 0.0873, &[0.5 * a.duration], DEFAULT_TRACK_HALF_LENGTH_M, &StepInfoConfig::default());
                rows.push(SweepRow { balanced: s.balanced, controller: kind.name().to_string(), fps, latency_ms, theta_rms_deg: s.theta_rms_deg, transfer_ms: lat });
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!("θ RMS (°) with the camera and the cart encoder in the loop, {:.0} % of frames dropped; ✗ = fell or left the track. Columns: transfer after the exposure (latency = half the exposure + transfer).\n", a.drop_rate * 100.0);
    let mut header = String::from("| controller | fps |");
    for l in &a.transfer_ms {
        header += &format!(" +{l} ms |");
    }
    println!("{header}");
    println!("|---|---|{}", "---|".repeat(a.transfer_ms.len()));
    // the runs above went through the transfers innermost: one line each
    for line_rows in rows.chunks(a.transfer_ms.len()) {
        let mut line = format!("| {} | {} |", line_rows[0].controller, line_rows[0].fps);
        for r in line_rows {
            line += &if r.balanced { format!(" {:.3} |", r.theta_rms_deg) } else { " ✗ |".to_string() };
        }
        println!("{line}");
    }
    Ok(())
}
