//! The line `live` prints of a [`Prediction`].

use super::{Prediction, Setup, BRACKET_N_S, DURATION_S, IMPULSE_AT_S};

impl Prediction {
    /// The line `live` prints.
    pub fn line(&self, s: &Setup) -> String {
        let c = &s.camera;
        let latency_ms = 0.5 * c.exposure_ms + c.transfer_ms;
        // to the millimetre, without trailing zeros: ±0.4 m, ±0.005 m
        let track = format!("{:.3}", s.safety.track_limit_m).trim_end_matches('0').trim_end_matches('.').to_string();
        let limits = format!("±{track} m and {:.0}° limits", s.safety.theta_limit_rad.to_degrees());
        let outcome = if !self.balanced {
            format!("the rod falls or the cart reaches live's {limits} within {DURATION_S} s of a 3° release")
        } else {
            let pushes = if self.largest_impulse_n_s >= BRACKET_N_S { format!("of {BRACKET_N_S} N·s or more") } else { format!("up to {:.2} N·s", self.largest_impulse_n_s) };
            format!("θ RMS {:.2}° over {DURATION_S} s from a 3° release, and impulses {pushes} either way recovered {IMPULSE_AT_S} s after it, inside live's {limits}", self.theta_rms_deg)
        };
        let mut link = s.link.describe();
        if s.observer.actuator_delay_s > 0.0 {
            link.push_str(&format!("; commands acting {:.0} ms late", s.observer.actuator_delay_s * 1e3));
        }
        format!(
            "predicted for this plant, {}, the camera at {:.0} fps, {:.0} ms latency{} and the cart's link as measured ({link}), by the camera-in-the-loop simulator: {outcome}",
            s.controller.name(),
            c.fps,
            latency_ms,
            if c.drop_rate > 0.0 { format!(", {:.0} % of frames lost", 100.0 * c.drop_rate) } else { String::new() },
        )
    }
}
