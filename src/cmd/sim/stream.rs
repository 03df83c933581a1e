//! `sim --mcap`: the recording, streamed as the run goes.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use anyhow::{Context, Result};
use pendulum_control::faults::{FaultEvent, Innovation};
use pendulum_control::sim::Sample;
use pendulum_recordings::messages::{self as msg, seconds_to_ns};
use pendulum_recordings::recorder::Recorder;
use pendulum_sim::vision_loop::{Recorded, VisionSensor};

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
pub(super) struct McapStream {
    rec: Recorder,
    angle_sensor: bool,
    latency_ms: f64,
    camera: Option<Rc<RefCell<Recorded>>>,
    samples: VecDeque<Sample>,
    images: VecDeque<(f64, Vec<u8>)>,
    frames: VecDeque<(f64, f64, f64, f64, bool)>,
    pub tests: Vec<Innovation>,
    pub faults: VecDeque<FaultEvent>,
    /// The first write that failed; the run goes on and reports it at the end.
    failed: Option<anyhow::Error>,
    dest: std::path::PathBuf,
}

impl McapStream {
    pub fn create((path, dest): (&std::path::Path, &std::path::Path), angle_sensor: bool, camera: Option<&VisionSensor>) -> Result<Self> {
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

    pub fn push(&mut self, s: &Sample) {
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
            self.rec.write(ns, &msg::Command { delivered: s.delivered_n, hold_velocity: s.hold_velocity_m_s, ..msg::Command::force(s.t_s, s.command.force_n, s.command.gains.map(msg::Gains::from)) })?;
        }
        Ok(())
    }

    /// Writes what is left and closes the file.
    pub fn finish(mut self) -> Result<()> {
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
