//! One dataset evaluated: tracked, paired with its truth, and reported.

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Result};
use pendulum_datasets::eval::{per_tag_theta, ErrorStats, EvalFrames, TrackerReport, ANGLE_THRESHOLD_DEG};
use pendulum_vision::tracker::Tracker;

use crate::cli::EvalArgs;
use crate::report::{EvalReport, OffsetRow, OmegaRow, Percentiles, StampRow, TagThetaRow, ThetaRow};

use super::super::eval_input::EvalInput;

pub(super) struct Row {
    pub name: String,
    pub report: EvalReport,
    pub theta_err_series: Vec<(f64, f64)>,
}

pub(super) fn eval_one(path: &Path, a: &EvalArgs) -> Result<Row> {
    let (mut input, true_rig, preset, total) = EvalInput::open(path, a.fps)?;
    let rig = match &a.rig {
        Some(r) => super::super::load_rig(r)?,
        None => true_rig.clone(),
    };
    // one pass gives both: the smoothed output and the causal filter values
    // blur-aware detection knows the dataset's exposure
    let cfg = pendulum_vision::tracker::TrackerConfig { exposure_s: if a.tracker.no_deblur { Some(0.0) } else { input.exposure_s(&true_rig) }, ..super::super::tracker_config(&a.tracker) };
    let fit_cfg = cfg.fit.clone();
    let mut tracker = Tracker::new(&rig, cfg.clone())?;
    // with --rig, the dataset's true rig runs beside it on the same frames
    let mut reference = match &a.rig {
        Some(_) => Some(Tracker::new(&true_rig, cfg)?),
        None => None,
    };
    let mut ref_errors = Vec::new();
    let bar = crate::progress::bar(total, &format!("eval {}", path.file_name().and_then(|n| n.to_str()).unwrap_or("")));
    let mut truths = Vec::new();
    let mut sensor = Vec::new();
    let mut latency = Vec::new();
    let mut ests = Vec::new();
    let mut t_err = Vec::new();
    while let Some(f) = input.next(path) {
        let f = f?;
        let frame = f.frame;
        truths.push(f.truth);
        sensor.push(f.angle_sensor);
        t_err.push((frame.t_s - f.truth.t_s) * 1e3);
        let start = Instant::now();
        let out = tracker.process(&frame)?;
        latency.push(start.elapsed().as_secs_f64() * 1e3);
        ests.extend(out);
        if let Some(r) = reference.as_mut() {
            ref_errors.extend(r.process(&frame)?.into_iter().map(|e| (e.frame, e.valid, e.theta_rad)));
        }
        bar.set_position(truths.len() as u64);
    }
    ests.extend(tracker.flush());
    if let Some(r) = reference.as_mut() {
        ref_errors.extend(r.flush().into_iter().map(|e| (e.frame, e.valid, e.theta_rad)));
    }
    let true_rig_theta: Vec<f64> = ref_errors.iter().filter(|e| e.1).map(|e| (e.2 - truths[e.0].state.theta_rad).to_degrees()).collect();
    bar.finish_and_clear();
    if let Some(line) = tracker.fit_failure_summary(truths.len()) {
        eprintln!("{}: {line}", path.display());
    }
    if truths.is_empty() {
        bail!("{}: no frames", path.display());
    }
    let r = TrackerReport::compute(&EvalFrames { estimates: &ests, truths: &truths, angle_sensor: &sensor, stamp_error_ms: &t_err, latency_ms: &latency });
    let name = if path.is_dir() { path.file_name() } else { path.file_stem() }.and_then(|s| s.to_str()).unwrap_or("dataset").to_string();
    let report = EvalReport {
        angle_sensor_deg: r.angle_sensor_deg.into(),
        cart_offsets_mm: tracker.cart_offsets().iter().map(|o| o.map(|o| OffsetRow { offset: o.offset_m * 1e3, std: o.var_m2.sqrt() * 1e3 })).collect(),
        causal_lag_ms: r.causal_lag_ms,
        dataset: path.display().to_string(),
        detection_rate: r.detection_rate,
        edge_tracked_frames: tracker.edge_tracked_frames(),
        frame_interval_ms: r.frame_interval_ms,
        frames: r.frames,
        full_frame_searches: tracker.full_frame_searches(),
        hidden_frames_theta_err_max_deg: r.hidden_frames_theta_err_max_deg,
        latency_ms: Percentiles { p50: r.latency_p50_ms, p99: r.latency_p99_ms },
        per_tag_theta_deg: a.per_tag.then(|| per_tag_theta(&rig, &ests, &truths, &fit_cfg).iter().map(TagThetaRow::from).collect()),
        omega_deg_s: OmegaRow { causal_rms: r.omega_causal_rms_deg_s, finite_difference_rms: r.omega_finite_difference_rms_deg_s, smoothed_rms: r.omega_smoothed_rms_deg_s },
        preset,
        t_err_ms: StampRow { max: r.stamp_error_ms.max, mean: r.stamp_error_mean_ms, rms: r.stamp_error_ms.rms },
        theta_bias_deg: r.theta_bias_deg,
        theta_deg: ThetaRow { causal: r.theta_causal_deg.into(), raw_fit: r.theta_raw_fit_deg.into(), smoothed: r.theta_smoothed_deg.into() },
        true_rig_theta_deg: a.rig.is_some().then(|| ErrorStats::of(&true_rig_theta, ANGLE_THRESHOLD_DEG).into()),
        valid_on_hidden_frames: r.valid_on_hidden_frames,
        visible_frames: r.visible_frames,
        x_mm_rms: r.x_rms_mm,
    };
    Ok(Row { name, report, theta_err_series: r.theta_err_series_deg })
}

