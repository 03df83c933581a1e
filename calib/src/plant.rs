//! The cart-pole's physics from recordings a user can make.
//!
//! The equations of motion (the control crate's `Plant`, θ from upright)
//! are linear in the plant's constants:
//!
//! - the rod: `J·θ̈ + ml·cosθ·ẍ = ml·g·sinθ − c·ω`, so
//!   `θ̈ = (ml/J)·(g·sinθ − ẍ·cosθ) − (c/J)·ω`;
//! - the cart: `F = (M+m)·ẍ + b·v + ml·(θ̈·cosθ − ω²·sinθ)`,
//!
//! with `J = I + m·l²` the rod's inertia about the pivot. A recording of the
//! rod swinging while it hangs (the cart free or still) fits the first
//! ([`fit_rod`]); one of the cart driven by known forces (`live --excite`)
//! fits the second as well ([`fit_cart`]). Both are least squares on the
//! equations integrated over half-second spans: a span's rows need only
//! the first derivatives at its ends (from a local cubic through each
//! signal's samples, [`local_cubic`]) and the integrals of the forces,
//! exact for commands held between ticks. Second derivatives never enter.
//!
//! The cart's equation is integrated once more, and every one of its terms
//! passes one filter: the derivative of the local cubic through x's own
//! samples (`CartPoint`). A motor drive's back-EMF damping dwarfs the
//! cart's friction (57 N·s/m against 0.77 on the NXT cart), so b is what is
//! left of the two: a filter that smoothed the back-EMF's term and the
//! force's differently by 0.01 % would move b by 1 %.
//!
//! The motion depends on the rod only through `ml` and `J`: m, l and I
//! cannot all come from any recording. [`split`] takes the rod's mass
//! (weighed) and gives M, m, l, I; a centre of mass found by balancing the
//! rod fixes ml before the cart's fit (`Given::ml` of [`fit_cart`]).

use nalgebra::{DMatrix, DVector};

use crate::error::{CalibError, Result};

/// One recording's signals, each sorted by time, in one time base.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The camera's θ, rad, at each valid frame's mid-exposure.
    pub theta: Vec<(f64, f64)>,
    /// The cart's x, m (its encoder, or the camera's cart tags).
    pub x: Vec<(f64, f64)>,
    /// The forces commanded, N, each held until the next (empty: the
    /// motors were off). For a motor drive, the force each command's
    /// voltage pushes with at standstill (NaN: not known, its spans left
    /// out).
    pub force: Vec<(f64, f64)>,
    /// The drive's damping, N·s/m: the motors' back-EMF takes this times
    /// the cart's velocity off `force`; 0 for a cart that takes forces.
    pub back_emf_n_s_m: f64,
}

/// Value, first and second derivative at `t0` of a least-squares cubic
/// through the samples within ±`half_s` (tricube weights). None with fewer
/// than 6 samples there, or none on one side of `t0`.
pub fn local_cubic(samples: &[(f64, f64)], t0: f64, half_s: f64) -> Option<[f64; 3]> {
    let (lo, w) = cubic_weights(samples, |s| s.0, t0, half_s)?;
    Some(w.iter().zip(&samples[lo..]).fold([0.0; 3], |acc, (w, s)| [acc[0] + w[0] * s.1, acc[1] + w[1] * s.1, acc[2] + w[2] * s.1]))
}

/// The local cubic as weights: the index of the first sample within
/// ±`half_s` of `t0`, and for each sample from it the weights that give
/// the cubic's value and first and second derivatives at `t0` as `Σ w·y`
/// (a least-squares fit is linear in what it fits). None as for
/// [`local_cubic`].
fn cubic_weights<T>(samples: &[T], time: impl Fn(&T) -> f64, t0: f64, half_s: f64) -> Option<(usize, Vec<[f64; 3]>)> {
    let lo = samples.partition_point(|s| time(s) < t0 - half_s);
    let hi = samples.partition_point(|s| time(s) <= t0 + half_s);
    let window = &samples[lo..hi];
    if window.len() < 6 || time(&window[0]) >= t0 || time(&window[window.len() - 1]) <= t0 {
        return None;
    }
    // normal equations in u = (t − t0)/h, for conditioning
    let rows: Vec<(f64, nalgebra::Vector4<f64>)> = window
        .iter()
        .map(|s| {
            let u = (time(s) - t0) / half_s;
            ((1.0 - u.abs().powi(3)).max(0.0).powi(3), nalgebra::Vector4::new(1.0, u, u * u, u * u * u))
        })
        .collect();
    let ata = rows.iter().fold(nalgebra::Matrix4::<f64>::zeros(), |m, (w, r)| m + *w * r * r.transpose());
    let inv = ata.try_inverse()?;
    Some((lo, rows.iter().map(|(w, r)| inv * r * *w).map(|c| [c[0], c[1] / half_s, 2.0 * c[2] / (half_s * half_s)]).collect()))
}

/// The running integral of samples from the first, each interval by the
/// cubic through its four nearest samples (the trapezoid where fewer, or
/// where they cannot fix one). The trapezoid rule would lose (ω·Δt)²/12 of
/// a sine's: 0.5 % at 1.2 Hz from an NXT's 32 Hz counts, which a motor
/// drive's back-EMF (74 times the NXT cart's b) would make a third of b.
fn running_integral(s: &[(f64, f64)]) -> Vec<f64> {
    let mut out = Vec::with_capacity(s.len());
    out.push(0.0);
    for i in 0..s.len().saturating_sub(1) {
        let h = s[i + 1].0 - s[i].0;
        let trapezoid = 0.5 * (s[i].1 + s[i + 1].1) * h;
        let cubic = (s.len() >= 4 && h > 0.0).then(|| {
            let lo = i.saturating_sub(1).min(s.len() - 4);
            // the cubic in u = (t − tᵢ)/h through the four, integrated over u in [0, 1]
            let v = nalgebra::Matrix4::from_fn(|r, c| ((s[lo + r].0 - s[i].0) / h).powi(c as i32));
            let y = nalgebra::Vector4::from_fn(|r, _| s[lo + r].1);
            v.lu().solve(&y).map(|c| h * (c[0] + c[1] / 2.0 + c[2] / 3.0 + c[3] / 4.0))
        });
        let last = out[out.len() - 1];
        out.push(last + cubic.flatten().filter(|v| v.is_finite()).unwrap_or(trapezoid));
    }
    out
}

/// Sub-steps per interval in [`running_static_integral`]: the shape turns
/// over ±5 mm/s, and a reversal crosses 60 mm/s between two counts.
const STATIC_SUBSTEPS: usize = 64;

/// The running integral of the static friction's excess shape σ_s(v) =
/// exp(−(v / v_S)²)·tanh(v / v_s) ([`pendulum_control::plant::STRIBECK_M_S`]
/// and [`pendulum_control::plant::COULOMB_SMOOTH_M_S`]), the velocity linear
/// between samples, by the midpoint rule over [`STATIC_SUBSTEPS`].
fn running_static_integral(v: &[(f64, f64)]) -> Vec<f64> {
    let (vs, vc) = (pendulum_control::plant::STRIBECK_M_S, pendulum_control::plant::COULOMB_SMOOTH_M_S);
    let shape = |v: f64| (-(v / vs).powi(2)).exp() * (v / vc).tanh();
    let mut out = Vec::with_capacity(v.len());
    out.push(0.0);
    for w in v.windows(2) {
        let (h, a, b) = (w[1].0 - w[0].0, w[0].1, w[1].1);
        let n = STATIC_SUBSTEPS as f64;
        let mean = (0..STATIC_SUBSTEPS).map(|k| shape(a + (b - a) * (k as f64 + 0.5) / n)).sum::<f64>() / n;
        let last = out[out.len() - 1];
        out.push(last + h * mean);
    }
    out
}

