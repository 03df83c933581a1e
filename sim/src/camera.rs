//! One simulated camera: its exposure, motion blur, rolling shutter,
//! image effects and lost frames, as a sans-io core ([`CameraSim`]) that
//! reads no clock. It exposes frame k from the true motion it is handed and
//! says when the frame is ready. [`crate::vision_loop::VisionSensor`] steps
//! it with the simulator's physics; [`crate::live_rig::LiveRig::camera`]
//! runs it on its own thread against the wall clock.

use std::collections::VecDeque;

use opencv::prelude::*;
use pendulum_control::plant::State;
use pendulum_vision::rig::Rig;
use pendulum_vision::source::Frame;

use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::exposure::{Exposure, RenderPath};
use pendulum_datasets::render::{RenderConfig, Renderer, SceneState};
use pendulum_datasets::rng::Rng;
use pendulum_datasets::{DatasetError, Result};

/// The camera's timing.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraTiming {
    /// Frame rate, Hz. Default 60.
    pub fps: f64,
    /// Readout plus transfer after the exposure ends, s: the frame reaches
    /// the tracker this long after its exposure ends. Default 0.008.
    pub transfer_s: f64,
    /// Fraction of frames lost in transfer, 0..1 (seeded). Default 0.
    pub drop_rate: f64,
    /// How many sub-frames each exposure's blur is rendered from (the
    /// states interpolated from the 1 ms physics steps). Default
    /// [`BlurSampling::default`].
    pub blur: BlurSampling,
    /// Rolling-shutter readout, top row to bottom, s; 0 (the default) is a
    /// global shutter. Row r of H is exposed at t_mid + (r/H − 0.5)·readout,
    /// drawn in bands of [`ROLLING_BAND_ROWS`] rows; the frame leaves the
    /// camera `transfer_s` after its last row's exposure ends, and the
    /// tracker's rig says the readout, as a calibrated rig would. Drawn by
    /// [`RenderPath::Patched`] only: [`RenderPath::Reference`] stays global.
    pub readout_s: f64,
}

/// Rows of a rolling-shutter band drawn at one instant: at a 25 ms readout
/// over 480 rows a row sits within 0.1 ms of its own time.
pub const ROLLING_BAND_ROWS: usize = 4;
/// Longest rolling-shutter readout, s (a frame interval at 10 Hz).
pub const MAX_READOUT_S: f64 = 0.1;

impl Default for CameraTiming {
    fn default() -> Self {
        Self { fps: 60.0, transfer_s: 0.008, drop_rate: 0.0, blur: BlurSampling::default(), readout_s: 0.0 }
    }
}

/// How many sub-frames an exposure's motion blur averages, each rendered at
/// the middle of its equal share of the exposure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BlurSampling {
    /// Always this many (≥ 1).
    Fixed(usize),
    /// As few as keep the image motion between consecutive sub-frames
    /// within `step_px`: ⌈D / step_px⌉ for a frame whose moving outlines'
    /// corners move at most D px over the exposure, at least one and at
    /// most `max`. A still frame is one render; a fast swing gets as many
    /// as its blur needs.
    Adaptive {
        /// Largest image motion between consecutive sub-frames, px (> 0).
        step_px: f64,
        /// Most sub-frames (≥ 1).
        max: usize,
    },
}

impl Default for BlurSampling {
    /// [`BlurSampling::Adaptive`] with a tenth-of-a-pixel step, at most 32.
    fn default() -> Self {
        Self::Adaptive { step_px: 0.1, max: 32 }
    }
}

impl BlurSampling {
    /// The sub-frame count for an exposure over which the image moves `motion_px`.
    pub fn subframes(&self, motion_px: f64) -> usize {
        match *self {
            Self::Fixed(n) => n,
            Self::Adaptive { step_px, max } => {
                let n = (motion_px / step_px).ceil();
                if n.is_nan() || n >= max as f64 {
                    max
                } else {
                    (n as usize).max(1)
                }
            }
        }
    }
}

/// Highest camera frame rate, Hz: a 1 ms physics step renders at most 1000 frames a second.
pub const MAX_FPS: f64 = 1000.0;
/// Longest transfer after the exposure, s: the observer keeps 500 ms of readings.
pub const MAX_TRANSFER_S: f64 = 0.4;
/// Most blur sub-frames per exposure: each is a full render.
pub const MAX_BLUR_SUBFRAMES: usize = 64;

