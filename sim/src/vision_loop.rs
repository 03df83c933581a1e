//! The camera in the simulated loop: a [`Sensor`] that renders what the
//! camera sees of the simulated state (exposure blur from the physics
//! steps), delivers each frame after the camera's latency, tracks it with
//! the causal tracker, and hands each fit to the loop's observer as a
//! reading stamped at mid-exposure (the observer predicts it to "now").

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use opencv::prelude::*;
use pendulum_control::observer::{Reading, SensorReading};
use pendulum_control::plant::State;
use pendulum_control::sensor::Sensor;
use pendulum_vision::fit::AngleMeasurement;
use pendulum_vision::rig::Rig;
use pendulum_vision::source::Frame;
use pendulum_vision::tracker::{Tracker, TrackerConfig};

use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::exposure::{Exposure, RenderPath};
use pendulum_datasets::{DatasetError, Result};
use pendulum_datasets::render::{RenderConfig, Renderer, SceneState};
use pendulum_datasets::rng::Rng;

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

/// A rendered frame waiting for its delivery time.
struct InFlight {
    ready_s: f64,
    frame: Frame,
    jpeg: Option<Vec<u8>>,
}

/// Per-run statistics of the camera.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VisionStats {
    /// Frames exposed.
    pub frames: usize,
    /// Frames delivered (not dropped).
    pub delivered: usize,
    /// Delivered frames that produced a measurement.
    pub frames_valid: usize,
    /// Blur sub-frames rendered, over all frames.
    pub subframes: usize,
}

/// The camera-and-tracker sensor.
pub struct VisionSensor {
    exposure: Exposure,
    path: RenderPath,
    effects: ImageEffects,
    timing: CameraTiming,
    tracker: Tracker,
    history: VecDeque<(f64, State)>,
    next_frame: usize,
    in_flight: VecDeque<InFlight>,
    rng: Rng,
    stats: VisionStats,
    /// When recording: what was delivered since the recording last took it.
    recorded: Option<Rc<RefCell<Recorded>>>,
}

/// What a recording camera delivered since its recording last took it
/// ([`VisionSensor::recorded`]): a recording streamed as the run goes takes
/// it every tick, so a run of any length holds a tick's frames.
#[derive(Debug, Default)]
pub struct Recorded {
    /// Delivered frames as JPEG, with their mid-exposure times.
    pub images: Vec<(f64, Vec<u8>)>,
    /// The tracker's estimate of each delivered frame: (t, θ, ω, x,
    /// valid), t the frame's own mid-exposure.
    pub estimates: Vec<(f64, f64, f64, f64, bool)>,
}

impl std::fmt::Debug for VisionSensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VisionSensor").field("timing", &self.timing).field("stats", &self.stats).finish()
    }
}

impl VisionSensor {
    /// A camera of `rig` with these effects and timing, tracked causally.
    pub fn new(rig: &Rig, effects: ImageEffects, timing: CameraTiming, seed: u64, record_jpeg: bool) -> Result<Self> {
        effects.validate()?;
        timing.validate(effects.exposure_s)?;
        // the tracker's rig says the simulated camera's readout
        let mut tracked = rig.clone();
        tracked.camera.readout_ms = timing.readout_s * 1e3;
        let tracker = Tracker::new(&tracked, TrackerConfig { smoother_lag: 0, ..TrackerConfig::default() })?;
        Ok(Self {
            exposure: Exposure::new(Renderer::new(rig, RenderConfig::default())?, effects.clone()),
            path: RenderPath::default(),
            effects,
            timing,
            tracker,
            history: VecDeque::new(),
            next_frame: 0,
            in_flight: VecDeque::new(),
            rng: Rng::new(seed, 0xca3),
            stats: VisionStats::default(),
            recorded: record_jpeg.then(Rc::default),
        })
    }

    /// Where a recording camera leaves its delivered frames and their
    /// estimates (None unless made with `record_jpeg`); whoever records the
    /// run drains it.
    pub fn recorded(&self) -> Option<Rc<RefCell<Recorded>>> {
        self.recorded.clone()
    }

    /// Draws the frames with `path` from now on (the default is
    /// [`RenderPath::Patched`]; [`RenderPath::Reference`] is for comparing).
    pub fn set_render_path(&mut self, path: RenderPath) {
        self.path = path;
    }

    /// Counts so far.
    pub fn stats(&self) -> &VisionStats {
        &self.stats
    }

    /// Latency from mid-exposure (the middle row's) to delivery, s.
    pub fn latency_s(&self) -> f64 {
        0.5 * self.effects.exposure_s + 0.5 * self.timing.readout_s + self.timing.transfer_s
    }

    fn state_at(&self, t: f64) -> State {
        state_at(&self.history, t)
    }

