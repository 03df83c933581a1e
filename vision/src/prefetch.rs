//! A frame source decoded on its own thread, through a bounded queue: the
//! caller tracks frame k while frame k + 1 decodes, and memory stays that
//! of `depth` frames however long the input is.
//!
//! [`Queue::All`] (files) keeps every frame, the decoder waiting while the
//! queue is full; [`Queue::Newest`] (live cameras) never waits, dropping the
//! oldest frame instead, so the caller always gets the newest one, with the
//! instant it arrived ([`Prefetch::next_within`]). A decoding error is the
//! last item: the thread stops there.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::error::{Result, VisionError};
use crate::source::{Frame, FrameSource};

/// What a full queue does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Queue {
    /// The decoder waits: every frame is delivered (files).
    All,
    /// The oldest queued frame is dropped: the newest is delivered (live).
    Newest,
}

struct Item {
    frame: Result<Frame>,
    warnings: Vec<String>,
    capture_stamped: bool,
    /// When the source handed the frame over.
    arrived: Instant,
}

/// What [`Prefetch::next_within`] found.
pub enum Fetch {
    /// A frame, the instant the source handed it over, and whether its
    /// `t_s` is the camera's capture stamp.
    Frame {
        /// The frame.
        frame: Frame,
        /// When it arrived.
        arrived: Instant,
        /// Its `t_s` is the backend's capture stamp.
        capture_stamped: bool,
    },
    /// Nothing within the timeout.
    Timeout,
    /// The source ended.
    Ended,
    /// The source failed; nothing comes after.
    Failed(VisionError),
}

#[derive(Default)]
struct State {
    items: VecDeque<Item>,
    ended: bool,
    /// The consumer is gone: the decoder stops.
    closed: bool,
    dropped: usize,
    /// What the source warned of when it ended (after its last frame).
    last_warnings: Vec<String>,
}

struct Shared {
    state: Mutex<State>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A [`FrameSource`] read ahead on a thread of its own.
pub struct Prefetch {
    shared: Arc<Shared>,
    len_hint: Option<usize>,
    stamps_at_exposure_start: bool,
    capture_stamped: bool,
    warnings: Vec<String>,
}

impl std::fmt::Debug for Fetch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fetch::Frame { frame, capture_stamped, .. } => write!(f, "Frame {{ index: {}, t_s: {}, capture_stamped: {capture_stamped} }}", frame.index, frame.t_s),
            Fetch::Timeout => write!(f, "Timeout"),
            Fetch::Ended => write!(f, "Ended"),
            Fetch::Failed(e) => write!(f, "Failed({e})"),
        }
    }
}

