//! The camera in the simulated loop: a [`Sensor`] that renders what the
//! camera sees of the simulated state (exposure blur from the physics
//! steps), delivers each frame after the camera's latency, tracks it with
//! the causal tracker through the same front end as `live`
//! ([`pendulum_vision::front_end`]), and hands each fit to the loop's observer as a
//! reading stamped at mid-exposure (the observer predicts it to "now").

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use pendulum_control::observer::{Reading, SensorReading};
use pendulum_control::plant::State;
use pendulum_control::sensor::Sensor;
use pendulum_vision::fit::AngleMeasurement;
use pendulum_vision::rig::Rig;
use pendulum_vision::front_end::{Arrival, VisionFrontEnd};
use pendulum_vision::tracker::{Tracker, TrackerConfig};

use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::exposure::RenderPath;
use pendulum_datasets::Result;
use pendulum_datasets::rng::Rng;

use crate::camera::CameraSim;
use crate::camera::{state_at, Exposed};
pub use crate::camera::{BlurSampling, CameraTiming, MAX_BLUR_SUBFRAMES, MAX_FPS, MAX_READOUT_S, MAX_TRANSFER_S, ROLLING_BAND_ROWS};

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
    camera: CameraSim,
    front: VisionFrontEnd,
    history: VecDeque<(f64, State)>,
    next_frame: usize,
    in_flight: VecDeque<Exposed>,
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
        f.debug_struct("VisionSensor").field("timing", self.camera.timing()).field("stats", &self.stats).finish()
    }
}

impl VisionSensor {
    /// A camera of `rig` with these effects and timing, tracked causally.
    pub fn new(rig: &Rig, effects: ImageEffects, timing: CameraTiming, seed: u64, record_jpeg: bool) -> Result<Self> {
        // the tracker's rig says the simulated camera's readout
        let mut tracked = rig.clone();
        tracked.camera.readout_ms = timing.readout_s * 1e3;
        let camera = CameraSim::new(rig, effects, timing, Rng::new(seed, 0xca3), record_jpeg)?;
        let tracker = Tracker::new(&tracked, TrackerConfig { smoother_lag: 0, ..TrackerConfig::default() })?;
        Ok(Self {
            camera,
            front: VisionFrontEnd::new(tracker, 0.0),
            history: VecDeque::new(),
            next_frame: 0,
            in_flight: VecDeque::new(),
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
        self.camera.set_render_path(path);
    }

    /// Counts so far.
    pub fn stats(&self) -> &VisionStats {
        &self.stats
    }

    /// Latency from mid-exposure (the middle row's) to delivery, s.
    pub fn latency_s(&self) -> f64 {
        self.camera.latency_s()
    }

    fn expose(&mut self, k: usize) {
        let history = &self.history;
        let exposed = self.camera.expose(k, &|t| state_at(history, t));
        let c = self.camera.stats();
        (self.stats.frames, self.stats.subframes) = (c.frames, c.subframes);
        self.in_flight.extend(exposed);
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
            if self.camera.exposed_by_s(self.next_frame) > t_s {
                break;
            }
            let k = self.next_frame;
            self.expose(k);
            self.next_frame += 1;
        }
        // keep a little more history than one exposure
        let keep_from = self.next_frame as f64 / self.camera.timing().fps - 0.05;
        while self.history.len() > 2 && self.history[1].0 < keep_from {
            self.history.pop_front();
        }
    }

    fn poll(&mut self, t_s: f64, _state: &State, out: &mut Vec<SensorReading>) {
        while self.in_flight.front().is_some_and(|f| f.ready_s <= t_s + 1e-9) {
            let Some(f) = self.in_flight.pop_front() else { break };
            self.stats.delivered += 1;
            let t_frame = f.frame.t_s;
            // the simulated camera stamps its frames at mid-exposure
            if let Ok(front) = self.front.frame(f.frame, Arrival::Stamped) {
                if let Some(r) = &self.recorded {
                    r.borrow_mut().estimates.extend(front.estimates.iter().map(|e| (e.t_s, e.theta_rad, e.omega_rad_s, e.x_m, e.valid)));
                }
                for (t, m) in front.fits() {
                    self.stats.frames_valid += 1;
                    out.extend(camera_reading(t, &m));
                }
            }
            if let (Some(j), Some(r)) = (f.jpeg, &self.recorded) {
                r.borrow_mut().images.push((t_frame, j));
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

