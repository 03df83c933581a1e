//! One module per verb, and what several verbs share: the rig an input is
//! tracked with (`inputs`) and the tracker's flags (`tracking`).

mod calibrate;
mod compare;
mod dataset;
mod eval;
mod eval_input;
mod live;
mod track;
mod tracking;
mod fuzzy;
mod inputs;
mod model;
mod plant;
mod predict;
mod rig;
mod sim;
mod sweep;
mod tune;
mod verify;

use anyhow::Result;

pub use inputs::{dataset_exposure_s, load_rig, rig_for_input};
pub use tracking::{check_tracker_args, tracker_config};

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
    let (name, model) = plant_model(a)?;
    Ok((name, model.params, model.tuning()))
}

/// [`plant_and_gains`] with the drive that pushes the cart: a params file's
/// or rig's motor keys, else the NXT pair.
pub fn plant_model(a: &PlantArgs) -> Result<(String, crate::io::PlantModel)> {
    match &a.params {
        Some(path) => {
            let model = crate::io::read_params(path)?;
            if let Some(w) = model.gains_warning(&path.display().to_string()) {
                tracing::warn!("{w}");
            }
            Ok((path.display().to_string(), model))
        }
        None => Ok((a.preset.name().to_string(), crate::io::PlantModel { params: pendulum_control::plant::Params::preset(a.preset.name())?, ..crate::io::PlantModel::paper() })),
    }
}
