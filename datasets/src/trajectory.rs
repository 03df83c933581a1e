//! Motions of the rig over time: scripted ones and the simulator's.

use pendulum_control::controller::{PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
use pendulum_control::plant::{Params, Plant, State};
use pendulum_control::sensor::IdealSensor;
use pendulum_control::sim::{sim_safety, simulate, Disturbance, DisturbanceKind, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_control::session::LoopSession;
use pendulum_control::step::StepConfig;

use crate::error::Result;
use crate::rng::Rng;

/// The state (x, v, θ, ω) at a time.
pub trait Trajectory: Send {
    /// State at `t_s` (seconds from the start).
    fn state(&self, t_s: f64) -> State;
}

/// A sum of sinusoids: θ(t) = Σ aᵢ sin(2π fᵢ t + φᵢ) and the same for x.
#[derive(Debug, Clone)]
pub struct Sines {
    /// (amplitude rad, frequency Hz, phase rad) of θ.
    pub theta: Vec<(f64, f64, f64)>,
    /// (amplitude m, frequency Hz, phase rad) of x.
    pub x: Vec<(f64, f64, f64)>,
}

fn eval_sines(c: &[(f64, f64, f64)], t: f64) -> (f64, f64) {
    c.iter().fold((0.0, 0.0), |(p, v), &(a, f, ph)| {
        let w = std::f64::consts::TAU * f;
        (p + a * (w * t + ph).sin(), v + a * w * (w * t + ph).cos())
    })
}

impl Trajectory for Sines {
    fn state(&self, t: f64) -> State {
        let (theta, omega) = eval_sines(&self.theta, t);
        let (x, v) = eval_sines(&self.x, t);
        State { x_m: x, v_m_s: v, theta_rad: theta, omega_rad_s: omega }
    }
}

impl Sines {
    /// Random smooth motion: `n` components with random phases, frequencies
    /// in [f_lo, f_hi] Hz, the θ amplitude split so that |θ| ≤ theta_max.
    pub fn random(seed: u64, n: usize, theta_max_rad: f64, x_max_m: f64, f_lo: f64, f_hi: f64) -> Self {
        let mut rng = Rng::new(seed, 0x7a1);
        let mut comp = |amp: f64| -> Vec<(f64, f64, f64)> {
            (0..n).map(|_| (amp / n as f64 * rng.range(0.5, 1.0), rng.range(f_lo, f_hi), rng.range(0.0, std::f64::consts::TAU))).collect()
        };
        let theta = comp(theta_max_rad);
        let x = comp(x_max_m);
        Self { theta, x }
    }
}

/// A linear chirp of θ from f0 to f1 Hz over `duration_s`, cart still.
#[derive(Debug, Clone)]
pub struct Chirp {
    /// Amplitude, rad.
    pub amplitude_rad: f64,
    /// Start frequency, Hz.
    pub f0_hz: f64,
    /// End frequency, Hz.
    pub f1_hz: f64,
    /// Sweep length, s.
    pub duration_s: f64,
}

impl Trajectory for Chirp {
    fn state(&self, t: f64) -> State {
        let k = (self.f1_hz - self.f0_hz) / self.duration_s;
        let phase = std::f64::consts::TAU * (self.f0_hz * t + 0.5 * k * t * t);
        let freq = self.f0_hz + k * t;
        State {
            theta_rad: self.amplitude_rad * phase.sin(),
            omega_rad_s: self.amplitude_rad * std::f64::consts::TAU * freq * phase.cos(),
            ..State::default()
        }
    }
}

/// Smoothed steps: θ moves between levels with a raised-cosine ramp.
#[derive(Debug, Clone)]
pub struct Steps {
    /// Angles held, rad, cycled.
    pub levels_rad: Vec<f64>,
    /// Time per level, s.
    pub period_s: f64,
    /// Ramp duration, s.
    pub ramp_s: f64,
}

impl Trajectory for Steps {
    fn state(&self, t: f64) -> State {
        let n = self.levels_rad.len().max(1);
        let k = (t / self.period_s).floor().max(0.0) as usize;
        let (from, to) = (self.levels_rad[k % n], self.levels_rad[(k + 1) % n]);
        let tau = t - k as f64 * self.period_s - (self.period_s - self.ramp_s);
        if tau <= 0.0 {
            return State { theta_rad: from, ..State::default() };
        }
        let u = (tau / self.ramp_s).min(1.0);
        let s = 0.5 - 0.5 * (std::f64::consts::PI * u).cos();
        let ds = if u < 1.0 { 0.5 * std::f64::consts::PI * (std::f64::consts::PI * u).sin() / self.ramp_s } else { 0.0 };
        State { theta_rad: from + (to - from) * s, omega_rad_s: (to - from) * ds, ..State::default() }
    }
}

/// States sampled by the simulator at a fixed step, interpolated by cubic
/// Hermite splines (positions with their derivatives).
#[derive(Debug, Clone)]
pub struct Sampled {
    dt_s: f64,
    states: Vec<State>,
}

impl Sampled {
    /// Runs the nonlinear plant for `duration_s`: free fall from `theta0`
    /// when `balance` is false, otherwise the PD balancing it through the
    /// given impulses (N·s at s).
    pub fn simulate(params: Params, duration_s: f64, theta0: f64, balance: bool, impulses: &[(f64, f64)]) -> Result<Self> {
        let plant = Plant::new(params)?;
        let dt = 1e-3;
        let cfg = SimConfig {
            physics_dt_s: dt,
            control_rate_hz: 1.0 / dt,
            duration_s: duration_s + 2.0 * dt,
            initial: State::at_angle(theta0),
            disturbances: impulses.iter().map(|&(n_s, at_s)| Disturbance { kind: DisturbanceKind::Impulse { n_s }, at_s }).collect(),
            ..SimConfig::default()
        };
        let mut samples = Vec::new();
        let run = if balance {
            let pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default()))?;
            let step_cfg = StepConfig { safety: sim_safety(DEFAULT_TRACK_HALF_LENGTH_M), ..StepConfig::default() };
            let mut step = LoopSession::new(plant, Box::new(pd), &step_cfg, 0.0)?;
            simulate(&plant, &cfg, Some((&mut IdealSensor, &mut step)), &mut samples)
        } else {
            simulate::<IdealSensor>(&plant, &cfg, None, &mut samples)
        };
        run?;
        Ok(Self { dt_s: dt, states: samples.iter().map(|s| s.state).collect() })
    }
}

