//! `pendulum sim`: simulation runs with CSV, JSON, MCAP and plot outputs.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use anyhow::{bail, Context, Result};
use pendulum_control::controller::{Controller, PidBalancer, DEFAULT_FORCE_LIMIT_N};
use pendulum_control::tune::Tuning;
use pendulum_control::fuzzy::{self, controllers::{FuzzyBalancer, FuzzyPid, FUZZY_FLL, FUZZY_PID_FLL, FUZZY_PID_PAPER_FLL}, Engine};
use pendulum_control::metrics::{summarize, RunSummary, StepInfoConfig};
use pendulum_control::observer::{ObserverConfig, ObserverStats};
use pendulum_control::plant::{Params, Plant, State};
use pendulum_control::faults::{FaultEvent, Innovation};
use pendulum_control::cart::EncoderLink;
use pendulum_control::sensor::{AngleSensor, AngleSensorConfig, Both, CartEncoder, IdealSensor, Polled, Slip};
use pendulum_control::sim::{sim_safety, simulate, Disturbance, DisturbanceKind, Sample, SampleSink, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_control::step::{ControlStep, StepConfig};
use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::presets::loop_rig;
use pendulum_sim::vision_loop::{CameraTiming, Recorded, VisionSensor, MAX_TRANSFER_S};
use pendulum_recordings::messages::{self as msg, seconds_to_ns};
use pendulum_recordings::recorder::Recorder;

use crate::cli::{ControllerKind, SensorKind, SimArgs};
use crate::io::csv_f64;
use crate::report::{FaultRow, GainsRow, ObserverRow, SimReport};

/// Parses `impulse:0.5@5` or `step:-1@2.5`, given with `flag`: a finite
/// value at a finite time ≥ 0.
pub fn parse_disturbance(spec: &str, flag: &str) -> Result<Disturbance> {
    let err = || anyhow::anyhow!("bad {flag} `{spec}`: expected impulse:N_S@T or step:N@T, a finite value at a finite time ≥ 0 s");
    let (kind, rest) = spec.split_once(':').ok_or_else(err)?;
    let (value, at) = rest.split_once('@').ok_or_else(err)?;
    let value: f64 = value.trim().parse().map_err(|_| err())?;
    let at_s: f64 = at.trim().parse().map_err(|_| err())?;
    if !(value.is_finite() && at_s.is_finite() && at_s >= 0.0) {
        return Err(err());
    }
    let kind = match kind.trim() {
        "impulse" => DisturbanceKind::Impulse { n_s: value },
        "step" => DisturbanceKind::Step { force_n: value },
        _ => return Err(err()),
    };
    Ok(Disturbance { kind, at_s })
}

/// The controller a run asks for, on `tuning`'s gains (with its position
/// loop or without); `engine` replaces a fuzzy controller's shipped engine.
pub fn build_controller(kind: ControllerKind, tuning: &Tuning, position_loop: bool, engine: Option<&std::path::Path>) -> Result<Option<Box<dyn Controller>>> {
    if engine.is_some() && !matches!(kind, ControllerKind::Fuzzy | ControllerKind::FuzzyPid | ControllerKind::FuzzyPidPaper) {
        bail!("--engine applies only to --controller fuzzy or fuzzy-pid");
    }
    let load = |shipped: &str| -> Result<Engine> {
        match engine {
            Some(path) => crate::io::read_engine(path),
            None => Ok(fuzzy::engine_from_fll(shipped)?),
        }
    };
    let limit = DEFAULT_FORCE_LIMIT_N;
    let position = position_loop.then_some(tuning.position);
    let scale = tuning.fuzzy_scale();
    Ok(match kind {
        ControllerKind::None => None,
        ControllerKind::Pd => Some(Box::new(PidBalancer::new(tuning.pd, limit, position)?)),
        ControllerKind::Pid => Some(Box::new(PidBalancer::new(tuning.pid, limit, position)?)),
        ControllerKind::Fuzzy => Some(Box::new(FuzzyBalancer::new(load(FUZZY_FLL)?, limit, position).context("--engine")?.scaled(scale))),
        ControllerKind::FuzzyPid => Some(Box::new(FuzzyPid::new(load(FUZZY_PID_FLL)?, 0.0, limit, position).context("--engine")?.scaled(scale))),
        ControllerKind::FuzzyPidPaper => Some(Box::new(FuzzyPid::new(load(FUZZY_PID_PAPER_FLL)?, 0.0, limit, position).context("--engine")?.scaled(scale))),
    })
}

/// Camera settings of a vision run.
#[derive(Debug, Clone)]
pub struct CameraArgs {
    pub fps: f64,
    pub exposure_ms: f64,
    pub transfer_ms: f64,
    /// A rolling shutter's readout, ms (0: global).
    pub readout_ms: f64,
    pub drop_rate: f64,
    pub seed: u64,
    pub record: bool,
    /// The cart's motor encoder (NXT counts) is read every tick beside the camera.
    pub encoder: bool,
    /// One count of the encoder, m.
    pub encoder_step_m: f64,
    /// The encoder's wheel slips for a while.
    pub encoder_slip: Option<Slip>,
    /// How its readings come: at every tick, or polled over a cart's link.
    pub encoder_link: EncoderLink,
}

/// Parses `--encoder-slip START:DURATION:FACTOR`.
pub fn parse_slip(spec: &str) -> Result<Slip> {
    let err = || anyhow::anyhow!("bad --encoder-slip `{spec}`: expected START:DURATION:FACTOR in s, s and a share of the travel, e.g. 1:2:0.5");
    let parts: Vec<f64> = spec.split(':').map(|p| p.trim().parse::<f64>()).collect::<std::result::Result<_, _>>().map_err(|_| err())?;
    let [start_s, duration_s, factor] = parts[..] else { return Err(err()) };
    let slip = Slip { start_s, duration_s, factor };
    slip.validate().map_err(|e| anyhow::anyhow!("bad --encoder-slip `{spec}`: {e}"))?;
    Ok(slip)
}

pub fn vision_sensor(c: &CameraArgs) -> Result<VisionSensor> {
    let effects = ImageEffects { exposure_s: c.exposure_ms * 1e-3, ..ImageEffects::default() };
    let timing = CameraTiming { fps: c.fps, transfer_s: c.transfer_ms * 1e-3, drop_rate: c.drop_rate, readout_s: c.readout_ms * 1e-3, ..CameraTiming::default() };
    Ok(VisionSensor::new(&loop_rig(), effects, timing, c.seed, c.record)?)
}

/// What closes a simulated loop.
#[derive(Debug, Clone)]
pub enum SensorChoice {
    Ideal,
    AngleSensor { offset_deg: f64 },
    Vision(CameraArgs),
}

/// One simulated run: the plant, the run's settings, the controller and
/// the sensor, all driven through the same `ControlStep` as `live`.
pub struct LoopSpec<'a> {
    pub params: Params,
    pub cfg: SimConfig,
    pub controller: ControllerKind,
    pub engine: Option<&'a std::path::Path>,
    /// The gains, and whether the position loop runs.
    pub tuning: Tuning,
    pub position_loop: bool,
    pub sensor: SensorChoice,
    pub observer: ObserverConfig,
    /// Stream the run's recording as it runs: (the file written, the name
    /// it is for, in errors). The camera records its frames only when
    /// asked, `CameraArgs::record`.
    pub mcap: Option<(&'a std::path::Path, &'a std::path::Path)>,
}

