//! File helpers of the binary: the params file, and atomic text outputs.

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_control::plant::Params;
use serde::Deserialize;

/// The `--params FILE.toml` format: the keys of `model --json`'s `params`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
struct ParamsFile {
    M: f64,
    m: f64,
    b: f64,
    I: f64,
    l: f64,
    g: f64,
    #[serde(default)]
    pivot_friction: f64,
    #[serde(default)]
    track_half_length: Option<f64>,
}

/// Reads and validates a params file.
pub fn read_params(path: &Path) -> Result<Params> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read params file {}", path.display()))?;
    let f: ParamsFile = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {}", path.display(), one_line(&e.to_string())))?;
    let mut p = Params::new(f.M, f.m, f.b, f.I, f.l, f.g);
    p.pivot_friction_n_m_s = f.pivot_friction;
    p.track_half_length_m = f.track_half_length;
    p.validate().with_context(|| format!("params file {}", path.display()))?;
    Ok(p)
}

/// Collapses a multi-line parser message into one line.
pub fn one_line(s: &str) -> String {
    s.lines().map(str::trim).filter(|l| !l.is_empty() && !l.chars().all(|c| c == '|' || c == '^' || c == ' ')).collect::<Vec<_>>().join(" ")
}

/// Writes a file atomically (temporary + rename), with the path in any error.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<()> {
    pendulum_datasets::output::write_atomic(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// Fails unless the output's folder exists (checked before any work or motion).
pub fn check_output_dir(path: &Path) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        bail!("cannot write {}: folder {} does not exist", path.display(), dir.display());
    }
    Ok(())
}

/// Formats a float for CSV: full precision, `nan` for NaN.
pub fn csv_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else {
        format!("{v}")
    }
}

/// A JSON number, or null for NaN/∞.
pub fn json_f64(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

/// Fails when a path's extension is not one of `allowed`.
pub fn require_extension(path: &Path, allowed: &[&str], what: &str) -> Result<()> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if !allowed.contains(&ext.as_str()) {
        bail!("{what} {} must end in .{}", path.display(), allowed.join(" or ."));
    }
    Ok(())
}

/// Reads an engine file; the format comes from the extension (.fll or .fis).
pub fn read_engine(path: &Path) -> Result<pendulum_control::fuzzy::Engine> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext != "fll" && ext != "fis" {
        bail!("engine {} must end in .fll or .fis", path.display());
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read engine {}", path.display()))?;
    pendulum_control::fuzzy::engine_from_text(&text, &ext).with_context(|| format!("{}", path.display()))
}