fn hermite(p0: f64, m0: f64, p1: f64, m1: f64, h: f64, u: f64) -> (f64, f64) {
    let (u2, u3) = (u * u, u * u * u);
    let p = (2.0 * u3 - 3.0 * u2 + 1.0) * p0 + (u3 - 2.0 * u2 + u) * h * m0 + (-2.0 * u3 + 3.0 * u2) * p1 + (u3 - u2) * h * m1;
    let d = ((6.0 * u2 - 6.0 * u) * p0 + (3.0 * u2 - 4.0 * u + 1.0) * h * m0 + (-6.0 * u2 + 6.0 * u) * p1 + (3.0 * u2 - 2.0 * u) * h * m1) / h;
    (p, d)
}

impl Trajectory for Sampled {
    fn state(&self, t: f64) -> State {
        let f = (t / self.dt_s).max(0.0);
        let k = (f.floor() as usize).min(self.states.len().saturating_sub(2));
        let u = (f - k as f64).clamp(0.0, 1.0);
        let (a, b) = (self.states[k], self.states[k + 1]);
        let (theta, omega) = hermite(a.theta_rad, a.omega_rad_s, b.theta_rad, b.omega_rad_s, self.dt_s, u);
        let (x, v) = hermite(a.x_m, a.v_m_s, b.x_m, b.v_m_s, self.dt_s, u);
        State { x_m: x, v_m_s: v, theta_rad: theta, omega_rad_s: omega }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_are_consistent() {
        let trajs: Vec<Box<dyn Trajectory>> = vec![
            Box::new(Sines::random(3, 4, 0.3, 0.1, 0.2, 1.5)),
            Box::new(Chirp { amplitude_rad: 0.2, f0_hz: 0.2, f1_hz: 2.0, duration_s: 10.0 }),
            Box::new(Steps { levels_rad: vec![-0.1, 0.2, 0.0], period_s: 1.0, ramp_s: 0.3 }),
            Box::new(Sampled::simulate(Params::paper(), 3.0, 0.3, false, &[]).unwrap()),
        ];
        for tr in &trajs {
            for t in [0.37, 1.21, 2.53] {
                let h = 1e-5;
                let fd = (tr.state(t + h).theta_rad - tr.state(t - h).theta_rad) / (2.0 * h);
                assert!((fd - tr.state(t).omega_rad_s).abs() < 1e-3 * (1.0 + fd.abs()), "{fd} vs {}", tr.state(t).omega_rad_s);
            }
        }
    }
}
