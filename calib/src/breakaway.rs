//! The cart's static friction from recordings of `live --excite ramp`:
//! each force ramp from rest, and the time the cart's x had moved
//! [`BREAKAWAY_M`] from where it rested.
//!
//! A ramp's count of the force it broke away at is blurred by the link's
//! delay, the encoder's 32 Hz and the cart's acceleration once loose. So
//! nothing here reads a force off a threshold: the identified plant is run
//! from each ramp's start under the forces recorded, with the delay and
//! gain the cart's fit found, and the stiction is the one under which its
//! cart too has moved [`BREAKAWAY_M`] when the recorded one had.

use pendulum_control::plant::{Params, Plant, State, MAX_COULOMB_N_PER_KG};

use crate::error::{CalibError, Result};
use crate::plant::{local_cubic, Recording};

/// The travel from rest that counts as broken away, m: 20 encoder counts
/// of an NXT cart, half of what ends a ramp
/// ([`pendulum_control::excitation::RAMP_TRAVEL_M`]).
pub const BREAKAWAY_M: f64 = 0.01;
/// The rest a ramp must start from: no force for this long before it, s,
/// and the cart's x within [`REST_SPREAD_M`] over it.
pub const REST_BEFORE_S: f64 = 0.5;
/// How far the cart's x may wander while it rests, m (four NXT counts).
pub const REST_SPREAD_M: f64 = 0.002;
/// Fewest break-aways a fit takes.
pub const MIN_BREAKAWAYS: usize = 2;
/// The physics' step in the inversion, s (the simulator's is 1 ms).
const STEP_S: f64 = 2.5e-4;
/// θ's half-window at a ramp's start, s (as the rod's fit's).
const THETA_HALF_S: f64 = 0.06;

/// What the cart's fit found that the inversion runs with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// The force delivered per force recorded.
    pub gain: f64,
    /// From a command's stamp to its force acting, s.
    pub delay_s: f64,
}

/// One ramp that broke away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Breakaway {
    /// The ramp's first force, s.
    pub t0_s: f64,
    /// +1 toward +X, −1 toward −X.
    pub direction: f64,
    /// When the cart had moved [`BREAKAWAY_M`], s.
    pub moved_s: f64,
    /// The force acting then (the gain times the command recorded a delay
    /// before), N.
    pub force_n: f64,
    /// The stiction under which the plant moves as far by then, N.
    pub stiction_n: f64,
}

/// The static friction found.
#[derive(Debug, Clone, PartialEq)]
pub struct StictionFit {
    /// The mean of the break-aways' stictions, N.
    pub stiction_n: f64,
    /// Its standard error, N.
    pub stiction_std_n: f64,
    /// Every ramp that broke away.
    pub breakaways: Vec<Breakaway>,
    /// Ramps from rest that never moved [`BREAKAWAY_M`].
    pub unbroken: usize,
    /// Ramps left out: not from rest, of both signs, without θ, or cut off
    /// by the recording's end.
    pub unusable: usize,
}

impl StictionFit {
    /// The mean and standard error of one direction's stictions, with
    /// their count (None without two).
    pub fn direction(&self, sign: f64) -> Option<(f64, f64, usize)> {
        let s: Vec<f64> = self.breakaways.iter().filter(|b| b.direction == sign).map(|b| b.stiction_n).collect();
        (s.len() >= 2).then(|| mean_and_error(&s)).map(|(m, e)| (m, e, s.len()))
    }
}

fn mean_and_error(s: &[f64]) -> (f64, f64) {
    let n = s.len() as f64;
    let mean = s.iter().sum::<f64>() / n;
    let var = s.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, (var / n).sqrt())
}

/// A ramp in a recording: its forces' span and where the cart rested.
#[derive(Debug, Clone, Copy)]
struct Span {
    t0_s: f64,
    end_s: f64,
    direction: f64,
    x0_m: f64,
}

/// The ramps of one recording: each a run of forces after
/// [`REST_BEFORE_S`] of none; None for one of both signs, one whose cart's
/// x was not still over that rest, and one the recording's end cut off.
fn ramps(rec: &Recording) -> Vec<Option<Span>> {
    let f = &rec.force;
    let mut out = Vec::new();
    let mut zero_since = f.first().map(|c| c.0);
    let mut i = 0;
    while i < f.len() {
        if f[i].1 == 0.0 {
            zero_since = zero_since.or(Some(f[i].0));
            i += 1;
            continue;
        }
        let start = i;
        while i < f.len() && f[i].1 != 0.0 {
            i += 1;
        }
        let rested = zero_since.is_some_and(|z| f[start].0 - z >= REST_BEFORE_S);
        zero_since = None;
        if !rested {
            continue;
        }
        let (t0_s, direction) = (f[start].0, f[start].1.signum());
        // a ramp the recording's end cut off tells nothing
        let Some(end_s) = f.get(i).map(|c| c.0) else {
            out.push(None);
            continue;
        };
        let one_sign = f[start..i].iter().all(|c| c.1.signum() == direction);
        let rest: Vec<f64> = rec.x.iter().filter(|s| s.0 >= t0_s - REST_BEFORE_S && s.0 <= t0_s).map(|s| s.1).collect();
        let spread = rest.iter().copied().fold(f64::NEG_INFINITY, f64::max) - rest.iter().copied().fold(f64::INFINITY, f64::min);
        if !one_sign || rest.len() < 2 || spread > REST_SPREAD_M {
            out.push(None);
            continue;
        }
        let x0_m = rest.iter().sum::<f64>() / rest.len() as f64;
        out.push(Some(Span { t0_s, end_s, direction, x0_m }));
    }
    out
}

