//! `pendulum eval`: the tracker against ground truth, beside the simulated
//! 1° angle sensor, per dataset (an MCAP, or a folder `dataset export` wrote).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Result};
use pendulum_vision::tracker::Tracker;
use serde_json::{json, Value};

use crate::cli::EvalArgs;
use crate::io::json_f64;
use crate::plot::{Panel, Series};

use super::eval_input::{is_export, EvalInput};

/// Error statistics of one signal, in its display unit.
#[derive(Debug, Clone, Copy, Default)]
pub struct ErrorStats {
    pub n: usize,
    pub rms: f64,
    pub p99: f64,
    pub max: f64,
    pub over_1: usize,
}

pub fn stats(errors: &[f64], threshold: f64) -> ErrorStats {
    let mut a: Vec<f64> = errors.iter().map(|e| e.abs()).filter(|e| e.is_finite()).collect();
    if a.is_empty() {
        return ErrorStats { n: 0, rms: f64::NAN, p99: f64::NAN, max: f64::NAN, over_1: 0 };
    }
    a.sort_by(f64::total_cmp);
    let n = a.len();
    let rms = (a.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
    let p99 = a[((0.99 * (n - 1) as f64).round() as usize).min(n - 1)];
    ErrorStats { n, rms, p99, max: a[n - 1], over_1: a.iter().filter(|e| **e > threshold).count() }
}

/// Mean of the finite values (NaN when there are none).
fn mean(v: &[f64]) -> f64 {
    let a: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if a.is_empty() {
        f64::NAN
    } else {
        a.iter().sum::<f64>() / a.len() as f64
    }
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut a: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if a.is_empty() {
        return f64::NAN;
    }
    a.sort_by(f64::total_cmp);
    a[((q * (a.len() - 1) as f64).round() as usize).min(a.len() - 1)]
}

fn datasets(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() && is_export(p) {
            out.push(p.clone());
        } else if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
            v.sort();
            if v.is_empty() {
                bail!("{}: no .mcap datasets in this folder, and no gt.csv with rig.toml", p.display());
            }
            out.extend(v);
        } else if p.exists() {
            out.push(p.clone());
        } else {
            bail!("{}: no such file or folder", p.display());
        }
    }
    Ok(out)
}

struct Row {
    name: String,
    report: Value,
    theta_err_series: Vec<(f64, f64)>,
}