/// The running integral of the dry friction's shape σ(v) = tanh(v / v_s)
/// (v_s = [`pendulum_control::plant::COULOMB_SMOOTH_M_S`]) over velocity
/// samples, the velocity linear between them: exact for that, where a
/// cubic through samples of σ would blur each reversal (a step 10 ms wide
/// at most, between counts 31 ms apart) over the samples around it.
fn running_dry_integral(v: &[(f64, f64)]) -> Vec<f64> {
    let vs = pendulum_control::plant::COULOMB_SMOOTH_M_S;
    // ln cosh z, without overflow
    let ln_cosh = |z: f64| z.abs() + (-2.0 * z.abs()).exp().ln_1p() - std::f64::consts::LN_2;
    let mut out = Vec::with_capacity(v.len());
    out.push(0.0);
    for w in v.windows(2) {
        let (h, (a, b)) = (w[1].0 - w[0].0, (w[0].1 / vs, w[1].1 / vs));
        // ∫₀¹ tanh(a + (b − a)·u) du
        let mean = if (b - a).abs() < 1e-9 { (0.5 * (a + b)).tanh() } else { (ln_cosh(b) - ln_cosh(a)) / (b - a) };
        let last = out[out.len() - 1];
        out.push(last + h * mean);
    }
    out
}

/// The signals at one camera sample, as the rod's fit reads them: θ, ω
/// and the cart's v.
#[derive(Debug, Clone, Copy)]
struct Point {
    t: f64,
    theta: f64,
    omega: f64,
    v: f64,
}

/// The recording's points at its camera's samples, where θ (and x, when
/// the recording has one) have a local fit; the cart is taken still without.
fn points(rec: &Recording, w: &Windows) -> Vec<Point> {
    let w = w.fitted_to(rec);
    rec.theta
        .iter()
        .filter_map(|&(t, _)| {
            let [theta, omega, _] = local_cubic(&rec.theta, t, w.theta_s)?;
            let [_, v, _] = if rec.x.is_empty() { [0.0; 3] } else { local_cubic(&rec.x, t, w.x_s)? };
            Some(Point { t, theta, omega, v })
        })
        .collect()
}

/// Spans of the samples at `t` `SPAN_S` long (each sample starts one),
/// with no gap longer than `MAX_GAP_S` inside, as (first, last) indices.
fn spans(t: &[f64]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut j = 0;
    for i in 0..t.len() {
        j = j.max(i);
        while j + 1 < t.len() && t[j] - t[i] < SPAN_S {
            j += 1;
            if t[j] - t[j - 1] > MAX_GAP_S {
                break;
            }
        }
        let gapless = t[i..=j].windows(2).all(|w| w[1] - w[0] <= MAX_GAP_S);
        if gapless && t[j] - t[i] >= SPAN_S && t[j] - t[i] < 1.5 * SPAN_S {
            out.push((i, j));
        }
    }
    out
}

/// Trapezoid integral of `f` over a span's points.
fn integral(s: &[Point], f: impl Fn(&Point) -> f64) -> f64 {
    s.windows(2).map(|w| 0.5 * (f(&w[0]) + f(&w[1])) * (w[1].t - w[0].t)).sum()
}

/// The forces' first and second running integrals from the first command,
/// and how much of that time the force was unknown (NaN), at each command.
struct Cumulative {
    t: Vec<f64>,
    f: Vec<f64>,
    g: Vec<f64>,
    g2: Vec<f64>,
    unknown: Vec<f64>,
}

impl Cumulative {
    fn new(force: &[(f64, f64)]) -> Self {
        let (mut g, mut g2, mut unknown) = (vec![0.0], vec![0.0], vec![0.0]);
        for w in force.windows(2) {
            let (dt, f) = (w[1].0 - w[0].0, if w[0].1.is_finite() { w[0].1 } else { 0.0 });
            let (gl, g2l, ul) = (g[g.len() - 1], g2[g2.len() - 1], unknown[unknown.len() - 1]);
            g.push(gl + f * dt);
            g2.push(g2l + gl * dt + 0.5 * f * dt * dt);
            unknown.push(ul + if w[0].1.is_finite() { 0.0 } else { dt });
        }
        Self { t: force.iter().map(|f| f.0).collect(), f: force.iter().map(|f| f.1).collect(), g, g2, unknown }
    }

    /// (∫∫F, unknown time) up to `t`, exact for forces held between
    /// commands; None before the first command.
    fn at(&self, t: f64) -> Option<(f64, f64)> {
        let k = self.t.partition_point(|c| *c <= t).checked_sub(1)?;
        let dt = t - self.t[k];
        let (f, known) = if self.f[k].is_finite() { (self.f[k], true) } else { (0.0, false) };
        Some((self.g2[k] + self.g[k] * dt + 0.5 * f * dt * dt, self.unknown[k] + if known { 0.0 } else { dt }))
    }
}

/// The cart's equation integrated twice, `k·∫∫F − back·∫x = (M+m)·x +
/// b·∫x + ml·sinθ + c₁·t + c₀` (`back` a motor drive's back-EMF damping;
/// `Δ(ω·cosθ)` is `Δ d(sinθ)/dt`), seen at one of x's samples through one
/// filter D: the first derivative there of the local cubic through x's
/// samples within x's window. Every term passes the same D, so a filter
/// cannot show in one term and not in another; `D[x]` is the velocity and
/// `D[∫x]` the smoothed position.
struct CartPoint {
    t: f64,
    /// The first of x's samples in the window, and D's weight for each.
    lo: usize,
    weights: Vec<f64>,
    /// D[x], D[∫x] and D[sinθ] (θ's local cubic at each of x's samples).
    v: f64,
    integral_x: f64,
    sin_theta: f64,
    /// D[∫∫σ(v)], σ the dry friction's shape (a smoothed sign of the cart's
    /// velocity, `tanh(v / COULOMB_SMOOTH_M_S)`, the velocity from x's local
    /// cubic at each of its samples): the friction's force is F_c·σ(v).
    friction: f64,
    /// D[∫∫σ_s(v)], σ_s the static friction's excess shape
    /// ([`running_static_integral`]): with a static friction F_s, the dry
    /// friction's force is F_c·(σ − σ_s) + F_s·σ_s.
    static_friction: f64,
}

