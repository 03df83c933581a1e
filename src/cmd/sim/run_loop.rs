//! One simulated loop through the same `LoopSession` as `live`, its
//! samples collected and its recording streamed.

use anyhow::Result;
use pendulum_control::cart::EncoderLink;
use pendulum_control::faults::{FaultEvent, Innovation};
use pendulum_control::observer::{ObserverConfig, ObserverStats};
use pendulum_control::plant::{Params, Plant};
use pendulum_control::safety::SafetyConfig;
use pendulum_control::sensor::{AngleSensor, AngleSensorConfig, Both, CartEncoder, IdealSensor, Polled};
use pendulum_control::sim::{sim_safety, simulate, Sample, SampleSink, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_control::session::LoopSession;
use pendulum_control::step::{Dither, StepConfig};
use pendulum_control::tune::Tuning;
use pendulum_sim::vision_loop::VisionSensor;

use super::args::{build_controller, vision_sensor, SensorChoice};
use super::stream::McapStream;
use crate::cli::ControllerKind;

/// One simulated run: the plant, the run's settings, the controller and
/// the sensor, all driven through the same `LoopSession` as `live`.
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
    /// A force added to every command for the gain learner (off unless
    /// asked).
    pub dither: Dither,
    /// Where the session stops the motors: `None` for the simulator's own
    /// limits ([`sim_safety`] on the plant's track), or `live`'s when a run
    /// predicts it.
    pub safety: Option<SafetyConfig>,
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
    let safety = spec.safety.clone().unwrap_or_else(|| sim_safety(spec.params.track_half_length_m.unwrap_or(DEFAULT_TRACK_HALF_LENGTH_M)));
    let step_cfg = StepConfig { observer: spec.observer.clone(), safety, dither: spec.dither };
    let mut step = LoopSession::new(plant, controller, &step_cfg, 0.0)?;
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
