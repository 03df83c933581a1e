//! The camera's front end: a frame in, its time put right, tracked, and
//! the fits a state observer can take out. `sim`'s camera in the loop and
//! `live` both go through it; they differ only in where a frame's time
//! comes from.
//!
//! A frame's time is its mid-exposure. A simulated camera stamps it so
//! ([`Arrival::Stamped`]). A live frame is stamped on arrival, less the
//! camera's latency ([`Arrival::Live`]); when the camera also stamps its
//! captures, the frame that came soonest after its stamp fixes the offset
//! between the two clocks, and every later frame is put back by its extra
//! delivery delay, so that queueing jitter does not reach the observer.

use crate::error::Result;
use crate::fit::AngleMeasurement;
use crate::source::Frame;
use crate::tracker::{StateEstimate, Tracker};

/// Where a frame's time comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arrival {
    /// The frame's stamp is its mid-exposure already (a simulated camera,
    /// a recording).
    Stamped,
    /// A live frame that arrived at `arrived_s` on the loop's clock; with
    /// `capture_stamped`, its stamp is the camera's capture time on the
    /// camera's own clock.
    Live {
        /// When it arrived, s.
        arrived_s: f64,
        /// Whether its own stamp is the camera's capture time.
        capture_stamped: bool,
    },
}

/// What one frame gave.
pub struct FrontEndOutput {
    /// The frame, stamped with its mid-exposure on the loop's clock.
    pub frame: Frame,
    /// The tracker's estimates that came out (none, one, or several when a
    /// smoother releases them), in order.
    pub estimates: Vec<StateEstimate>,
}

impl FrontEndOutput {
    /// The valid estimates' fits, each at the time it describes (where a
    /// rolling shutter's fit sits): what an observer fuses.
    pub fn fits(&self) -> impl Iterator<Item = (f64, AngleMeasurement)> + '_ {
        self.estimates.iter().filter(|e| e.valid).filter_map(StateEstimate::camera_measurement)
    }
}

/// A frame's mid-exposure on the loop's clock, from how it came.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Restamp {
    latency_s: f64,
    /// The least delivery delay of a capture-stamped frame, s.
    fastest_s: f64,
}

impl Restamp {
    /// For a camera whose frames arrive `latency_s` after their mid-exposure.
    pub fn new(latency_s: f64) -> Self {
        Self { latency_s, fastest_s: f64::INFINITY }
    }

    /// The mid-exposure of a frame stamped `stamp_s` that came as `arrival`.
    pub fn mid_exposure(&mut self, stamp_s: f64, arrival: Arrival) -> f64 {
        match arrival {
            Arrival::Stamped => stamp_s,
            Arrival::Live { arrived_s, capture_stamped } => {
                let jitter = if capture_stamped {
                    let delay = arrived_s - stamp_s;
                    self.fastest_s = self.fastest_s.min(delay);
                    delay - self.fastest_s
                } else {
                    0.0
                };
                arrived_s - jitter - self.latency_s
            }
        }
    }
}

/// The tracker with the frames' times put right. See the module
/// documentation.
#[derive(Debug)]
pub struct VisionFrontEnd {
    tracker: Tracker,
    stamps: Restamp,
}

impl VisionFrontEnd {
    /// A front end over `tracker`, for a camera whose frames arrive
    /// `latency_s` after their mid-exposure (0 for stamped frames).
    pub fn new(tracker: Tracker, latency_s: f64) -> Self {
        Self { tracker, stamps: Restamp::new(latency_s) }
    }

    /// The tracker (its statistics, its configuration).
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// One frame: restamped, then tracked.
    pub fn frame(&mut self, frame: Frame, arrival: Arrival) -> Result<FrontEndOutput> {
        let frame = Frame { t_s: self.stamps.mid_exposure(frame.t_s, arrival), ..frame };
        let estimates = self.tracker.process(&frame)?;
        Ok(FrontEndOutput { frame, estimates })
    }

    /// The estimates a smoother still holds, at the end of a stream.
    pub fn flush(&mut self) -> Vec<StateEstimate> {
        self.tracker.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_frame_is_put_back_by_its_extra_delivery_delay_and_the_latency() {
        let mut r = Restamp::new(0.030);
        // the camera's clock is 10 s behind the loop's; the first frame came
        // 2 ms after its capture, the second 7 ms: it queued 5 ms longer
        let live = |arrived_s| Arrival::Live { arrived_s, capture_stamped: true };
        let a = r.mid_exposure(0.0, live(10.002));
        let b = r.mid_exposure(0.0167, live(10.0167 + 0.007));
        assert!((a - (10.002 - 0.030)).abs() < 1e-12, "{a}");
        assert!((b - a - 0.0167).abs() < 1e-12, "the captures' spacing is kept: {a} {b}");
        // a frame sooner than any before resets the offset from then on
        let c = r.mid_exposure(0.0333, live(10.0333 + 0.001));
        assert!((c - (10.0343 - 0.030)).abs() < 1e-12, "{c}");
        // without capture stamps: the arrival less the latency
        assert!((r.mid_exposure(5.0, Arrival::Live { arrived_s: 10.5, capture_stamped: false }) - 10.47).abs() < 1e-12);
        assert_eq!(r.mid_exposure(0.25, Arrival::Stamped), 0.25);
    }
}