impl CartPoint {
    /// The points of a recording at x's samples where x's window has θ
    /// throughout, and a local cubic.
    fn of(rec: &Recording, windows: &Windows) -> Vec<CartPoint> {
        let w = windows.fitted_to(rec);
        let ix: Vec<f64> = running_integral(&rec.x);
        // ∫σ(v) with v from x's cubic at each of its samples and linear
        // between them (0 where the cubic cannot be fitted, at the
        // recording's ends: a constant and a slope it adds to the double
        // integral after them, which D and a span's difference drop)
        let v: Vec<(f64, f64)> = rec.x.iter().map(|s| (s.0, local_cubic(&rec.x, s.0, w.x_s).map_or(0.0, |c| c[1]))).collect();
        let once: Vec<(f64, f64)> = rec.x.iter().zip(running_dry_integral(&v)).map(|(s, i)| (s.0, i)).collect();
        let twice = running_integral(&once);
        let once_static: Vec<(f64, f64)> = rec.x.iter().zip(running_static_integral(&v)).map(|(s, i)| (s.0, i)).collect();
        let twice_static = running_integral(&once_static);
        let sin_theta: Vec<Option<f64>> = rec.x.iter().map(|s| local_cubic(&rec.theta, s.0, w.theta_s).map(|c| c[0].sin())).collect();
        rec.x
            .iter()
            .filter_map(|&(t, _)| {
                let (lo, cw) = cubic_weights(&rec.x, |s| s.0, t, w.x_s)?;
                let weights: Vec<f64> = cw.iter().map(|c| c[1]).collect();
                let n = weights.len();
                let sin: Vec<f64> = sin_theta[lo..lo + n].iter().copied().collect::<Option<_>>()?;
                let x: Vec<f64> = rec.x[lo..lo + n].iter().map(|s| s.1).collect();
                let (v, integral_x, sin_theta) = (d_of(&weights, &x), d_of(&weights, &ix[lo..]), d_of(&weights, &sin));
                let (friction, static_friction) = (d_of(&weights, &twice[lo..]), d_of(&weights, &twice_static[lo..]));
                Some(CartPoint { t, lo, weights, v, integral_x, sin_theta, friction, static_friction })
            })
            .collect()
    }

    /// D[∫∫F] with the forces `delay_s` after their commands, and the time
    /// the force was unknown up to the window's first and last samples;
    /// None before the first command.
    fn double_impulse(&self, c: &Cumulative, xs: &[(f64, f64)], delay_s: f64) -> Option<(f64, f64, f64)> {
        let g: Vec<(f64, f64)> = xs[self.lo..self.lo + self.weights.len()].iter().map(|s| c.at(s.0 - delay_s)).collect::<Option<_>>()?;
        let g2: Vec<f64> = g.iter().map(|g| g.0).collect();
        Some((d_of(&self.weights, &g2), g.first()?.1, g.last()?.1))
    }
}

/// `Σ w·y` over a window (`y` from its first sample on).
fn d_of(weights: &[f64], y: &[f64]) -> f64 {
    weights.iter().zip(y).map(|(w, y)| w * y).sum()
}

/// The local cubics' half-widths, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Windows {
    /// θ's (the camera's frames).
    pub theta_s: f64,
    /// x's (the encoder's counts, coarser and often sparser).
    pub x_s: f64,
}

impl Default for Windows {
    /// ±60 ms for θ (7 frames either side at 60 fps), ±100 ms for x.
    fn default() -> Self {
        Self { theta_s: 0.06, x_s: 0.1 }
    }
}

/// Samples a local cubic needs either side of its centre, in sample
/// intervals: 3.5 leaves it the 6 it must have with a margin.
const HALF_WINDOW_SAMPLES: f64 = 3.5;

impl Windows {
    /// These windows, each widened where its signal comes too seldom to
    /// fill it: an NXT's counts over Bluetooth come at 32 Hz (seven in
    /// ±100 ms), and with a one-way delay on the link at 21 Hz (four).
    pub fn fitted_to(&self, rec: &Recording) -> Windows {
        let widen = |half_s: f64, samples: &[(f64, f64)]| {
            let mut dt: Vec<f64> = samples.windows(2).map(|w| w[1].0 - w[0].0).filter(|d| *d > 0.0).collect();
            dt.sort_by(f64::total_cmp);
            dt.get(dt.len() / 2).map_or(half_s, |median| half_s.max(HALF_WINDOW_SAMPLES * median))
        };
        Windows { theta_s: widen(self.theta_s, &rec.theta), x_s: widen(self.x_s, &rec.x) }
    }
}

/// The equations are integrated over spans this long, s: their rows take
/// only first derivatives, at the spans' ends, and the forces' integral.
pub const SPAN_S: f64 = 0.5;
/// Longest gap between camera samples inside a span, s.
pub const MAX_GAP_S: f64 = 0.1;

/// A least-squares fit: coefficients, their standard errors and the RMS
/// residual.
#[derive(Debug, Clone)]
struct LeastSquares {
    coef: Vec<f64>,
    std_err: Vec<f64>,
    residual_rms: f64,
}

/// Solves `y ≈ X·c`. Neighbouring rows share most of their span, so the
/// standard errors count one independent row per `per_row`.
fn least_squares(rows: &[Vec<f64>], y: &[f64], per_row: f64) -> Option<LeastSquares> {
    let (n, k) = (rows.len(), rows.first()?.len());
    if n <= k {
        return None;
    }
    let x = DMatrix::from_fn(n, k, |i, j| rows[i][j]);
    let yv = DVector::from_column_slice(y);
    let xtx = x.transpose() * &x;
    let inv = xtx.try_inverse()?;
    let coef = &inv * x.transpose() * &yv;
    let resid = &yv - &x * &coef;
    let dof = (n - k) as f64;
    let sigma2 = resid.norm_squared() / dof;
    let std_err = (0..k).map(|j| (inv[(j, j)] * sigma2 * per_row.max(1.0)).sqrt()).collect();
    Some(LeastSquares { coef: coef.iter().copied().collect(), std_err, residual_rms: (resid.norm_squared() / n as f64).sqrt() })
}

/// RMS of a column.
fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt()
    }
}

/// Rows per independent one: a span over the median step between the
/// samples at `t` that start them.
fn per_row(t: &[f64]) -> f64 {
    let mut dt: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    if dt.is_empty() {
        return 1.0;
    }
    dt.sort_by(f64::total_cmp);
    let median = dt[dt.len() / 2];
    if median > 0.0 {
        SPAN_S / median
    } else {
        1.0
    }
}

/// How late one position's samples are stamped against another's of the
/// same motion, and its standard error, s: the shift δ that makes `late(t)`
/// match `reference(t + δ)`
/// best, a constant offset between them allowed (an encoder counts from
/// where it was zeroed). Searched over ±`max_s` in 0.5 ms steps, then at the
/// least of the parabola through the best step and its neighbours. An
/// NXT's count over a link with a one-way delay is sampled that delay after
/// the request it is stamped with; the camera's cart x is stamped at its
/// exposure. None with fewer than 100 samples of `late` inside `reference`,
/// when the least lies at the end of the search, or when the motion cannot
/// tell it within [`MAX_LAG_STD_S`] (a cart standing still).
pub fn lag_s(late: &[(f64, f64)], reference: &[(f64, f64)], max_s: f64) -> Option<(f64, f64)> {
    let step = 5e-4;
    let at = |t: f64| -> Option<f64> {
        let i = reference.partition_point(|r| r.0 <= t);
        let (a, b) = (reference.get(i.checked_sub(1)?)?, reference.get(i)?);
        Some(a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0))
    };
    let mse = |d: f64| -> Option<f64> {
        let diffs: Vec<f64> = late.iter().filter_map(|&(t, x)| at(t + d).map(|r| x - r)).collect();
        if diffs.len() < 100 {
            return None;
        }
        let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
        Some(diffs.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / diffs.len() as f64)
    };
    let n = (max_s / step).round() as i64;
    let grid: Vec<(f64, f64)> = (-n..=n).map(|k| k as f64 * step).map(|d| mse(d).map(|m| (d, m))).collect::<Option<_>>()?;
    let i = (0..grid.len()).min_by(|&a, &b| grid[a].1.total_cmp(&grid[b].1))?;
    if i == 0 || i + 1 == grid.len() {
        return None;
    }
    let (a, b, c) = (grid[i - 1].1, grid[i].1, grid[i + 1].1);
    let bend = a - 2.0 * b + c;
    if !(bend > 0.0) {
        return None;
    }
    // the shift where the sum of squares has grown by one residual variance
    let n = late.len() as f64;
    let std = (2.0 * b * step * step / (n * bend)).sqrt();
    (std < MAX_LAG_STD_S).then(|| (grid[i].0 + 0.5 * step * (a - c) / bend, std))
}