/// When the recorded cart had moved [`BREAKAWAY_M`] from its rest, its x
/// linear between samples; None if it never had by `until_s`.
fn moved_at(x: &[(f64, f64)], span: &Span, until_s: f64) -> Option<f64> {
    let after: Vec<&(f64, f64)> = x.iter().filter(|s| s.0 >= span.t0_s && s.0 <= until_s).collect();
    let k = after.iter().position(|s| (s.1 - span.x0_m).abs() >= BREAKAWAY_M)?;
    if k == 0 {
        return Some(after[0].0);
    }
    let (a, b) = (after[k - 1], after[k]);
    let (da, db) = ((a.1 - span.x0_m).abs(), (b.1 - span.x0_m).abs());
    Some(a.0 + (b.0 - a.0) * ((BREAKAWAY_M - da) / (db - da)).clamp(0.0, 1.0))
}

/// θ and ω at `t_s` from the camera's θ around it, unwrapped (a hanging
/// rod's θ sits at ±π).
fn rod_at(theta: &[(f64, f64)], t_s: f64) -> Option<(f64, f64)> {
    let near: Vec<(f64, f64)> = theta.iter().filter(|s| (s.0 - t_s).abs() <= THETA_HALF_S).copied().collect();
    let first = near.first()?.1;
    let unwrapped: Vec<(f64, f64)> =
        near.iter().map(|&(t, th)| (t, first + (th - first + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI)).collect();
    local_cubic(&unwrapped, t_s, THETA_HALF_S).map(|c| (c[0], c[1]))
}

/// When `plant`'s cart, from `start` at the span's start under the forces
/// recorded (the drive's gain and delay, the back-EMF at its velocity), has
/// moved [`BREAKAWAY_M`]; None if not by `until_s`.
fn simulated_move(plant: &Plant, rec: &Recording, drive: &Drive, span: &Span, start: State, until_s: f64) -> Option<f64> {
    let (mut s, mut t) = (start, span.t0_s);
    // the command acting at t: the last stamped a delay before it
    let mut k = rec.force.partition_point(|c| c.0 + drive.delay_s <= t);
    while t < until_s {
        while k < rec.force.len() && rec.force[k].0 + drive.delay_s <= t {
            k += 1;
        }
        let f = if k == 0 { 0.0 } else { rec.force[k - 1].1 };
        let next = plant.rk4_step_with(&s, |st| drive.gain * (f - rec.back_emf_n_s_m * st.v_m_s), STEP_S);
        let (da, db) = ((s.x_m - span.x0_m).abs(), (next.x_m - span.x0_m).abs());
        if db >= BREAKAWAY_M {
            return Some(t + STEP_S * ((BREAKAWAY_M - da) / (db - da)).clamp(0.0, 1.0));
        }
        (s, t) = (next, t + STEP_S);
    }
    None
}

/// The static friction of `params`' cart (its sliding friction, mass, b
/// and rod as identified) under which it breaks away from each ramp's rest
/// when the recorded one did.
pub fn fit_stiction(recs: &[&Recording], params: &Params, drive: &Drive) -> Result<StictionFit> {
    if !(drive.gain > 0.0 && drive.gain.is_finite() && drive.delay_s.is_finite()) {
        return Err(CalibError::Other(format!("the drive's gain {} and delay {} s must be finite, the gain > 0", drive.gain, drive.delay_s)));
    }
    let (lo, hi) = (params.cart_coulomb_n, MAX_COULOMB_N_PER_KG * params.total_mass());
    let at = |stiction: f64| Plant::new(Params { cart_stiction_n: stiction, ..*params }).map_err(|e| CalibError::Other(format!("the plant: {e}")));
    let (sliding, most) = (at(lo)?, at(hi)?);
    let (mut breakaways, mut unbroken, mut unusable) = (Vec::new(), 0, 0);
    for rec in recs {
        for span in ramps(rec) {
            let Some((span, (theta, omega))) = span.and_then(|s| Some((s, rod_at(&rec.theta, s.t0_s)?))) else {
                unusable += 1;
                continue;
            };
            let until = span.end_s + 0.5;
            let Some(moved) = moved_at(&rec.x, &span, until) else {
                unbroken += 1;
                continue;
            };
            let start = State { x_m: span.x0_m, v_m_s: 0.0, theta_rad: theta, omega_rad_s: omega };
            // the model's cart moves later the more it sticks: a bisection
            // between the sliding friction (no excess) and the most allowed
            let limit = moved + 1.0;
            let late = |plant: &Plant| simulated_move(plant, rec, drive, &span, start, limit).is_none_or(|t| t >= moved);
            let stiction = if late(&sliding) {
                lo
            } else if !late(&most) {
                unusable += 1;
                continue;
            } else {
                let (mut a, mut b) = (lo, hi);
                while b - a > 1e-4 {
                    let mid = 0.5 * (a + b);
                    if late(&at(mid)?) {
                        b = mid;
                    } else {
                        a = mid;
                    }
                }
                0.5 * (a + b)
            };
            let k = rec.force.partition_point(|c| c.0 + drive.delay_s <= moved);
            let force_n = if k == 0 { 0.0 } else { drive.gain * rec.force[k - 1].1 };
            breakaways.push(Breakaway { t0_s: span.t0_s, direction: span.direction, moved_s: moved, force_n, stiction_n: stiction });
        }
    }
    if breakaways.len() < MIN_BREAKAWAYS {
        return Err(CalibError::Other(format!(
            "{} ramps from rest broke away ({MIN_BREAKAWAYS} needed; {unbroken} never moved {:.0} mm, {unusable} left out: not from rest or cut off): record `pendulum live --excite ramp --controller none --duration 30 --mcap …` with the rod hanging",
            breakaways.len(),
            BREAKAWAY_M * 1e3
        )));
    }
    let (stiction_n, stiction_std_n) = mean_and_error(&breakaways.iter().map(|b| b.stiction_n).collect::<Vec<_>>());
    Ok(StictionFit { stiction_n, stiction_std_n, breakaways, unbroken, unusable })
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_control::excitation::Ramp;
    use pendulum_control::sensor::IdealSensor;
    use pendulum_control::session::LoopSession;
    use pendulum_control::sim::{sim_safety, simulate, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
    use pendulum_control::step::StepConfig;

    /// The heavy cart of the issue with a LEGO drive train's sliding friction.
    fn heavy(stiction: f64) -> Params {
        Params {
            cart_mass_kg: 1.0,
            pend_mass_kg: 0.1215,
            com_length_m: 0.403,
            inertia_kg_m2: 0.00151,
            cart_friction_n_s_m: 0.7672,
            cart_coulomb_n: 1.4,
            cart_stiction_n: stiction,
            ..Params::paper()
        }
    }

    /// An NXT's counts: 0.49 mm, at 32 Hz.
    fn counts(x: &[(f64, f64)]) -> Vec<(f64, f64)> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        for &(t, v) in x {
            if out.last().is_none_or(|l| t - l.0 >= 1.0 / 32.0) {
                out.push((t, (v / 4.9e-4).round() * 4.9e-4));
            }
        }
        out
    }

    /// `live --excite ramp` on `params`' cart, the rod hanging, 30 s: the
    /// forces at each tick, the counts and θ at every tick.
    fn ramp_recording(params: Params) -> Recording {
        let truth = Plant::new(params).unwrap();
        let told = Plant::new(Params { cart_coulomb_n: 0.0, cart_stiction_n: 0.0, ..params }).unwrap();
        let mut safety = sim_safety(DEFAULT_TRACK_HALF_LENGTH_M);
        safety.theta_limit_rad = std::f64::consts::PI;
        let mut step = LoopSession::new(told, Box::new(Ramp::new(1.0, 0.0).unwrap()), &StepConfig { safety, ..StepConfig::default() }, 0.0).unwrap();
        let cfg = SimConfig { duration_s: 30.0, initial: State::at_angle(std::f64::consts::PI), ..SimConfig::default() };
        let mut trajectory = Vec::new();
        simulate(&truth, &cfg, Some((&mut IdealSensor, &mut step)), &mut trajectory).unwrap();
        let x: Vec<(f64, f64)> = trajectory.iter().map(|s| (s.t_s, s.state.x_m)).collect();
        Recording {
            theta: trajectory.iter().map(|s| (s.t_s, s.state.theta_rad)).collect(),
            x: counts(&x),
            force: trajectory.iter().map(|s| (s.t_s, s.command.force_n)).collect(),
            back_emf_n_s_m: 0.0,
        }
    }

    const ALONE: Drive = Drive { gain: 1.0, delay_s: 0.0 };

    #[test]
    fn the_stiction_of_a_simulated_cart_is_found_from_its_ramps() {
        for stiction in [2.1, 2.8] {
            let rec = ramp_recording(heavy(stiction));
            let fit = fit_stiction(&[&rec], &heavy(0.0), &ALONE).unwrap();
            // every ramp broke away, but one the run's end may cut off
            assert!(fit.breakaways.len() >= 5 && fit.unbroken == 0 && fit.unusable <= 1, "{fit:?}");
            assert!((fit.stiction_n / stiction - 1.0).abs() < 0.02 && fit.stiction_std_n < 0.02 * stiction, "{stiction}: {fit:?}");
            for sign in [1.0, -1.0] {
                let (m, _, n) = fit.direction(sign).unwrap();
                assert!(n >= 2 && (m / stiction - 1.0).abs() < 0.03, "{sign}: {fit:?}");
            }
        }
        // a cart that starts as easily as it slides shows no excess
        let fit = fit_stiction(&[&ramp_recording(heavy(0.0))], &heavy(0.0), &ALONE).unwrap();
        assert!(fit.stiction_n < 1.4 * 1.05, "{fit:?}");
    }

    /// A cart that truly sticks, a friction law that is not the model's:
    /// held at rest by up to F_s, sliding against F_c once loose, no rod to
    /// speak of. The model identified from its ramps starts where it does.
    #[test]
    fn a_cart_that_truly_sticks_is_given_a_model_that_starts_at_its_force() {
        let (fs, fc, b, mt) = (2.1, 1.4, 0.7672, 1.1);
        let params = Params {
            cart_mass_kg: mt - 1e-3,
            pend_mass_kg: 1e-3,
            com_length_m: 0.05,
            inertia_kg_m2: 1e-7,
            cart_friction_n_s_m: b,
            cart_coulomb_n: fc,
            cart_stiction_n: 0.0,
            ..Params::paper()
        };
        let dt = 1e-4;
        let mut rec = Recording::default();
        let (mut x, mut v, mut f, mut phase, mut x0) = (0.0f64, 0.0f64, 0.0f64, (0.0f64, 1.0f64, false), 0.0f64);
        let mut xs = Vec::new();
        for k in 0..250_000 {
            let t = k as f64 * dt;
            if k % 100 == 0 {
                // the ramp at 100 Hz: 1 N/s after 2 s of rest, until 20 mm
                let (since, dir, rising) = phase;
                if !rising && t - since >= 2.0 {
                    phase = (t, dir, true);
                    x0 = x;
                }
                f = if phase.2 { phase.1 * (t - phase.0) } else { 0.0 };
                if phase.2 && (x - x0).abs() >= 0.02 {
                    phase = (t, -phase.1, false);
                    f = 0.0;
                }
                rec.force.push((t, f));
                rec.theta.push((t, std::f64::consts::PI));
                xs.push((t, x));
            }
            if v == 0.0 && f.abs() > fs {
                // breaks away: the friction is the sliding one from here
                v = (f - fc * f.signum()) / mt * dt;
            } else if v != 0.0 {
                let nv = v + (f - b * v - fc * v.signum()) / mt * dt;
                // the sliding friction stops the cart, and it sticks
                v = if nv.signum() != v.signum() { 0.0 } else { nv };
            }
            x += v * dt;
        }
        rec.x = counts(&xs);
        let fit = fit_stiction(&[&rec], &params, &ALONE).unwrap();
        assert!(fit.breakaways.len() >= 5, "{fit:?}");
        let model = Params { cart_stiction_n: fit.stiction_n, ..params };
        // the model's curve peaks where its cart breaks away
        let start = model.breakaway_n();
        assert!((start / fs - 1.0).abs() < 0.05, "the model starts at {start:.3} N, the cart at {fs} N: {fit:?}");
    }

    #[test]
    fn recordings_without_ramps_from_rest_are_refused_saying_what_to_record() {
        // a servo's forces never rest
        let rec = Recording {
            theta: (0..3000).map(|i| (i as f64 * 0.01, std::f64::consts::PI)).collect(),
            x: (0..1000).map(|i| (i as f64 * 0.03, 0.05 * (i as f64 * 0.1).sin())).collect(),
            force: (0..3000).map(|i| (i as f64 * 0.01, 2.0 * (i as f64 * 0.03).sin() + 0.1)).collect(),
            back_emf_n_s_m: 0.0,
        };
        let e = fit_stiction(&[&rec], &heavy(0.0), &ALONE).unwrap_err().to_string();
        assert!(e.contains("0 ramps from rest broke away") && e.contains("--excite ramp"), "{e}");
        assert!(fit_stiction(&[&rec], &heavy(0.0), &Drive { gain: 0.0, delay_s: 0.0 }).is_err());
    }
}