impl Prefetch {
    /// Opens the source on a new thread (`open` runs there: a source need
    /// not be `Send`) and starts decoding up to `depth` frames ahead. An
    /// error from `open` is returned here.
    pub fn spawn<F>(open: F, depth: usize, queue: Queue) -> Result<Self>
    where
        F: FnOnce() -> Result<Box<dyn FrameSource>> + Send + 'static,
    {
        let depth = depth.max(1);
        let shared = Arc::new(Shared { state: Mutex::new(State::default()), changed: Condvar::new() });
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<(Option<usize>, bool)>>(1);
        let s = shared.clone();
        std::thread::Builder::new()
            .name("decode".into())
            .spawn(move || {
                let mut src = match open() {
                    Ok(src) => src,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                if tx.send(Ok((src.len_hint(), src.stamps_at_exposure_start()))).is_err() {
                    return;
                }
                loop {
                    let next = src.next_frame();
                    let mut g = s.lock();
                    let Some(frame) = next else {
                        g.ended = true;
                        g.last_warnings = src.take_warnings();
                        drop(g);
                        s.changed.notify_all();
                        return;
                    };
                    let failed = frame.is_err();
                    let mut item = Item { frame, warnings: src.take_warnings(), capture_stamped: src.capture_stamped(), arrived: Instant::now() };
                    while queue == Queue::All && g.items.len() >= depth && !g.closed {
                        g = s.changed.wait(g).unwrap_or_else(|p| p.into_inner());
                    }
                    if g.closed {
                        return;
                    }
                    if g.items.len() >= depth {
                        // Queue::Newest: the oldest goes (its warnings stay)
                        if let Some(old) = g.items.pop_front() {
                            g.dropped += 1;
                            // to the next frame out: the new front, or this one at depth 1
                            let next = g.items.front_mut().unwrap_or(&mut item);
                            next.warnings.splice(0..0, old.warnings);
                        }
                    }
                    g.items.push_back(item);
                    // a failed source is not asked again (a camera would fail forever)
                    g.ended |= failed;
                    drop(g);
                    s.changed.notify_all();
                    if failed {
                        return;
                    }
                }
            })
            .map_err(|e| VisionError::Source { path: String::new(), reason: format!("cannot start the decoding thread: {e}") })?;
        let (len_hint, stamps_at_exposure_start) = rx.recv().map_err(|_| VisionError::Source { path: String::new(), reason: "the decoding thread ended while opening the input".into() })??;
        Ok(Self { shared, len_hint, stamps_at_exposure_start, capture_stamped: false, warnings: Vec::new() })
    }

    /// Frames dropped so far because a newer one arrived ([`Queue::Newest`]).
    pub fn dropped(&self) -> usize {
        self.shared.lock().dropped
    }

    /// The next frame, waiting at most `timeout` for it (a live loop's
    /// tick); its warnings go where [`FrameSource::take_warnings`] finds them.
    pub fn next_within(&mut self, timeout: Duration) -> Fetch {
        let g = self.shared.lock();
        let (mut g, _) = self.shared.changed.wait_timeout_while(g, timeout, |st| st.items.is_empty() && !st.ended).unwrap_or_else(|p| p.into_inner());
        let Some(item) = g.items.pop_front() else {
            return if g.ended { Fetch::Ended } else { Fetch::Timeout };
        };
        drop(g);
        let (arrived, capture_stamped) = (item.arrived, item.capture_stamped);
        match self.take(item) {
            Ok(frame) => Fetch::Frame { frame, arrived, capture_stamped },
            Err(e) => Fetch::Failed(e),
        }
    }

    /// Hands over an item popped from the queue (the lock released): the
    /// decoder may go on, the item's warnings and stamp flag are kept.
    fn take(&mut self, item: Item) -> Result<Frame> {
        self.shared.changed.notify_all();
        self.warnings.extend(item.warnings);
        self.capture_stamped = item.capture_stamped;
        item.frame
    }
}

impl FrameSource for Prefetch {
    fn next_frame(&mut self) -> Option<Result<Frame>> {
        let mut g = self.shared.lock();
        loop {
            if let Some(item) = g.items.pop_front() {
                drop(g);
                return Some(self.take(item));
            }
            if g.ended {
                return None;
            }
            g = self.shared.changed.wait(g).unwrap_or_else(|p| p.into_inner());
        }
    }

    fn len_hint(&self) -> Option<usize> {
        self.len_hint
    }

    fn take_warnings(&mut self) -> Vec<String> {
        let mut out = std::mem::take(&mut self.warnings);
        let mut g = self.shared.lock();
        // the source's last words, once every frame before them is out
        if g.ended && g.items.is_empty() {
            out.append(&mut g.last_warnings);
        }
        out
    }

    fn stamps_at_exposure_start(&self) -> bool {
        self.stamps_at_exposure_start
    }

    fn capture_stamped(&self) -> bool {
        self.capture_stamped
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Mat, Scalar, CV_8UC1};
    use opencv::prelude::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// `n` frames, each filled with its index; counts how many were decoded.
    struct Counting {
        n: usize,
        k: usize,
        decoded: Arc<AtomicUsize>,
    }

    impl FrameSource for Counting {
        fn next_frame(&mut self) -> Option<Result<Frame>> {
            if self.k == self.n {
                return None;
            }
            let gray = Mat::new_rows_cols_with_default(4, 4, CV_8UC1, Scalar::all(self.k as f64)).unwrap();
            self.k += 1;
            self.decoded.fetch_add(1, Ordering::SeqCst);
            Some(Ok(Frame { index: self.k - 1, t_s: self.k as f64, gray }))
        }
        fn take_warnings(&mut self) -> Vec<String> {
            if self.k == 3 {
                vec!["third".into()]
            } else {
                vec![]
            }
        }
    }

    fn counting(n: usize) -> (Arc<AtomicUsize>, impl FnOnce() -> Result<Box<dyn FrameSource>> + Send + 'static) {
        let decoded = Arc::new(AtomicUsize::new(0));
        let d = decoded.clone();
        (decoded, move || Ok(Box::new(Counting { n, k: 0, decoded: d }) as Box<dyn FrameSource>))
    }