/// The least certain lag [`lag_s`] gives, s.
pub const MAX_LAG_STD_S: f64 = 2e-3;

/// What the rod's swings gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodFit {
    /// ml/J, 1/m: the inverse of the equivalent simple pendulum's length.
    pub ml_over_j: f64,
    /// Its standard error.
    pub ml_over_j_std: f64,
    /// c/J, 1/s: the pivot's damping.
    pub c_over_j: f64,
    /// Its standard error.
    pub c_over_j_std: f64,
    /// RMS of the fit's residual change of ω over a span, rad/s.
    pub residual_rad_s: f64,
    /// RMS of the swing's angle from hanging, rad.
    pub swing_rms_rad: f64,
    /// Spans used.
    pub samples: usize,
}

/// Smallest RMS swing from hanging a rod fit accepts, rad (1°).
pub const MIN_SWING_RMS_RAD: f64 = 0.01745;
/// Fewest spans the rod's fit accepts (4 s at 50 fps).
pub const MIN_SAMPLES: usize = 200;
/// Least time the cart fit's spans start over, s (each of x's samples
/// starts one: an NXT's counts over Bluetooth come at 32 Hz).
pub const MIN_DRIVEN_S: f64 = 4.0;

/// Fits the rod's equation, integrated over spans, over the recordings:
/// every recording where the camera saw θ (swinging, or driven by the
/// cart) counts. Over a span, `J·Δω = ml·(g·∫sinθ − Δ(v·cosθ) − ∫v·ω·sinθ) − c·Δθ`.
pub fn fit_rod(recs: &[&Recording], gravity: f64, windows: &Windows) -> Result<RodFit> {
    let (mut rows, mut y, mut swing, mut per) = (Vec::new(), Vec::new(), Vec::new(), 1.0f64);
    for rec in recs {
        let pts = points(rec, windows);
        let times: Vec<f64> = pts.iter().map(|p| p.t).collect();
        per = per.max(per_row(&times));
        for p in &pts {
            // the angle from hanging, whichever way round it was counted
            swing.push((p.theta.rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI).abs());
        }
        for (i, j) in spans(&times) {
            let s = &pts[i..=j];
            let (a, b) = (s[0], s[s.len() - 1]);
            let drive = gravity * integral(s, |p| p.theta.sin()) - (b.v * b.theta.cos() - a.v * a.theta.cos()) - integral(s, |p| p.v * p.omega * p.theta.sin());
            rows.push(vec![drive, -(b.theta - a.theta)]);
            y.push(b.omega - a.omega);
        }
    }
    let samples = rows.len();
    if samples < MIN_SAMPLES {
        return Err(CalibError::Other(format!("{samples} spans of θ in view, {MIN_SAMPLES} needed: record at least 5 s of the rod swinging in view")));
    }
    let swing_rms = rms(swing.iter().copied());
    if swing_rms < MIN_SWING_RMS_RAD {
        return Err(CalibError::Other(format!(
            "the rod hardly swings: {:.2}° RMS from hanging, {:.0}° needed; let it go from 10–20° off the bottom",
            swing_rms.to_degrees(),
            MIN_SWING_RMS_RAD.to_degrees()
        )));
    }
    let fit = least_squares(&rows, &y, per).ok_or_else(|| CalibError::Other("the rod's swing cannot be fitted (singular)".into()))?;
    if !(fit.coef[0] > 0.0) {
        return Err(CalibError::Other(format!("the swing gives ml/J = {:.4} 1/m, not a hanging pendulum: is θ counted from upright?", fit.coef[0])));
    }
    Ok(RodFit {
        ml_over_j: fit.coef[0],
        ml_over_j_std: fit.std_err[0],
        c_over_j: fit.coef[1],
        c_over_j_std: fit.std_err[1],
        residual_rad_s: fit.residual_rms,
        swing_rms_rad: swing_rms,
        samples,
    })
}

/// What the driven cart gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartFit {
    /// M + m, kg.
    pub total_mass: f64,
    /// Its standard error.
    pub total_mass_std: f64,
    /// b, N·s/m.
    pub friction: f64,
    /// Its standard error.
    pub friction_std: f64,
    /// The dry (Coulomb) friction F_c, N: the force against the cart's
    /// motion whatever its speed.
    pub coulomb: f64,
    /// Its standard error.
    pub coulomb_std: f64,
    /// ml, kg·m: fitted, or the one given.
    pub ml: f64,
    /// Its standard error (0 when given).
    pub ml_std: f64,
    /// The actuator's gain, the force delivered per force the drive's model
    /// gives for a command: fitted when the cart's mass and ml are given,
    /// else 1 (a gain and the mass scale alike: only the weighed mass parts
    /// them, and the rod's swing under the cart blurs them unless ml is known).
    pub gain: f64,
    /// Its standard error (0 when taken as 1).
    pub gain_std: f64,
    /// The delay from a command to its force: given, taken as 0, or
    /// searched when the cart's mass is given, s.
    pub delay_s: f64,
    /// Its standard error when searched (0 when given or taken), s; the
    /// other standard errors include what it costs them.
    pub delay_std_s: f64,
    /// Whether the delay was searched.
    pub delay_searched: bool,
    /// RMS residual impulse over a span, N·s.
    pub residual_n_s: f64,
    /// RMS of the cart's mean acceleration over a span, m/s².
    pub accel_rms: f64,
    /// Spans used.
    pub samples: usize,
}

/// Smallest RMS cart acceleration the cart fit accepts, m/s².
pub const MIN_ACCEL_RMS: f64 = 0.3;

/// How [`fit_cart`] has the delay from a command to its force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Delay {
    /// Given, s: used as it is.
    Given(f64),
    /// Searched when the cart's mass is given; else taken as 0.
    Search,
    /// Not given, over a link whose encoder counts were found `lag_s`
    /// late (so its commands act late too): searched when the cart's mass
    /// is given; else the fit is refused once the cart is seen to move.
    Lagged(f64),
}

/// What the cart's fit is given rather than fits (None: fitted).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Given {
    /// The rod's ml, kg·m (its mass times its centre of mass).
    pub ml: Option<f64>,
    /// M + m, kg (the cart weighed, with the rod's mass).
    pub total_mass: Option<f64>,
    /// The dry friction F_c, N (0 for a cart said to have none). Fitting
    /// it costs b about three times its standard error: F_c·sign(v) and
    /// b·v move together under a two-tone excitation.
    pub coulomb: Option<f64>,
    /// The static friction F_s, N, measured apart (`calibrate plant
    /// --breakaway`; None: the cart has none). Near rest the dry friction
    /// rises from F_c to it over [`pendulum_control::plant::STRIBECK_M_S`],
    /// and known, that excess is taken off the cart's equation. A servo's
    /// cart is seldom that slow (under 5 mm/s for 3 % of a two-tone
    /// excitation): knowing 2.1 N of it moved b by 6 % and ml by 1 %.
    pub stiction: Option<f64>,
}

