//! Linearisation at the upright, state-space and transfer-function forms, and
//! polynomial roots (through nalgebra's eigenvalue solver).
//!
//! The state is `[x, v, θ, ω]` and the input is the cart force F. The output of
//! interest is θ, so the transfer function is Θ(s)/F(s). The cart position x
//! adds an integrator that Θ(s)/F(s) cannot see: it appears in A as a pole at
//! 0 that the numerator's zero cancels, so the minimal Θ(s)/F(s) is third
//! order, as the paper and CTMS state it.

use nalgebra::{Complex, DMatrix, Matrix2, Matrix4, RowVector4, Vector2, Vector4};

use crate::error::{ControlError, Result};
use crate::plant::Params;

/// A continuous-time single-input, single-output state-space model.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// State matrix over `[x, v, θ, ω]`.
    pub a: Matrix4<f64>,
    /// Input matrix (force, N).
    pub b: Vector4<f64>,
    /// Output matrix (θ).
    pub c: RowVector4<f64>,
    /// Feed-through.
    pub d: f64,
}

/// A transfer function as a ratio of polynomials in s, highest power first.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    /// Numerator coefficients, highest power first.
    pub num: Vec<f64>,
    /// Denominator coefficients, highest power first (monic).
    pub den: Vec<f64>,
}

/// Poles, zeros and gain of a minimal transfer function.
#[derive(Debug, Clone, PartialEq)]
pub struct PoleZero {
    /// Roots of the denominator.
    pub poles: Vec<Complex<f64>>,
    /// Roots of the numerator.
    pub zeros: Vec<Complex<f64>>,
    /// The high-frequency gain: numerator leading coefficient over the monic denominator's.
    pub gain: f64,
}

/// Relative size under which a leading polynomial coefficient counts as zero
/// (floating-point residue of the adjugate, ~1e-15 of the others).
const TRIM_REL_TOL: f64 = 1e-10;
/// How close a pole and a zero must be to cancel, relative to 1 + |root|.
/// Exact cancellations (the x integrator) land at ~1e-12; 1e-7 leaves a wide
/// margin without merging distinct physical roots.
const CANCEL_REL_TOL: f64 = 1e-7;

/// Linearises the plant at the upright equilibrium (θ = ω = 0, any x, v = 0).
pub fn linearise(p: &Params) -> Result<StateSpace> {
    p.validate()?;
    let ml = p.ml();
    let mass = Matrix2::new(p.total_mass(), ml, ml, p.pivot_inertia());
    let inv = mass
        .try_inverse()
        .ok_or_else(|| ControlError::Numerical("singular mass matrix".into()))?;
    let d_v = inv * Vector2::new(-p.cart_friction_n_s_m, 0.0);
    let d_theta = inv * Vector2::new(0.0, ml * p.gravity_m_s2);
    let d_omega = inv * Vector2::new(0.0, -p.pivot_friction_n_m_s);
    let d_force = inv * Vector2::new(1.0, 0.0);
    #[rustfmt::skip]
    let a = Matrix4::new(
        0.0, 1.0,    0.0,        0.0,
        0.0, d_v[0], d_theta[0], d_omega[0],
        0.0, 0.0,    0.0,        1.0,
        0.0, d_v[1], d_theta[1], d_omega[1],
    );
    let b = Vector4::new(0.0, d_force[0], 0.0, d_force[1]);
    Ok(StateSpace { a, b, c: RowVector4::new(0.0, 0.0, 1.0, 0.0), d: 0.0 })
}

impl StateSpace {
    /// The transfer function C (sI − A)⁻¹ B + D by the Faddeev–LeVerrier
    /// recursion (exact for this small order), before any cancellation.
    pub fn transfer_function(&self) -> TransferFunction {
        let n = 4;
        let eye = Matrix4::<f64>::identity();
        // den = s^n + c[n-1] s^(n-1) + ... + c[0]; adj(sI-A) = sum_k M_k s^(n-k)
        let mut den = vec![1.0];
        let mut m_prev = Matrix4::<f64>::zeros();
        let mut c_prev = 1.0;
        let mut num_terms = Vec::with_capacity(n);
        for k in 1..=n {
            let m_k = self.a * m_prev + eye * c_prev;
            let c_k = -(self.a * m_k).trace() / k as f64;
            num_terms.push((self.c * m_k * self.b)[0]);
            den.push(c_k);
            m_prev = m_k;
            c_prev = c_k;
        }
        // numerator has degree n-1; prepend a zero s^n term for D·den
        let mut num = vec![0.0];
        num.extend(num_terms);
        for (ni, di) in num.iter_mut().zip(&den) {
            *ni += self.d * di;
        }
        TransferFunction { num, den }
    }
}

/// Drops leading coefficients that are negligible against the largest.
fn trim(poly: &[f64]) -> Vec<f64> {
    let scale = poly.iter().fold(0.0_f64, |m, c| m.max(c.abs()));
    let first = poly.iter().position(|c| c.abs() > TRIM_REL_TOL * scale).unwrap_or(poly.len());
    poly[first..].to_vec()
}

