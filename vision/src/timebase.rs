//! Frame times from container stamps: constant-rate streams under coarse
//! stamps get the fitted line's times, irregular streams keep their stamps.
//!
//! Matroska and WebM store milliseconds, so a 60 fps stream reads 0, 17, 33,
//! 50 ms…, up to 0.5 ms from the true times. [`Timebase`] fits the stamps
//! linearly against the frame's slot (its index, plus any frames dropped
//! before it) and, while every residual stays within the stamps' resolution,
//! gives each frame its time on the line. A stamp off the line (a variable
//! rate) ends that: from there on the stamps are kept as they are. A gap of a
//! whole number of frame intervals is a dropped frame, and keeps its gap.
//!
//! It works on a stream with a bounded look-ahead: a frame leaves after
//! `lookahead` later frames have been seen, so its time comes from a line
//! through every stamp so far plus those. A purely causal running fit would
//! give the first frames a line through one or two stamps, as coarse as the
//! stamps themselves; the look-ahead costs `lookahead` frames of delay and
//! memory, never the whole file. The fit keeps running sums only.
//!
//! Stamps that repeat or go backwards, or are missing (NaN), give one
//! warning; such a frame gets the previous time plus one frame interval, so
//! frames stay in file order and no time is NaN. Frames a decoder drains
//! after the last packet ([`Timebase::push_drained`]: H.264 with B-frames,
//! whose last frames OpenCV stamps 0) take the next slot without a warning.

use std::collections::VecDeque;

/// Frames of look-ahead by default: the line through 31 stamps rounded to
/// 1 ms is within ~0.1 ms at its ends (σ of a rounded stamp is 0.29 ms).
pub const DEFAULT_LOOKAHEAD: usize = 30;

/// A stamp resolution: the coarsest of these grids on which every stamp lies.
const GRIDS_S: [f64; 4] = [1e-3, 1e-4, 1e-5, 1e-6];

/// How the times are being made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeMode {
    /// Still filling the first look-ahead window.
    Learning,
    /// Constant rate: times on the fitted line.
    Fitted,
    /// Irregular stamps: kept as they are.
    Stamps,
}

/// Least-squares line t = a + b·slot from running sums (slots relative to the first).
#[derive(Debug, Clone, Default)]
struct LineFit {
    n: f64,
    sk: f64,
    st: f64,
    skk: f64,
    skt: f64,
    t0: f64,
}

impl LineFit {
    fn add(&mut self, slot: f64, t: f64) {
        if self.n == 0.0 {
            self.t0 = t;
        }
        let t = t - self.t0;
        self.n += 1.0;
        self.sk += slot;
        self.st += t;
        self.skk += slot * slot;
        self.skt += slot * t;
    }

    /// (a, b) of t = a + b·slot, when two slots differ.
    fn line(&self) -> Option<(f64, f64)> {
        let d = self.n * self.skk - self.sk * self.sk;
        if self.n < 2.0 || d.abs() < 1e-12 {
            return None;
        }
        let b = (self.n * self.skt - self.sk * self.st) / d;
        let a = (self.st - b * self.sk) / self.n;
        Some((a + self.t0, b))
    }
}

struct Pending<T> {
    raw_s: f64,
    slot: f64,
    item: T,
}

/// The time-base state machine; `T` is whatever travels with a frame.
pub struct Timebase<T> {
    lookahead: usize,
    nominal_dt_s: f64,
    queue: VecDeque<Pending<T>>,
    fit: LineFit,
    mode: TimeMode,
    resolution_s: f64,
    last_raw_s: f64,
    last_out_s: f64,
    dropped: usize,
    warnings: Vec<String>,
    warned_order: bool,
    pushed: usize,
    /// The slot of the newest frame that has one.
    last_slot: f64,
}

impl<T> Timebase<T> {
    /// A time base for a stream whose nominal rate is `fps` (used only for
    /// stamps that are missing or out of order), with `lookahead` frames.
    pub fn new(fps: f64, lookahead: usize) -> Self {
        Self {
            lookahead: lookahead.max(1),
            nominal_dt_s: if fps > 0.0 && fps.is_finite() { 1.0 / fps } else { 1.0 / 60.0 },
            queue: VecDeque::new(),
            fit: LineFit::default(),
            mode: TimeMode::Learning,
            resolution_s: GRIDS_S[0],
            last_raw_s: f64::NEG_INFINITY,
            last_out_s: f64::NEG_INFINITY,
            dropped: 0,
            warnings: Vec::new(),
            warned_order: false,
            pushed: 0,
            last_slot: f64::NEG_INFINITY,
        }
    }

