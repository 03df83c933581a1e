//! `pendulum calibrate camera | rig | pivot | latency | plant`: each a
//! driver over the calib crate's fits, which read what the recordings and
//! images give.

mod camera;
mod images;
mod latency;
mod pivot;
mod rig;

use std::path::Path;

use anyhow::Result;
use pendulum_calib::camera::{Board, CalibOptions};

use crate::cli::CalibrateCommand;

pub fn run(c: &CalibrateCommand) -> Result<()> {
    match c {
        CalibrateCommand::Camera { input, board, output, ros, fix_principal_point, fix_k3, zero_tangent, max_views } => {
            let board = Board::parse(board)?;
            let opts = CalibOptions { fix_principal_point: *fix_principal_point, fix_k3: *fix_k3, zero_tangent: *zero_tangent };
            camera::camera(input, &board, output, ros.as_deref(), &opts, *max_views)
        }
        CalibrateCommand::Rig { input, calib, rig_template, board, board_origin, board_offset, output } => rig::rig(input, calib, rig_template, board, board_origin, *board_offset, output),
        CalibrateCommand::Pivot { swing, rest, rig, output } => pivot::pivot(swing, rest.as_deref(), rig, output),
        CalibrateCommand::Latency { recording, rig, output } => latency::latency(recording, rig.as_deref(), output),
        CalibrateCommand::Plant { recordings, breakaway, rig, rod_mass, rod_com, cart_mass, force_delay_ms, dry_friction, poles, output } => {
            let weighed = super::plant::Weighed { rod_mass: *rod_mass, rod_com: *rod_com, cart_mass: *cart_mass, force_delay_ms: *force_delay_ms, dry_friction: *dry_friction };
            super::plant::run(recordings, breakaway, rig.as_deref(), &weighed, poles, output)
        }
    }
}

/// Whether INPUT names a live camera: a device index, a /dev/video path or a GStreamer pipeline.
pub(super) fn is_camera(input: &Path) -> bool {
    let s = input.to_string_lossy();
    s.parse::<u32>().is_ok() || s.starts_with("/dev/video") || s.contains('!')
}