    fn expose(&mut self, k: usize) {
        let start = k as f64 / self.timing.fps;
        let exp = self.effects.exposure_s;
        let (w, h) = (self.exposure.renderer().width(), self.exposure.renderer().height());
        let scene = |s: State| SceneState { x_m: s.x_m, theta_rad: s.theta_rad, occluders: vec![] };
        let motion = match self.timing.blur {
            BlurSampling::Fixed(_) => 0.0,
            BlurSampling::Adaptive { .. } => self.exposure.renderer().motion_px(&scene(self.state_at(start)), &scene(self.state_at(start + exp))),
        };
        let n = self.timing.blur.subframes(motion);
        self.stats.subframes += n;
        let readout = self.timing.readout_s;
        let reference;
        let px: &[u8] = match self.path {
            RenderPath::Patched if readout > 0.0 => {
                let rows = h as f64;
                let history = &self.history;
                let at = |i: usize, r: f64| scene(state_at(history, start + exp * (i as f64 + 0.5) / n as f64 + (r / rows - 0.5) * readout));
                self.exposure.expose_rolling(n, &at, ROLLING_BAND_ROWS, &mut self.rng)
            }
            RenderPath::Patched => {
                let states: Vec<SceneState> = (0..n).map(|i| scene(self.state_at(start + exp * (i as f64 + 0.5) / n as f64))).collect();
                self.exposure.expose(&states, &mut self.rng)
            }
            RenderPath::Reference => {
                let states: Vec<SceneState> = (0..n).map(|i| scene(self.state_at(start + exp * (i as f64 + 0.5) / n as f64))).collect();
                reference = self.exposure.expose_reference(&states, &mut self.rng);
                &reference
            }
        };
        self.stats.frames += 1;
        if self.timing.drop_rate > 0.0 && self.rng.uniform() < self.timing.drop_rate {
            return;
        }
        let t_mid = start + 0.5 * exp;
        let jpeg = if self.recorded.is_some() { pendulum_datasets::effects::encode(px, w, h, ".jpg", 80).ok() } else { None };
        let Ok(flat) = opencv::core::Mat::from_slice(px) else { return };
        let Ok(gray) = flat.reshape(1, h as i32).and_then(|m| m.try_clone()) else { return };
        self.in_flight.push_back(InFlight { ready_s: start + exp + 0.5 * readout + self.timing.transfer_s, frame: Frame { index: k, t_s: t_mid, gray }, jpeg });
    }
}

impl Sensor for VisionSensor {
    fn name(&self) -> &str {
        "vision"
    }

    fn observe(&mut self, t_s: f64, state: &State) {
        self.history.push_back((t_s, *state));
        // expose every frame whose exposure has ended
        loop {
            // the last row's exposure ends half the readout after the middle row's
            let end = self.next_frame as f64 / self.timing.fps + self.effects.exposure_s + 0.5 * self.timing.readout_s;
            if end > t_s {
                break;
            }
            let k = self.next_frame;
            self.expose(k);
            self.next_frame += 1;
        }
        // keep a little more history than one exposure
        let keep_from = self.next_frame as f64 / self.timing.fps - 0.05;
        while self.history.len() > 2 && self.history[1].0 < keep_from {
            self.history.pop_front();
        }
    }

    fn poll(&mut self, t_s: f64, _state: &State, out: &mut Vec<SensorReading>) {
        while self.in_flight.front().is_some_and(|f| f.ready_s <= t_s + 1e-9) {
            let Some(f) = self.in_flight.pop_front() else { break };
            self.stats.delivered += 1;
            if let Ok(est) = self.tracker.process(&f.frame) {
                if let Some(r) = &self.recorded {
                    r.borrow_mut().estimates.extend(est.iter().map(|e| (e.t_s, e.theta_rad, e.omega_rad_s, e.x_m, e.valid)));
                }
                for (t, m) in est.iter().filter(|e| e.valid).filter_map(|e| e.camera_measurement()) {
                    self.stats.frames_valid += 1;
                    out.extend(camera_reading(t, &m));
                }
            }
            if let (Some(j), Some(r)) = (f.jpeg, &self.recorded) {
                r.borrow_mut().images.push((f.frame.t_s, j));
            }
        }
    }
}

/// The observer's reading of one fit: θ, and x when the fit has it, with
/// the fit's covariance (a residual-free fit's zero variance becomes the
/// observer's floor). None for a fit without a finite θ and variance.
pub fn camera_reading(t_s: f64, m: &AngleMeasurement) -> Option<SensorReading> {
    let c = &m.covariance;
    let finite = |v: f64| v.is_finite().then_some(v);
    let theta_var = finite(c[(0, 0)])?.max(f64::MIN_POSITIVE);
    finite(m.theta_rad)?;
    let x = finite(m.x_m).zip(finite(c[(1, 1)])).zip(finite(c[(0, 1)]));
    let reading = match x {
        Some(((x_m, x_var), cov)) => Reading::Camera { theta_rad: m.theta_rad, x_m: Some(x_m), theta_var_rad2: theta_var, x_var_m2: x_var.max(f64::MIN_POSITIVE), theta_x_cov: cov },
        None => Reading::Camera { theta_rad: m.theta_rad, x_m: None, theta_var_rad2: theta_var, x_var_m2: 0.0, theta_x_cov: 0.0 },
    };
    Some(SensorReading::at(t_s, reading))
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