    /// The current mode.
    pub fn mode(&self) -> TimeMode {
        self.mode
    }

    /// Frames found missing between stamps of a constant-rate stream.
    pub fn dropped_frames(&self) -> usize {
        self.dropped
    }

    /// Warnings raised since the last call (each kind once per stream).
    pub fn take_warnings(&mut self) -> Vec<String> {
        std::mem::take(&mut self.warnings)
    }

    /// The largest residual a constant-rate stream may show: half the
    /// stamps' resolution, plus a fifth of it for the line's own error.
    fn tolerance_s(&self) -> f64 {
        0.6 * self.resolution_s + 1e-9
    }

    fn interval_s(&self) -> f64 {
        self.fit.line().map_or(self.nominal_dt_s, |(_, b)| b).max(1e-9)
    }

    /// Feeds the next frame in file order with its container stamp, s.
    pub fn push(&mut self, raw_s: f64, item: T) {
        let index = self.pushed;
        self.pushed += 1;
        let usable = raw_s.is_finite() && raw_s > self.last_raw_s;
        if !usable {
            if !self.warned_order {
                self.warned_order = true;
                let what = if raw_s.is_finite() { format!("goes backwards or repeats ({:.3} ms after {:.3} ms)", raw_s * 1e3, self.last_raw_s * 1e3) } else { "is missing".to_string() };
                self.warnings.push(format!("the timestamp of frame {index} {what}; such frames keep their order and get the previous time plus one frame interval"));
            }
            if self.mode != TimeMode::Stamps {
                self.to_stamps();
            }
        }
        let slot = match self.mode {
            TimeMode::Learning => index as f64,
            TimeMode::Fitted => {
                let (a, b) = self.fit.line().unwrap_or((0.0, self.nominal_dt_s));
                let last = self.queue.back().map_or(f64::NEG_INFINITY, |p| p.slot);
                let slot = ((raw_s - a) / b).round().max(last + 1.0);
                if (raw_s - (a + b * slot)).abs() <= self.tolerance_s() {
                    if last.is_finite() && slot > last + 1.0 {
                        self.dropped += (slot - last - 1.0) as usize;
                    }
                    self.fit.add(slot, raw_s);
                    slot
                } else {
                    self.warnings.push(format!("frame {index}: the stamps stop following a constant rate; keeping the container's stamps from here"));
                    self.to_stamps();
                    f64::NAN
                }
            }
            TimeMode::Stamps => f64::NAN,
        };
        if usable {
            self.last_raw_s = raw_s;
        }
        let raw_s = if usable { raw_s } else { f64::NAN };
        self.queue_frame(raw_s, slot, item);
    }

    fn queue_frame(&mut self, raw_s: f64, slot: f64, item: T) {
        if slot.is_finite() {
            self.last_slot = slot;
        }
        self.queue.push_back(Pending { raw_s, slot, item });
        if self.mode == TimeMode::Learning && self.queue.len() > self.lookahead {
            self.decide();
        }
    }

    /// Feeds a frame that has no stamp because the decoder drained it after
    /// the container's last packet (OpenCV's FFmpeg backend reports 0 for
    /// those): on a constant-rate stream it takes the next slot on the
    /// line, otherwise one interval after the previous time; no warning.
    pub fn push_drained(&mut self, item: T) {
        let index = self.pushed;
        self.pushed += 1;
        let slot = match self.mode {
            TimeMode::Learning => index as f64,
            TimeMode::Fitted => self.last_slot + 1.0,
            TimeMode::Stamps => f64::NAN,
        };
        self.queue_frame(f64::NAN, slot, item);
    }

