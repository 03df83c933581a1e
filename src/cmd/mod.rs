//! One module per verb.

mod compare;
mod dataset;
mod fuzzy;
mod model;
mod sim;

use anyhow::Result;

use crate::cli::{Cli, Command, PlantArgs};

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Model(a) => model::run(&a),
        Command::Sim(a) => sim::run(&a),
        Command::Fuzzy(c) => fuzzy::run(&c),
        Command::Compare(a) => compare::run(&a),
        Command::Dataset(c) => dataset::run(&c),
    }
}

/// The plant parameters a verb asked for, and the name to report.
pub fn plant_params(a: &PlantArgs) -> Result<(String, pendulum_control::plant::Params)> {
    match &a.params {
        Some(path) => Ok((path.display().to_string(), crate::io::read_params(path)?)),
        None => Ok((a.preset.name().to_string(), pendulum_control::plant::Params::preset(a.preset.name())?)),
    }
}
