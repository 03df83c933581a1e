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
    }
}