/// What a run produced.
pub struct LoopRun {
    pub samples: Vec<Sample>,
    pub vision: Option<VisionSensor>,
    pub observer: Option<ObserverStats>,
    /// Why the step stopped the motors, if it did.
    pub stop_reason: Option<String>,
    /// The sensors the observer dropped and took back, in order.
    pub faults: Vec<FaultEvent>,
}

/// Forwards samples to a vector and the recording, and ticks a progress bar.
struct Progress<'a> {
    samples: &'a mut Vec<Sample>,
    bar: Option<&'a indicatif::ProgressBar>,
    faults: Vec<FaultEvent>,
    mcap: Option<McapStream>,
}

impl SampleSink for Progress<'_> {
    fn push(&mut self, sample: &Sample) -> pendulum_control::Result<()> {
        self.samples.push(*sample);
        if let Some(m) = self.mcap.as_mut() {
            m.push(sample);
        }
        if let Some(b) = self.bar {
            b.inc(1);
        }
        Ok(())
    }

    fn observed(&mut self, innovations: &[Innovation], faults: &[FaultEvent]) -> pendulum_control::Result<()> {
        self.faults.extend_from_slice(faults);
        if let Some(m) = self.mcap.as_mut() {
            m.tests.extend_from_slice(innovations);
            m.faults.extend(faults.iter().cloned());
        }
        Ok(())
    }
}

