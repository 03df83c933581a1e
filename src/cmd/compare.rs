//! `pendulum compare`: the controllers on the same runs, side by side, on
//! the full plant or (`--model tf`) on the paper's Θ(s)/F(s) alone.

use anyhow::{bail, Context, Result};
use pendulum_control::linear::linearise;
use pendulum_control::metrics::{summarize, RunSummary, StepInfoConfig};
use pendulum_control::observer::ObserverConfig;
use pendulum_control::plant::State;
use pendulum_control::sim::{simulate_linear, Disturbance, DisturbanceKind, Sample, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_sim::vision_loop::MAX_TRANSFER_S;

use super::sim::{build_controller, run_loop, CameraArgs, LoopSpec, SensorChoice};
use crate::cli::{CompareArgs, CompareModel, ControllerKind, SensorKind};
use crate::report::CompareRow;

const CONTROLLERS: [ControllerKind; 5] = [ControllerKind::Pd, ControllerKind::Pid, ControllerKind::Fuzzy, ControllerKind::FuzzyPid, ControllerKind::FuzzyPidPaper];
/// When the impulse starts in the impulse run and in the robustness search, s.
const IMPULSE_AT_S: f64 = 1.0;
const IMPULSE_BRACKET_N_S: f64 = 20.0;
/// Longest run compare accepts, s (a run costs ~1 ms per simulated second
/// with an ideal sensor, and real time with the camera).
const MAX_DURATION_S: f64 = 600.0;

fn run_one(a: &CompareArgs, kind: ControllerKind, theta0: f64, impulse: Option<f64>) -> Result<(RunSummary, Vec<Sample>)> {
    let (_, params, tuning) = super::plant_and_gains(&a.plant)?;
    let disturbances: Vec<Disturbance> =
        impulse.map(|n_s| Disturbance { kind: DisturbanceKind::Impulse { n_s }, at_s: IMPULSE_AT_S }).into_iter().collect();
    let cfg = SimConfig { duration_s: a.duration, initial: State::at_angle(theta0), disturbances: disturbances.clone(), ..SimConfig::default() };
    let samples = if a.model == CompareModel::Tf {
        // the paper's analysis: Θ(s)/F(s) alone, so no position loop
        let mut controller = build_controller(kind, &tuning, false, None)?.context("a controller")?;
        let mut samples = Vec::new();
        simulate_linear(&linearise(&params)?, &cfg, controller.as_mut(), &mut samples)?;
        samples
    } else {
        let sensor = match a.sensor {
            SensorKind::Ideal => SensorChoice::Ideal,
            SensorKind::AngleSensor => SensorChoice::AngleSensor { offset_deg: 0.0 },
            SensorKind::Vision => SensorChoice::Vision(CameraArgs { fps: 60.0, exposure_ms: 2.0, transfer_ms: a.transfer_ms, readout_ms: 0.0, drop_rate: a.drop_rate, seed: 0, record: false, encoder: true, encoder_step_m: pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT, encoder_slip: None, encoder_link: pendulum_control::cart::EncoderLink::EachTick }),
        };
        let spec = LoopSpec { params, cfg, controller: kind, engine: None, tuning, position_loop: true, sensor, observer: ObserverConfig::default(), dither: Default::default(), safety: None, mcap: None };
        run_loop(&spec, None)?.samples
    };
    let track = params.track_half_length_m.unwrap_or(DEFAULT_TRACK_HALF_LENGTH_M);
    let times: Vec<f64> = disturbances.iter().map(|d| d.at_s).collect();
    Ok((summarize(&samples, theta0, &times, track, &StepInfoConfig::default()), samples))
}

/// Largest impulse (N·s) the controller recovers from, by bisection.
fn max_impulse(a: &CompareArgs, kind: ControllerKind, bar: &indicatif::ProgressBar) -> Result<f64> {
    let mut runs = 0;
    let found = super::sim::largest_impulse(IMPULSE_BRACKET_N_S, a.robustness_steps, |impulse| {
        runs += 1;
        bar.inc(1);
        let (s, samples) = run_one(a, kind, 0.0, Some(impulse))?;
        Ok(super::sim::recovered(&s, &samples))
    })?;
    // a bracket recovered at once skips the bisection's steps
    bar.inc((1 + a.robustness_steps as u64).saturating_sub(runs));
    Ok(found)
}

pub fn run(a: &CompareArgs) -> Result<()> {
    // the impulse run needs the push and a second after it to judge recovery
    if !(a.duration >= IMPULSE_AT_S + 2.0 && a.duration <= MAX_DURATION_S) {
        bail!("--duration must be in [{}, {MAX_DURATION_S}] s (the impulse comes at {IMPULSE_AT_S} s), got {}", IMPULSE_AT_S + 2.0, crate::io::csv_f64(a.duration));
    }
    if !(a.theta0.is_finite() && a.theta0 != 0.0 && a.theta0.abs() < 0.7) {
        bail!("--theta0 must be a non-zero angle within ±0.7 rad, got {}", crate::io::csv_f64(a.theta0));
    }
    if !(a.impulse > 0.0 && a.impulse.is_finite()) {
        bail!("--impulse must be a positive number of N·s, got {}", crate::io::csv_f64(a.impulse));
    }
    if a.model == CompareModel::Tf && a.sensor != SensorKind::Ideal {
        bail!("--plant tf is the paper's analysis of Θ(s)/F(s) with an ideal sensor; drop --sensor");
    }
    if !(a.transfer_ms >= 0.0 && a.transfer_ms <= MAX_TRANSFER_S * 1e3) {
        bail!("--transfer-ms must be in [0, {}] ms (the observer keeps 500 ms of readings), got {}", MAX_TRANSFER_S * 1e3, crate::io::csv_f64(a.transfer_ms));
    }
    if !(0.0..1.0).contains(&a.drop_rate) {
        bail!("--drop-rate must be in [0, 1), got {}", crate::io::csv_f64(a.drop_rate));
    }
    // 2 runs, then the bracket check and the bisection steps, per controller
    let per = 3 + a.robustness_steps as u64;
    let bar = crate::progress::bar(per * CONTROLLERS.len() as u64, "comparing controllers");
    let mut rows = Vec::new();
    for kind in CONTROLLERS {
        let (initial, _) = run_one(a, kind, a.theta0, None)?;
        bar.inc(1);
        let (impulse, _) = run_one(a, kind, 0.0, Some(a.impulse))?;
        bar.inc(1);
        rows.push((kind, initial, impulse, max_impulse(a, kind, &bar)?));
    }
    bar.finish_and_clear();
    if a.json {
        let v: Vec<CompareRow> =
            rows.iter().map(|(k, i, d, m)| CompareRow { controller: k.name().to_string(), impulse: d.into(), initial_angle: i.into(), max_impulse_n_s: *m }).collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let f = |v: f64, d: usize| if v.is_finite() { format!("{v:.d$}") } else { "—".into() };
    println!(
        "| controller | θ0 = {:.1}°: settling (s) | overshoot (%) | θ RMS (°) | peak force (N) | cart travel (m) | {} N·s impulse: settling (s) | overshoot (%) | θ RMS (°) | peak force (N) | cart travel (m) | largest impulse recovered (N·s) |",
        a.theta0.to_degrees(),
        a.impulse
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (k, i, d, m) in &rows {
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            k.name(),
            f(i.response.settling_time_s, 2),
            f(i.response.overshoot_pct, 1),
            f(i.theta_rms_deg, 3),
            f(i.force_max_n, 1),
            f(i.x_max_m, 3),
            f(d.response.settling_time_s, 2),
            f(d.response.overshoot_pct, 1),
            f(d.theta_rms_deg, 3),
            f(d.force_max_n, 1),
            f(d.x_max_m, 3),
            f(*m, 2),
        );
    }
    let (_, _, tuning) = super::plant_and_gains(&a.plant)?;
    let (pd, pid) = (tuning.pd, tuning.pid);
    let position = if a.model == CompareModel::Tf {
        "no position loop (Θ(s)/F(s) has no x)".to_string()
    } else {
        let p = tuning.position;
        format!("position loop kx = {} rad/m, kv = {} rad·s/m", p.kx_rad_m, p.kv_rad_s_m)
    };
    println!(
        "\nGains: pd Kp = {} N/rad, Kd = {} N·s/rad; pid adds Ki = {} N/(rad·s); fuzzy-pid and fuzzy-pid-paper schedule Kp and Kd from control/engines/fuzzy-pid.fll and fuzzy-pid-paper.fll; {position}.",
        pd.kp, pd.kd, pid.ki
    );
    Ok(())
}
