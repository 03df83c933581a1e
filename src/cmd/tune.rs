//! `pendulum tune`: the controllers' gains for a plant, by the pole
//! placement that tuned the paper preset, written to its `[gains]` table.

use anyhow::{bail, Context, Result};
use pendulum_control::plant::Params;
use pendulum_control::tune::{Tuning, DESIGN_POLES};

use crate::cli::TuneArgs;

pub fn run(a: &TuneArgs) -> Result<()> {
    crate::io::refuse_overwrite(&[("FILE", &a.file)], &[("-o", &a.output)])?;
    crate::io::check_output_dir(&a.output)?;
    let model = crate::io::read_params(&a.file)?;
    let poles = design_poles(&a.poles)?;
    let text = std::fs::read_to_string(&a.file).with_context(|| format!("cannot read {}", a.file.display()))?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {}", a.file.display(), crate::io::one_line(&e.to_string())))?;
    let (tuning, spec) = design(&model.params, &poles)?;
    table.insert("gains".into(), toml::Value::try_from(&spec)?);
    crate::io::write_output(&a.output, toml::to_string(&table)?.as_bytes())?;
    print_design(&model.params, &tuning, &poles)?;
    println!("wrote {} with its [gains]", a.output.display());
    Ok(())
}

/// `--poles`: four real, negative, distinct closed-loop poles.
pub fn design_poles(given: &[f64]) -> Result<[f64; 4]> {
    if given.is_empty() {
        return Ok(DESIGN_POLES);
    }
    let Ok(p) = <[f64; 4]>::try_from(given) else { bail!("--poles takes 4 poles, got {}", given.len()) };
    for (i, a) in p.iter().enumerate() {
        if !(a.is_finite() && *a < 0.0) {
            bail!("--poles: {a} is not a finite negative pole (s⁻¹)");
        }
        if p[..i].iter().any(|b| (a - b).abs() < 1e-3 * (1.0 + a.abs())) {
            bail!("--poles: {a} is given twice (the poles must be distinct)");
        }
    }
    Ok(p)
}

/// The gains for `params` and their `[gains]` table.
pub fn design(params: &Params, poles: &[f64; 4]) -> Result<(Tuning, pendulum_vision::rig::GainsSpec)> {
    let tuning = Tuning::design(params, poles).context("cannot design gains for this plant")?;
    Ok((tuning, crate::io::gains_spec(&tuning, poles)))
}

/// The gains, and the closed-loop poles the linearised plant gets from them.
pub fn print_design(params: &Params, t: &Tuning, poles: &[f64; 4]) -> Result<()> {
    let got = t.closed_loop_poles(params)?;
    let fmt = |z: &nalgebra::Complex<f64>| if z.im.abs() < 1e-9 { format!("{:.3}", z.re) } else { format!("{:.3}{:+.3}i", z.re, z.im) };
    println!(
        "gains   pd Kp = {:.2} N/rad, Kd = {:.3} N·s/rad; pid Ki = {:.2} N/(rad·s); position loop kx = {:.4} rad/m, kv = {:.4} rad·s/m; fuzzy rescaled ×{:.3} (force, kp), ×{:.3} (kd)",
        t.pd.kp, t.pd.kd, t.pid.ki, t.position.kx_rad_m, t.position.kv_rad_s_m, t.fuzzy_scale().kp, t.fuzzy_scale().kd
    );
    println!(
        "closed loop (pd with the position loop, linearised): poles {} (placed at {})",
        got.iter().map(fmt).collect::<Vec<_>>().join(", "),
        poles.iter().map(|p| format!("{p}")).collect::<Vec<_>>().join(", ")
    );
    Ok(())
}