    #[test]
    fn every_frame_in_order_with_the_decoder_at_most_depth_ahead() {
        let (decoded, open) = counting(50);
        let mut p = Prefetch::spawn(open, 3, Queue::All).unwrap();
        let mut warnings = Vec::new();
        for k in 0..50 {
            let f = p.next_frame().unwrap().unwrap();
            assert_eq!(f.index, k);
            assert_eq!(*f.gray.at_2d::<u8>(0, 0).unwrap() as usize, k);
            warnings.extend(p.take_warnings());
            // wait until the decoder has filled the queue, then check it stopped there
            while decoded.load(Ordering::SeqCst) < (k + 1 + 3).min(50) {
                std::thread::yield_now();
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
            assert!(decoded.load(Ordering::SeqCst) <= k + 1 + 3 + 1, "decoded {} with {} taken", decoded.load(Ordering::SeqCst), k + 1);
        }
        assert!(p.next_frame().is_none());
        assert_eq!(warnings, vec!["third".to_string()]);
        assert_eq!(p.dropped(), 0);
    }

    #[test]
    fn live_keeps_the_newest() {
        // depth 2, and depth 1 (what `live` runs): a dropped frame's warnings
        // go to the next frame out even when the queue held only it
        for depth in [2, 1] {
            let (decoded, open) = counting(40);
            let mut p = Prefetch::spawn(open, depth, Queue::Newest).unwrap();
            while decoded.load(Ordering::SeqCst) < 40 {
                std::thread::yield_now();
            }
            // all 40 decoded without waiting for the caller; only the newest are left
            let left: Vec<usize> = std::iter::from_fn(|| p.next_frame()).map(|f| f.unwrap().index).collect();
            assert_eq!(left, (40 - depth..40).collect::<Vec<_>>(), "depth {depth}");
            assert_eq!(p.dropped(), 40 - depth);
            assert_eq!(p.take_warnings(), vec!["third".to_string()], "depth {depth}: a dropped frame's warnings are kept");
        }
    }

    /// Two frames after `delay`, then an error; asked again, it would count it.
    struct Failing {
        k: usize,
        delay: std::time::Duration,
        asked_after_error: Arc<AtomicUsize>,
    }

    impl FrameSource for Failing {
        fn next_frame(&mut self) -> Option<Result<Frame>> {
            std::thread::sleep(self.delay);
            self.k += 1;
            match self.k {
                1 | 2 => Some(Ok(Frame { index: self.k - 1, t_s: 0.0, gray: Mat::default() })),
                3 => Some(Err(VisionError::Source { path: "cam".into(), reason: "unplugged".into() })),
                _ => {
                    self.asked_after_error.fetch_add(1, Ordering::SeqCst);
                    None
                }
            }
        }
    }

    #[test]
    fn next_within_waits_no_longer_than_told_and_a_failure_is_the_last_item() {
        let asked = Arc::new(AtomicUsize::new(0));
        let a = asked.clone();
        let delay = std::time::Duration::from_millis(150);
        let mut p = Prefetch::spawn(move || Ok(Box::new(Failing { k: 0, delay, asked_after_error: a }) as Box<dyn FrameSource>), 4, Queue::All).unwrap();
        let asked_at = Instant::now();
        assert!(matches!(p.next_within(std::time::Duration::from_millis(1)), Fetch::Timeout));
        let mut got = Vec::new();
        loop {
            match p.next_within(std::time::Duration::from_secs(5)) {
                Fetch::Frame { frame, arrived, .. } => {
                    // it arrived after the source's delay, and before we took it
                    assert!(arrived >= asked_at && arrived <= Instant::now());
                    got.push(frame.index);
                }
                Fetch::Failed(e) => {
                    assert!(e.to_string().contains("unplugged"), "{e}");
                    break;
                }
                other => panic!("{other:?} after {got:?}"),
            }
        }
        assert_eq!(got, vec![0, 1]);
        assert!(matches!(p.next_within(std::time::Duration::from_secs(1)), Fetch::Ended));
        std::thread::sleep(delay * 2);
        assert_eq!(asked.load(Ordering::SeqCst), 0, "a failed source is not read again");
    }

    #[test]
    fn an_open_error_comes_back_to_the_caller() {
        let e = Prefetch::spawn(|| Err(VisionError::Source { path: "x.avi".into(), reason: "no such file".into() }), 2, Queue::All).err().unwrap();
        assert!(e.to_string().contains("no such file"), "{e}");
    }
}