    /// With a full first window: constant rate or not.
    fn decide(&mut self) {
        // drained frames (no stamp) have a slot but nothing to fit
        let stamps: Vec<(f64, f64)> = self.queue.iter().map(|p| (p.slot, p.raw_s)).filter(|(_, t)| t.is_finite()).collect();
        self.resolution_s = GRIDS_S.iter().copied().find(|g| stamps.iter().all(|(_, t)| ((t / g) - (t / g).round()).abs() < 1e-3)).unwrap_or(0.0);
        let mut fit = LineFit::default();
        for (k, t) in &stamps {
            fit.add(*k, *t);
        }
        let regular = fit.line().is_some_and(|(a, b)| b > 0.0 && stamps.iter().all(|(k, t)| (t - (a + b * k)).abs() <= self.tolerance_s()));
        if regular {
            self.fit = fit;
            self.mode = TimeMode::Fitted;
        } else {
            self.mode = TimeMode::Stamps;
        }
    }

    /// Leaves the line: queued frames get fitted times where they have a slot.
    fn to_stamps(&mut self) {
        if self.mode == TimeMode::Learning {
            self.decide();
        }
        if self.mode == TimeMode::Fitted {
            if let Some((a, b)) = self.fit.line() {
                for p in self.queue.iter_mut() {
                    if p.slot.is_finite() {
                        p.raw_s = a + b * p.slot;
                        p.slot = f64::NAN;
                    }
                }
            }
        }
        self.mode = TimeMode::Stamps;
    }

    fn emit(&mut self) -> Option<(f64, T)> {
        let p = self.queue.pop_front()?;
        let t = match (self.mode, self.fit.line()) {
            (TimeMode::Fitted, Some((a, b))) if p.slot.is_finite() => a + b * p.slot,
            _ => p.raw_s,
        };
        // a missing or out-of-order stamp: one interval after the previous time
        let t = if t.is_finite() && t > self.last_out_s { t } else if self.last_out_s.is_finite() { self.last_out_s + self.interval_s() } else { 0.0 };
        self.last_out_s = t;
        Some((t, p.item))
    }

    /// The next frame whose time is final, if any.
    pub fn pop(&mut self) -> Option<(f64, T)> {
        if self.mode == TimeMode::Learning || self.queue.len() <= self.lookahead {
            return None;
        }
        self.emit()
    }

