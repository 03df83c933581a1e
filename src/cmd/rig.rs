//! `pendulum rig print`: the rig's tags and a calibration board to print.

use anyhow::Result;

use crate::cli::RigCommand;
use crate::io::write_output;
use crate::print::{rig_sheet, to_pdf, to_svg, Paper};

pub fn run(c: &RigCommand) -> Result<()> {
    match c {
        RigCommand::Print { rig, output, board, paper } => {
            crate::io::refuse_overwrite(&[("RIG", rig.as_path())], &[("-o", output.as_path())])?;
            crate::io::require_extension(output, &["pdf", "svg"], "-o")?;
            crate::io::check_output_dir(output)?;
            let paper = Paper::parse(paper)?;
            let r = super::load_rig(rig)?;
            let board = board.as_deref().map(|b| pendulum_calib::camera::Board::parse(b).map(|p| (p, b))).transpose()?;
            let sheet = rig_sheet(&r, &rig.display().to_string(), board.as_ref().map(|(p, s)| (p, *s)), paper)?;
            let pdf = output.extension().is_some_and(|e| e.eq_ignore_ascii_case("pdf"));
            let bytes = if pdf { to_pdf(&sheet) } else { to_svg(&sheet).into_bytes() };
            write_output(output, &bytes)?;
            println!(
                "{}: {} page{} ({} rod tag{}, {} cart tag{}{}), print at 100 %: the scale bar measures 100 mm",
                output.display(),
                sheet.pages.len(),
                if sheet.pages.len() == 1 { "" } else { "s" },
                r.tags.len(),
                if r.tags.len() == 1 { "" } else { "s" },
                r.cart_tags.len(),
                if r.cart_tags.len() == 1 { "" } else { "s" },
                board.map(|(_, b)| format!(", the board {b}")).unwrap_or_default()
            );
            Ok(())
        }
        RigCommand::Init { output, rod_length, rod_width, rod_thickness, tags, cart_tags, camera_distance, camera_height, image, hfov_deg } => init(
            &Measured { rod_length: *rod_length, rod_width: *rod_width, rod_thickness: *rod_thickness, tags, cart_tags, camera_distance: *camera_distance, camera_height: *camera_height, image, hfov_deg: *hfov_deg },
            output,
        ),
    }
}

/// The measurements `rig init` takes.
pub struct Measured<'a> {
    pub rod_length: f64,
    pub rod_width: f64,
    pub rod_thickness: f64,
    pub tags: &'a [String],
    pub cart_tags: &'a [String],
    pub camera_distance: f64,
    pub camera_height: f64,
    pub image: &'a str,
    pub hfov_deg: f64,
}

/// `ID:V:V…` with `n` numbers after the id.
fn parse_tag(flag: &str, spec: &str, names: &str, n: usize) -> Result<(u32, Vec<f64>)> {
    let bad = || anyhow::anyhow!("{flag} takes {names} (metres), got `{spec}`");
    let mut parts = spec.split(':');
    let id = parts.next().and_then(|v| v.trim().parse::<u32>().ok()).ok_or_else(bad)?;
    let v: Vec<f64> = parts.map(|p| p.trim().parse::<f64>().map_err(|_| bad())).collect::<Result<_>>()?;
    if v.len() != n || !v.iter().all(|x| x.is_finite()) {
        return Err(bad());
    }
    Ok((id, v))
}