/// Fits the cart's equation, integrated over spans, over the recordings
/// with forces: `k·∫F = (M+m)·Δv + b·Δx + ml·Δ(ω·cosθ)`, with `ml` fitted too
/// unless given, each force acting the delay after its command's stamp.
/// The actuator's gain `k` is 1 unless M + m and ml are both given (the
/// cart weighed, the rod's centre of mass found): then it is fitted, so that
/// another motor, other gearing or a battery that is not the one the driver
/// read shows as what it is.
///
/// Without M + m the delay cannot be searched: for a motor drive the
/// force's largest part is the back-EMF compensation, about the drive's
/// damping times the cart's velocity, so a delay δ moves the fitted M + m
/// by that damping times δ (57 g per ms for an NXT pair) while the residual
/// barely changes. It is the one given, or 0. With M + m given, that term
/// cannot hide in the mass, and [`Delay::Search`] searches it over
/// [`DELAYS_S`] ([`search_delay`]). With ml given too, the same term moves
/// the gain (5 % a ms on an NXT cart) at a fixed delay, but not the fit's
/// residual's least: the gain and the delay are fitted together.
pub fn fit_cart(recs: &[&Recording], given: &Given, windows: &Windows, delay: Delay) -> Result<CartFit> {
    let (ml_given, total_mass_given) = (given.ml, given.total_mass);
    let pts: Vec<Driven> = recs
        .iter()
        .filter(|r| !r.force.is_empty())
        .map(|r| {
            if r.x.is_empty() {
                return Err(CalibError::Other("a recording with forces has no cart position (no /cart/encoder and no cart tags)".into()));
            }
            Ok(Driven { points: CartPoint::of(r, windows), forces: Cumulative::new(&r.force), rec: r })
        })
        .collect::<Result<_>>()?;
    if let Delay::Given(d) = delay {
        if !d.is_finite() {
            return Err(CalibError::Other(format!("the force's delay must be a finite number of s, got {d}")));
        }
    }
    // the gain trades with ml through the rod's swing under the cart (7 %
    // in one simulated run): fitted only with both given
    let fit_gain = total_mass_given.is_some() && ml_given.is_some();
    let best = match (total_mass_given, delay) {
        (Some(_), Delay::Search | Delay::Lagged(_)) => search_delay(&pts, given, fit_gain)?,
        (_, Delay::Given(d)) => fit_cart_at(&pts, given, fit_gain, d)?,
        (None, Delay::Search | Delay::Lagged(_)) => fit_cart_at(&pts, given, false, 0.0)?,
    };
    if best.accel_rms < MIN_ACCEL_RMS {
        return Err(CalibError::Other(format!(
            "the cart hardly moves: {:.2} m/s² RMS, {MIN_ACCEL_RMS} needed; record `live --excite` with a larger amplitude or frequency",
            best.accel_rms
        )));
    }
    if !(best.gain > 0.0) {
        return Err(CalibError::Other(format!("the driven cart gives an actuator gain of {:.3}: are the forces' signs those of +X?", best.gain)));
    }
    if !(best.total_mass > 0.0) {
        return Err(CalibError::Other(format!("the driven cart gives M + m = {:.3} kg: are the forces' signs those of +X?", best.total_mass)));
    }
    if let (None, Delay::Lagged(lag)) = (total_mass_given, delay) {
        return Err(CalibError::Other(format!(
            "the encoder's counts lag {:.1} ms behind the camera's cart x, so the link delays its telegrams and the commands act late by a delay the fit cannot tell from the cart's mass: give the cart's mass (`--cart-mass`, the delay is then fitted) or the delay (`--force-delay-ms`)",
            lag * 1e3
        )));
    }
    if ml_given.is_none() && !(best.ml > 0.0 && best.ml_std < 0.1 * best.ml) {
        return Err(CalibError::Other(format!(
            "the driven cart cannot tell the rod's ml from the cart's mass (ml = {:.4} ± {:.4} kg·m): excite at two frequencies (`--excite 0.06@0.5+1.2`), give the rod's centre of mass, or, over a link that delays commands, the cart's mass (the delay is then fitted) or the delay",
            best.ml, best.ml_std
        )));
    }
    Ok(best)
}

/// Command-to-force delays searched when the cart's mass is given, s.
pub const DELAYS_S: (f64, f64) = (-0.01, 0.06);
/// The search's grid step, s.
const DELAY_STEP_S: f64 = 5e-4;

/// The delay with the least residual, M + m given: fitted at every step of
/// [`DELAYS_S`], then at the least of the parabola through the best step
/// and its neighbours. Its standard error is where that parabola's sum of
/// squares has grown by one residual variance (the spans' overlap counted,
/// as for every coefficient); each coefficient's error then adds its
/// change per second of delay times it.
fn search_delay(pts: &[Driven], given: &Given, fit_gain: bool) -> Result<CartFit> {
    let steps = ((DELAYS_S.1 - DELAYS_S.0) / DELAY_STEP_S).round() as usize;
    let at = |k: usize| DELAYS_S.0 + k as f64 * DELAY_STEP_S;
    let fits: Vec<CartFit> = (0..=steps).map(|k| fit_cart_at(pts, given, fit_gain, at(k))).collect::<Result<_>>()?;
    let mse = |f: &CartFit| f.residual_n_s * f.residual_n_s;
    let i = (0..fits.len()).min_by(|&a, &b| mse(&fits[a]).total_cmp(&mse(&fits[b]))).unwrap_or(0);
    if i == 0 || i == steps {
        return Err(CalibError::Other(format!(
            "the force's delay fits best at {:.1} ms, the end of the {:.0}…{:.0} ms searched: give it (--force-delay-ms)",
            at(i) * 1e3,
            DELAYS_S.0 * 1e3,
            DELAYS_S.1 * 1e3
        )));
    }
    let (a, b, c) = (mse(&fits[i - 1]), mse(&fits[i]), mse(&fits[i + 1]));
    let bend = a - 2.0 * b + c;
    if !(bend > 0.0) {
        return Err(CalibError::Other(format!("the recordings cannot tell the force's delay (the fit is as good at {:.1} ms as beside it): give it (--force-delay-ms)", at(i) * 1e3)));
    }
    let mut best = fit_cart_at(pts, given, fit_gain, at(i) + 0.5 * DELAY_STEP_S * (a - c) / bend)?;
    let per = pts.iter().map(|d| d.per_row()).fold(1.0, f64::max);
    let curvature = bend / (DELAY_STEP_S * DELAY_STEP_S);
    let delay_std = (2.0 * mse(&best) * per / (best.samples as f64 * curvature)).sqrt();
    let slope = |f: fn(&CartFit) -> f64| (f(&fits[i + 1]) - f(&fits[i - 1])) / (2.0 * DELAY_STEP_S);
    let with_delay = |std: f64, f: fn(&CartFit) -> f64| std.hypot(slope(f) * delay_std);
    best.friction_std = with_delay(best.friction_std, |f| f.friction);
    if given.coulomb.is_none() {
        best.coulomb_std = with_delay(best.coulomb_std, |f| f.coulomb);
    }
    if fit_gain {
        best.gain_std = with_delay(best.gain_std, |f| f.gain);
    }
    if given.ml.is_none() {
        best.ml_std = with_delay(best.ml_std, |f| f.ml);
    }
    best.delay_std_s = delay_std;
    best.delay_searched = true;
    Ok(best)
}

/// A driven recording as the cart's fit reads it.
struct Driven<'a> {
    points: Vec<CartPoint>,
    forces: Cumulative,
    rec: &'a Recording,
}

impl Driven<'_> {
    fn per_row(&self) -> f64 {
        per_row(&self.points.iter().map(|p| p.t).collect::<Vec<_>>())
    }
}

