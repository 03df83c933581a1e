//! Dataset files: MCAP recordings of rendered frames with ground truth and
//! sensor streams, written frame by frame in constant memory, and read back.
//!
//! Layout (interfaces.md §5): the rig as attachment `rig.toml`; metadata
//! `pendulum.dataset`; `/camera/image` as `foxglove.RawImage` (mono8) or
//! `foxglove.CompressedImage` (jpeg); `/pendulum/truth` {t, theta, omega, x,
//! v, frame, visible} at each frame's mid-exposure; `/pendulum/angle_sensor`,
//! `/pendulum/gyro` and `/cart/encoder` at their own rates.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Point3;
use pendulum_control::plant::State;
use pendulum_vision::image_msg;
use pendulum_vision::mcap_stream::{McapItem, McapStream};
use pendulum_vision::rig::Rig;
use pendulum_vision::tags::{TAG36H11_BLACK_CELLS, TAG36H11_TOTAL_CELLS};
use serde_json::json;

use crate::effects::encode;
use crate::error::{DatasetError, Result};
use crate::presets::Preset;
use crate::recording::{seconds_to_ns, JsonTopic, Recorder, ANGLE_SENSOR, ENCODER, GYRO};
use crate::render::{Occluder, Renderer, SceneState, Shutter};
use crate::rng::Rng;
use crate::sensors::{AngleSensorModel, EncoderModel, GyroModel, Reading, SensorSuite};
use crate::trajectory::Trajectory;

/// `/pendulum/truth` with the dataset's extra fields.
pub const DATASET_TRUTH: JsonTopic = JsonTopic {
    topic: "/pendulum/truth",
    schema_name: "pendulum.Truth",
    schema: r#"{"type":"object","properties":{"t":{"type":"number","description":"s"},"theta":{"type":"number","description":"rad"},"omega":{"type":"number","description":"rad/s"},"x":{"type":"number","description":"m"},"v":{"type":"number","description":"m/s"},"frame":{"type":"integer"},"visible":{"type":"boolean"}},"required":["t","theta","omega","x","v"]}"#,
};
/// Image topic.
pub const IMAGE_TOPIC: &str = "/camera/image";
/// Name of the rig attachment.
pub const RIG_ATTACHMENT: &str = "rig.toml";
/// Name of the metadata record.
pub const METADATA_NAME: &str = "pendulum.dataset";

/// Ground truth of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    /// 0-based frame index.
    pub frame: usize,
    /// Mid-exposure time, s.
    pub t_s: f64,
    /// State at mid-exposure.
    pub state: State,
    /// Every rod tag's printed area is in the image and uncovered for the whole exposure.
    pub visible: bool,
}

/// What `generate` wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateSummary {
    /// Frames written.
    pub frames: usize,
    /// Frames with every rod tag visible.
    pub visible_frames: usize,
    /// Sensor readings written.
    pub readings: usize,
}

/// Samples per side of a tag's printed area when testing visibility.
const VISIBILITY_GRID: usize = 9;

fn covered(rig: &Rig, cam_centre: Point3<f64>, p: &Point3<f64>, st: &SceneState, occluders: &[Occluder]) -> bool {
    // the cart face (toward the camera from the rod plane) and the occluders
    let mut planes: Vec<(f64, f64, f64, f64, f64)> = occluders.iter().map(|o| (o.y_m, o.x_m, o.z_m, o.width_m, o.height_m)).collect();
    planes.push((-rig.cart_front_dy(), st.x_m, -rig.cart.drop, rig.cart.width, rig.cart.height));
    planes.iter().any(|&(y, cx, cz, w, h)| {
        let lambda = (y - cam_centre.y) / (p.y - cam_centre.y);
        if !(lambda > 0.0 && lambda < 1.0) {
            return false;
        }
        let q = cam_centre + (p - cam_centre) * lambda;
        (q.x - cx).abs() <= 0.5 * w && (q.z - cz).abs() <= 0.5 * h
    })
}

