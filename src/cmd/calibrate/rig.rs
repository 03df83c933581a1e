//! `calibrate rig`: the camera's pose from a chessboard on the front plane.

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_calib::camera::{detect, Board};
use pendulum_calib::intrinsics::read_yaml;

use crate::io::write_output;

pub(super) fn rig(input: &Path, calib: &Path, template: &Path, board: &str, origin: &[f64], offset: f64, output: &Path) -> Result<()> {
    crate::io::refuse_overwrite(&[("INPUT", input), ("--calib", calib), ("--rig-template", template)], &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    let board = Board::parse(board)?;
    let Board::Chess { cols, rows, square_m } = board else {
        bail!("calibrate rig takes a chessboard (chess:COLSxROWS:SQUARE_M)");
    };
    if origin.len() != 2 || !origin.iter().all(|v| v.is_finite() && v.abs() <= 100.0) {
        bail!("--board-origin takes X,Z in metres, each finite and within ±100 m, got {}", origin.iter().map(|v| crate::io::csv_f64(*v)).collect::<Vec<_>>().join(","));
    }
    if !(offset.is_finite() && offset.abs() <= 100.0) {
        bail!("--board-offset must be a finite distance within ±100 m, got {}", crate::io::csv_f64(offset));
    }
    let intr = read_yaml(calib)?;
    let mut rig = pendulum_vision::rig::Rig::load(template).or_else(|_| -> Result<_> {
        // a template may name no valid camera yet: read it without validation
        let text = std::fs::read_to_string(template).with_context(|| format!("cannot read {}", template.display()))?;
        Ok(toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {}", template.display(), crate::io::one_line(&e.to_string())))?)
    })?;
    intr.apply_to(&mut rig.camera);
    rig.camera.calibration = None;
    let img = crate::io::read_gray_image(input)?;
    let corners = detect(&img, &board)?.with_context(|| format!("{}: no {cols}x{rows} chessboard found", input.display()))?.1;
    let plane = pendulum_calib::extrinsics::FrontPlaneBoard { cols, rows, square_m, origin_xz_m: (origin[0], origin[1]), offset_m: offset };
    let ext = pendulum_calib::extrinsics::solve_settled(&intr, &plane, &img, &corners).with_context(|| format!("{}", input.display()))?;
    let (r, t, worst) = (ext.rvec, ext.tvec, ext.max_reprojection_px);
    rig.camera.rvec = r;
    rig.camera.tvec = t;
    rig.validate()?;
    // the rig this pose makes must see its own tags
    let unseen = pendulum_calib::extrinsics::tags_out_of_view(&rig, false);
    if !unseen.is_empty() {
        bail!(
            "{}: with this camera pose the rig's {} would be outside the image: check --board-origin ({}) and --board-offset against where the board really hung, or move the camera so it sees the whole rod (docs/rig.md)",
            input.display(),
            unseen.join(", "),
            origin.iter().map(|v| crate::io::csv_f64(*v)).collect::<Vec<_>>().join(",")
        );
    }
    write_output(output, rig.to_toml().as_bytes())?;
    let orientation = if (cols + rows) % 2 == 1 { "first corner by the board's black corner square" } else { "a symmetric board: first corner chosen with the camera upright" };
    println!(
        "rvec [{:.6}, {:.6}, {:.6}] tvec [{:.5}, {:.5}, {:.5}]; board reprojection error ≤ {worst:.3} px ({orientation}); every rig tag projects into the image; wrote {}",
        r[0],
        r[1],
        r[2],
        t[0],
        t[1],
        t[2],
        output.display()
    );
    Ok(())
}

