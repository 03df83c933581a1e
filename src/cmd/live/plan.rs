//! What a run will be, worked out and checked before anything opens: the
//! rig, the plant the loop assumes and the one the simulated rig runs, the
//! controller, the outputs, and the prediction to make once the cart answers.

use anyhow::{bail, Result};
use pendulum_control::cart::{EncoderLink, LinkModel};
use pendulum_control::controller::{Controller, Idle};
use pendulum_control::excitation::{Excitation, Ramp};
use pendulum_control::plant::{Params, Plant};
use pendulum_control::sim::Disturbance;
use pendulum_vision::rig::Rig;

use super::settings::{parse_excite, settings, Excite, Settings, SIM_LATENCY_MS};
use super::TIME_LEAD_S;
use crate::carts::CartKind;
use crate::cli::{ControllerKind, LiveArgs};
use crate::io::PlantModel;

pub(super) struct Plan {
    /// `--camera sim`: the simulated rig renders the frames.
    pub simulated: bool,
    pub rig: Rig,
    /// The rig's file, or "the built-in rig".
    pub rig_name: String,
    /// The plant the observer predicts with and the drivers turn forces
    /// into motor power through.
    pub plant: PlantModel,
    pub plant_model: Plant,
    /// The simulated rig's own physics: the loop's plant unless told otherwise.
    pub truth: PlantModel,
    pub settings: Settings,
    /// Said once the cart answers, in this order.
    pub warnings: Vec<String>,
    pub disturbances: Vec<Disturbance>,
    /// Nothing drives the motors: `--controller none` without `--excite`, or `--check`.
    pub motors_off: bool,
    /// What to predict before any motor moves (the link filled in once timed).
    pub predict: Option<super::super::predict::Setup>,
}

