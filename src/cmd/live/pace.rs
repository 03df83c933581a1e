//! Spacing the timer's ticks between frames.

/// The timer's ticks spread evenly between frames: a tick at each frame,
/// and between two frames as few timer ticks as keep the rate, equally
/// spaced. At 60 fps and 100 Hz the ticks then come every 8.3 ms, where a
/// timer 10 ms after the last tick would alternate 10 and 6.7 ms. Each
/// hold is then as long as the last, which the step predicts a motor's
/// back-EMF over (the velocity halfway through it). When the next frame is
/// due, the timer waits half a spacing more for it, so that a frame a
/// little late does not tick just after a timer tick; a lost frame's hold
/// is thus 1.5 spacings once.
#[derive(Debug, Default)]
pub(super) struct FramePace {
    /// The last frame's stamp, s.
    last_s: Option<f64>,
    /// The frames' period, s: a running mean of the intervals, a lost
    /// frame's long interval left out.
    period_s: Option<f64>,
    /// Timer ticks since the last frame's.
    timer_ticks: usize,
}

impl FramePace {
    /// Intervals longer than this many periods are a frame lost.
    const LOST: f64 = 1.5;
    /// The running mean's weight of a new interval.
    const WEIGHT: f64 = 0.05;
    /// How long the timer waits for a frame that is due, in spacings.
    const GRACE: f64 = 1.5;

    /// A frame stamped `t_s` (the camera's mid-exposure, on the run's
    /// clock) ticks now.
    pub fn frame(&mut self, t_s: f64) {
        if let Some(last) = self.last_s {
            let dt = t_s - last;
            self.period_s = match self.period_s {
                _ if !(dt > 0.0) => self.period_s,
                None => Some(dt),
                Some(p) if dt > Self::LOST * p => Some(p),
                Some(p) => Some(p + Self::WEIGHT * (dt - p)),
            };
        }
        self.last_s = Some(t_s);
        self.timer_ticks = 0;
    }

    /// The time from a tick to the next timer tick (`frame`: the tick was
    /// a frame's), with the rate's `tick_s` between ticks when frames come
    /// no faster.
    pub fn next(&mut self, tick_s: f64, frame: bool) -> f64 {
        if !frame {
            self.timer_ticks += 1;
        }
        match self.period_s {
            Some(p) if p > tick_s => {
                let n = (p / tick_s).ceil() as usize;
                let spacing = p / n as f64;
                if self.timer_ticks + 1 == n { Self::GRACE * spacing } else { spacing }
            }
            _ => tick_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::FramePace;

    const PERIOD: f64 = 1.0 / 60.0;

    fn paced() -> FramePace {
        let mut pace = FramePace::default();
        for k in 0..10 {
            pace.frame(k as f64 * PERIOD);
        }
        pace
    }

    #[test]
    fn the_timer_splits_the_frame_period_evenly_and_waits_for_a_frame_due() {
        let mut pace = FramePace::default();
        assert_eq!(pace.next(0.01, true), 0.01, "no period yet: the rate");
        // 100 Hz at 60 fps: one timer tick halfway, 8.3 ms after the frame's
        let mut pace = paced();
        assert!((pace.next(0.01, true) - PERIOD / 2.0).abs() < 1e-12);
        // then the frame is due: the timer waits 1.5 spacings for it
        assert!((pace.next(0.01, false) - 0.75 * PERIOD).abs() < 1e-12);
        // frames lost: the timer goes on at the spacing
        assert!((pace.next(0.01, false) - PERIOD / 2.0).abs() < 1e-12);
        // 250 Hz: five ticks a frame
        let mut pace = paced();
        let holds: Vec<f64> = (0..5).map(|k| pace.next(0.004, k == 0) / (PERIOD / 5.0)).collect();
        assert!(holds.iter().zip([1.0, 1.0, 1.0, 1.0, 1.5]).all(|(h, w)| (h - w).abs() < 1e-9), "{holds:?}");
        // 30 Hz: the frames tick, the timer only when they stop
        assert_eq!(paced().next(1.0 / 30.0, true), 1.0 / 30.0);
    }

    #[test]
    fn a_lost_frame_does_not_stretch_the_period() {
        let mut pace = paced();
        pace.frame(11.0 * PERIOD);
        assert!((pace.period_s.unwrap() - PERIOD).abs() < 1e-12);
        // a frame early by a fifth moves it by a hundredth of that
        pace.frame(11.8 * PERIOD);
        assert!((pace.period_s.unwrap() - PERIOD * 0.99).abs() < 1e-12);
    }
}
