//! The camera on its own thread, the run's clock, and the cart's link.

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use pendulum_control::cart::{Cart, EncoderLink, LinkModel};
use pendulum_sim::live_rig::{LiveCameraConfig, LiveRig};
use pendulum_vision::prefetch::{Fetch, Prefetch, Queue};
use pendulum_vision::source::{Frame, FrameSource, VideoSource};

use super::TIME_LEAD_S;

/// A captured frame: the frame, when it arrived, and whether its `t_s` is
/// the camera's capture stamp.
pub(super) type Captured = (Frame, Instant, bool);

/// Opens the camera on its own thread (OpenCV captures stay on the thread
/// that opened them), which captures into a one-frame queue that keeps the
/// newest: the loop never works on a stale frame, and each one it skips is
/// counted ([`Prefetch::dropped`]).
pub(super) fn start_capture(camera: &str, fps: Option<f64>, sim: Option<(&LiveRig, &pendulum_vision::rig::Rig, LiveCameraConfig)>) -> Result<Prefetch> {
    let open: Box<dyn FnOnce() -> pendulum_vision::error::Result<Box<dyn FrameSource>> + Send> = match sim {
        Some((rig, r, cfg)) => {
            let cam = rig.camera(r, cfg)?;
            Box::new(move || Ok(Box::new(cam) as Box<dyn FrameSource>))
        }
        None => {
            let spec = camera.to_string();
            Box::new(move || VideoSource::open_camera(&spec, fps).map(|c| Box::new(c) as Box<dyn FrameSource>))
        }
    };
    // the opening itself may hang (a device that never answers): give it 10 s
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(Prefetch::spawn(open, 1, Queue::Newest));
    });
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(Ok(p)) => Ok(p),
        Ok(Err(e)) => bail!("{e}"),
        Err(_) => bail!("{camera}: the camera did not open within 10 s"),
    }
}

/// The next frame within `timeout`; Err(None) at the end of the stream,
/// Err(Some(why)) when the camera failed.
pub(super) fn wait_frame(src: &mut Prefetch, timeout: Duration) -> std::result::Result<Option<Captured>, Option<String>> {
    let fetched = src.next_within(timeout);
    // the camera's warnings (stamps out of order…), printed as they come
    for w in src.take_warnings() {
        eprintln!("warning: {w}");
    }
    match fetched {
        Fetch::Frame { frame, arrived, capture_stamped } => Ok(Some((frame, arrived, capture_stamped))),
        Fetch::Timeout => Ok(None),
        Fetch::Ended => Err(None),
        Fetch::Failed(e) => Err(Some(e.to_string())),
    }
}

/// The next frame, within 5 s; `ended` says what a stream's end means here.
pub(super) fn first_frame(cap: &mut Prefetch, camera: &str, ended: &str) -> Result<Captured> {
    match wait_frame(cap, Duration::from_secs(5)) {
        Ok(Some(f)) => Ok(f),
        Ok(None) => bail!("{camera}: no frame within 5 s"),
        Err(None) => bail!("{camera}: {ended}"),
        Err(Some(e)) => bail!("the camera failed: {e}"),
    }
}

/// The cart's link as its driver has timed it: waits up to 1 s for the
/// encoder's first readings.
pub(super) fn measured_link(cart: &dyn Cart) -> LinkModel {
    let until = Instant::now() + Duration::from_secs(1);
    loop {
        let link = cart.link_model();
        if link.encoder != EncoderLink::Unmeasured || Instant::now() >= until {
            return link;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The run's clock: the first frame arrived at t = [`TIME_LEAD_S`].
#[derive(Debug, Clone, Copy)]
pub(super) struct Clock {
    /// When the first frame arrived.
    pub start: Instant,
}

impl Clock {
    /// The run's time of an instant (before the start too).
    pub fn since(&self, i: Instant) -> f64 {
        TIME_LEAD_S + i.saturating_duration_since(self.start).as_secs_f64() - self.start.saturating_duration_since(i).as_secs_f64()
    }

    /// The run's time now.
    pub fn now(&self) -> f64 {
        TIME_LEAD_S + self.start.elapsed().as_secs_f64()
    }
}
