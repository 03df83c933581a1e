//! Writing dataset files: each frame rendered with its ground truth and the
//! sensor streams, streamed into an MCAP recording in constant memory, in
//! the layout `pendulum-recordings` reads back (its `dataset` module, which
//! names the attachment, metadata and topics).

use std::collections::BTreeMap;
use std::path::Path;

use pendulum_recordings::dataset::{EXPOSURE_KEY, METADATA_NAME, RIG_ATTACHMENT};
use pendulum_recordings::image_msg::mono8_message;
use pendulum_recordings::messages::{seconds_to_ns, AngleSensor, Encoder, Gyro, JsonMessage, Truth, IMAGE_TOPIC};
use pendulum_recordings::recorder::Recorder;

use crate::dataset::render_frame;
use crate::effects::encode;
use crate::error::{DatasetError, Result};
use crate::presets::Preset;
use crate::render::{RenderConfig, Renderer};
use crate::rng::Rng;
use crate::sensors::{AngleSensorModel, EncoderModel, GyroModel, SensorSuite};
use pendulum_control::observer::Reading;

/// What [`generate`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateSummary {
    /// Frames written.
    pub frames: usize,
    /// Frames with every rod tag visible.
    pub visible_frames: usize,
    /// Sensor readings written.
    pub readings: usize,
}

/// Writes a dataset of `frames` frames; `progress(k)` is called after each.
/// The output is a function of (preset, seed, frames) alone.
pub fn generate(preset: &Preset, seed: u64, frames: usize, path: &Path, progress: &mut dyn FnMut(usize)) -> Result<GenerateSummary> {
    if frames == 0 {
        return Err(DatasetError::Invalid("--frames must be at least 1".into()));
    }
    let duration = frames as f64 / preset.fps + preset.effects.exposure_s;
    let traj = preset.motion.trajectory(seed, duration)?;
    let renderer = Renderer::new(&preset.rig, RenderConfig { texture_seed: seed, ..preset.render.clone() })?;
    let (w, h) = (renderer.width(), renderer.height());
    let mut rec = Recorder::create(path)?;
    rec.attach(RIG_ATTACHMENT, "application/toml", preset.rig.to_toml().as_bytes())?;
    let meta: BTreeMap<String, String> = [
        ("preset", preset.name.to_string()),
        ("seed", seed.to_string()),
        ("frames", frames.to_string()),
        ("fps", preset.fps.to_string()),
        (EXPOSURE_KEY, preset.effects.exposure_s.to_string()),
        ("width", w.to_string()),
        ("height", h.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    rec.metadata(METADATA_NAME, meta)?;
    rec.add_json_topic(&Truth::TOPIC)?;
    let mut sensors = SensorSuite::new(AngleSensorModel::default(), GyroModel::default(), EncoderModel::default(), seed);
    let mut noise = Rng::new(seed, 0x1_0a5e);
    let mut readings = Vec::new();
    let mut summary = GenerateSummary { frames, visible_frames: 0, readings: 0 };
    for k in 0..frames {
        let (pixels, truth) = render_frame(&renderer, preset, traj.as_ref(), k, &mut noise);
        readings.clear();
        sensors.advance(traj.as_ref(), truth.t_s, &mut readings);
        for r in &readings {
            let t_s = r.t_s;
            match r.reading {
                Reading::AngleSensor { theta_rad, .. } => rec.write(seconds_to_ns(t_s), &AngleSensor { t: t_s, theta: theta_rad })?,
                Reading::Gyro { omega_rad_s, .. } => rec.write(seconds_to_ns(t_s), &Gyro { t: t_s, omega: omega_rad_s })?,
                Reading::Encoder { x_m, .. } => rec.write(seconds_to_ns(t_s), &Encoder { t: t_s, x: x_m })?,
                Reading::Camera { .. } | Reading::FullState(_) => {}
            }
        }
        summary.readings += readings.len();
        let ns = seconds_to_ns(truth.t_s);
        match preset.effects.jpeg_quality {
            Some(q) => rec.write_jpeg(ns, encode(&pixels, w, h, ".jpg", q)?)?,
            None => rec.write_foxglove(IMAGE_TOPIC, ns, &mono8_message(ns, pixels, w as u32, h as u32))?,
        }
        let s = truth.state;
        rec.write(ns, &Truth { t: truth.t_s, theta: s.theta_rad, omega: s.omega_rad_s, x: s.x_m, v: s.v_m_s, frame: Some(k as u64), visible: Some(truth.visible) })?;
        summary.visible_frames += truth.visible as usize;
        progress(k + 1);
    }
    rec.finish()?;
    Ok(summary)
}