    /// At the end of the stream: the frames still waiting, one at a time.
    pub fn pop_at_end(&mut self) -> Option<(f64, T)> {
        if self.mode == TimeMode::Learning && !self.queue.is_empty() {
            self.decide();
        }
        self.emit()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(stamps: &[f64], fps: f64) -> (Vec<f64>, Timebase<usize>) {
        let mut tb = Timebase::new(fps, DEFAULT_LOOKAHEAD);
        let mut out = Vec::new();
        for (k, t) in stamps.iter().enumerate() {
            tb.push(*t, k);
            while let Some((t, k)) = tb.pop() {
                assert_eq!(k, out.len(), "frames in order");
                out.push(t);
            }
        }
        while let Some((t, k)) = tb.pop_at_end() {
            assert_eq!(k, out.len(), "frames in order");
            out.push(t);
        }
        assert_eq!(out.len(), stamps.len());
        (out, tb)
    }

    fn max_err(out: &[f64], truth: impl Fn(usize) -> f64) -> f64 {
        out.iter().enumerate().map(|(k, t)| (t - truth(k)).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn millisecond_stamps_of_a_constant_rate_snap_to_the_line() {
        for fps in [60.0, 50.0, 120.0, 59.94, 29.97] {
            let truth = |k: usize| 0.004 + k as f64 / fps;
            let ms: Vec<f64> = (0..300).map(|k| (truth(k) * 1e3).round() * 1e-3).collect();
            let (out, tb) = run(&ms, 60.0);
            assert_eq!(tb.mode(), TimeMode::Fitted, "{fps}");
            let raw = max_err(&ms, truth);
            let fitted = max_err(&out, truth);
            // the line through ≥ 31 rounded stamps is within 0.15 ms even at the first frame
            assert!(fitted < 0.15e-3 && fitted <= raw.max(1e-12), "{fps} fps: fitted {fitted}, raw {raw}");
            // short streams decide at their end
            let (short, _) = run(&ms[..5], 60.0);
            assert!(max_err(&short, truth) < 0.5e-3);
        }
    }

    #[test]
    fn a_dropped_frame_keeps_its_gap_and_exact_stamps_stay_exact() {
        let fps = 60.0;
        let slots: Vec<usize> = (0..200).filter(|k| *k != 100 && *k != 150 && *k != 151).collect();
        let ms: Vec<f64> = slots.iter().map(|k| (*k as f64 / fps * 1e3).round() * 1e-3).collect();
        let (out, tb) = run(&ms, fps);
        assert_eq!((tb.mode(), tb.dropped_frames()), (TimeMode::Fitted, 3));
        assert!(max_err(&out, |i| slots[i] as f64 / fps) < 0.1e-3);
        let exact: Vec<f64> = (0..100).map(|k| k as f64 / 50.0).collect();
        let (out, _) = run(&exact, 50.0);
        assert!(max_err(&out, |k| exact[k]) < 1e-12);
    }

    #[test]
    fn a_variable_rate_keeps_its_stamps() {
        // the frame interval wanders ±20 %: stamps are the truth, to 1 ms
        let mut t = 0.0;
        let mut truth = Vec::new();
        for k in 0..200 {
            truth.push(t);
            t += (1.0 + 0.2 * (k as f64 * 0.37).sin()) / 60.0;
        }
        let ms: Vec<f64> = truth.iter().map(|t| (t * 1e3_f64).round() * 1e-3).collect();
        let (out, mut tb) = run(&ms, 60.0);
        assert_eq!(tb.mode(), TimeMode::Stamps);
        assert_eq!(out, ms);
        assert!(tb.take_warnings().is_empty(), "no stamp was out of order");
        // a change of rate after a constant start (60 to 45 fps, off the 60 fps
        // grid; 30 fps would be every other frame dropped): fitted, then the stamps
        let mut ms: Vec<f64> = (0..100).map(|k| (k as f64 / 60.0 * 1e3).round() * 1e-3).collect();
        ms.extend((1..100).map(|k| ((99.0 / 60.0 + k as f64 / 45.0) * 1e3).round() * 1e-3));
        let (out, mut tb) = run(&ms, 60.0);
        assert_eq!(tb.mode(), TimeMode::Stamps);
        assert_eq!(&out[120..], &ms[120..]);
        assert!(max_err(&out[..60], |k| k as f64 / 60.0) < 0.15e-3);
        assert_eq!(tb.take_warnings().len(), 1);
    }

    #[test]
    fn frames_drained_at_the_end_take_the_next_slots_without_a_warning() {
        // 1 ms stamps of 60 fps, the last 2 frames drained (both a file
        // longer than the look-ahead and one shorter)
        for n in [100usize, 20] {
            let mut tb = Timebase::new(60.0, DEFAULT_LOOKAHEAD);
            let mut out = Vec::new();
            for k in 0..n {
                if k + 2 < n {
                    tb.push((k as f64 / 60.0 * 1e3).round() * 1e-3, k);
                } else {
                    tb.push_drained(k);
                }
                while let Some((t, _)) = tb.pop() {
                    out.push(t);
                }
            }
            while let Some((t, _)) = tb.pop_at_end() {
                out.push(t);
            }
            assert!(tb.take_warnings().is_empty());
            assert_eq!(tb.mode(), TimeMode::Fitted, "{n} frames");
            assert!(max_err(&out, |k| k as f64 / 60.0) < 0.15e-3, "{n} frames: {out:?}");
        }
    }

    #[test]
    fn backwards_repeated_and_missing_stamps_warn_once_and_stay_in_order() {
        let mut ms: Vec<f64> = (0..120).map(|k| (k as f64 / 60.0 * 1e3).round() * 1e-3).collect();
        ms[40] = ms[39]; // repeat
        ms[70] = ms[60]; // backwards
        ms[90] = f64::NAN; // missing
        let (out, mut tb) = run(&ms, 60.0);
        let w = tb.take_warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("frame 40") && w[0].contains("repeats"), "{}", w[0]);
        assert!(out.iter().all(|t| t.is_finite()));
        assert!(out.windows(2).all(|p| p[1] > p[0]), "times increase");
        // a container without stamps (all 0): one frame interval apart
        let (out, mut tb) = run(&[0.0; 10], 50.0);
        assert_eq!(tb.take_warnings().len(), 1);
        assert!(max_err(&out, |k| k as f64 / 50.0) < 1e-12, "{out:?}");
    }
}