/// The queue's first item, taken if it is due.
fn pop_due<T>(queue: &mut VecDeque<T>, due: impl Fn(&T) -> bool) -> Option<T> {
    if queue.front().is_some_and(due) {
        queue.pop_front()
    } else {
        None
    }
}

/// How long a sample waits before it is written, s: longer than any
/// reading's lateness (the observer keeps 500 ms), so that every test,
/// frame and estimate of its time has come in and the file keeps time order.
const RECORDING_REORDER_S: f64 = 2.0;

/// A run's MCAP recording, written as the run goes: each sample once
/// [`RECORDING_REORDER_S`] has passed, after the camera's frames, the
/// frames' estimates, the observer's tests and the faults of its time. With
/// a camera, each frame's own estimate goes to `/pendulum/estimate` at the
/// frame's stamp and the observer's, at each tick, to `/pendulum/state` (as
/// `live` records them); without one, `/pendulum/estimate` is the
/// observer's. A run of any length holds a few seconds of it.
struct McapStream {
    rec: Recorder,
    angle_sensor: bool,
    latency_ms: f64,
    camera: Option<Rc<RefCell<Recorded>>>,
    samples: VecDeque<Sample>,
    images: VecDeque<(f64, Vec<u8>)>,
    frames: VecDeque<(f64, f64, f64, f64, bool)>,
    tests: Vec<Innovation>,
    faults: VecDeque<FaultEvent>,
    /// The first write that failed; the run goes on and reports it at the end.
    failed: Option<anyhow::Error>,
    dest: std::path::PathBuf,
}

impl McapStream {
    fn create((path, dest): (&std::path::Path, &std::path::Path), angle_sensor: bool, camera: Option<&VisionSensor>) -> Result<Self> {
        Ok(Self {
            rec: Recorder::create(path).with_context(|| format!("cannot write {}", dest.display()))?,
            dest: dest.to_path_buf(),
            angle_sensor,
            latency_ms: camera.map_or(0.0, |v| v.latency_s() * 1e3),
            camera: camera.and_then(VisionSensor::recorded),
            samples: VecDeque::new(),
            images: VecDeque::new(),
            frames: VecDeque::new(),
            tests: Vec::new(),
            faults: VecDeque::new(),
            failed: None,
        })
    }

    fn take_camera(&mut self) {
        if let Some(c) = &self.camera {
            let mut c = c.borrow_mut();
            self.images.extend(c.images.drain(..));
            self.frames.extend(c.estimates.drain(..));
        }
    }

    fn push(&mut self, s: &Sample) {
        self.take_camera();
        self.samples.push_back(*s);
        while self.samples.front().is_some_and(|f| f.t_s < s.t_s - RECORDING_REORDER_S) {
            let Some(f) = self.samples.pop_front() else { break };
            if self.failed.is_none() {
                if let Err(e) = self.write(&f) {
                    self.failed = Some(e);
                }
            }
        }
    }

