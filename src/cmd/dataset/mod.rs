//! `pendulum dataset generate | export | preview`.

mod export;
mod preview;

use anyhow::{bail, Result};
use pendulum_datasets::presets::{Motion, Preset};
use pendulum_datasets::write::generate;

use crate::cli::DatasetCommand;

pub fn run(c: &DatasetCommand) -> Result<()> {
    match c {
        DatasetCommand::Generate { preset, seed, frames, motion, fps, exposure_ms, rig, output } => {
            let mut p = Preset::by_name(preset)?;
            if let Some(r) = rig {
                p.rig = super::load_rig(r)?;
                // the rendered camera's readout and gamma are the preset's, whatever the file says
                p.describe_camera()?;
            }
            if let Some(m) = motion {
                p.motion = Motion::by_name(m)?;
            }
            if let Some(ms) = exposure_ms {
                if !(*ms >= 0.0 && ms.is_finite()) {
                    bail!("--exposure-ms must be 0 or more, got {}", crate::io::csv_f64(*ms));
                }
                p.effects.exposure_s = ms * 1e-3;
                p.effects.validate()?;
            }
            if let Some(f) = fps {
                if !(*f > 0.0 && f.is_finite()) || 1.0 / f < p.effects.exposure_s {
                    bail!("--fps {f} must be positive and leave room for the {} ms exposure", p.effects.exposure_s * 1e3);
                }
                p.fps = *f;
            }
            if *frames == 0 {
                bail!("--frames must be at least 1");
            }
            if !(p.fps >= 1.0 && p.fps <= 1000.0) {
                bail!("--fps must be in [1, 1000] Hz, got {}", crate::io::csv_f64(p.fps));
            }
            if 1.0 / p.fps < p.effects.exposure_s {
                bail!("--exposure-ms {} is longer than a frame at {} fps", exposure_ms.unwrap_or(p.effects.exposure_s * 1e3), p.fps);
            }
            crate::io::refuse_overwrite(&rig.iter().map(|r| ("--rig", r.as_path())).collect::<Vec<_>>(), &[("-o", output.as_path())])?;
            crate::io::check_output_dir(output)?;
            let bar = crate::progress::bar(*frames as u64, "rendering");
            let s = generate(&p, *seed, *frames, output, &mut |k| bar.set_position(k as u64)).map_err(|e| match e {
                pendulum_datasets::DatasetError::Recording(pendulum_recordings::RecordingError::Output(e)) => crate::io::write_error(output, e),
                e => anyhow::Error::new(e).context(format!("cannot write {}", output.display())),
            })?;
            bar.finish_and_clear();
            println!("{}: {} frames ({} with every rod tag visible), {} sensor readings", output.display(), s.frames, s.visible_frames, s.readings);
            Ok(())
        }
        DatasetCommand::Export { dataset, video } => export::export(dataset, video),
        DatasetCommand::Preview { dataset, output, count } => preview::preview(dataset, output, *count),
    }
}

