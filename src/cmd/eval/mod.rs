//! `pendulum eval`: the tracker against ground truth, beside the simulated
//! 1° angle sensor, per dataset (an MCAP, or a folder `dataset export` wrote).

mod one;

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use crate::cli::EvalArgs;
use crate::report::EvalReport;
use crate::plot::{Panel, Series};

use super::eval_input::is_export;
use one::eval_one;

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
            let true_rig = v.true_rig_theta_deg;
            println!("| {} | {} | {} | {} / {} |", r.name, fixed(v.theta_deg.smoothed.rms, 4), fixed(true_rig.map_or(f64::NAN, |t| t.rms), 4), fixed(v.theta_deg.smoothed.max, 4), fixed(true_rig.map_or(f64::NAN, |t| t.max), 4));
        }
        println!();
    }
    if a.json {
        let v: Vec<&EvalReport> = rows.iter().map(|r| &r.report).collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("| dataset | detection | θ RMS (°) | θ bias (°) | θ p99 (°) | θ max (°) | > 1° | causal θ RMS (°), lag (ms) | ω RMS smoothed / causal / finite diff. (°/s) | x RMS (mm) | t error RMS / max (ms) | latency p50 / p99 (ms) | angle sensor θ RMS / max (°), > 1° | valid on hidden frames |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let v = &r.report;
        let (th, om) = (&v.theta_deg, &v.omega_deg_s);
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {}, {} | {} / {} / {} | {} | {} / {} | {} / {} | {} / {}, {} | {} |",
            r.name,
            v.detection_rate.filter(|d| d.is_finite()).map_or("—".into(), |d| format!("{:.2} %", 100.0 * d)),
            fixed(th.smoothed.rms, 4),
            fixed(v.theta_bias_deg, 4),
            fixed(th.smoothed.p99, 4),
            fixed(th.smoothed.max, 4),
            th.smoothed.over_1deg,
            fixed(th.causal.rms, 4),
            fixed(v.causal_lag_ms, 2),
            fixed(om.smoothed_rms, 2),
            fixed(om.causal_rms, 2),
            fixed(om.finite_difference_rms, 2),
            fixed(v.x_mm_rms, 3),
            fixed(v.t_err_ms.rms, 3),
            fixed(v.t_err_ms.max, 3),
            fixed(v.latency_ms.p50, 3),
            fixed(v.latency_ms.p99, 3),
            fixed(v.angle_sensor_deg.rms, 3),
            fixed(v.angle_sensor_deg.max, 3),
            v.angle_sensor_deg.over_1deg,
            v.valid_on_hidden_frames,
        );
    }
    if a.per_tag {
        println!("\n| dataset | tag | s (m) | at rest: θ mean / RMS (°), frames | swinging fast: θ mean / RMS (°), frames |\n|---|---|---|---|---|");
        for (r, t) in rows.iter().flat_map(|r| r.report.per_tag_theta_deg.iter().flatten().map(move |t| (r, t))) {
            let (a, f) = (t.at_rest, t.fast);
            println!("| {} | {} | {:.3} | {} / {}, {} | {} / {}, {} |", r.name, t.id, t.s_m, fixed(a.mean, 4), fixed(a.rms, 4), a.n, fixed(f.mean, 4), fixed(f.rms, 4), f.n);
        }
    }
    Ok(())
}

/// `d` decimals, or — for a number that is not finite (null in the JSON).
fn fixed(v: f64, d: usize) -> String {
    if v.is_finite() {
        format!("{v:.d$}")
    } else {
        "—".into()
    }
}