    /// Writes one sample, after everything else of its time.
    fn write(&mut self, s: &Sample) -> Result<()> {
        let ns = seconds_to_ns(s.t_s);
        while let Some((t, jpeg)) = pop_due(&mut self.images, |(t, _)| *t <= s.t_s) {
            self.rec.write_jpeg(seconds_to_ns(t), jpeg)?;
        }
        let latency_ms = self.latency_ms;
        while let Some((t, theta, omega, x, valid)) = pop_due(&mut self.frames, |e| e.0 <= s.t_s) {
            self.rec.write(seconds_to_ns(t), &msg::Estimate { t, theta, omega, x, valid, latency_ms, horizon_ms: None, v: None, actuator_gain: None })?;
        }
        // the tests in time order (a stable sort keeps each time's in arrival order)
        self.tests.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        let due = self.tests.partition_point(|i| i.t_s <= s.t_s);
        for i in self.tests.drain(..due) {
            self.rec.write(seconds_to_ns(i.t_s), &msg::Innovation::from(&i))?;
        }
        while let Some(f) = pop_due(&mut self.faults, |f| f.t_s <= s.t_s) {
            self.rec.write(seconds_to_ns(f.t_s), &msg::Fault::from(&f))?;
        }
        let st = s.state;
        self.rec.write(ns, &msg::Truth { t: s.t_s, theta: st.theta_rad, omega: st.omega_rad_s, x: st.x_m, v: st.v_m_s, frame: None, visible: None })?;
        if let (Some((t, theta)), true) = (s.reading, self.angle_sensor) {
            self.rec.write(seconds_to_ns(t), &msg::AngleSensor { t, theta })?;
        }
        if let Some(e) = s.estimate {
            let est = msg::Estimate::observed(&e, latency_ms);
            if self.camera.is_some() {
                self.rec.write(seconds_to_ns(e.t_s), &msg::LoopState(est))?;
            } else {
                self.rec.write(seconds_to_ns(e.t_s), &est)?;
            }
        }
        if !s.stopped {
            self.rec.write(ns, &msg::Command::force(s.t_s, s.command.force_n, s.command.gains.map(msg::Gains::from)))?;
        }
        Ok(())
    }

    /// Writes what is left and closes the file.
    fn finish(mut self) -> Result<()> {
        let dest = self.dest.clone();
        let mut all = || -> Result<()> {
            if let Some(e) = self.failed.take() {
                return Err(e);
            }
            self.take_camera();
            while let Some(s) = self.samples.pop_front() {
                self.write(&s)?;
            }
            Ok(())
        };
        all().and_then(|_| Ok(self.rec.finish()?)).with_context(|| format!("cannot write {}", dest.display()))
    }
}

