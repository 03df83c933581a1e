//! `pendulum model`: the linearised model's poles and zeros.

use anyhow::Result;
use pendulum_control::linear::linearise;

use crate::cli::ModelArgs;
use crate::report::{ComplexRow, ModelReport, ParamsRow};

pub fn run(a: &ModelArgs) -> Result<()> {
    let (name, p) = super::plant_params(&a.plant)?;
    let ss = linearise(&p)?;
    let tf = ss.transfer_function();
    let pz = tf.pole_zero();
    let minimal = tf.minimal();
    if a.json {
        let out = ModelReport {
            den: minimal.den,
            gain: pz.gain,
            num: minimal.num,
            params: ParamsRow { I: p.inertia_kg_m2, M: p.cart_mass_kg, b: p.cart_friction_n_s_m, g: p.gravity_m_s2, l: p.com_length_m, m: p.pend_mass_kg },
            poles: pz.poles.iter().map(ComplexRow::from).collect(),
            preset: name.to_string(),
            zeros: pz.zeros.iter().map(ComplexRow::from).collect(),
        };
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!("preset {name}");
    println!(
        "params  M = {} kg, m = {} kg, b = {} N·s/m, I = {} kg·m², l = {} m, g = {} m/s²",
        p.cart_mass_kg, p.pend_mass_kg, p.cart_friction_n_s_m, p.inertia_kg_m2, p.com_length_m, p.gravity_m_s2
    );
    if p.cart_coulomb_n > 0.0 {
        println!("dry friction {} N: left out of the linear model (every loop compensates it in its commands)", p.cart_coulomb_n);
    }
    if p.cart_stiction_n > p.cart_coulomb_n {
        println!("static friction {} N: left out of the linear model (every loop compensates it in its commands)", p.cart_stiction_n);
    }
    print_poles_zeros(&p)?;
    println!("state [x, v, θ, ω]; A, and B (the force's column):");
    for i in 0..4 {
        let row: Vec<String> = (0..4).map(|j| fixed5(ss.a[(i, j)])).collect();
        println!("  [{}]   [{}]", row.join(" "), fixed5(ss.b[i]));
    }
    Ok(())
}

/// Θ(s)/F(s), its poles and its zeros, as `model` prints them.
pub fn print_poles_zeros(p: &pendulum_control::plant::Params) -> Result<()> {
    let tf = linearise(p)?.transfer_function();
    let (pz, minimal) = (tf.pole_zero(), tf.minimal());
    println!("Θ(s)/F(s) = {} / {}", poly(&minimal.num), poly(&minimal.den));
    let fmt = |z: &nalgebra::Complex<f64>| if z.im == 0.0 { format!("{:.4}", z.re) } else { format!("{:.4}{:+.4}i", z.re, z.im) };
    println!("poles   {}", pz.poles.iter().map(fmt).collect::<Vec<_>>().join(", "));
    println!("zeros   {}", pz.zeros.iter().map(fmt).collect::<Vec<_>>().join(", "));
    Ok(())
}

/// `{:10.5}`, without the sign of a value that rounds to zero (no `-0.00000`).
fn fixed5(v: f64) -> String {
    let v = if (v * 1e5).round() == 0.0 { 0.0 } else { v };
    format!("{v:10.5}")
}

fn poly(c: &[f64]) -> String {
    let n = c.len().saturating_sub(1);
    let terms: Vec<String> = c
        .iter()
        .enumerate()
        .filter(|(_, v)| **v != 0.0)
        .map(|(i, v)| match n - i {
            0 => format!("{v:.4}"),
            1 => format!("{v:.4} s"),
            k => format!("{v:.4} s^{k}"),
        })
        .collect();
    if terms.is_empty() {
        "0".into()
    } else {
        format!("({})", terms.join(" + ").replace("+ -", "- "))
    }
}
