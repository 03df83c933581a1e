//! `pendulum sim`: simulation runs with CSV, JSON, MCAP and plot outputs.
//! The flags are checked into a loop's spec ([`checks`]), the loop runs
//! ([`run_loop`], its recording streamed by [`stream`]) and reports
//! ([`report`]); [`args`] turns the command line's words into parts that
//! `compare`, `sweep`, `live` and the prediction share.

mod args;
mod checks;
mod report;
mod run_loop;
mod stream;

use anyhow::{Context, Result};
use pendulum_control::metrics::{summarize, StepInfoConfig};
use pendulum_control::sim::DEFAULT_TRACK_HALF_LENGTH_M;

pub use args::{build_controller, dither, parse_disturbance, CameraArgs, SensorChoice};
pub use report::{largest_impulse, recovered, trajectory_csv};
pub use run_loop::{run_loop, LoopSpec};

use crate::cli::{ControllerKind, SensorKind, SimArgs};
use crate::report::{FaultRow, ObserverRow};

pub fn run(a: &SimArgs) -> Result<()> {
    let mut inputs = Vec::new();
    inputs.extend(a.plant.params.as_deref().map(|p| ("--params", p)));
    inputs.extend(a.engine.as_deref().map(|p| ("--engine", p)));
    let outputs: Vec<(&str, &std::path::Path)> =
        [("--csv", &a.csv), ("--json", &a.json), ("--mcap", &a.mcap), ("--plot", &a.plot)].into_iter().filter_map(|(f, p)| p.as_deref().map(|p| (f, p))).collect();
    crate::io::refuse_overwrite(&inputs, &outputs)?;
    for (_, p) in &outputs {
        crate::io::check_output_dir(p)?;
    }
    let (preset, model) = super::plant_model(&a.plant)?;
    let (params, tuning) = (model.params, model.tuning());
    let (spec, disturbances) = checks::loop_spec(a, params, tuning, model.motor)?;
    let ticks = (a.duration * a.rate).round() as u64;
    // every output to a temporary; renamed into place only when all are
    // complete (the recording is written as the run goes)
    let mut out = crate::io::Outputs::default();
    let staged = a.mcap.as_ref().map(|p| out.stage(p).map(|s| (s, p.as_path()))).transpose()?;
    let spec = LoopSpec { mcap: staged.as_ref().map(|(s, p)| (s.as_path(), *p)), ..spec };
    let bar = (a.sensor == SensorKind::Vision).then(|| crate::progress::bar(ticks, "simulating with the camera in the loop"));
    let run = run_loop(&spec, bar.as_ref())?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let samples = &run.samples;

    let track = params.track_half_length_m.unwrap_or(DEFAULT_TRACK_HALF_LENGTH_M);
    let times: Vec<f64> = disturbances.iter().map(|d| d.at_s).collect();
    let summary = summarize(samples, a.theta0, &times, track, &StepInfoConfig::default());
    let sensor_name = if a.controller == ControllerKind::None { "none" } else { a.sensor.name() };
    let mut report = report::sim_report(&preset, a, sensor_name, &summary, samples);
    if let Some(v) = &run.vision {
        let st = v.stats();
        report.frames = Some(st.frames);
        report.frames_valid = Some(st.frames_valid);
        report.frames_delivered = Some(st.delivered);
        report.blur_subframes_mean = Some(st.subframes as f64 / st.frames.max(1) as f64);
        report.camera_fps = Some(a.camera_fps);
        report.camera_latency_ms = Some(v.latency_s() * 1e3);
        report.drop_rate = Some(a.drop_rate);
    }
    report.stop_reason = run.stop_reason.clone();
    report.observer = run.observer.map(ObserverRow::from);
    for f in &run.faults {
        tracing::warn!("t = {:.2} s: {}: {}", f.t_s, f.sensor.name(), f.reason);
    }
    report.faults = run.faults.iter().map(FaultRow::from).collect();

    if let Some(path) = &a.csv {
        out.bytes(path, &trajectory_csv(samples)?)?;
    }
    if let Some(path) = &a.json {
        out.bytes(path, format!("{}\n", serde_json::to_string_pretty(&report)?).as_bytes())?;
    }
    if let Some(path) = &a.plot {
        let title = format!("{} · {} · {}", preset, a.controller.name(), sensor_name);
        crate::plot::trajectory(&out.stage(path)?, &title, samples).with_context(|| format!("cannot write {}", path.display()))?;
    }
    out.commit()?;
    report::print_summary(&report);
    Ok(())
}