/// Runs one loop; `bar`, when given, advances once per control tick.
pub fn run_loop(spec: &LoopSpec, bar: Option<&indicatif::ProgressBar>) -> Result<LoopRun> {
    let plant = Plant::new(spec.params)?;
    spec.cfg.validate()?;
    let mut samples = Vec::with_capacity((spec.cfg.duration_s * spec.cfg.control_rate_hz) as usize + 1);
    let angle_sensor = matches!(spec.sensor, SensorChoice::AngleSensor { .. });
    let stream = |camera: Option<&VisionSensor>| spec.mcap.map(|p| McapStream::create(p, angle_sensor, camera)).transpose();
    let mut sink = Progress { samples: &mut samples, bar, faults: Vec::new(), mcap: None };
    let Some(controller) = build_controller(spec.controller, &spec.tuning, spec.position_loop, spec.engine)? else {
        sink.mcap = stream(None)?;
        simulate::<IdealSensor>(&plant, &spec.cfg, None, &mut sink)?;
        if let Some(m) = sink.mcap.take() {
            m.finish()?;
        }
        return Ok(LoopRun { samples, vision: None, observer: None, stop_reason: None, faults: Vec::new() });
    };
    let track = spec.params.track_half_length_m.unwrap_or(DEFAULT_TRACK_HALF_LENGTH_M);
    let step_cfg = StepConfig { observer: spec.observer.clone(), safety: sim_safety(track) };
    let mut step = ControlStep::new(plant, controller, &step_cfg, 0.0)?;
    let mut vision = None;
    match &spec.sensor {
        SensorChoice::Ideal => {
            sink.mcap = stream(None)?;
            simulate(&plant, &spec.cfg, Some((&mut IdealSensor, &mut step)), &mut sink)?;
        }
        SensorChoice::AngleSensor { offset_deg } => {
            let mut s = AngleSensor::new(AngleSensorConfig { offset_deg: *offset_deg, ..AngleSensorConfig::default() })?;
            sink.mcap = stream(None)?;
            simulate(&plant, &spec.cfg, Some((&mut s, &mut step)), &mut sink)?;
        }
        SensorChoice::Vision(c) if c.encoder => {
            let mut encoder = match c.encoder_slip {
                Some(slip) => CartEncoder::slipping(slip)?,
                None => CartEncoder::default(),
            };
            encoder.step_m = c.encoder_step_m;
            if let EncoderLink::Polled { period_s, delay_s, t_std_s } = c.encoder_link {
                let mut v = Both(vision_sensor(c)?, Polled::new(encoder, period_s, delay_s, t_std_s)?);
                sink.mcap = stream(Some(&v.0))?;
                simulate(&plant, &spec.cfg, Some((&mut v, &mut step)), &mut sink)?;
                vision = Some(v.0);
            } else {
                let mut v = Both(vision_sensor(c)?, encoder);
                sink.mcap = stream(Some(&v.0))?;
                simulate(&plant, &spec.cfg, Some((&mut v, &mut step)), &mut sink)?;
                vision = Some(v.0);
            }
        }
        SensorChoice::Vision(c) => {
            let mut v = vision_sensor(c)?;
            sink.mcap = stream(Some(&v))?;
            simulate(&plant, &spec.cfg, Some((&mut v, &mut step)), &mut sink)?;
            vision = Some(v);
        }
    }
    let Progress { faults, mcap, .. } = sink;
    if let Some(m) = mcap {
        m.finish()?;
    }
    Ok(LoopRun { samples, vision, observer: Some(step.observer().stats()), stop_reason: step.stopped().map(|r| r.to_string()), faults })
}

/// |θ| the rod must be back within over a run's last second, rad (1°: the
/// angle sensor's resolution, so a quantised loop can pass too).
const RECOVERED_BAND_RAD: f64 = std::f64::consts::PI / 180.0;

/// Recovered: stayed balanced (|θ| ≤ 45°, cart on the track) and ended
/// within [`RECOVERED_BAND_RAD`] of upright over the last second.
pub fn recovered(s: &RunSummary, samples: &[Sample]) -> bool {
    let end = samples.last().map_or(0.0, |x| x.t_s);
    s.balanced && samples.iter().filter(|x| x.t_s >= end - 1.0).all(|x| x.state.theta_rad.abs() <= RECOVERED_BAND_RAD)
}