/// Whether every rod tag's printed area (black square plus its one-cell
/// margin) is inside the image and uncovered, at this state.
pub fn tags_visible(rig: &Rig, st: &SceneState) -> bool {
    let cam = rig.camera_model();
    let centre = cam.centre_world();
    let margin = TAG36H11_TOTAL_CELLS as f64 / TAG36H11_BLACK_CELLS as f64;
    rig.tags.iter().all(|tag| {
        let big = pendulum_vision::rig::RodTag { size: tag.size * margin, ..tag.clone() };
        let c = rig.rod_tag_corners(&big, st.theta_rad, st.x_m);
        (0..VISIBILITY_GRID).all(|i| {
            (0..VISIBILITY_GRID).all(|j| {
                let (a, b) = (i as f64 / (VISIBILITY_GRID - 1) as f64, j as f64 / (VISIBILITY_GRID - 1) as f64);
                let p = c[0] + (c[1] - c[0]) * a + (c[3] - c[0]) * b;
                cam.project(&p).is_some_and(|px| cam.in_image(&px)) && !covered(rig, centre, &p, st, &st.occluders)
            })
        })
    })
}

fn scene(traj: &dyn Trajectory, preset: &Preset, t: f64) -> SceneState {
    let s = traj.state(t);
    SceneState { x_m: s.x_m, theta_rad: s.theta_rad, occluders: preset.occluders.at(t) }
}

/// Mid-exposure time of frame k, s.
pub fn frame_time(preset: &Preset, k: usize) -> f64 {
    k as f64 / preset.fps + 0.5 * preset.effects.exposure_s
}

/// Renders frame k (blur and rolling shutter included) and its truth.
pub fn render_frame(renderer: &Renderer, preset: &Preset, traj: &dyn Trajectory, k: usize, rng: &mut Rng) -> (Vec<u8>, FrameTruth) {
    let fx = &preset.effects;
    let (w, h) = (renderer.width(), renderer.height());
    let t_mid = frame_time(preset, k);
    let n = fx.blur_subframes.max(1);
    let mut acc = vec![0.0f32; w * h];
    let mut buf = Vec::new();
    let mut times = Vec::new();
    for i in 0..n {
        let dt = if n == 1 { 0.0 } else { ((i as f64 + 0.5) / n as f64 - 0.5) * fx.exposure_s };
        let t = t_mid + dt;
        times.push(t);
        if fx.rolling_shutter_row_s > 0.0 {
            let row_time = |j: usize| t + (j as f64 - 0.5 * h as f64) * fx.rolling_shutter_row_s;
            renderer.render_into(&mut buf, Shutter::Rolling(&|j| scene(traj, preset, row_time(j))));
        } else {
            renderer.render_into(&mut buf, Shutter::Global(&scene(traj, preset, t)));
        }
        acc.iter_mut().zip(&buf).for_each(|(a, b)| *a += b);
    }
    let inv = 1.0 / n as f32;
    acc.iter_mut().for_each(|a| *a *= inv);
    let pixels = fx.apply(&acc, w, h, rng);
    // visible over the whole exposure (and every row's time with a rolling shutter)
    let half_rows = 0.5 * h as f64 * fx.rolling_shutter_row_s;
    let checks = [t_mid - 0.5 * fx.exposure_s - half_rows, t_mid, t_mid + 0.5 * fx.exposure_s + half_rows];
    let visible = checks.iter().all(|&t| tags_visible(&preset.rig, &scene(traj, preset, t)));
    (pixels, FrameTruth { frame: k, t_s: t_mid, state: traj.state(t_mid), visible })
}

fn image_message(pixels: &[u8], w: usize, h: usize, t_s: f64, jpeg: Option<i32>) -> Result<(bool, Vec<u8>)> {
    use foxglove::Encode;
    let ns = seconds_to_ns(t_s);
    let ts = foxglove::messages::Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32);
    let mut out = Vec::new();
    match jpeg {
        Some(q) => {
            let msg = foxglove::messages::CompressedImage { timestamp: Some(ts), frame_id: "camera".into(), data: encode(pixels, w, h, ".jpg", q)?.into(), format: "jpeg".into() };
            msg.encode(&mut out).map_err(|e| DatasetError::Invalid(e.to_string()))?;
            Ok((true, out))
        }
        None => {
            let msg = foxglove::messages::RawImage {
                timestamp: Some(ts),
                frame_id: "camera".into(),
                width: w as u32,
                height: h as u32,
                encoding: "mono8".into(),
                step: w as u32,
                data: pixels.to_vec().into(),
            };
            msg.encode(&mut out).map_err(|e| DatasetError::Invalid(e.to_string()))?;
            Ok((false, out))
        }
    }
}