impl CameraTiming {
    /// Checks every field against its range, and that a frame interval
    /// holds an exposure of `exposure_s`.
    pub fn validate(&self, exposure_s: f64) -> Result<()> {
        let out = |field, value, allowed| Err(DatasetError::OutOfRange(pendulum_limits::OutOfRange::new("CameraTiming", field, value, allowed)));
        if !(self.fps > 0.0 && self.fps <= MAX_FPS) {
            return out("fps", self.fps, "(0, 1000] Hz");
        }
        if 1.0 / self.fps < exposure_s {
            return Err(DatasetError::Invalid(format!("CameraTiming: a {} Hz frame interval is shorter than the {} ms exposure", self.fps, exposure_s * 1e3)));
        }
        if !(self.transfer_s >= 0.0 && self.transfer_s <= MAX_TRANSFER_S) {
            return out("transfer_s", self.transfer_s, "[0, 0.4] s");
        }
        if !(0.0..1.0).contains(&self.drop_rate) {
            return out("drop_rate", self.drop_rate, "[0, 1)");
        }
        if !(self.readout_s >= 0.0 && self.readout_s <= MAX_READOUT_S) {
            return out("readout_s", self.readout_s, "[0, 0.1] s");
        }
        match self.blur {
            BlurSampling::Fixed(n) if !(1..=MAX_BLUR_SUBFRAMES).contains(&n) => return out("blur", n as f64, "[1, 64] sub-frames"),
            BlurSampling::Adaptive { step_px, .. } if !(step_px.is_finite() && step_px > 0.0) => return out("blur step_px", step_px, "(0, ∞) px"),
            BlurSampling::Adaptive { max, .. } if !(1..=MAX_BLUR_SUBFRAMES).contains(&max) => return out("blur max", max as f64, "[1, 64] sub-frames"),
            _ => {}
        }
        Ok(())
    }
}

/// A frame exposed and not lost: what the camera delivers, when.
pub struct Exposed {
    /// The frame: its index k, its mid-exposure (the middle row's), its pixels.
    pub frame: Frame,
    /// When it reaches the tracker, s: its last row's exposure end plus the
    /// transfer.
    pub ready_s: f64,
    /// The frame as a JPEG, when the camera encodes them.
    pub jpeg: Option<Vec<u8>>,
}

/// Counts of a camera's exposures.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CameraStats {
    /// Frames exposed (lost ones included).
    pub frames: usize,
    /// Blur sub-frames rendered, over all frames.
    pub subframes: usize,
}

/// The camera's core. See the module documentation.
pub struct CameraSim {
    exposure: Exposure,
    path: RenderPath,
    effects: ImageEffects,
    timing: CameraTiming,
    rng: Rng,
    encode_jpeg: bool,
    stats: CameraStats,
}

impl CameraSim {
    /// A camera of `rig` with these effects and timing; `rng` draws its
    /// image noise and its losses; with `encode_jpeg` each frame delivered
    /// also comes as a JPEG.
    pub fn new(rig: &Rig, effects: ImageEffects, timing: CameraTiming, rng: Rng, encode_jpeg: bool) -> Result<Self> {
        effects.validate()?;
        timing.validate(effects.exposure_s)?;
        Ok(Self { exposure: Exposure::new(Renderer::new(rig, RenderConfig::default())?, effects.clone()), path: RenderPath::default(), effects, timing, rng, encode_jpeg, stats: CameraStats::default() })
    }

    /// Draws the frames with `path` from now on (the default is
    /// [`RenderPath::Patched`]; [`RenderPath::Reference`] is for comparing).
    pub fn set_render_path(&mut self, path: RenderPath) {
        self.path = path;
    }

    /// The timing.
    pub fn timing(&self) -> &CameraTiming {
        &self.timing
    }

    /// Counts so far.
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// Latency from mid-exposure (the middle row's) to delivery, s.
    pub fn latency_s(&self) -> f64 {
        0.5 * self.effects.exposure_s + 0.5 * self.timing.readout_s + self.timing.transfer_s
    }

    /// Frame k's mid-exposure (its middle row's), s: its stamp.
    pub fn mid_exposure_s(&self, k: usize) -> f64 {
        k as f64 / self.timing.fps + 0.5 * self.effects.exposure_s
    }

    /// When frame k's last row has been exposed, s: from then on it can be
    /// exposed (frame k starts at k / fps).
    pub fn exposed_by_s(&self, k: usize) -> f64 {
        k as f64 / self.timing.fps + self.effects.exposure_s + 0.5 * self.timing.readout_s
    }