/// The largest impulse in [0, `bracket`] N·s that `recovers`, by `steps`
/// bisection steps (the bracket itself first).
pub fn largest_impulse(bracket: f64, steps: u32, mut recovers: impl FnMut(f64) -> Result<bool>) -> Result<f64> {
    if recovers(bracket)? {
        return Ok(bracket);
    }
    let (mut lo, mut hi) = (0.0, bracket);
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        if recovers(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

/// Longest simulated run, s: an hour of 100 Hz samples is 360,000 rows.
const MAX_DURATION_S: f64 = 3600.0;
/// Smallest physics step, s: below it a run of any length takes hours.
const MIN_DT_S: f64 = 1e-5;

pub fn run(a: &SimArgs) -> Result<()> {
    let mut inputs = Vec::new();
    inputs.extend(a.plant.params.as_deref().map(|p| ("--params", p)));
    inputs.extend(a.engine.as_deref().map(|p| ("--engine", p)));
    let outputs: Vec<(&str, &std::path::Path)> =
        [("--csv", &a.csv), ("--json", &a.json), ("--mcap", &a.mcap), ("--plot", &a.plot)].into_iter().filter_map(|(f, p)| p.as_deref().map(|p| (f, p))).collect();
    crate::io::refuse_overwrite(&inputs, &outputs)?;
    for (_, p) in &outputs {
        crate::io::check_output_dir(p)?;
    }
    let (preset, params, tuning) = super::plant_and_gains(&a.plant)?;
    Plant::new(params)?;
    if !(a.duration > 0.0 && a.duration <= MAX_DURATION_S) {
        bail!("--duration must be in (0, {MAX_DURATION_S}] s, got {}", crate::io::csv_f64(a.duration));
    }
    if !(a.theta0.abs() <= std::f64::consts::PI) {
        bail!("--theta0 must be an angle in [−π, π] rad, got {}", crate::io::csv_f64(a.theta0));
    }
    if !(a.dt >= MIN_DT_S && a.dt <= 0.01) {
        bail!("--dt must be in [{MIN_DT_S}, 0.01] s, got {}", crate::io::csv_f64(a.dt));
    }
    if !(a.rate > 0.0 && a.rate <= 10_000.0) {
        bail!("--rate must be in (0, 10000] Hz, got {}", crate::io::csv_f64(a.rate));
    }
    if a.sensor == SensorKind::Vision && !(a.camera_fps > 0.0 && a.camera_fps <= 1000.0) {
        bail!("--camera-fps must be in (0, 1000] Hz, got {}", crate::io::csv_f64(a.camera_fps));
    }
    if a.sensor == SensorKind::Vision && !(a.exposure_ms >= 0.0 && a.exposure_ms <= 1000.0 / a.camera_fps) {
        bail!("--exposure-ms must be in [0, the frame interval {} ms], got {}", 1000.0 / a.camera_fps, a.exposure_ms);
    }
    if a.sensor == SensorKind::Vision && !(0.0..1.0).contains(&a.drop_rate) {
        bail!("--drop-rate must be in [0, 1), got {}", crate::io::csv_f64(a.drop_rate));
    }
    if a.sensor == SensorKind::Vision && !(a.transfer_ms >= 0.0 && a.transfer_ms <= MAX_TRANSFER_S * 1e3) {
        bail!("--transfer-ms must be in [0, {}] ms (the observer keeps 500 ms of readings), got {}", MAX_TRANSFER_S * 1e3, crate::io::csv_f64(a.transfer_ms));
    }
    if a.sensor == SensorKind::Vision && !(a.readout_ms >= 0.0 && a.readout_ms <= 100.0) {
        bail!("--readout-ms must be in [0, 100] ms, got {}", crate::io::csv_f64(a.readout_ms));
    }
    let disturbances = a.disturbance.iter().map(|d| parse_disturbance(d, "--disturbance")).collect::<Result<Vec<_>>>()?;
    let cfg = SimConfig {
        physics_dt_s: a.dt,
        control_rate_hz: a.rate,
        duration_s: a.duration,
        initial: State::at_angle(a.theta0),
        disturbances: disturbances.clone(),
        actuator_gain: a.actuator_gain,
        drive: None,
        command_delay_s: a.command_delay_ms * 1e-3,
    };
    if !(a.command_delay_ms >= 0.0 && a.command_delay_ms < 500.0) {
        bail!("--command-delay-ms must be in [0, 500) ms (the observer keeps 500 ms of commands), got {}", csv_f64(a.command_delay_ms));
    }
    if !(a.actuator_gain > 0.0 && a.actuator_gain.is_finite()) {
        bail!("--actuator-gain must be a finite number > 0, got {}", csv_f64(a.actuator_gain));
    }
    cfg.validate()?;
    if let Some(p) = &a.plot {
        crate::io::require_extension(p, &["svg", "png"], "--plot")?;
    }
    let encoder_slip = a.encoder_slip.as_deref().map(parse_slip).transpose()?;
    if encoder_slip.is_some() && (a.sensor != SensorKind::Vision || a.no_encoder) {
        bail!("--encoder-slip needs --sensor vision with the encoder (not --no-encoder)");
    }
    if !(a.encoder_step_mm > 0.0 && a.encoder_step_mm <= 100.0) {
        bail!("--encoder-step-mm must be in (0, 100] mm, got {}", crate::io::csv_f64(a.encoder_step_mm));
    }
    let camera = CameraArgs {
        fps: a.camera_fps,
        exposure_ms: a.exposure_ms,
        transfer_ms: a.transfer_ms,
        readout_ms: a.readout_ms,
        drop_rate: a.drop_rate,
        seed: a.seed,
        record: a.mcap.is_some(),
        encoder: !a.no_encoder,
        encoder_step_m: a.encoder_step_mm * 1e-3,
        encoder_slip,
        encoder_link: EncoderLink::EachTick,
    };
    let sensor = match a.sensor {
        SensorKind::Ideal => SensorChoice::Ideal,
        SensorKind::AngleSensor => SensorChoice::AngleSensor { offset_deg: a.sensor_offset_deg },
        SensorKind::Vision => {
            vision_sensor(&camera)?; // checks the camera settings before the run
            SensorChoice::Vision(camera)
        }
    };
    let spec = LoopSpec {
        params,
        cfg,
        controller: a.controller,
        engine: a.engine.as_deref(),
        tuning,
        position_loop: !a.no_position_loop,
        sensor,
        observer: ObserverConfig {
            force_noise_n2_s: a.force_noise,
            gate_sigma: a.gate_sigma,
            gain_walk_per_s: a.gain_walk,
            encoder_walk_m2_s: a.encoder_walk,
            actuator_delay_s: a.command_delay_ms * 1e-3,
            ..ObserverConfig::default()
        },
        mcap: None,
    };
    spec.observer.validate().context("--force-noise, --gate-sigma, --gain-walk or --encoder-walk")?;
    let ticks = (a.duration * a.rate).round() as u64;
    // every output to a temporary; renamed into place only when all are
    // complete (the recording is written as the run goes)
    let mut out = crate::io::Outputs::default();
    let staged = a.mcap.as_ref().map(|p| out.stage(p).map(|s| (s, p.as_path()))).transpose()?;
    let spec = LoopSpec { mcap: staged.as_ref().map(|(s, p)| (s.as_path(), *p)), ..spec };
    let bar = (a.sensor == SensorKind::Vision).then(|| crate::progress::bar(ticks, "simulating with the camera in the loop"));
    let run = run_loop(&spec, bar.as_ref())?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let samples = &run.samples;

    let track = params.track_half_length_m.unwrap_or(DEFAULT_TRACK_HALF_LENGTH_M);
    let times: Vec<f64> = disturbances.iter().map(|d| d.at_s).collect();
    let summary = summarize(samples, a.theta0, &times, track, &StepInfoConfig::default());
    let sensor_name = if a.controller == ControllerKind::None { "none" } else { a.sensor.name() };
    let mut report = sim_report(&preset, a, sensor_name, &summary, samples);
    if let Some(v) = &run.vision {
        let st = v.stats();
        report.frames = Some(st.frames);
        report.frames_valid = Some(st.frames_valid);
        report.frames_delivered = Some(st.delivered);
        report.blur_subframes_mean = Some(st.subframes as f64 / st.frames.max(1) as f64);
        report.camera_fps = Some(a.camera_fps);
        report.camera_latency_ms = Some(v.latency_s() * 1e3);
        report.drop_rate = Some(a.drop_rate);
    }
    report.stop_reason = run.stop_reason.clone();
    report.observer = run.observer.map(ObserverRow::from);
    for f in &run.faults {
        tracing::warn!("t = {:.2} s: {}: {}", f.t_s, f.sensor.name(), f.reason);
    }
    report.faults = run.faults.iter().map(FaultRow::from).collect();

    if let Some(path) = &a.csv {
        out.bytes(path, trajectory_csv(samples).as_bytes())?;
    }
    if let Some(path) = &a.json {
        out.bytes(path, format!("{}\n", serde_json::to_string_pretty(&report)?).as_bytes())?;
    }
    if let Some(path) = &a.plot {
        let title = format!("{} · {} · {}", preset, a.controller.name(), sensor_name);
        crate::plot::trajectory(&out.stage(path)?, &title, samples).with_context(|| format!("cannot write {}", path.display()))?;
    }
    out.commit()?;
    print_summary(&report);
    Ok(())
}

fn sim_report(preset: &str, a: &SimArgs, sensor: &str, s: &RunSummary, samples: &[Sample]) -> SimReport {
    // the angle loop's gains over the whole run, the same definition for
    // every sensor: first (at the first tick that had an estimate), and the
    // range a scheduling controller (fuzzy-PID) swept
    let all: Vec<_> = samples.iter().filter_map(|s| s.command.gains).collect();
    let range = |f: &dyn Fn(&pendulum_control::pid::Gains) -> f64| {
        let (lo, hi) = all.iter().map(f).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        [lo, hi]
    };
    let gains = all.first().map(|g| GainsRow { kd: g.kd, kd_range: range(&|g| g.kd), ki: g.ki, kp: g.kp, kp_range: range(&|g| g.kp) });
    let estimated = a.sensor != SensorKind::Ideal && a.controller != ControllerKind::None;
    SimReport {
        // the observer's actuator gain at the end (1 unless --gain-walk lets it learn)
        actuator_gain: samples.iter().rev().find_map(|s| s.estimate).map(|e| e.actuator_gain),
        balanced: s.balanced,
        blur_subframes_mean: None,
        camera_fps: None,
        camera_latency_ms: None,
        control_rate_hz: a.rate,
        controller: a.controller.name().to_string(),
        disturbances: a.disturbance.clone(),
        drop_rate: None,
        duration_s: s.duration_s,
        estimate_omega_rms_deg_s: estimated.then_some(s.estimate_omega_rms_deg_s),
        estimate_rms_deg: estimated.then_some(s.estimate_rms_deg),
        faults: Vec::new(),
        force_max_n: s.force_max_n,
        frames: None,
        frames_delivered: None,
        frames_valid: None,
        gains,
        observer: None,
        overshoot_pct: s.response.overshoot_pct,
        preset: preset.to_string(),
        rise_time_s: s.response.rise_time_s,
        sensor: sensor.to_string(),
        settling_time_s: s.response.settling_time_s,
        steady_state_error_deg: s.steady_state_error_deg,
        stop_reason: None,
        stopped: samples.iter().any(|s| s.stopped),
        theta0_rad: a.theta0,
        theta_max_deg: s.theta_max_deg,
        theta_rms_deg: s.theta_rms_deg,
        x_max_m: s.x_max_m,
    }
}

fn print_summary(r: &SimReport) {
    let f = |v: f64| if v.is_finite() { format!("{v:.4}") } else { "n/a".into() };
    println!(
        "{} / {} on {}: balanced={} θ_rms={}° θ_max={}° x_max={} m settling={} s overshoot={}% F_max={} N",
        r.controller,
        r.sensor,
        r.preset,
        r.balanced,
        f(r.theta_rms_deg),
        f(r.theta_max_deg),
        f(r.x_max_m),
        f(r.settling_time_s),
        f(r.overshoot_pct),
        f(r.force_max_n),
    );
}

/// `t,theta,omega,x,v,force`, one row per control step.
pub fn trajectory_csv(samples: &[Sample]) -> String {
    let mut out = String::with_capacity(samples.len() * 80 + 32);
    out.push_str("t,theta,omega,x,v,force\n");
    for s in samples {
        let st = s.state;
        let row = [s.t_s, st.theta_rad, st.omega_rad_s, st.x_m, st.v_m_s, s.command.force_n].map(csv_f64);
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disturbance_specs_parse() {
        let d = parse_disturbance("impulse:0.5@5", "--disturbance").unwrap();
        assert_eq!(d.kind, DisturbanceKind::Impulse { n_s: 0.5 });
        assert_eq!(d.at_s, 5.0);
        assert!(parse_disturbance("kick:1@2", "--disturbance").is_err());
        assert!(parse_disturbance("impulse:x@2", "--disturbance").is_err());
        assert!(parse_disturbance("step:1", "--disturbance").is_err());
        for bad in ["impulse:nan@1", "impulse:1@inf", "step:1@-2", "step:inf@1"] {
            assert!(parse_disturbance(bad, "--sim-disturbance").unwrap_err().to_string().contains("bad --sim-disturbance"), "{bad}");
        }
    }
}
