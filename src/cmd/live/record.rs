//! `live --mcap`: the recording, written as the loop goes.

use anyhow::Result;
use opencv::prelude::*;
use pendulum_control::cart::ReadingKind;
use pendulum_control::observer::{FaultEvent, Innovation};
use pendulum_recordings::messages::{self as msg, seconds_to_ns};
use pendulum_recordings::recorder::Recorder;
use pendulum_sim::live_rig::LiveRig;
use pendulum_vision::rig::Rig;
use pendulum_vision::source::Frame;

use super::capture::Clock;
use super::plan::Plan;

pub(super) struct Recording {
    rec: Recorder,
    rig: Rig,
    /// The simulated rig's dense truth is recorded up to here (the run's clock).
    truth_until: f64,
}

impl Recording {
    /// A recording into `path` (a temporary), with the rig as the loop used
    /// it attached. `truth_from` is where the simulated rig's dense truth starts.
    pub fn create(path: &std::path::Path, plan: &Plan, sim_exposure_s: f64, truth_from: f64) -> Result<Self> {
        let mut rec = Recorder::create(path)?;
        let mut used = plan.rig.clone();
        used.camera.latency_ms = plan.settings.latency_s * 1e3;
        used.plant = Some(crate::io::spec_of(&plan.plant));
        rec.attach(pendulum_recordings::dataset::RIG_ATTACHMENT, "application/toml", used.to_toml().as_bytes())?;
        if plan.simulated {
            rec.metadata(pendulum_recordings::dataset::METADATA_NAME, pendulum_recordings::dataset::live_metadata(sim_exposure_s))?;
        }
        Ok(Self { rec, rig: plan.rig.clone(), truth_until: truth_from })
    }

    /// A reading of the cart's sensors at `t`.
    pub fn cart_reading(&mut self, t: f64, kind: &ReadingKind) -> Result<()> {
        let r = &mut self.rec;
        match *kind {
            ReadingKind::Encoder { x_m } => r.write(seconds_to_ns(t), &msg::Encoder { t, x: x_m })?,
            ReadingKind::AngleSensor { theta_rad } => r.write(seconds_to_ns(t), &msg::AngleSensor { t, theta: theta_rad })?,
            ReadingKind::Battery { volts } => r.write(seconds_to_ns(t), &msg::Battery { t, volts })?,
        }
        Ok(())
    }

    /// The observer's fault events and its tests of the readings.
    pub fn observed(&mut self, faults: &[FaultEvent], innovations: &[Innovation]) -> Result<()> {
        for f in faults {
            self.rec.write(seconds_to_ns(f.t_s), &msg::Fault::from(f))?;
        }
        for i in innovations {
            self.rec.write(seconds_to_ns(i.t_s), &msg::Innovation::from(i))?;
        }
        Ok(())
    }

    /// A control tick at `now`: the observer's state, the command (None
    /// with the motors off) and the simulated rig's truth since the last tick.
    pub fn tick(&mut self, now: f64, estimate: Option<&msg::Estimate>, command: Option<&msg::Command>, sim: Option<(&LiveRig, Clock)>) -> Result<()> {
        if let Some(e) = estimate {
            self.rec.write(seconds_to_ns(now), &msg::LoopState(*e))?;
        }
        if let Some(c) = command {
            self.rec.write(seconds_to_ns(now), c)?;
        }
        if let Some((sim, clock)) = sim {
            let offset = clock.since(sim.t0());
            for (t, st) in sim.truth_since(self.truth_until - offset) {
                let tl = t + offset;
                self.truth_until = tl;
                self.rec.write(seconds_to_ns(tl), &msg::Truth { t: tl, theta: st.theta_rad, omega: st.omega_rad_s, x: st.x_m, v: st.v_m_s, frame: None, visible: None })?;
            }
        }
        Ok(())
    }

    /// Frame number `index`, with its own estimate; when simulated, its
    /// truth at its true mid-exposure (`capture_s` on the rig's clock): what
    /// `eval` pairs it with (the dense truth is for plots).
    pub fn frame(&mut self, index: usize, frame: &Frame, estimate: &msg::Estimate, sim: Option<(f64, &LiveRig, Clock)>) -> Result<()> {
        if let Some((capture_s, sim, clock)) = sim {
            let (t, st) = (capture_s + clock.since(sim.t0()), sim.truth_at(capture_s));
            let visible = pendulum_calib::extrinsics::rod_tags_visible(&self.rig, st.theta_rad, st.x_m);
            self.rec.write(seconds_to_ns(t), &msg::Truth { t, theta: st.theta_rad, omega: st.omega_rad_s, x: st.x_m, v: st.v_m_s, frame: Some(index as u64), visible: Some(visible) })?;
        }
        let mut buf = opencv::core::Vector::<u8>::new();
        opencv::imgcodecs::imencode(".jpg", &frame.gray, &mut buf, &opencv::core::Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 90]))?;
        self.rec.write_jpeg(seconds_to_ns(frame.t_s), buf.to_vec())?;
        self.rec.write(seconds_to_ns(frame.t_s), estimate)?;
        Ok(())
    }

    /// The stop at `t`, as the cart confirmed it or not; the file finished.
    pub fn finish(mut self, t: f64, stop_confirmed: bool, reason: &str) -> Result<()> {
        self.rec.write(seconds_to_ns(t), &msg::Command { stop: Some(stop_confirmed), reason: Some(reason.to_string()), ..msg::Command::force(t, 0.0, None) })?;
        self.rec.finish()?;
        Ok(())
    }
}