/// Writes a dataset of `frames` frames; `progress(k)` is called after each.
/// The output is a function of (preset, seed, frames) alone.
pub fn generate(preset: &Preset, seed: u64, frames: usize, path: &Path, progress: &mut dyn FnMut(usize)) -> Result<GenerateSummary> {
    if frames == 0 {
        return Err(DatasetError::Invalid("--frames must be at least 1".into()));
    }
    let duration = frames as f64 / preset.fps + preset.effects.exposure_s;
    let traj = preset.motion.trajectory(seed, duration)?;
    let renderer = Renderer::new(&preset.rig, crate::render::RenderConfig { texture_seed: seed, ..preset.render.clone() })?;
    let (w, h) = (renderer.width(), renderer.height());
    let mut rec = Recorder::create(path)?;
    rec.attach(RIG_ATTACHMENT, "application/toml", preset.rig.to_toml().as_bytes())?;
    let meta: BTreeMap<String, String> = [
        ("preset", preset.name.to_string()),
        ("seed", seed.to_string()),
        ("frames", frames.to_string()),
        ("fps", preset.fps.to_string()),
        ("exposure_s", preset.effects.exposure_s.to_string()),
        ("width", w.to_string()),
        ("height", h.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    rec.metadata(METADATA_NAME, meta)?;
    rec.add_json_topic(&DATASET_TRUTH)?;
    let mut sensors = SensorSuite::new(AngleSensorModel::default(), GyroModel::default(), EncoderModel::default(), seed);
    let mut noise = Rng::new(seed, 0x1_0a5e);
    let mut readings = Vec::new();
    let mut summary = GenerateSummary { frames, visible_frames: 0, readings: 0 };
    for k in 0..frames {
        let (pixels, truth) = render_frame(&renderer, preset, traj.as_ref(), k, &mut noise);
        readings.clear();
        sensors.advance(traj.as_ref(), truth.t_s, &mut readings);
        for r in &readings {
            match *r {
                Reading::Angle { t_s, theta_rad } => rec.write_json(&ANGLE_SENSOR, seconds_to_ns(t_s), &json!({"t": t_s, "theta": theta_rad}))?,
                Reading::Gyro { t_s, omega_rad_s } => rec.write_json(&GYRO, seconds_to_ns(t_s), &json!({"t": t_s, "omega": omega_rad_s}))?,
                Reading::Encoder { t_s, x_m } => rec.write_json(&ENCODER, seconds_to_ns(t_s), &json!({"t": t_s, "x": x_m}))?,
            }
        }
        summary.readings += readings.len();
        let (compressed, msg) = image_message(&pixels, w, h, truth.t_s, preset.effects.jpeg_quality)?;
        if compressed {
            rec.add_foxglove_topic::<foxglove::messages::CompressedImage>(IMAGE_TOPIC)?;
        } else {
            rec.add_foxglove_topic::<foxglove::messages::RawImage>(IMAGE_TOPIC)?;
        }
        let ns = seconds_to_ns(truth.t_s);
        rec.write_bytes(IMAGE_TOPIC, ns, &msg)?;
        let s = truth.state;
        rec.write_json(
            &DATASET_TRUTH,
            ns,
            &json!({"t": truth.t_s, "theta": s.theta_rad, "omega": s.omega_rad_s, "x": s.x_m, "v": s.v_m_s, "frame": k, "visible": truth.visible}),
        )?;
        summary.visible_frames += truth.visible as usize;
        progress(k + 1);
    }
    rec.finish()?;
    Ok(summary)
}

/// A frame read back from a dataset.
pub struct DatasetFrame {
    /// Frame index.
    pub frame: usize,
    /// Image timestamp (log time), s.
    pub t_s: f64,
    /// Decoded grey image.
    pub image: opencv::core::Mat,
    /// Its ground truth.
    pub truth: Option<FrameTruth>,
    /// The newest angle-sensor reading (t, θ) recorded before this frame.
    pub angle_sensor: Option<(f64, f64)>,
}

/// Streams a dataset's frames (constant memory).
pub struct DatasetReader {
    stream: McapStream,
    /// The rig stored in the file.
    pub rig: Rig,
    /// The metadata record.
    pub metadata: BTreeMap<String, String>,
    pending: Option<(f64, opencv::core::Mat)>,
    next_frame: usize,
    buffered: Vec<McapItem>,
    angle_sensor: Option<(f64, f64)>,
}

impl DatasetReader {
    /// Opens a dataset; the rig attachment must come before any frame.
    pub fn open(path: &Path) -> Result<Self> {
        let mut stream = McapStream::open(path).map_err(|e| DatasetError::Invalid(e.to_string()))?;
        let mut rig = None;
        let mut metadata = BTreeMap::new();
        let mut buffered = Vec::new();
        while rig.is_none() || metadata.is_empty() {
            match stream.next_item() {
                None => break,
                Some(Err(e)) => return Err(DatasetError::Invalid(e.to_string())),
                Some(Ok(McapItem::Attachment { name, data, .. })) if name == RIG_ATTACHMENT => {
                    let text = String::from_utf8(data).map_err(|_| DatasetError::Invalid("rig attachment is not UTF-8".into()))?;
                    rig = Some(Rig::from_toml(&text, path).map_err(|e| DatasetError::Invalid(e.to_string()))?);
                }
                Some(Ok(McapItem::Metadata { name, entries })) if name == METADATA_NAME => metadata = entries,
                Some(Ok(item)) => {
                    buffered.push(item);
                    if buffered.len() > 16 {
                        break;
                    }
                }
            }
        }
        let rig = rig.ok_or_else(|| DatasetError::Invalid(format!(
                "{}: no `{RIG_ATTACHMENT}` attachment, so not a dataset: a dataset carries its rig and each frame's ground truth, which recordings of `sim --mcap` and `demo` do not; make one with `pendulum dataset generate --preset clean --seed 1 -o clean.mcap` (or track the recording's frames with `pendulum track REC.mcap --rig RIG.toml`)",
                path.display()
            )))?;
        buffered.reverse();
        Ok(Self { stream, rig, metadata, pending: None, next_frame: 0, buffered, angle_sensor: None })
    }

    fn item(&mut self) -> Option<Result<McapItem>> {
        if let Some(i) = self.buffered.pop() {
            return Some(Ok(i));
        }
        self.stream.next_item().map(|r| r.map_err(|e| DatasetError::Invalid(e.to_string())))
    }

    /// The next frame with its truth; None at the end.
    pub fn next_frame(&mut self) -> Option<Result<DatasetFrame>> {
        loop {
            match self.item() {
                None => {
                    return self.pending.take().map(|(t_s, image)| {
                        self.next_frame += 1;
                        Ok(DatasetFrame { frame: self.next_frame - 1, t_s, image, truth: None, angle_sensor: self.angle_sensor })
                    });
                }
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(McapItem::Message { channel, log_time_ns, data })) => {
                    if channel.topic == IMAGE_TOPIC {
                        let img = match image_msg::decode(&channel.schema_name, &data).and_then(|d| image_msg::to_gray(&d.mat)) {
                            Ok(m) => m,
                            Err(e) => return Some(Err(DatasetError::Invalid(format!("frame {}: {e}", self.next_frame)))),
                        };
                        if let Some((t_s, image)) = self.pending.replace((log_time_ns as f64 * 1e-9, img)) {
                            self.next_frame += 1;
                            return Some(Ok(DatasetFrame { frame: self.next_frame - 1, t_s, image, truth: None, angle_sensor: self.angle_sensor }));
                        }
                    } else if channel.topic == ANGLE_SENSOR.topic {
                        if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&data) {
                            if let (Some(t), Some(th)) = (v["t"].as_f64(), v["theta"].as_f64()) {
                                self.angle_sensor = Some((t, th));
                            }
                        }
                    } else if channel.topic == DATASET_TRUTH.topic {
                        let v: serde_json::Value = match serde_json::from_slice(&data) {
                            Ok(v) => v,
                            Err(e) => return Some(Err(DatasetError::Json(e))),
                        };
                        let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
                        let truth = FrameTruth {
                            frame: v["frame"].as_u64().unwrap_or(self.next_frame as u64) as usize,
                            t_s: f("t"),
                            state: State { x_m: f("x"), v_m_s: f("v"), theta_rad: f("theta"), omega_rad_s: f("omega") },
                            visible: v["visible"].as_bool().unwrap_or(true),
                        };
                        if let Some((t_s, image)) = self.pending.take() {
                            self.next_frame += 1;
                            return Some(Ok(DatasetFrame { frame: self.next_frame - 1, t_s, image, truth: Some(truth), angle_sensor: self.angle_sensor }));
                        }
                    }
                }
                Some(Ok(_)) => {}
            }
        }
    }
}
