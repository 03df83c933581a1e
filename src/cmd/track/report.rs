//! What `track` says at the end: frames the container announced but did
//! not give, the source's warnings, cart tags off the rig, why frames gave
//! no measurement, and what was written.

use pendulum_vision::prefetch::Prefetch;
use pendulum_vision::source::FrameSource;
use pendulum_vision::tracker::Tracker;

use crate::cli::TrackArgs;

/// A cart offset beyond this (and beyond 3σ) is reported: half a millimetre
/// is a millimetre-scale ruler's reading error, and shifts x visibly.
const CART_OFFSET_WARN_M: f64 = 0.5e-3;

/// Prints the end of a run of `n` frames, `valid` of them measured.
pub(super) fn report(a: &TrackArgs, src: &mut Prefetch, tracker: &Tracker, n: usize, valid: usize, rig_name: &str) {
    // a container that announces more frames than it gave is cut short or
    // damaged: FFmpeg's path stops quietly at the first undecodable packet,
    // GStreamer's (H.264, HEVC) at its decoder's first failure, with a warning
    if let Some(total) = src.len_hint() {
        if n + 1 < total {
            let w = format!("{}: ended after {n} of the {total} frames its container announces ({} missing): the file looks truncated or damaged", a.video, total - n);
            eprintln!("warning: {w}");
        }
    }
    for w in src.take_warnings() {
        eprintln!("warning: {w}");
    }
    // the cart tags checked against the rig: x is corrected either way, θ never used their dx
    for (id, o) in tracker.cart_tags_off_the_rig(CART_OFFSET_WARN_M) {
        let w = format!(
            "cart tag {id} sits {:+.2} mm (± {:.2}) along X from where the rig puts it relative to the pivot; x was corrected by it and θ does not depend on it; check its dx in the rig",
            -o.offset_m * 1e3,
            o.var_m2.sqrt() * 1e3
        );
        eprintln!("warning: {w}");
    }
    if valid == 0 && tracker.fit_failures().no_tags == n {
        eprintln!("warning: no tag of the rig was found in any of the {n} frames; every row has valid = 0 (check the rig's tag ids and sizes)");
    } else if let Some(line) = tracker.fit_failure_summary(n) {
        eprintln!("{}: {line}", if valid == 0 { "warning" } else { "note" });
    }
    let written: Vec<String> = std::iter::once(&a.csv).chain(a.mcap.as_ref()).chain(a.annotate.as_ref()).map(|p| p.display().to_string()).collect();
    println!(
        "{}: {n} frames, {valid} with a measurement, {} tracked from their edges, {} full-frame searches; rig: {rig_name}; wrote {}",
        a.csv.display(),
        tracker.edge_tracked_frames(),
        tracker.full_frame_searches(),
        written.join(", ")
    );
}