fn fit_cart_at(recs: &[Driven], given: &Given, fit_gain: bool, delay_s: f64) -> Result<CartFit> {
    let (ml_given, mt_given) = (given.ml, given.total_mass);
    let (mut rows, mut y, mut accel, mut per, mut covered_s) = (Vec::new(), Vec::new(), Vec::new(), 1.0f64, 0.0);
    for d in recs {
        let (pts, rec) = (&d.points, d.rec);
        let before = rows.len();
        per = per.max(d.per_row());
        let g: Vec<Option<(f64, f64, f64)>> = pts.iter().map(|p| p.double_impulse(&d.forces, &rec.x, delay_s)).collect();
        let times: Vec<f64> = pts.iter().map(|p| p.t).collect();
        for (i, j) in spans(&times) {
            let (a, b) = (&pts[i], &pts[j]);
            // every force from a's window to b's known
            let (Some((ga, unknown_a, _)), Some((gb, _, unknown_b))) = (g[i], g[j]) else { continue };
            if unknown_b > unknown_a {
                continue;
            }
            // a motor drive's back-EMF at the cart's true velocity, through D
            let (dx, dv) = (b.integral_x - a.integral_x, b.v - a.v);
            let f = gb - ga - rec.back_emf_n_s_m * dx;
            let rod = b.sin_theta - a.sin_theta;
            // with a static friction known, its excess over the sliding one
            // is known but for F_c's share: F_c·(σ − σ_s) + F_s·σ_s
            let dry_static = b.static_friction - a.static_friction;
            let (dry, static_term) = match given.stiction {
                Some(fs) => (b.friction - a.friction - dry_static, fs * dry_static),
                None => (b.friction - a.friction, 0.0),
            };
            // the known terms move to the left: with the gain fitted,
            // `k·ΔD[∫∫F] − b·ΔD[∫x] − F_c·ΔD[∫∫σ] = (M+m)·ΔD[x] + ml·ΔD[sinθ]`;
            // else `ΔD[∫∫F] = (M+m)·ΔD[x] + b·ΔD[∫x] + F_c·ΔD[∫∫σ] +
            // ml·ΔD[sinθ]` (k = 1), M + m and ml where not given
            let mut row = Vec::with_capacity(4);
            let known = match (mt_given, ml_given) {
                (Some(mt), Some(ml)) if fit_gain => {
                    row.extend([f, -dx]);
                    match given.coulomb {
                        Some(fc) => mt * dv + ml * rod + fc * dry + static_term,
                        None => {
                            row.push(-dry);
                            mt * dv + ml * rod + static_term
                        }
                    }
                }
                _ => {
                    let mut known = f - static_term;
                    match mt_given {
                        Some(mt) => known -= mt * dv,
                        None => row.push(dv),
                    }
                    row.push(dx);
                    match given.coulomb {
                        Some(fc) => known -= fc * dry,
                        None => row.push(dry),
                    }
                    match ml_given {
                        Some(ml) => known -= ml * rod,
                        None => row.push(rod),
                    }
                    known
                }
            };
            rows.push(row);
            y.push(known);
            accel.push(dv / (b.t - a.t));
        }
        // the time the spans start over: one per sample of x
        covered_s += (rows.len() - before) as f64 * SPAN_S / d.per_row();
    }
    let samples = rows.len();
    if covered_s < MIN_DRIVEN_S || samples <= 5 {
        return Err(CalibError::Other(format!(
            "spans with forces, x and θ start over {covered_s:.1} s, {MIN_DRIVEN_S} s needed: record at least 5 s of `live --excite` with the rod in view"
        )));
    }
    let fit = least_squares(&rows, &y, per).ok_or_else(|| CalibError::Other("the driven cart cannot be fitted (singular: did the cart move?)".into()))?;
    // the fitted coefficients in order: [M + m] or [the gain], b, [F_c], [ml]
    let mut k = 0;
    let mut next = || {
        k += 1;
        (fit.coef[k - 1], fit.std_err[k - 1])
    };
    let ((total_mass, total_mass_std), (gain, gain_std)) = match mt_given {
        Some(mt) if fit_gain => ((mt, 0.0), next()),
        Some(mt) => ((mt, 0.0), (1.0, 0.0)),
        None => (next(), (1.0, 0.0)),
    };
    let (friction, friction_std) = next();
    let (coulomb, coulomb_std) = match given.coulomb {
        Some(fc) => (fc, 0.0),
        None => next(),
    };
    let (ml, ml_std) = match ml_given {
        Some(ml) => (ml, 0.0),
        None => next(),
    };
    Ok(CartFit {
        total_mass,
        total_mass_std,
        friction,
        friction_std,
        coulomb,
        coulomb_std,
        ml,
        ml_std,
        gain,
        gain_std,
        delay_s,
        delay_std_s: 0.0,
        delay_searched: false,
        residual_n_s: fit.residual_rms,
        accel_rms: rms(accel.into_iter()),
        samples,
    })
}

/// The plant identified.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Identified {
    /// Cart mass M, kg.
    pub cart_mass: f64,
    /// Pendulum mass m, kg (given).
    pub pend_mass: f64,
    /// Pivot to centre of mass l, m.
    pub com_length: f64,
    /// Inertia about the centre of mass I, kg·m².
    pub inertia: f64,
    /// Cart friction b, N·s/m.
    pub cart_friction: f64,
    /// The cart's dry friction F_c, N.
    pub cart_coulomb: f64,
    /// Pivot friction c, N·m·s/rad.
    pub pivot_friction: f64,
}