/// The run's plan, and the controller the step will own.
pub(super) fn plan(a: &LiveArgs) -> Result<(Plan, Box<dyn Controller>)> {
    let simulated = a.camera == crate::camera::CameraSpec::Sim;
    let sim_brick = a.cart.needs_sim_camera();
    if simulated && !matches!(a.cart.kind, CartKind::Sim) && !sim_brick {
        bail!("--camera sim renders the simulated rig: it needs --cart sim, --cart nxt:sim[?link=…&battery=…] (a simulated brick) or --cart ev3:sim[?battery=…] (a simulated sysfs tree)");
    }
    if sim_brick && !simulated {
        bail!("--cart {} is the simulated rig's cart: it needs --camera sim", a.cart.name());
    }
    let rig = match &a.rig {
        Some(p) => super::super::load_rig(p)?,
        None if simulated => {
            // a webcam-like camera: 40 ms from mid-exposure to arrival
            let mut r = pendulum_datasets::presets::loop_rig();
            r.camera.latency_ms = SIM_LATENCY_MS;
            r
        }
        None => bail!("--rig RIG.toml is required with a real camera"),
    };
    let rig_name = a.rig.as_ref().map_or("the built-in rig".to_string(), |p| p.display().to_string());
    let (plant, plant_warning) = match (&a.params, &a.rig) {
        (Some(p), _) => (crate::io::read_params(p)?, None),
        (None, Some(r)) => crate::io::rig_plant(&rig, r)?,
        (None, None) => (PlantModel::paper(), None),
    };
    // a plant that is not the paper's on the paper's gains, said when they balance
    let gains_source = a.params.as_ref().or(a.rig.as_ref()).map(|p| p.display().to_string());
    let gains_warning = gains_source.and_then(|s| plant.gains_warning(&s)).filter(|_| a.controller != ControllerKind::None && a.excite.is_none());
    let excite = a.excite.as_deref().map(parse_excite).transpose()?;
    // a ramp measures the dry friction: the step compensates none
    let plant_model = match excite {
        Some(Excite::Ramp { .. }) => Plant::new(Params { cart_coulomb_n: 0.0, cart_stiction_n: 0.0, ..plant.params })?,
        _ => Plant::new(plant.params)?,
    };
    let truth = match &a.sim_params {
        Some(_) if !simulated => bail!("--sim-params is the simulated rig's plant: it needs --camera sim"),
        Some(p) => crate::io::read_params(p)?,
        None => plant,
    };
    let s = settings(a, rig.camera.latency_ms)?;
    // a real camera's frames stamped as if they had no delay: said once the
    // cart answers (a simulated camera delivers after the latency assumed)
    let unmeasured_latency = (a.latency_ms.is_none() && rig.camera.latency_ms == 0.0 && (!simulated || a.sim_latency_ms.is_some()))
        .then(|| format!("{rig_name} gives no camera latency (`[camera] latency_ms` is 0): frames are stamped as if they arrived at mid-exposure; measure it with `pendulum calibrate latency`, or give --latency-ms"));
    if !(a.rate > 0.0 && a.rate.is_finite()) {
        bail!("--rate must be a positive number of Hz, got {}", crate::io::csv_f64(a.rate));
    }
    if simulated && !(a.sim_theta0.is_finite() && a.sim_theta0.abs() <= std::f64::consts::PI) {
        bail!("--sim-theta0 must be a finite angle within ±π rad (π hangs), got {}", crate::io::csv_f64(a.sim_theta0));
    }
    let mut inputs = Vec::new();
    inputs.extend(a.rig.as_deref().map(|p| ("--rig", p)));
    inputs.extend(a.params.as_deref().map(|p| ("--params", p)));
    inputs.extend(a.sim_params.as_deref().map(|p| ("--sim-params", p)));
    inputs.extend(a.engine.as_deref().map(|p| ("--engine", p)));
    let outputs: Vec<(&str, &std::path::Path)> = [("--csv", &a.csv), ("--mcap", &a.mcap)].into_iter().filter_map(|(f, p)| p.as_deref().map(|p| (f, p))).collect();
    crate::io::refuse_overwrite(&inputs, &outputs)?;
    for (_, out) in &outputs {
        crate::io::check_output_dir(out)?;
    }
    let disturbances = a.sim_disturbance.iter().map(|d| super::super::sim::parse_disturbance(d, "--sim-disturbance")).collect::<Result<Vec<_>>>()?;
    // --controller none records only: the motors stay off and no limit stops
    // the run (a free swing passes 180°), unless --excite drives the cart
    if a.check && a.excite.is_some() {
        bail!("--check moves no motor: it cannot --excite");
    }
    let motors_off = (a.controller == ControllerKind::None && a.excite.is_none()) || a.check;
    // an excitation is the controller: what the step commands is what the cart gets
    let controller: Box<dyn Controller> = match excite {
        // every tone starts at 0 with the run (live's clock reads TIME_LEAD_S then)
        Some(Excite::Sines { amplitude_m, tones_hz }) => Box::new(Excitation::new(amplitude_m, tones_hz, TIME_LEAD_S)?),
        Some(Excite::Ramp { rate_n_per_s }) => Box::new(Ramp::new(rate_n_per_s, TIME_LEAD_S)?),
        None => super::super::sim::build_controller(a.controller, &plant.tuning(), true, a.engine.as_deref())?.unwrap_or_else(|| Box::new(Idle)),
    };
    // what the simulator predicts for this plant, controller, camera and the
    // cart's link: worked out once the cart has answered and its driver has
    // timed its link, printed before any motor moves
    let predict = (!a.no_predict && !motors_off && a.controller != ControllerKind::None && a.excite.is_none()).then(|| {
        let (fps, exposure_ms, drop_rate) = if simulated { (a.sim_fps, a.sim_exposure_ms, a.sim_drop_rate) } else { (60.0, if rig.camera.exposure_ms > 0.0 { rig.camera.exposure_ms } else { 2.0 }, 0.0) };
        let camera = super::super::sim::CameraArgs {
            fps,
            exposure_ms,
            transfer_ms: (s.latency_s * 1e3 - 0.5 * exposure_ms).max(0.0),
            readout_ms: rig.camera.readout_ms,
            drop_rate,
            seed: a.seed,
            record: false,
            encoder: !a.no_encoder,
            encoder_step_m: plant.motor.m_per_motor_degree(),
            encoder_slip: None,
            encoder_link: EncoderLink::EachTick,
        };
        let link = LinkModel { encoder: EncoderLink::Unmeasured, battery_v: None };
        super::super::predict::Setup { params: plant.params, tuning: plant.tuning(), controller: a.controller, engine: a.engine.clone(), camera, observer: s.observer.clone(), dither: s.dither, link, motor: plant.motor, safety: s.safety.clone() }
    });
    let warnings = [plant_warning, gains_warning, unmeasured_latency].into_iter().flatten().collect();
    Ok((Plan { simulated, rig, rig_name, plant, plant_model, truth, settings: s, warnings, disturbances, motors_off, predict }, controller))
}
