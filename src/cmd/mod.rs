//! One module per verb.

mod calibrate;
mod check;
mod compare;
mod dataset;
mod eval;
mod eval_input;
mod live;
mod track;
mod fuzzy;
mod model;
mod plant;
mod predict;
mod rig;
mod sim;
mod sweep;
mod tune;
mod verify;

use anyhow::Result;

use crate::cli::{Cli, Command, PlantArgs};

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Model(a) => model::run(&a),
        Command::Sim(a) => sim::run(&a),
        Command::Tune(a) => tune::run(&a),
        Command::Fuzzy(c) => fuzzy::run(&c),
        Command::Compare(a) => compare::run(&a),
        Command::Demo { out, plant } => sweep::demo(&out, plant),
        Command::Sweep(a) => sweep::run(&a),
        Command::Dataset(c) => dataset::run(&c),
        Command::Track(a) => track::run(&a),
        Command::Live(a) => live::run(&a),
        Command::Calibrate(c) => calibrate::run(&c),
        Command::Eval(a) => eval::run(&a),
        Command::Rig(c) => rig::run(&c),
    }
}

/// The plant parameters a verb asked for, and the name to report.
pub fn plant_params(a: &PlantArgs) -> Result<(String, pendulum_control::plant::Params)> {
    match &a.params {
        Some(path) => Ok((path.display().to_string(), crate::io::read_params(path)?.params)),
        None => Ok((a.preset.name().to_string(), pendulum_control::plant::Params::preset(a.preset.name())?)),
    }
}

/// The plant a simulating verb asked for, the gains its controllers run
/// with (a params file's or rig's `[gains]`, else the paper's, with a
/// warning when the plant is not the paper's), and the name to report.
pub fn plant_and_gains(a: &PlantArgs) -> Result<(String, pendulum_control::plant::Params, pendulum_control::tune::Tuning)> {
    match &a.params {
        Some(path) => {
            let model = crate::io::read_params(path)?;
            if let Some(w) = model.gains_warning(&path.display().to_string()) {
                tracing::warn!("{w}");
            }
            Ok((path.display().to_string(), model.params, model.tuning()))
        }
        None => Ok((a.preset.name().to_string(), pendulum_control::plant::Params::preset(a.preset.name())?, pendulum_control::tune::Tuning::paper())),
    }
}

/// Best smoother noise density for the CV model, rad²/s³ (swept on `clean` and `blur`).
const SMOOTHER_Q_CV: f64 = 0.05;
/// ... and for the CA model, rad²/s⁵.
const SMOOTHER_Q_CA: f64 = 100.0;

/// Checks the tracker flags before any work: each finite and in its range.
pub fn check_tracker_args(a: &crate::cli::TrackerArgs) -> Result<()> {
    if !(a.decimate >= 1.0 && a.decimate <= 8.0) {
        anyhow::bail!("--decimate must be in [1, 8], got {}", a.decimate);
    }
    if !(a.sigma >= 0.0 && a.sigma <= 10.0) {
        anyhow::bail!("--sigma must be in [0, 10] px, got {}", a.sigma);
    }
    if let Some(q) = a.q_theta {
        if !(q > 0.0 && q.is_finite()) {
            anyhow::bail!("--q-theta must be a finite number > 0, got {q}");
        }
    }
    if a.threads == 0 {
        anyhow::bail!("--threads must be at least 1");
    }
    Ok(())
}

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
        crate::cli::ModelArg::Ca => (MotionModel::ConstantAcceleration, SMOOTHER_Q_CA),
        crate::cli::ModelArg::Cj => (MotionModel::ConstantJerk, pendulum_vision::tracker::TrackerConfig::default().q_theta),
    };
    pendulum_vision::tracker::TrackerConfig {
        model,
        q_theta: a.q_theta.unwrap_or(q_default),
        // the default (constant jerk) runs with constant acceleration beside it; another model runs alone
        second_model: if a.model == crate::cli::ModelArg::Cj { pendulum_vision::tracker::TrackerConfig::default().second_model } else { None },
        detector: DetectorConfig { backend, decimate: a.decimate, sigma: a.sigma, refine_edges: !a.no_refine_edges, threads: a.threads, ..DetectorConfig::default() },
        roi: !a.no_roi,
        smoother_lag: if a.causal { 0 } else { pendulum_vision::tracker::TrackerConfig::default().smoother_lag },
        // no exposure, no blur to undo
        exposure_s: a.no_deblur.then_some(0.0),
        edge_tracking: if a.no_edge_tracking { None } else { pendulum_vision::tracker::TrackerConfig::default().edge_tracking },
        ..pendulum_vision::tracker::TrackerConfig::default()
    }
}

