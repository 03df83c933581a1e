//! One module per verb.

mod calibrate;
mod compare;
mod dataset;
mod eval;
mod eval_input;
mod live;
mod track;
mod fuzzy;
mod model;
mod sim;
mod sweep;

use anyhow::Result;

use crate::cli::{Cli, Command, PlantArgs};

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Model(a) => model::run(&a),
        Command::Sim(a) => sim::run(&a),
        Command::Fuzzy(c) => fuzzy::run(&c),
        Command::Compare(a) => compare::run(&a),
        Command::Demo { out } => sweep::demo(&out),
        Command::Sweep(a) => sweep::run(&a),
        Command::Dataset(c) => dataset::run(&c),
        Command::Track(a) => track::run(&a),
        Command::Live(a) => live::run(&a),
        Command::Calibrate(c) => calibrate::run(&c),
        Command::Eval(a) => eval::run(&a),
    }
}

/// The plant parameters a verb asked for, and the name to report.
pub fn plant_params(a: &PlantArgs) -> Result<(String, pendulum_control::plant::Params)> {
    match &a.params {
        Some(path) => Ok((path.display().to_string(), crate::io::read_params(path)?)),
        None => Ok((a.preset.name().to_string(), pendulum_control::plant::Params::preset(a.preset.name())?)),
    }
}

/// Best smoother noise density for the CV model, rad²/s³ (swept on `clean` and `blur`).
const SMOOTHER_Q_CV: f64 = 0.05;

/// Tracker settings from the command line.
pub fn tracker_config(a: &crate::cli::TrackerArgs) -> pendulum_vision::tracker::TrackerConfig {
    use pendulum_vision::detect::{Backend, DetectorConfig};
    let backend = match a.backend {
        crate::cli::BackendArg::Apriltag => Backend::AprilTag,
        crate::cli::BackendArg::Aruco => Backend::Aruco,
    };
    use pendulum_vision::estimate::MotionModel;
    // the smoother's model; the causal filter keeps its own (CV) defaults
    let (model, q_default) = match a.model {
        crate::cli::ModelArg::Cv => (MotionModel::ConstantVelocity, SMOOTHER_Q_CV),
        crate::cli::ModelArg::Ca => (MotionModel::ConstantAcceleration, pendulum_vision::tracker::TrackerConfig::default().q_theta),
    };
    pendulum_vision::tracker::TrackerConfig {
        model,
        q_theta: a.q_theta.unwrap_or(q_default),
        detector: DetectorConfig { backend, decimate: a.decimate, sigma: a.sigma, refine_edges: !a.no_refine_edges, threads: a.threads, ..DetectorConfig::default() },
        roi: !a.no_roi,
        smoother_lag: if a.causal { 0 } else { pendulum_vision::tracker::TrackerConfig::default().smoother_lag },
        ..pendulum_vision::tracker::TrackerConfig::default()
    }
}

/// Reads a rig file (intrinsics from `calibration = ...` when it names one).
pub fn load_rig(path: &std::path::Path) -> anyhow::Result<pendulum_vision::rig::Rig> {
    use anyhow::Context;
    let rig = pendulum_vision::rig::Rig::load(path)?;
    if let Some(cal) = rig.calibration_path(path) {
        let mut rig = rig;
        let cam = pendulum_calib::intrinsics::read_yaml(&cal).with_context(|| format!("rig {} names calibration {}", path.display(), cal.display()))?;
        cam.apply_to(&mut rig.camera);
        rig.validate()?;
        return Ok(rig);
    }
    Ok(rig)
}