/// Roots of a polynomial (highest power first) as eigenvalues of its companion matrix.
pub fn roots(poly: &[f64]) -> Vec<Complex<f64>> {
    let p = trim(poly);
    if p.len() < 2 {
        return Vec::new();
    }
    let n = p.len() - 1;
    let mut comp = DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        comp[(0, j)] = -p[j + 1] / p[0];
    }
    for i in 1..n {
        comp[(i, i - 1)] = 1.0;
    }
    let mut r: Vec<Complex<f64>> = comp.complex_eigenvalues().iter().copied().collect();
    r.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    r
}

/// Expands a monic polynomial from its roots (highest power first, real parts).
pub fn poly_from_roots(rs: &[Complex<f64>]) -> Vec<f64> {
    let mut c = vec![Complex::new(1.0, 0.0)];
    for r in rs {
        let mut next = vec![Complex::new(0.0, 0.0); c.len() + 1];
        for (i, ci) in c.iter().enumerate() {
            next[i] += ci;
            next[i + 1] -= ci * r;
        }
        c = next;
    }
    c.into_iter().map(|z| z.re).collect()
}

impl TransferFunction {
    /// Poles, zeros and gain after cancelling common pole–zero pairs.
    pub fn pole_zero(&self) -> PoleZero {
        let num = trim(&self.num);
        let den = trim(&self.den);
        let mut zeros = roots(&num);
        let mut poles = roots(&den);
        let gain = num.first().copied().unwrap_or(0.0) / den.first().copied().unwrap_or(1.0);
        let mut i = 0;
        while i < zeros.len() {
            let z = zeros[i];
            if let Some(j) = poles.iter().position(|p| (p - z).norm() < CANCEL_REL_TOL * (1.0 + z.norm())) {
                poles.remove(j);
                zeros.remove(i);
            } else {
                i += 1;
            }
        }
        for r in poles.iter_mut().chain(zeros.iter_mut()) {
            if r.im.abs() < CANCEL_REL_TOL * (1.0 + r.re.abs()) {
                r.im = 0.0;
            }
            if r.re.abs() < 1e-12 {
                r.re = 0.0;
            }
        }
        PoleZero { poles, zeros, gain }
    }

    /// The minimal transfer function (common factors removed).
    pub fn minimal(&self) -> TransferFunction {
        let pz = self.pole_zero();
        let num = poly_from_roots(&pz.zeros).into_iter().map(|c| c * pz.gain).collect();
        TransferFunction { num, den: poly_from_roots(&pz.poles) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn real_poles(p: &Params) -> Vec<f64> {
        let pz = linearise(p).unwrap().transfer_function().pole_zero();
        assert!(pz.poles.iter().all(|z| z.im == 0.0));
        pz.poles.iter().map(|z| z.re).collect()
    }

    #[test]
    fn ctms_poles() {
        let poles = real_poles(&Params::ctms());
        let want = [5.5651, -0.1428, -5.6041];
        assert_eq!(poles.len(), 3);
        for (got, want) in poles.iter().zip(want) {
            assert!((got - want).abs() < 5e-5, "{poles:?}");
        }
    }

    #[test]
    fn paper_poles_and_zero_to_four_decimals() {
        let p = Params::paper();
        let poles = real_poles(&p);
        let want = [3.8286, -0.8989, -3.8844];
        for (got, want) in poles.iter().zip(want) {
            assert!((got - want).abs() < 5e-5, "{poles:?}");
        }
        let pz = linearise(&p).unwrap().transfer_function().pole_zero();
        assert_eq!(pz.zeros.len(), 1);
        assert!(pz.zeros[0].norm() < 1e-9);
        // our θ convention flips the sign of the paper's gain: push right, top falls left
        assert!(pz.gain < 0.0);
    }

    #[test]
    fn minimal_tf_matches_closed_form() {
        let p = Params::ctms();
        let tf = linearise(&p).unwrap().transfer_function().minimal();
        let q = p.total_mass() * p.pivot_inertia() - p.ml().powi(2);
        assert_eq!(tf.den.len(), 4);
        assert!((tf.den[1] - p.cart_friction_n_s_m * p.pivot_inertia() / q).abs() < 1e-9);
        assert!((tf.den[2] + p.total_mass() * p.ml() * p.gravity_m_s2 / q).abs() < 1e-9);
        assert!((tf.num[0] + p.ml() / q).abs() < 1e-9);
    }

    #[test]
    fn roots_of_known_polynomial() {
        let r = roots(&[1.0, -6.0, 11.0, -6.0]);
        let re: Vec<f64> = r.iter().map(|z| z.re).collect();
        for (g, w) in re.iter().zip([3.0, 2.0, 1.0]) {
            assert!((g - w).abs() < 1e-9);
        }
        let c = roots(&[1.0, 0.0, 1.0]);
        assert!((c[0].im.abs() - 1.0).abs() < 1e-12);
    }
}