/// M, m, l, I, b and c from the fits and the rod's mass `m`, kg (weighed;
/// its centre of mass, when measured, reaches here inside `cart.ml`).
pub fn split(rod: &RodFit, cart: &CartFit, m: f64) -> Result<Identified> {
    if !(m.is_finite() && m > 0.0) {
        return Err(CalibError::Other(format!("the rod's mass must be a finite number of kg > 0, got {m}")));
    }
    let ml = cart.ml;
    let l = ml / m;
    let j = ml / rod.ml_over_j;
    let inertia = j - m * l * l;
    if inertia < -0.05 * j {
        return Err(CalibError::Other(format!(
            "the rod's mass and the recordings disagree: with m = {m} kg and ml = {ml:.4} kg·m the rod's inertia about its centre would be {inertia:.5} kg·m² (< 0); check the rod's mass"
        )));
    }
    let cart_mass = cart.total_mass - m;
    if !(cart_mass > 0.0) {
        return Err(CalibError::Other(format!("the driven cart's M + m = {:.3} kg is less than the rod's {m} kg", cart.total_mass)));
    }
    Ok(Identified {
        cart_mass,
        pend_mass: m,
        com_length: l,
        inertia: inertia.max(0.0),
        cart_friction: cart.friction.max(0.0),
        cart_coulomb: cart.coulomb.max(0.0),
        pivot_friction: (rod.c_over_j * j).max(0.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_local_cubic_gives_a_sine_and_its_derivatives() {
        let w = 4.0;
        let s: Vec<(f64, f64)> = (0..300).map(|i| i as f64 / 60.0).map(|t| (t, (w * t).sin())).collect();
        let t0 = 2.0;
        let [v, d, dd] = local_cubic(&s, t0, 0.08).unwrap();
        assert!((v - (w * t0).sin()).abs() < 1e-4, "{v}");
        assert!((d - w * (w * t0).cos()).abs() < 2e-3, "{d}");
        // the cubic's second derivative loses ~(ωh)²/… of the curvature
        assert!((dd + w * w * (w * t0).sin()).abs() < 0.02 * w * w, "{dd}");
        assert!(local_cubic(&s, 0.0, 0.08).is_none(), "no samples before t0");
    }

    /// A frictionless hanging pendulum with a moving cart, integrated finely.
    fn hanging(ml_over_j: f64, c_over_j: f64, xdd: impl Fn(f64) -> f64) -> Recording {
        let (mut th, mut w) = (std::f64::consts::PI - 0.3, 0.0);
        let dt = 1e-4;
        let mut rec = Recording::default();
        let (mut x, mut v) = (0.0, 0.0);
        for k in 0..100_000 {
            let t = k as f64 * dt;
            if k % 166 == 0 {
                rec.theta.push((t, th));
                rec.x.push((t, x));
            }
            let a = xdd(t);
            let tdd = ml_over_j * (9.81 * f64::sin(th) - a * th.cos()) - c_over_j * w;
            w += tdd * dt;
            th += w * dt;
            v += a * dt;
            x += v * dt;
        }
        rec
    }

    #[test]
    fn the_rod_fit_recovers_the_equivalent_length_and_damping() {
        let rec = hanging(1.0 / 0.7, 0.05, |t| 0.5 * (2.0 * t).sin());
        let fit = fit_rod(&[&rec], 9.81, &Windows::default()).unwrap();
        assert!((fit.ml_over_j * 0.7 - 1.0).abs() < 0.01, "{fit:?}");
        assert!((fit.c_over_j - 0.05).abs() < 0.01, "{fit:?}");
    }

    #[test]
    fn a_still_rod_is_refused_with_the_reason() {
        let mut rec = Recording::default();
        for k in 0..600 {
            rec.theta.push((k as f64 / 60.0, std::f64::consts::PI + 1e-4 * (k as f64).sin()));
        }
        let e = fit_rod(&[&rec], 9.81, &Windows::default()).unwrap_err().to_string();
        assert!(e.contains("hardly swings"), "{e}");
    }

    /// The rod's ml given (0.05 kg·m), the cart said to have no dry
    /// friction, and M + m as given.
    fn given(total_mass: Option<f64>) -> Given {
        Given { ml: Some(0.05), total_mass, coulomb: Some(0.0), stiction: None }
    }

    /// A cart that delivers `gain` of each held command, 12 ms late,
    /// `(M+m)·ẍ = gain·F − b·v`, the rod hanging still; the encoder read at
    /// 100 Hz, the camera at 60 fps.
    fn driven(gain: f64, mt: f64, b: f64) -> Recording {
        let force = |t: f64| 2.0 * (std::f64::consts::TAU * 0.5 * t).sin() + 1.5 * (std::f64::consts::TAU * 1.2 * t).sin();
        let (dt, delay) = (1e-4, 0.012);
        let mut rec = Recording::default();
        let (mut x, mut v) = (0.0, 0.0);
        for k in 0..200_000 {
            let t = k as f64 * dt;
            if k % 100 == 0 {
                rec.force.push((t, force(t)));
                rec.x.push((t, x));
            }
            if k % 166 == 0 {
                rec.theta.push((t, std::f64::consts::PI));
            }
            // the command in force: the last one sent `delay` ago
            let sent = ((t - delay) / 0.01).floor() * 0.01;
            let f = if sent >= 0.0 { gain * force(sent) } else { 0.0 };
            v += (f - b * v) / mt * dt;
            x += v * dt;
        }
        rec
    }

    #[test]
    fn a_weighed_cart_gives_the_actuators_gain_and_an_unweighed_one_hides_it_in_the_mass() {
        let rec = driven(0.8, 1.12, 0.77);
        let fit = fit_cart(&[&rec], &given(Some(1.12)), &Windows::default(), Delay::Given(0.012)).unwrap();
        assert!((fit.gain - 0.8).abs() < 0.008, "{fit:?}");
        assert!((fit.friction - 0.77).abs() < 0.04, "{fit:?}");
        assert_eq!(fit.delay_s, 0.012, "the delay given is kept");
        // not weighed: the gain is taken as 1, and the mass takes it up
        let fit = fit_cart(&[&rec], &given(None), &Windows::default(), Delay::Given(0.012)).unwrap();
        assert_eq!((fit.gain, fit.gain_std), (1.0, 0.0));
        assert!((fit.total_mass - 1.12 / 0.8).abs() < 0.02, "{fit:?}");
        // forces of the wrong sign
        let mut flipped = rec.clone();
        flipped.force.iter_mut().for_each(|f| f.1 = -f.1);
        let e = fit_cart(&[&flipped], &given(Some(1.12)), &Windows::default(), Delay::Given(0.012)).unwrap_err().to_string();
        assert!(e.contains("actuator gain") && e.contains("signs"), "{e}");
    }

    #[test]
    fn an_encoders_lag_behind_the_cameras_cart_x_is_found() {
        // the cart's x at 60 fps, and its counts (0.49 mm, zeroed 3 cm from
        // the camera's origin) at 21 Hz, each sampled 15 ms after its stamp
        let x = |t: f64| 0.08 * (std::f64::consts::TAU * 0.5 * t).sin() + 0.03 * (std::f64::consts::TAU * 1.2 * t).sin();
        let camera: Vec<(f64, f64)> = (0..1200).map(|k| k as f64 / 60.0).map(|t| (t, x(t))).collect();
        let counts: Vec<(f64, f64)> = (0..400).map(|k| k as f64 / 21.0).map(|t| (t, ((x(t + 0.015) - 0.03) / 4.9e-4).round() * 4.9e-4)).collect();
        let (lag, std) = lag_s(&counts, &camera, 0.1).unwrap();
        assert!((lag - 0.015).abs() < 5e-4 && std > 0.0 && std < 5e-4, "{lag} ± {std}");
        assert!(lag_s(&counts[..50], &camera, 0.1).is_none(), "too few counts");
        // a lag beyond the search's ends is not taken for its end
        let late: Vec<(f64, f64)> = counts.iter().map(|&(t, c)| (t - 0.2, c)).collect();
        assert!(lag_s(&late, &camera, 0.1).is_none());
        // nor is one a cart standing still cannot tell
        let still: Vec<(f64, f64)> = camera.iter().map(|&(t, _)| (t, 1e-5 * (t * 7.0).sin())).collect();
        let counts: Vec<(f64, f64)> = (0..400).map(|k| (k as f64 / 21.0, 0.0)).collect();
        assert!(lag_s(&counts, &still, 0.1).is_none());
    }

    #[test]
    fn a_weighed_cart_gives_the_gain_and_the_delay_together() {
        // the same cart, the delay not given: searched with the gain, it
        // comes out as the 12 ms the commands took, and the gain as 0.8
        let rec = driven(0.8, 1.12, 0.77);
        let fit = fit_cart(&[&rec], &given(Some(1.12)), &Windows::default(), Delay::Search).unwrap();
        assert!(fit.delay_searched && fit.delay_std_s > 0.0 && fit.delay_std_s < 1e-3, "{fit:?}");
        assert!((fit.delay_s - 0.012).abs() < 2e-4 && (fit.gain - 0.8).abs() < 0.004, "{fit:?}");
        // the mass not given: the delay cannot be told, and is taken as 0
        let fit = fit_cart(&[&rec], &given(None), &Windows::default(), Delay::Search).unwrap();
        assert!(!fit.delay_searched && fit.delay_s == 0.0, "{fit:?}");
        // over a link whose counts were found late, that 0 would be wrong:
        // refused without the mass, searched with it as before
        let e = fit_cart(&[&rec], &given(None), &Windows::default(), Delay::Lagged(0.012)).unwrap_err().to_string();
        assert!(e.contains("lag 12.0 ms") && e.contains("--cart-mass") && e.contains("--force-delay-ms"), "{e}");
        let lagged = fit_cart(&[&rec], &given(Some(1.12)), &Windows::default(), Delay::Lagged(0.012)).unwrap();
        let searched = fit_cart(&[&rec], &given(Some(1.12)), &Windows::default(), Delay::Search).unwrap();
        assert_eq!((lagged.delay_s, lagged.gain), (searched.delay_s, searched.gain));
        assert!(lagged.delay_searched && (lagged.delay_s - 0.012).abs() < 2e-4, "{lagged:?}");
    }

    #[test]
    fn the_running_integral_is_exact_for_a_cubic_and_close_for_a_sine_at_32_hz() {
        // irregular stamps, as an NXT's counts over Bluetooth come
        let t: Vec<f64> = (0..200).map(|k| k as f64 / 32.0 + 0.004 * ((k * 7 % 5) as f64 - 2.0)).collect();
        let cubic: Vec<(f64, f64)> = t.iter().map(|&t| (t, 0.3 - 0.2 * t + 0.05 * t * t - 0.01 * t * t * t)).collect();
        let f = |t: f64| 0.3 * t - 0.1 * t * t + 0.05 * t.powi(3) / 3.0 - 0.0025 * t.powi(4);
        let got = running_integral(&cubic);
        assert!(got.iter().zip(&t).all(|(g, &ti)| (g - (f(ti) - f(t[0]))).abs() < 1e-9), "{:?}", &got[..4]);
        // a 1.2 Hz sine: the trapezoid would lose (ω·Δt)²/12 ≈ 0.5 %
        let w = std::f64::consts::TAU * 1.2;
        let sine: Vec<(f64, f64)> = t.iter().map(|&t| (t, (w * t).cos())).collect();
        let got = running_integral(&sine);
        let want = |ti: f64| ((w * ti).sin() - (w * t[0]).sin()) / w;
        let worst = |got: &[f64]| got.iter().zip(&t).map(|(g, &ti)| (g - want(ti)).abs()).fold(0.0, f64::max);
        let trapezoid: Vec<f64> = std::iter::once(0.0).chain(sine.windows(2).scan(0.0, |a, w| Some(*a + 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0)).inspect(|v| *a = *v))).collect();
        assert!(worst(&got) < 0.05 * worst(&trapezoid) && worst(&got) < 2e-4 / w, "{} against the trapezoid's {}", worst(&got), worst(&trapezoid));
        assert_eq!(running_integral(&sine[..2]), vec![0.0, 0.5 * (sine[0].1 + sine[1].1) * (t[1] - t[0])]);
    }

    /// `motor_cart` with dry friction: `(M+m)·ẍ = F − (back + b)·v −
    /// F_c·tanh(v / 5 mm/s)`, 30 s.
    fn motor_cart(coulomb: f64) -> Recording {
        let (mt, b, back) = (1.1215, 0.7672, 56.6);
        let volts = |t: f64| 12.0 * (std::f64::consts::TAU * 0.5 * t).sin() + 9.0 * (std::f64::consts::TAU * 1.2 * t).sin();
        let (dt, step) = (1e-4, 4.9e-4);
        let mut rec = Recording { back_emf_n_s_m: back, ..Recording::default() };
        let (mut x, mut v, mut f) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..300_000 {
            let t = k as f64 * dt;
            if k % 166 == 0 {
                f = volts(t);
                rec.force.push((t, f));
                rec.theta.push((t, std::f64::consts::PI));
            }
            if k % 312 == 0 {
                rec.x.push((t, (x / step).round() * step));
            }
            let dry = coulomb * (v / pendulum_control::plant::COULOMB_SMOOTH_M_S).tanh();
            v += (f - (back + b) * v - dry) / mt * dt;
            x += v * dt;
        }
        rec
    }

    #[test]
    fn a_motor_drives_back_emf_leaves_b_to_the_fit_from_counts_at_32_hz() {
        // the drive's back-EMF 74 times the cart's b, the commands at 60 Hz,
        // the counts 0.49 mm at 32 Hz
        let fit = fit_cart(&[&motor_cart(0.0)], &given(Some(1.1215)), &Windows::default(), Delay::Given(0.0)).unwrap();
        assert!((fit.friction / 0.7672 - 1.0).abs() < 0.01, "{fit:?}");
    }

    #[test]
    fn a_drive_trains_dry_friction_is_fitted_when_asked_and_hides_in_b_when_not() {
        // an NXT pair's no-load current is about 1.4 N of it at the cart
        // (the cart not weighed, so that the gain is not fitted: with it, the
        // gain, b and F_c trade three ways)
        let rec = motor_cart(1.4);
        let free = Given { coulomb: None, ..given(None) };
        let fit = fit_cart(&[&rec], &free, &Windows::default(), Delay::Given(0.0)).unwrap();
        assert!((fit.coulomb - 1.4).abs() < 0.05 && fit.coulomb_std > 0.0 && fit.coulomb_std < 0.05, "{fit:?}");
        // b is the loosest: the counts, 31 ms apart, place each reversal,
        // where the friction turns, only so well (13 % low here)
        assert!((fit.friction / 0.7672 - 1.0).abs() < 0.2 && (fit.total_mass / 1.1215 - 1.0).abs() < 0.03, "{fit:?}");
        // told there is none, b takes it up several times over
        let fit = fit_cart(&[&rec], &given(None), &Windows::default(), Delay::Given(0.0)).unwrap();
        assert!(fit.friction > 2.0 * 0.7672 && fit.coulomb == 0.0, "{fit:?}");
        // and on a cart without it, the fit finds none
        let fit = fit_cart(&[&motor_cart(0.0)], &free, &Windows::default(), Delay::Given(0.0)).unwrap();
        assert!(fit.coulomb.abs() < 3.0 * fit.coulomb_std + 0.02, "{fit:?}");
    }

    #[test]
    fn the_split_needs_a_consistent_rod() {
        let rod = RodFit { ml_over_j: 1.0 / 0.7, ml_over_j_std: 0.0, c_over_j: 0.0, c_over_j_std: 0.0, residual_rad_s: 0.0, swing_rms_rad: 0.2, samples: 1000 };
        let cart = CartFit { total_mass: 1.0, total_mass_std: 0.0, friction: 0.5, friction_std: 0.0, coulomb: 0.0, coulomb_std: 0.0, ml: 0.05, ml_std: 0.0, gain: 1.0, gain_std: 0.0, delay_s: 0.0, delay_std_s: 0.0, delay_searched: false, residual_n_s: 0.0, accel_rms: 1.0, samples: 1000 };
        // m = 0.1 kg: l = 0.5 m, J = 0.035, I = 0.035 − 0.025 = 0.01
        let id = split(&rod, &cart, 0.1).unwrap();
        assert!((id.com_length - 0.5).abs() < 1e-12 && (id.inertia - 0.01).abs() < 1e-9 && (id.cart_mass - 0.9).abs() < 1e-12, "{id:?}");
        // a rod so light its centre would lie beyond the equivalent length
        let e = split(&rod, &cart, 0.03).unwrap_err().to_string();
        assert!(e.contains("disagree"), "{e}");
    }
}
