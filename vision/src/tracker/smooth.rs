//! The fixed-lag smoother: θ's filter run again over the window with the
//! cart offsets known by then, the RTS pass, and two motion models mixed by
//! their likelihoods once both run at their base noise.

use super::*;

/// θ's filter run over the smoother's window: each entry's step and the
/// log-likelihood of its innovation, and the filter after the last.
pub(super) struct Chain {
    pub(super) steps: VecDeque<Step>,
    pub(super) lls: VecDeque<f64>,
    pub(super) end: AxisFilter,
}

impl Chain {
    pub(super) fn pop_front(&mut self) {
        self.steps.pop_front();
        self.lls.pop_front();
    }
}

pub(super) struct Pending {
    pub(super) est: StateEstimate,
    pub(super) steps: Option<(Step, Step)>,
    /// The frame's θ measurement as the smoother's filter takes it.
    pub(super) theta_obs: Option<ThetaObs>,
}

/// One θ measurement waiting in the smoother's window.
pub(super) struct ThetaObs {
    pub(super) theta_rad: f64,
    pub(super) var_rad2: f64,
    /// Set when θ leant on the cart tags' offsets (one rod tag): redone
    /// with the offsets known when the frame leaves the window.
    pub(super) held: Option<HeldPivot>,
}

impl ThetaObs {
    /// (θ, variance) with the cart tags' offsets `offsets`.
    pub(super) fn with_offsets(&self, offsets: &[CartOffset]) -> (f64, f64) {
        match &self.held {
            Some(h) => {
                let (theta, _, cov) = h.redo(self.theta_rad, offsets);
                (theta, cov[(0, 0)])
            }
            None => (self.theta_rad, self.var_rad2),
        }
    }
}

impl Tracker {
    /// Smooths the window and pops its oldest estimate. θ's filter is run
    /// again over the window from its front, each measurement taken with the
    /// cart offsets known now, so a θ that leant on an offset not yet
    /// measured (the first frames, with one rod tag) is revisited; so is the
    /// second model's, and the two are averaged by their likelihoods.
    pub(super) fn smoothed_front(&mut self) -> StateEstimate {
        let offsets = self.offsets_at(self.window.back().map_or(f64::NEG_INFINITY, |p| p.est.t_s));
        // last frame's chains serve again unless a θ in the window leans on
        // the cart offsets, which may have moved since
        let reusable = !self.window.iter().any(|p| p.theta_obs.as_ref().is_some_and(|o| o.held.is_some()));
        let (cached, cached_alt) = self.chains.take().filter(|_| reusable).map_or((None, None), |(a, b)| (Some(a), b));
        let mut main = Self::chain(&self.theta_front, &self.window, &offsets, cached);
        let alt = self.theta_front_alt.as_ref().map(|f| Self::chain(f, &self.window, &offsets, cached_alt));
        // the two models' likelihoods compare only once both filters run at
        // their base noise: a loose filter's innovations (the first frames'),
        // as a diffuse prior's, say how loose it is, not how well it fits
        let settled = self.theta_front.noise_scale() == 1.0 && self.theta_front_alt.as_ref().is_some_and(|f| f.noise_scale() == 1.0);
        // the front's smoothed θ, ω (the two models mixed) and x, v
        let smoothed = (main.steps.len() >= 2)
            .then(|| {
                let mut theta = rts_front(main.steps.iter())?;
                if let Some(c) = alt.as_ref().filter(|c| c.steps.len() >= 2 && settled) {
                    theta = mix(theta, rts_front(c.steps.iter())?, main.lls.iter().sum(), c.lls.iter().sum());
                }
                // x's steps: the window's leading run of frames that had them
                let n = self.window.iter().take_while(|p| p.steps.is_some()).count();
                let x = rts_front(self.window.iter().take(n).filter_map(|p| p.steps.as_ref().map(|s| &s.1)))?;
                Some((theta, x))
            })
            .flatten();
        let Some(pending) = self.window.pop_front() else {
            return StateEstimate { frame: 0, t_s: f64::NAN, theta_rad: f64::NAN, omega_rad_s: f64::NAN, x_m: f64::NAN, v_m_s: f64::NAN, valid: false, measurement: None, detections: vec![], full_frame: false, causal: (f64::NAN, f64::NAN), rolling: None };
        };
        if pending.steps.is_some() {
            Self::theta_step(&mut self.theta_front, &pending, &offsets);
            if let Some(f) = self.theta_front_alt.as_mut() {
                Self::theta_step(f, &pending, &offsets);
            }
        }
        // what the next frame can reuse: both chains over the whole window,
        // less the entry just popped
        let whole = |c: &Chain| c.steps.len() == self.window.len() + 1;
        if pending.steps.is_some() && whole(&main) && alt.as_ref().is_none_or(whole) {
            main.pop_front();
            self.chains = Some((main, alt.map(|mut c| {
                c.pop_front();
                c
            })));
        }
        let mut front = pending.est;
        if let Some(((th, w), (x, v))) = smoothed.filter(|_| front.theta_rad.is_finite()) {
            front.theta_rad = th;
            front.omega_rad_s = w;
            front.x_m = x;
            front.v_m_s = v;
        }
        front
    }