/// A commented rig.toml from measurements, checked by loading it back.
pub fn init_text(m: &Measured) -> Result<String> {
    let (w, h) = m
        .image
        .split_once('x')
        .and_then(|(a, b)| Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?)))
        .filter(|&(w, h)| w > 0 && h > 0)
        .ok_or_else(|| anyhow::anyhow!("--image takes WIDTHxHEIGHT in pixels, like 640x480, got `{}`", m.image))?;
    for (flag, v) in [("--rod-length", m.rod_length), ("--rod-width", m.rod_width), ("--rod-thickness", m.rod_thickness)] {
        if !(v > 0.0 && v <= 100.0) {
            anyhow::bail!("{flag} must be a length in m, > 0 and at most 100, got {}", crate::io::csv_f64(v));
        }
    }
    if !(m.hfov_deg > 1.0 && m.hfov_deg < 170.0) {
        anyhow::bail!("--hfov-deg must be between 1 and 170 degrees, got {}", crate::io::csv_f64(m.hfov_deg));
    }
    if !(m.camera_distance > 0.0 && m.camera_distance.is_finite()) {
        anyhow::bail!("--camera-distance must be a distance in m > 0, got {}", crate::io::csv_f64(m.camera_distance));
    }
    if !m.camera_height.is_finite() {
        anyhow::bail!("--camera-height must be a finite distance in m");
    }
    let f = 0.5 * w as f64 / (0.5 * m.hfov_deg.to_radians()).tan();
    let f = (f * 10.0).round() / 10.0;
    let mut t = String::new();
    t += "# The rig: made by `pendulum rig init` from measurements. Keys marked\n";
    t += "# `calibrate …` are first guesses that that calibration measures and rewrites;\n";
    t += "# the others must be right as measured. Keys, units and the drawing: docs/rig.md.\n\n";
    t += &format!("# the camera, {:?} m in front of the pivot and {:?} m above it, looking along +Y\n", m.camera_distance, m.camera_height);
    t += "[camera]\n";
    t += &format!("width = {w}\nheight = {h}\n");
    t += &format!("fx = {f:.1}            # calibrate camera (from a {:.0}° lens guess)\nfy = {f:.1}            # calibrate camera\n", m.hfov_deg);
    t += &format!("cx = {:.1}            # calibrate camera\ncy = {:.1}            # calibrate camera\n", w as f64 / 2.0, h as f64 / 2.0);
    t += "dist = [0.0, 0.0, 0.0, 0.0, 0.0]   # calibrate camera\n";
    t += "rvec = [1.5707963, 0.0, 0.0]      # calibrate rig, then calibrate pivot\n";
    t += &format!("tvec = [0.0, {:?}, {:?}]      # calibrate rig, then calibrate pivot\n", m.camera_height, m.camera_distance);
    t += "latency_ms = 0.0     # calibrate latency (0: never measured; live warns)\n\n";
    t += "[pendulum]\n";
    t += &format!("length = {:?}\nrod_width = {:?}     # a tag and its one-cell white border must fit across it\nrod_thickness = {:?}\n", m.rod_length, m.rod_width, m.rod_thickness);
    for spec in m.tags {
        let (id, v) = parse_tag("--tag", spec, "ID:SIZE:S", 2)?;
        t += &format!("\n[[tags]]             # on the rod's front face\nid = {id}\nsize = {:?}          # the black square, measured on the print\ns = {:?}             # its centre from the pivot, along the rod\n", v[0], v[1]);
    }
    for spec in m.cart_tags {
        let (id, v) = parse_tag("--cart-tag", spec, "ID:SIZE:DX:DY:DZ", 4)?;
        t += &format!("\n[[cart_tags]]        # on the cart's front face\nid = {id}\nsize = {:?}\ndx = {:?}            # calibrate pivot\ndy = {:?}           # the cart's face in front of the rod's axis\ndz = {:?}          # calibrate pivot\n", v[0], v[1], v[2], v[3]);
    }
    // what it wrote must load, and the camera must see what it will track
    let rig = pendulum_vision::rig::Rig::from_toml(&t, std::path::Path::new("the rig rig init writes"))?;
    rig.validate()?;
    Ok(t)
}

/// `rig init`: writes the file, and says what the camera would not see.
pub fn init(m: &Measured, output: &std::path::Path) -> Result<()> {
    crate::io::check_output_dir(output)?;
    let text = init_text(m)?;
    let rig = pendulum_vision::rig::Rig::from_toml(&text, output)?;
    write_output(output, text.as_bytes())?;
    println!("wrote {} ({} rod tag{}, {} cart tag{}); next: `pendulum rig print {} -o tags.pdf --board chess:9x6:0.018`, then `calibrate camera`", output.display(), rig.tags.len(), if rig.tags.len() == 1 { "" } else { "s" }, rig.cart_tags.len(), if rig.cart_tags.len() == 1 { "" } else { "s" }, output.display());
    let unseen = pendulum_calib::extrinsics::tags_out_of_view(&rig, true);
    if !unseen.is_empty() {
        eprintln!("warning: from {} m the camera would not see {}: `calibrate pivot` needs the rod upright and hanging in view; stand it further back, or lower or raise it (--camera-distance, --camera-height)", m.camera_distance, unseen.join(", "));
    }
    Ok(())
}
