//! The tracker's flags, shared by `track` and `eval`: checked, and turned
//! into the tracker's config.

use anyhow::Result;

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