/// Reads a rig file (intrinsics from `calibration = ...` when it names one).
pub fn load_rig(path: &std::path::Path) -> anyhow::Result<pendulum_vision::rig::Rig> {
    // a rig that parses but is invalid: name the file (read and syntax errors already do)
    let named = |e: pendulum_vision::VisionError| match e {
        e @ pendulum_vision::VisionError::BadRig(_) => anyhow::anyhow!("{}: {e}", path.display()),
        e => e.into(),
    };
    let rig = pendulum_vision::rig::Rig::load(path).map_err(named)?;
    with_calibration(rig, path).map_err(|e| match e.downcast::<pendulum_vision::VisionError>() {
        Ok(v) => named(v),
        Err(e) => e,
    })
}

/// Applies the intrinsics file a rig names (`calibration = ...`, relative
/// to `path`'s folder), if any.
fn with_calibration(rig: pendulum_vision::rig::Rig, path: &std::path::Path) -> anyhow::Result<pendulum_vision::rig::Rig> {
    use anyhow::Context;
    if let Some(cal) = rig.calibration_path(path) {
        let mut rig = rig;
        let cam = pendulum_calib::intrinsics::read_yaml(&cal).with_context(|| format!("rig {} names calibration {}", path.display(), cal.display()))?;
        cam.apply_to(&mut rig.camera);
        rig.validate()?;
        return Ok(rig);
    }
    Ok(rig)
}

/// The rig to track a recording with, and how to name it: `--rig` when
/// given, else the `rig.toml` attached to an MCAP input (datasets of
/// `dataset generate` and `live --mcap` recordings carry one).
pub fn rig_for_input(rig: Option<&std::path::Path>, input: &str) -> anyhow::Result<(pendulum_vision::rig::Rig, String)> {
    use pendulum_recordings::dataset::RIG_ATTACHMENT;
    if let Some(p) = rig {
        return Ok((load_rig(p)?, p.display().to_string()));
    }
    let path = std::path::Path::new(input);
    let is_mcap = path.is_file() && {
        let mut head = [0u8; 8];
        std::fs::File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head)).is_ok() && &head == b"\x89MCAP0\r\n"
    };
    if !is_mcap {
        anyhow::bail!("{input}: --rig RIG.toml is needed (only an MCAP recording can carry its rig, as the attachment `{RIG_ATTACHMENT}`)");
    }
    let Some(bytes) = pendulum_recordings::mcap_stream::read_attachment(path, RIG_ATTACHMENT)? else {
        anyhow::bail!("{input}: --rig RIG.toml is needed: this MCAP file has no `{RIG_ATTACHMENT}` attachment (datasets of `pendulum dataset generate` and `live --mcap` recordings carry one)");
    };
    let text = String::from_utf8(bytes).map_err(|_| anyhow::anyhow!("{input}: its `{RIG_ATTACHMENT}` attachment is not UTF-8 text"))?;
    let name = std::path::PathBuf::from(format!("{input} (attachment {RIG_ATTACHMENT})"));
    let rig = pendulum_vision::rig::Rig::from_toml(&text, &name)?;
    Ok((with_calibration(rig, path)?, format!("the `{RIG_ATTACHMENT}` attached to {input}")))
}

/// The exposure a dataset of `pendulum dataset generate` was rendered with,
/// s (its metadata's `exposure_s`); None for any other input.
pub fn dataset_exposure_s(input: &str) -> Option<f64> {
    let path = std::path::Path::new(input);
    if !path.is_file() {
        return None;
    }
    let meta = pendulum_recordings::mcap_stream::read_metadata(path, pendulum_recordings::dataset::METADATA_NAME).ok()??;
    pendulum_recordings::dataset::exposure_s(&meta)
}