    /// Exposes frame k from the true motion, `state_at(t)` for any t within
    /// its exposure: None when the frame is lost.
    pub fn expose(&mut self, k: usize, state_at: &dyn Fn(f64) -> State) -> Option<Exposed> {
        let t_mid = self.mid_exposure_s(k);
        let start = k as f64 / self.timing.fps;
        let exp = self.effects.exposure_s;
        let (w, h) = (self.exposure.renderer().width(), self.exposure.renderer().height());
        let scene = |s: State| SceneState { x_m: s.x_m, theta_rad: s.theta_rad, occluders: vec![] };
        let motion = match self.timing.blur {
            BlurSampling::Fixed(_) => 0.0,
            BlurSampling::Adaptive { .. } => self.exposure.renderer().motion_px(&scene(state_at(start)), &scene(state_at(start + exp))),
        };
        let n = self.timing.blur.subframes(motion);
        self.stats.subframes += n;
        let readout = self.timing.readout_s;
        let reference;
        let px: &[u8] = match self.path {
            RenderPath::Patched if readout > 0.0 => {
                let rows = h as f64;
                let at = |i: usize, r: f64| scene(state_at(start + exp * (i as f64 + 0.5) / n as f64 + (r / rows - 0.5) * readout));
                self.exposure.expose_rolling(n, &at, ROLLING_BAND_ROWS, &mut self.rng)
            }
            RenderPath::Patched => {
                let states: Vec<SceneState> = (0..n).map(|i| scene(state_at(start + exp * (i as f64 + 0.5) / n as f64))).collect();
                self.exposure.expose(&states, &mut self.rng)
            }
            RenderPath::Reference => {
                let states: Vec<SceneState> = (0..n).map(|i| scene(state_at(start + exp * (i as f64 + 0.5) / n as f64))).collect();
                reference = self.exposure.expose_reference(&states, &mut self.rng);
                &reference
            }
        };
        self.stats.frames += 1;
        if self.timing.drop_rate > 0.0 && self.rng.uniform() < self.timing.drop_rate {
            return None;
        }
        let jpeg = if self.encode_jpeg { pendulum_datasets::effects::encode(px, w, h, ".jpg", 80).ok() } else { None };
        let flat = opencv::core::Mat::from_slice(px).ok()?;
        let gray = flat.reshape(1, h as i32).and_then(|m| m.try_clone()).ok()?;
        Some(Exposed { ready_s: start + exp + 0.5 * readout + self.timing.transfer_s, frame: Frame { index: k, t_s: t_mid, gray }, jpeg })
    }
}

/// The state at `t` by linear interpolation between the two physics states
/// around it in a time-sorted history (the nearest end outside it).
pub(crate) fn state_at(history: &VecDeque<(f64, State)>, t: f64) -> State {
    let k = history.partition_point(|(ts, _)| *ts < t);
    match (k.checked_sub(1).and_then(|i| history.get(i)), history.get(k)) {
        (Some(a), Some(b)) if b.0 > a.0 => {
            let u = (t - a.0) / (b.0 - a.0);
            let l = |p: f64, q: f64| p + (q - p) * u;
            State { x_m: l(a.1.x_m, b.1.x_m), v_m_s: l(a.1.v_m_s, b.1.v_m_s), theta_rad: l(a.1.theta_rad, b.1.theta_rad), omega_rad_s: l(a.1.omega_rad_s, b.1.omega_rad_s) }
        }
        (_, Some(b)) => b.1,
        (Some(a), None) => a.1,
        (None, None) => State::default(),
    }
}

#[cfg(test)]
mod timing_tests {
    use super::CameraTiming;
    use pendulum_datasets::DatasetError;

    #[test]
    fn camera_timing_names_the_bad_field() {
        assert!(CameraTiming::default().validate(0.002).is_ok());
        for (t, field) in [
            (CameraTiming { fps: f64::INFINITY, ..Default::default() }, "fps"),
            (CameraTiming { transfer_s: f64::NAN, ..Default::default() }, "transfer_s"),
            (CameraTiming { drop_rate: 1.0, ..Default::default() }, "drop_rate"),
            (CameraTiming { blur: super::BlurSampling::Fixed(0), ..Default::default() }, "blur"),
            (CameraTiming { blur: super::BlurSampling::Adaptive { step_px: f64::NAN, max: 8 }, ..Default::default() }, "blur step_px"),
        ] {
            match t.validate(0.002) {
                Err(DatasetError::OutOfRange(e)) => assert_eq!(e.field, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        assert!(CameraTiming { fps: 500.0, ..Default::default() }.validate(0.004).is_err(), "exposure longer than the frame");
    }
}
