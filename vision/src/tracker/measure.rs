//! One frame in: its detections deskewed for a rolling shutter, the rig
//! fitted, the filters updated with the measurement, and the frame's
//! estimate out (or, with the smoother, queued in its window).

use super::*;

/// A rolling shutter's fit: corners deskewed at the causal filter's
/// predicted ω and v, and the fit's offsets in time
/// ([`crate::rolling::time_offsets`]). Each filter is updated with the fit
/// as a measurement τ after the frame's time (its own axis's τ), that is
/// with the first-order shift the deskewing took out put back: the
/// deskewed corners are the linearisation, the filter's gain the model.
#[derive(Debug, Clone, Copy)]
pub(super) struct RollingFit {
    pub(super) omega: f64,
    pub(super) v: f64,
    pub(super) offsets: [[f64; 2]; 2],
}

impl RollingFit {
    /// θ's measurement and offset for the θ filter.
    pub(super) fn theta(&self, theta: f64) -> (f64, f64) {
        let tau = self.offsets[0][0];
        (theta + tau * self.omega, tau)
    }

    /// x's measurement and offset for the x filter.
    pub(super) fn x(&self, x: f64) -> (f64, f64) {
        let tau = self.offsets[1][1];
        (x + tau * self.v, tau)
    }
}

impl Tracker {
    /// Processes one frame. Returns the estimates now final: the frame
    /// itself in causal mode, the frame `smoother_lag` back otherwise.
    ///
    /// A gamma-encoded camera's pixels are read in linear light (see
    /// [`crate::rig::CameraSpec::gamma`]): blur and defocus average light,
    /// so a blurred edge's centre and the deblurring's model hold there and
    /// not in the encoded values.
    pub fn process(&mut self, frame: &Frame) -> Result<Vec<StateEstimate>> {
        if frame.gray.cols() as u32 != self.cam.width || frame.gray.rows() as u32 != self.cam.height {
            return Err(crate::error::VisionError::BadRig(format!(
                "frame {} is {}x{} but the rig's camera is {}x{}",
                frame.index,
                frame.gray.cols(),
                frame.gray.rows(),
                self.cam.width,
                self.cam.height
            )));
        }
        let t = frame.t_s;
        // a frame older than the filter is out of order: no update, no prediction
        let in_order = self.theta.time().is_none_or(|t0| t >= t0);
        let prediction = if in_order && t - self.last_measurement_s <= self.cfg.max_coast_s { self.predict(t).map(|p| (p.theta_rad, p.x_m)) } else { None };
        let (dets, full_frame) = self.detect(frame, prediction)?;
        // a rolling shutter's corners, moved to the frame's time (the middle row's)
        let readout_s = self.rig.camera.readout_ms * 1e-3;
        // and how far in time the fit then sits from it, for the filters' gains
        let (deskewed, rolling) = match prediction.and_then(|_| self.predict(t)) {
            Some(state) if readout_s > 0.0 => {
                let moved = crate::rolling::deskew(&self.rig, &self.cam, &dets, state, readout_s);
                let offsets = crate::rolling::time_offsets(&self.rig, &self.cam, &moved, state, readout_s);
                (std::borrow::Cow::Owned(moved), offsets.map(|o| RollingFit { omega: state.omega_rad_s, v: state.v_m_s, offsets: o }))
            }
            _ => (std::borrow::Cow::Borrowed(&dets), None),
        };
        let offsets = self.offsets_at(t);
        let fitted = fit_rig(&self.rig, &self.cam, &deskewed, prediction, &self.cfg.fit, &offsets);
        let (observed, held) = match &fitted {
            Ok(f) => (f.cart_offsets_observed.clone(), f.held_pivot.clone()),
            Err(_) => (Vec::new(), None),
        };
        let measured = fitted.map(|f| f.measurement);
        if let Err(why) = measured {
            self.failures.record(why);
        }
        let steps = if in_order {
            let pt = self.theta.predict_to(t);
            let px = self.x.predict_to(t);
            self.theta_causal.predict_to(t);
            self.x_causal.predict_to(t);
            if let Ok(m) = &measured {
                let (rt, rx) = (m.covariance[(0, 0)], m.covariance[(1, 1)].max(1e-12));
                let (zt, tau_t) = rolling.as_ref().map_or((m.theta_rad, 0.0), |r| r.theta(m.theta_rad));
                let (zx, tau_x) = rolling.as_ref().map_or((m.x_m, 0.0), |r| r.x(m.x_m));
                self.theta.update_offset(zt, rt, t, tau_t);
                self.x.update_offset(zx, rx, t, tau_x);
                self.theta_causal.update_offset(zt, rt, t, tau_t);
                self.x_causal.update_offset(zx, rx, t, tau_x);
                self.last_measurement_s = t;
                self.last_x_measurement_s = t;
                self.measured_frames = (self.measured_frames + 1).min(2);
                self.locked = self.measured_frames >= 2;
                for (i, seen) in &observed {
                    if let Some(f) = self.cart_offsets.get_mut(*i) {
                        f.update(*seen, t);
                    }
                }
            } else if measured == Err(FitFailure::NoRodTags) {
                // cart tags alone still give x (the pivot's: each tag's plus its offset)
                let guess = if self.x_causal.initialised() { self.x_causal.state().0 } else { 0.0 };
                if let Some((x, var)) = fit_cart_x(&self.rig, &self.cam, &deskewed, guess, &self.cfg.fit, &offsets) {
                    // the cart tags' own offset in time (θ is not fitted)
                    let cart_only = rolling.as_ref().and_then(|r| {
                        let cart: Vec<_> = deskewed.iter().filter(|d| self.rig.cart_tags.iter().any(|c| c.id == d.id)).cloned().collect();
                        let state = self.predict(t)?;
                        crate::rolling::time_offsets(&self.rig, &self.cam, &cart, state, readout_s).map(|offsets| RollingFit { offsets, ..*r })
                    });
                    let (zx, tau_x) = cart_only.as_ref().map_or((x, 0.0), |r| r.x(x));
                    self.x.update_offset(zx, var.max(1e-12), t, tau_x);
                    self.x_causal.update_offset(zx, var.max(1e-12), t, tau_x);
                    self.last_x_measurement_s = t;
                }
            }
            match (pt, px) {
                (Some(a), Some(b)) => Some((self.theta.snapshot(&a), self.x.snapshot(&b))),
                // the frame that initialised the filters starts the smoother's chain
                _ => self.theta.initial_step().zip(self.x.initial_step()),
            }
        } else {
            None
        };
        let fresh = t - self.last_measurement_s <= self.cfg.max_coast_s && self.theta.initialised();
        let x_fresh = t - self.last_x_measurement_s <= self.cfg.max_coast_s && self.x.initialised();
        // live mode reports the causal filter; the smoother refines the other
        let (f_theta, f_x) = if self.cfg.smoother_lag == 0 { (&self.theta_causal, &self.x_causal) } else { (&self.theta, &self.x) };
        let (th, mut w) = f_theta.state();
        let (x, mut v) = f_x.state();
        let (cth, mut cw) = self.theta_causal.state();
        let nan = f64::NAN;
        // one measurement gives no velocity: say so rather than report 0
        if self.theta.updates() < 2 {
            w = nan;
            v = nan;
            cw = nan;
        }
        let valid = measured.is_ok() && in_order;
        let est = StateEstimate {
            frame: frame.index,
            t_s: t,
            theta_rad: if fresh { th } else { nan },
            omega_rad_s: if fresh { w } else { nan },
            x_m: if x_fresh { x } else { nan },
            v_m_s: if x_fresh { v } else { nan },
            valid,
            measurement: measured.ok(),
            detections: dets,
            full_frame,
            causal: (if fresh { cth } else { nan }, if fresh { cw } else { nan }),
            rolling: rolling.filter(|_| valid).map(|r| RollingShift { offset_s: r.offsets[0][0], omega_rad_s: r.omega, v_m_s: r.v }),
        };
        if self.cfg.smoother_lag == 0 {
            return Ok(vec![est]);
        }
        let theta_obs = est.measurement.filter(|_| steps.is_some()).map(|m| ThetaObs { theta_rad: m.theta_rad, var_rad2: m.covariance[(0, 0)], held });
        self.window.push_back(Pending { est, steps, theta_obs });
        let mut out = Vec::new();
        if self.window.len() > self.cfg.smoother_lag {
            out.push(self.smoothed_front());
        }
        Ok(out)
    }
}
