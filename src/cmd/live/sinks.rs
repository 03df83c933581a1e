//! Where a run's data goes as the loop hands it over: the CSV of frames,
//! the MCAP recording ([`Recording`]) and the live view. The files are
//! staged as temporaries and renamed into place together at the end.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use opencv::prelude::*;
use pendulum_control::cart::ReadingKind;
use pendulum_control::faults::{FaultEvent, Innovation};
use pendulum_recordings::messages as msg;
use pendulum_recordings::view::LiveView;
use pendulum_sim::live_rig::LiveRig;
use pendulum_vision::rig::Rig;
use pendulum_vision::source::Frame;
use pendulum_vision::tracker::StateEstimate;

use super::capture::Clock;
use super::plan::Plan;
use super::record::Recording;
use super::TIME_LEAD_S;
use crate::cli::LiveArgs;
use crate::rows::{CsvWriter, LiveRow};

pub(super) struct Sinks {
    out: crate::io::Outputs,
    rec: Option<Recording>,
    view: Option<LiveView>,
    csv: Option<(PathBuf, CsvWriter<Vec<u8>>)>,
    rig: Rig,
    /// Frames handled.
    pub frames: usize,
}

impl Sinks {
    /// Stages the outputs and starts the view; `first_t_s` is the first
    /// frame's stamp (the dense truth starts at its exposure: the rod held
    /// while the prediction ran is not the run's).
    pub fn create(a: &LiveArgs, plan: &Plan, clock: Clock, sim_rig: Option<&LiveRig>, first_t_s: f64) -> Result<Self> {
        let mut out = crate::io::Outputs::default();
        let truth_from = sim_rig.map_or(f64::NEG_INFINITY, |sim| first_t_s + clock.since(sim.t0()));
        let rec = match &a.mcap {
            Some(p) => Some(Recording::create(&out.stage(p)?, plan, a.sim_exposure_ms * 1e-3, truth_from)?),
            None => None,
        };
        // the view's clock: the run's t = 0 (the first frame's arrival) as Unix time
        let view = if a.view { Some(LiveView::start(a.view_port, std::time::SystemTime::now() - clock.start.elapsed() - Duration::from_secs_f64(TIME_LEAD_S))?) } else { None };
        if let Some(v) = &view {
            eprintln!("live view: open Foxglove and connect to ws://127.0.0.1:{}", v.port());
        }
        let csv = a.csv.clone().map(|p| Ok::<_, anyhow::Error>((p, CsvWriter::new::<LiveRow>(Vec::new())?))).transpose()?;
        Ok(Self { out, rec, view, csv, rig: plan.rig.clone(), frames: 0 })
    }

    /// A reading of the cart's sensors at `t`.
    pub fn cart_reading(&mut self, t: f64, kind: &ReadingKind) -> Result<()> {
        self.rec.as_mut().map_or(Ok(()), |r| r.cart_reading(t, kind))
    }

    /// What the observer made of the readings: one line per sensor dropped
    /// or taken back, and every test in the recording.
    pub fn observed(&mut self, faults: &[FaultEvent], innovations: &[Innovation]) -> Result<()> {
        for f in faults {
            tracing::warn!("t = {:.2} s: {}: {}", f.t_s, f.sensor.name(), f.reason);
        }
        match self.rec.as_mut() {
            Some(r) => r.observed(faults, innovations),
            None => Ok(()),
        }
    }

    /// A control tick at `now`: see [`Recording::tick`].
    pub fn tick(&mut self, now: f64, estimate: Option<&msg::Estimate>, command: Option<&msg::Command>, sim: Option<(&LiveRig, Clock)>) -> Result<()> {
        self.rec.as_mut().map_or(Ok(()), |r| r.tick(now, estimate, command, sim))
    }

    /// A frame, after its command went out (a JPEG costs ~1 ms): recorded
    /// (with its truth when simulated, see [`Recording::frame`]), its CSV
    /// row, and the view.
    pub fn frame(&mut self, frame: &Frame, est: Option<&StateEstimate>, force: f64, command: &msg::Command, latency_ms: f64, sim: Option<(f64, &LiveRig, Clock)>) -> Result<()> {
        let estimate = frame_estimate(frame.t_s, est, latency_ms);
        if let Some(r) = self.rec.as_mut() {
            r.frame(self.frames, frame, &estimate, sim)?;
        }
        self.frames += 1;
        let valid = est.is_some_and(|e| e.valid);
        let (th, w, x) = est.map_or((f64::NAN, f64::NAN, f64::NAN), |e| (e.theta_rad, e.omega_rad_s, e.x_m));
        if let Some((_, csv)) = self.csv.as_mut() {
            csv.row(&LiveRow { source_frame: frame.index as u64, t: frame.t_s, theta: th, omega: w, x, valid: valid as u8, force, latency_ms })?;
        }
        if let Some(v) = &self.view {
            let mut buf = opencv::core::Vector::<u8>::new();
            if let Some(e) = est {
                let annotated = super::super::track::annotate(&self.rig, &frame.gray, e)?;
                opencv::imgcodecs::imencode(".jpg", &annotated, &mut buf, &opencv::core::Vector::new())?;
            }
            v.publish(frame.t_s, buf.to_vec(), &estimate, command);
        }
        tracing::debug!("frame {} θ={:.3}° F={force:.2} N latency {latency_ms:.2} ms", frame.index, th.to_degrees());
        Ok(())
    }

    /// The stop at `t`, as the cart confirmed it or not, and every output
    /// renamed into place.
    pub fn finish(mut self, t: f64, stop_confirmed: bool, reason: &str) -> Result<()> {
        if let Some((p, csv)) = self.csv.take() {
            self.out.bytes(&p, &csv.finish()?)?;
        }
        if let Some(r) = self.rec {
            r.finish(t, stop_confirmed, reason)?;
        }
        self.out.commit()
    }
}

/// A frame's own estimate (the tracker's, as in `--csv`), stamped with the
/// frame's mid-exposure: what `/pendulum/estimate` carries beside the image
/// in a recording and in the view.
fn frame_estimate(t_s: f64, est: Option<&StateEstimate>, latency_ms: f64) -> msg::Estimate {
    let (theta, omega, x, valid) = est.map_or((f64::NAN, f64::NAN, f64::NAN, false), |e| (e.theta_rad, e.omega_rad_s, e.x_m, e.valid));
    msg::Estimate { t: t_s, theta, omega, x, valid, latency_ms, horizon_ms: None, v: None, actuator_gain: None }
}