    /// θ's filter run from `base` over the window's front run of entries
    /// with steps (a gap ends it). `cached`, last frame's chain less its
    /// first entry, is extended by the newest entry instead when it covers
    /// all the others: the same filter over the same measurements gives the
    /// same steps (the caller passes none while a θ in the window leans on
    /// the cart offsets).
    pub(super) fn chain(base: &AxisFilter, window: &VecDeque<Pending>, offsets: &[CartOffset], cached: Option<Chain>) -> Chain {
        if let Some(mut c) = cached.filter(|c| c.steps.len() + 1 == window.len()) {
            if let Some(p) = window.back().filter(|p| p.steps.is_some()) {
                if let Some((step, l)) = Self::theta_step(&mut c.end, p, offsets) {
                    c.steps.push_back(step);
                    c.lls.push_back(l);
                }
            }
            return c;
        }
        let mut c = Chain { steps: VecDeque::new(), lls: VecDeque::new(), end: base.clone() };
        for p in window.iter().take_while(|p| p.steps.is_some()) {
            let Some((step, l)) = Self::theta_step(&mut c.end, p, offsets) else { break };
            c.steps.push_back(step);
            c.lls.push_back(l);
        }
        c
    }

    /// Advances `filter` through one window entry (predict, then its θ
    /// with `offsets`); the step for the smoother and the log-likelihood of
    /// its innovation (0 without one), None while no measurement has
    /// initialised it.
    pub(super) fn theta_step(filter: &mut AxisFilter, p: &Pending, offsets: &[CartOffset]) -> Option<(Step, f64)> {
        let predicted = filter.predict_to(p.est.t_s);
        let mut ll = 0.0;
        if let Some(o) = &p.theta_obs {
            let (z, r) = o.with_offsets(offsets);
            if let Some(a) = &predicted {
                let (nu, s) = (z - a.x_p[0], a.p_p[(0, 0)] + r);
                ll = -0.5 * (nu * nu / s + s.ln());
            }
            filter.update(z, r, p.est.t_s);
        }
        match predicted {
            Some(a) => Some((filter.snapshot(&a), ll)),
            None => filter.initial_step().map(|s| (s, 0.0)),
        }
    }
}

/// Two models' estimates averaged by their posterior probabilities (equal
/// priors) from the log-likelihoods of their innovations; the first alone
/// when the likelihoods say nothing (NaN).
fn mix(a: (f64, f64), b: (f64, f64), ll_a: f64, ll_b: f64) -> (f64, f64) {
    let p = 1.0 / (1.0 + (ll_b - ll_a).exp());
    let p = if p.is_nan() { 1.0 } else { p };
    (p * a.0 + (1.0 - p) * b.0, p * a.1 + (1.0 - p) * b.1)
}

#[cfg(test)]
mod mix_tests {
    use super::mix;

    #[test]
    pub(super) fn the_likelier_model_wins_and_nothing_overflows() {
        assert_eq!(mix((1.0, 2.0), (3.0, 4.0), -5.0, -5.0), (2.0, 3.0));
        // e² ≈ 7.4 times likelier: 88 % of the weight
        let (t, _) = mix((1.0, 0.0), (0.0, 0.0), 0.0, -2.0);
        assert!((t - 1.0 / (1.0 + (-2.0f64).exp())).abs() < 1e-12 && t > 0.88);
        assert_eq!(mix((1.0, 1.0), (0.0, 0.0), -1e6, 0.0), (0.0, 0.0));
        assert_eq!(mix((1.0, 1.0), (0.0, 0.0), 0.0, -1e6), (1.0, 1.0));
        assert_eq!(mix((1.0, 1.0), (0.0, 0.0), f64::NAN, 0.0), (1.0, 1.0));
    }
}