fn eval_one(path: &Path, a: &EvalArgs) -> Result<Row> {
    let (mut input, true_rig, preset, total) = EvalInput::open(path, a.fps)?;
    let rig = match &a.rig {
        Some(r) => super::load_rig(r)?,
        None => true_rig.clone(),
    };
    // one pass gives both: the smoothed output and the causal filter values
    let cfg = super::tracker_config(&a.tracker);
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
    if let Some(line) = super::fit_failure_line(&tracker, truths.len()) {
        eprintln!("{}: {line}", path.display());
    }
    if truths.is_empty() {
        bail!("{}: no frames", path.display());
    }
    let visible = truths.iter().filter(|t| t.visible).count();
    let detected_visible = ests.iter().zip(&truths).filter(|(e, t)| t.visible && e.valid).count();
    let (mut th_s, mut th_c, mut th_raw, mut w_s, mut w_c, mut x_e, mut sens) = (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut invisible_valid = 0;
    let mut invisible_err = Vec::new();
    let mut series = Vec::new();
    for (e, t) in ests.iter().zip(&truths) {
        let s = t.state;
        if let Some((_, th)) = sensor[e.frame] {
            sens.push((th - s.theta_rad).to_degrees());
        }
        if !e.valid {
            // no measurement: a gap in the plotted line, not a straight line across
            series.push((e.t_s, f64::NAN));
            continue;
        }
        let m = e.measurement.as_ref().map_or(f64::NAN, |m| m.theta_rad);
        if !t.visible {
            invisible_valid += 1;
            invisible_err.push((m - s.theta_rad).to_degrees());
        }
        th_s.push((e.theta_rad - s.theta_rad).to_degrees());
        th_c.push((e.causal.0 - s.theta_rad).to_degrees());
        th_raw.push((m - s.theta_rad).to_degrees());
        w_s.push((e.omega_rad_s - s.omega_rad_s).to_degrees());
        w_c.push((e.causal.1 - s.omega_rad_s).to_degrees());
        x_e.push((e.x_m - s.x_m) * 1e3);
        series.push((e.t_s, (e.theta_rad - s.theta_rad).to_degrees()));
    }
    // finite-difference ω from consecutive raw measurements (central where possible)
    let mut w_fd = Vec::new();
    for k in 1..ests.len().saturating_sub(1) {
        let (p, q) = (&ests[k - 1], &ests[k + 1]);
        if let (Some(mp), Some(mq)) = (&p.measurement, &q.measurement) {
            let w = (mq.theta_rad - mp.theta_rad) / (q.t_s - p.t_s);
            w_fd.push((w - truths[k].state.omega_rad_s).to_degrees());
        }
    }
    // causal lag: the time shift τ that best explains causal − truth ≈ −τ·ω
    let (mut num, mut den) = (0.0, 0.0);
    for (e, t) in ests.iter().zip(&truths) {
        if e.valid && e.causal.0.is_finite() {
            num += (e.causal.0 - t.state.theta_rad) * t.state.omega_rad_s;
            den += t.state.omega_rad_s * t.state.omega_rad_s;
        }
    }
    let lag_ms = if den > 0.0 { -num / den * 1e3 } else { f64::NAN };
    let frame_ms = if truths.len() > 1 { (truths[truths.len() - 1].t_s - truths[0].t_s) / (truths.len() - 1) as f64 * 1e3 } else { f64::NAN };
    let one = |v: &[f64]| stats(v, 1.0);
    let to_json = |s: ErrorStats| json!({"n": s.n, "rms": json_f64(s.rms), "p99": json_f64(s.p99), "max": json_f64(s.max), "over_1deg": s.over_1});
    let name = if path.is_dir() { path.file_name() } else { path.file_stem() }.and_then(|s| s.to_str()).unwrap_or("dataset").to_string();
    let report = json!({
        "dataset": path.display().to_string(),
        "preset": preset,
        "frames": truths.len(),
        "visible_frames": visible,
        "detection_rate": if visible > 0 { json_f64(detected_visible as f64 / visible as f64) } else { Value::Null },
        "valid_on_hidden_frames": invisible_valid,
        "hidden_frames_theta_err_max_deg": json_f64(stats(&invisible_err, 1.0).max),
        "theta_deg": {"smoothed": to_json(one(&th_s)), "causal": to_json(one(&th_c)), "raw_fit": to_json(one(&th_raw))},
        "omega_deg_s": {"smoothed_rms": json_f64(one(&w_s).rms), "causal_rms": json_f64(one(&w_c).rms), "finite_difference_rms": json_f64(one(&w_fd).rms)},
        "x_mm_rms": json_f64(one(&x_e).rms),
        "theta_bias_deg": json_f64(mean(&th_s)),
        "t_err_ms": {"rms": json_f64(one(&t_err).rms), "max": json_f64(one(&t_err).max), "mean": json_f64(mean(&t_err))},
        "cart_offsets_mm": tracker.cart_offsets().iter().map(|o| o.map_or(Value::Null, |o| json!({"offset": json_f64(o.offset_m * 1e3), "std": json_f64(o.var_m2.sqrt() * 1e3)}))).collect::<Vec<_>>(),
        "causal_lag_ms": json_f64(lag_ms),
        "frame_interval_ms": json_f64(frame_ms),
        "latency_ms": {"p50": json_f64(percentile(&latency, 0.5)), "p99": json_f64(percentile(&latency, 0.99))},
        "full_frame_searches": tracker.full_frame_searches(),
        "angle_sensor_deg": to_json(one(&sens)),
        "true_rig_theta_deg": if a.rig.is_some() { to_json(one(&true_rig_theta)) } else { Value::Null },
    });
    Ok(Row { name, report, theta_err_series: series })
}

pub fn run(a: &EvalArgs) -> Result<()> {
    super::check_tracker_args(&a.tracker)?;
    let files = datasets(&a.datasets)?;
    if let Some(plot) = &a.plot {
        let mut inputs: Vec<(&str, &Path)> = files.iter().map(|f| ("DATASET", f.as_path())).collect();
        inputs.extend(a.rig.as_deref().map(|r| ("--rig", r)));
        crate::io::refuse_overwrite(&inputs, &[("--plot", plot.as_path())])?;
        crate::io::require_extension(plot, &["svg", "png"], "--plot")?;
        crate::io::check_output_dir(plot)?;
    }
    let mut rows = Vec::new();
    for f in &files {
        rows.push(eval_one(f, a)?);
    }
    if let Some(p) = &a.plot {
        let panels: Vec<Panel> = rows.iter().map(|r| Panel { y_label: format!("{} θ error (deg)", r.name), series: vec![Series { name: "smoothed − truth".into(), points: r.theta_err_series.clone() }] }).collect();
        crate::plot::stacked(p, "tracker θ error against ground truth", "t (s)", &panels)?;
    }
    if a.rig.is_some() && !a.json {
        println!("| dataset | θ RMS with --rig (°) | θ RMS with the true rig (°) | θ max with --rig / true (°) |");
        println!("|---|---|---|---|");
        for r in &rows {
            let v = &r.report;
            let f = |x: &Value| x.as_f64().map_or("—".into(), |x| format!("{x:.4}"));
            println!("| {} | {} | {} | {} / {} |", r.name, f(&v["theta_deg"]["smoothed"]["rms"]), f(&v["true_rig_theta_deg"]["rms"]), f(&v["theta_deg"]["smoothed"]["max"]), f(&v["true_rig_theta_deg"]["max"]));
        }
        println!();
    }
    if a.json {
        let v: Vec<&Value> = rows.iter().map(|r| &r.report).collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let f = |v: &Value, d: usize| v.as_f64().map_or("—".into(), |x| format!("{x:.d$}"));
    println!("| dataset | detection | θ RMS (°) | θ bias (°) | θ p99 (°) | θ max (°) | > 1° | causal θ RMS (°), lag (ms) | ω RMS smoothed / causal / finite diff. (°/s) | x RMS (mm) | t error RMS / max (ms) | latency p50 / p99 (ms) | angle sensor θ RMS / max (°), > 1° | valid on hidden frames |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let v = &r.report;
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {}, {} | {} / {} / {} | {} | {} / {} | {} / {} | {} / {}, {} | {} |",
            r.name,
            v["detection_rate"].as_f64().map_or("—".into(), |d| format!("{:.2} %", 100.0 * d)),
            f(&v["theta_deg"]["smoothed"]["rms"], 4),
            f(&v["theta_bias_deg"], 4),
            f(&v["theta_deg"]["smoothed"]["p99"], 4),
            f(&v["theta_deg"]["smoothed"]["max"], 4),
            v["theta_deg"]["smoothed"]["over_1deg"],
            f(&v["theta_deg"]["causal"]["rms"], 4),
            f(&v["causal_lag_ms"], 2),
            f(&v["omega_deg_s"]["smoothed_rms"], 2),
            f(&v["omega_deg_s"]["causal_rms"], 2),
            f(&v["omega_deg_s"]["finite_difference_rms"], 2),
            f(&v["x_mm_rms"], 3),
            f(&v["t_err_ms"]["rms"], 3),
            f(&v["t_err_ms"]["max"], 3),
            f(&v["latency_ms"]["p50"], 3),
            f(&v["latency_ms"]["p99"], 3),
            f(&v["angle_sensor_deg"]["rms"], 3),
            f(&v["angle_sensor_deg"]["max"], 3),
            v["angle_sensor_deg"]["over_1deg"],
            v["valid_on_hidden_frames"],
        );
    }
    Ok(())
}
