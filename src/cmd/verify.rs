//! Every calibration checks what it is about to write: its own input tracked
//! again through the new rig, the share of frames with a measurement printed,
//! and a rig that tracks under [`MIN_TRACKED`] of them refused.

use anyhow::{bail, Context, Result};
use pendulum_vision::rig::Rig;
use pendulum_vision::tracker::{Tracker, TrackerConfig};

/// The share of its own input's frames a calibrated rig must track.
pub const MIN_TRACKED: f64 = 0.9;

/// Frames read and frames with a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tracked {
    pub frames: usize,
    pub valid: usize,
}

impl Tracked {
    pub fn share(&self) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            self.valid as f64 / self.frames as f64
        }
    }
}

/// Tracks INPUT through `rig` with the tracker's default settings.
pub fn track_again(input: &str, rig: &Rig) -> Result<Tracked> {
    let mut src = pendulum_recordings::open(input, None, None)?;
    let mut tracker = Tracker::new(rig, TrackerConfig::default())?;
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "checking the new rig");
    let mut t = Tracked { frames: 0, valid: 0 };
    while let Some(frame) = src.next_frame() {
        let frame = frame?;
        t.frames += 1;
        t.valid += tracker.process(&frame).with_context(|| format!("{input}: frame {}", frame.index))?.iter().filter(|e| e.valid).count();
        bar.set_position(t.frames as u64);
    }
    t.valid += tracker.flush().iter().filter(|e| e.valid).count();
    bar.finish_and_clear();
    Ok(t)
}

/// Tracks INPUT through the rig a calibration is about to write: prints the
/// result, or refuses the rig when it tracks under [`MIN_TRACKED`] of the
/// frames, with `redo`, the step to take again.
pub fn verify(input: &str, rig: &Rig, redo: &str) -> Result<Tracked> {
    let t = track_again(input, rig)?;
    if t.frames == 0 {
        bail!("{input}: no frames could be read to check the new rig");
    }
    if t.share() < MIN_TRACKED {
        bail!(
            "{input}: the rig this calibration fits tracks only {} of the {} frames it was made from ({:.1} %, {:.0} % needed), so it was not written: {redo}",
            t.valid,
            t.frames,
            100.0 * t.share(),
            100.0 * MIN_TRACKED
        );
    }
    println!("check: the new rig tracks {} of the {} frames of {input} ({:.1} %)", t.valid, t.frames, 100.0 * t.share());
    Ok(t)
}
