//! `pendulum sim`: simulation runs with CSV, JSON, MCAP and plot outputs.

use anyhow::{bail, Context, Result};
use pendulum_control::controller::{Controller, PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD, PAPER_PID};
use pendulum_control::fuzzy::{self, controllers::{FuzzyBalancer, FuzzyPid, FUZZY_FLL, FUZZY_PID_FLL}, Engine};
use pendulum_control::metrics::{summarize, RunSummary, StepInfoConfig};
use pendulum_control::plant::{Plant, State};
use pendulum_control::sensor::{AngleSensor, AngleSensorConfig, IdealSensor, Sensor};
use pendulum_control::sim::{simulate, Disturbance, DisturbanceKind, Sample, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::vision_loop::{loop_rig, CameraTiming, VisionSensor};
use pendulum_datasets::recording::{seconds_to_ns, Recorder, ANGLE_SENSOR, COMMAND, ESTIMATE, TRUTH};
use serde_json::{json, Value};

use crate::cli::{ControllerKind, SensorKind, SimArgs};
use crate::io::{csv_f64, json_f64, write_output};

/// Parses `impulse:0.5@5` or `step:-1@2.5`.
pub fn parse_disturbance(spec: &str) -> Result<Disturbance> {
    let err = || anyhow::anyhow!("bad --disturbance `{spec}`: expected impulse:N_S@T or step:N@T");
    let (kind, rest) = spec.split_once(':').ok_or_else(err)?;
    let (value, at) = rest.split_once('@').ok_or_else(err)?;
    let value: f64 = value.trim().parse().map_err(|_| err())?;
    let at_s: f64 = at.trim().parse().map_err(|_| err())?;
    let kind = match kind.trim() {
        "impulse" => DisturbanceKind::Impulse { n_s: value },
        "step" => DisturbanceKind::Step { force_n: value },
        _ => return Err(err()),
    };
    Ok(Disturbance { kind, at_s })
}

/// The controller a run asks for; `engine` replaces a fuzzy controller's shipped engine.
pub fn build_controller(kind: ControllerKind, position: Option<PositionLoop>, engine: Option<&std::path::Path>) -> Result<Option<Box<dyn Controller>>> {
    if engine.is_some() && !matches!(kind, ControllerKind::Fuzzy | ControllerKind::FuzzyPid) {
        bail!("--engine applies only to --controller fuzzy or fuzzy-pid");
    }
    let load = |shipped: &str| -> Result<Engine> {
        match engine {
            Some(path) => crate::io::read_engine(path),
            None => Ok(fuzzy::engine_from_fll(shipped)?),
        }
    };
    let limit = DEFAULT_FORCE_LIMIT_N;
    Ok(match kind {
        ControllerKind::None => None,
        ControllerKind::Pd => Some(Box::new(PidBalancer::new(PAPER_PD, limit, position)?)),
        ControllerKind::Pid => Some(Box::new(PidBalancer::new(PAPER_PID, limit, position)?)),
        ControllerKind::Fuzzy => Some(Box::new(FuzzyBalancer::new(load(FUZZY_FLL)?, limit, position).context("--engine")?)),
        ControllerKind::FuzzyPid => Some(Box::new(FuzzyPid::new(load(FUZZY_PID_FLL)?, 0.0, limit, position).context("--engine")?)),
    })
}

/// Camera settings of a vision run.
#[derive(Debug, Clone)]
pub struct CameraArgs {
    pub fps: f64,
    pub exposure_ms: f64,
    pub transfer_ms: f64,
    pub drop_rate: f64,
    pub seed: u64,
    pub record: bool,
}

pub fn vision_sensor(c: &CameraArgs) -> Result<VisionSensor> {
    let effects = ImageEffects { exposure_s: c.exposure_ms * 1e-3, ..ImageEffects::default() };
    let timing = CameraTiming { fps: c.fps, transfer_s: c.transfer_ms * 1e-3, drop_rate: c.drop_rate, ..CameraTiming::default() };
    Ok(VisionSensor::new(&loop_rig(), effects, timing, c.seed, c.record)?)
}

pub fn build_sensor(kind: SensorKind, offset_deg: f64, camera: &CameraArgs) -> Result<Box<dyn Sensor>> {
    Ok(match kind {
        SensorKind::Ideal => Box::new(IdealSensor),
        SensorKind::AngleSensor => Box::new(AngleSensor::new(AngleSensorConfig { offset_deg, ..AngleSensorConfig::default() })?),
        SensorKind::Vision => Box::new(vision_sensor(camera)?),
    })
}

pub fn run(a: &SimArgs) -> Result<()> {
    let (preset, params) = super::plant_params(&a.plant)?;
    let plant = Plant::new(params)?;
    if !(a.duration > 0.0 && a.duration.is_finite()) {
        bail!("--duration must be a positive number of seconds, got {}", a.duration);
    }
    if !a.theta0.is_finite() {
        bail!("--theta0 must be finite");
    }
    let disturbances = a.disturbance.iter().map(|d| parse_disturbance(d)).collect::<Result<Vec<_>>>()?;
    let cfg = SimConfig {
        physics_dt_s: a.dt,
        control_rate_hz: a.rate,
        duration_s: a.duration,
        initial: State::at_angle(a.theta0),
        disturbances: disturbances.clone(),
    };
    cfg.validate()?;
    if let Some(p) = &a.plot {
        crate::io::require_extension(p, &["svg", "png"], "--plot")?;
    }
    let position = (!a.no_position_loop).then(PositionLoop::default);
    let mut controller = build_controller(a.controller, position, a.engine.as_deref())?;
    let camera = CameraArgs { fps: a.camera_fps, exposure_ms: a.exposure_ms, transfer_ms: a.transfer_ms, drop_rate: a.drop_rate, seed: a.seed, record: a.mcap.is_some() };
    let mut samples: Vec<Sample> = Vec::with_capacity((a.duration * a.rate) as usize + 1);
    let mut vision = None;
    if a.sensor == SensorKind::Vision && controller.is_some() {
        let mut v = vision_sensor(&camera)?;
        let bar = crate::progress::bar(0, "simulating with the camera in the loop");
        simulate(&plant, &cfg, controller.as_mut().map(|c| (&mut v, c.as_mut())), &mut samples)?;
        bar.finish_and_clear();
        vision = Some(v);
    } else {
        let mut sensor = build_sensor(a.sensor, a.sensor_offset_deg, &camera)?;
        let looped = controller.as_mut().map(|c| (sensor.as_mut(), c.as_mut()));
        simulate(&plant, &cfg, looped, &mut samples)?;
    }

    let track = params.track_half_length_m.unwrap_or(DEFAULT_TRACK_HALF_LENGTH_M);
    let times: Vec<f64> = disturbances.iter().map(|d| d.at_s).collect();
    let summary = summarize(&samples, a.theta0, &times, track, &StepInfoConfig::default());
    let sensor_name = if a.controller == ControllerKind::None { "none" } else { a.sensor.name() };
    let mut report = summary_json(&preset, a, sensor_name, &summary, &samples);
    if let Some(v) = &vision {
        report["frames"] = json!(v.stats().frames);
        report["frames_valid"] = json!(v.stats().frames_valid);
        report["camera_fps"] = json!(a.camera_fps);
        report["camera_latency_ms"] = json!(v.latency_s() * 1e3);
    }

    if let Some(path) = &a.csv {
        write_output(path, trajectory_csv(&samples).as_bytes())?;
    }
    if let Some(path) = &a.json {
        write_output(path, format!("{}\n", serde_json::to_string_pretty(&report)?).as_bytes())?;
    }
    if let Some(path) = &a.mcap {
        let images = vision.as_ref().map(|v| v.recorded.as_slice()).unwrap_or(&[]);
        let latency_ms = vision.as_ref().map_or(0.0, |v| v.latency_s() * 1e3);
        write_mcap(path, &samples, a.sensor, images, latency_ms).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &a.plot {
        let title = format!("{} · {} · {}", preset, a.controller.name(), sensor_name);
        crate::plot::trajectory(path, &title, &samples)?;
    }
    print_summary(&report);
    Ok(())
}

fn summary_json(preset: &str, a: &SimArgs, sensor: &str, s: &RunSummary, samples: &[Sample]) -> Value {
    let gains = samples.first().and_then(|s| s.command.gains).map(|g| json!({"kp": g.kp, "ki": g.ki, "kd": g.kd}));
    let estimate_rms = if a.sensor == SensorKind::Ideal || a.controller == ControllerKind::None { Value::Null } else { json_f64(s.measurement_rms_deg) };
    json!({
        "preset": preset,
        "controller": a.controller.name(),
        "sensor": sensor,
        "duration_s": s.duration_s,
        "balanced": s.balanced,
        "theta0_rad": a.theta0,
        "disturbances": a.disturbance,
        "theta_rms_deg": json_f64(s.theta_rms_deg),
        "theta_max_deg": json_f64(s.theta_max_deg),
        "x_max_m": json_f64(s.x_max_m),
        "force_max_n": json_f64(s.force_max_n),
        "settling_time_s": json_f64(s.response.settling_time_s),
        "overshoot_pct": json_f64(s.response.overshoot_pct),
        "rise_time_s": json_f64(s.response.rise_time_s),
        "steady_state_error_deg": json_f64(s.steady_state_error_deg),
        "estimate_rms_deg": estimate_rms,
        "frames": Value::Null,
        "frames_valid": Value::Null,
        "gains": gains,
        "control_rate_hz": a.rate,
    })
}

fn print_summary(r: &Value) {
    let f = |k: &str| match &r[k] {
        Value::Number(n) => format!("{:.4}", n.as_f64().unwrap_or(f64::NAN)),
        Value::Null => "n/a".into(),
        v => v.to_string(),
    };
    println!(
        "{} / {} on {}: balanced={} θ_rms={}° θ_max={}° x_max={} m settling={} s overshoot={}% F_max={} N",
        r["controller"].as_str().unwrap_or(""),
        r["sensor"].as_str().unwrap_or(""),
        r["preset"].as_str().unwrap_or(""),
        r["balanced"],
        f("theta_rms_deg"),
        f("theta_max_deg"),
        f("x_max_m"),
        f("settling_time_s"),
        f("overshoot_pct"),
        f("force_max_n"),
    );
}

/// `t,theta,omega,x,v,force`, one row per control step.
pub fn trajectory_csv(samples: &[Sample]) -> String {
    let mut out = String::with_capacity(samples.len() * 80 + 32);
    out.push_str("t,theta,omega,x,v,force\n");
    for s in samples {
        let st = s.state;
        let row = [s.t_s, st.theta_rad, st.omega_rad_s, st.x_m, st.v_m_s, s.command.force_n].map(csv_f64);
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

fn write_mcap(path: &std::path::Path, samples: &[Sample], sensor: SensorKind, images: &[(f64, Vec<u8>)], latency_ms: f64) -> Result<()> {
    let mut rec = Recorder::create(path)?;
    let mut images = images.iter().peekable();
    for s in samples {
        let ns = seconds_to_ns(s.t_s);
        while let Some((t, jpeg)) = images.next_if(|(t, _)| *t <= s.t_s) {
            let tns = seconds_to_ns(*t);
            let ts = foxglove::messages::Timestamp::new((tns / 1_000_000_000) as u32, (tns % 1_000_000_000) as u32);
            let msg = foxglove::messages::CompressedImage { timestamp: Some(ts), frame_id: "camera".into(), data: jpeg.clone().into(), format: "jpeg".into() };
            rec.write_foxglove("/camera/image", tns, &msg)?;
        }
        let st = s.state;
        rec.write_json(&TRUTH, ns, &json!({"t": s.t_s, "theta": st.theta_rad, "omega": st.omega_rad_s, "x": st.x_m, "v": st.v_m_s}))?;
        if let Some(m) = s.measurement {
            if sensor == SensorKind::AngleSensor {
                rec.write_json(&ANGLE_SENSOR, ns, &json!({"t": m.t_s, "theta": m.theta_rad}))?;
            }
            let est = json!({"t": m.t_s, "theta": json_f64(m.theta_rad), "omega": m.omega_rad_s, "x": m.x_m, "valid": m.theta_rad.is_finite(), "latency_ms": latency_ms});
            rec.write_json(&ESTIMATE, ns, &est)?;
            let mut cmd = json!({"t": s.t_s, "force": s.command.force_n});
            if let Some(g) = s.command.gains {
                cmd["gains"] = json!({"kp": g.kp, "ki": g.ki, "kd": g.kd});
            }
            rec.write_json(&COMMAND, ns, &cmd)?;
        }
    }
    rec.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disturbance_specs_parse() {
        let d = parse_disturbance("impulse:0.5@5").unwrap();
        assert_eq!(d.kind, DisturbanceKind::Impulse { n_s: 0.5 });
        assert_eq!(d.at_s, 5.0);
        assert!(parse_disturbance("kick:1@2").is_err());
        assert!(parse_disturbance("impulse:x@2").is_err());
        assert!(parse_disturbance("step:1").is_err());
    }
}
