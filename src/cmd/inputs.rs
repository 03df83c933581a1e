//! The rig an input is tracked with: a rig file (with its calibration), or
//! the one a dataset or recording carries; and a dataset's own exposure.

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
