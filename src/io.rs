//! File helpers of the binary: the params file, and atomic text outputs.

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_control::controller::PositionLoop;
use pendulum_control::pid::Gains;
use pendulum_control::plant::{MotorModel, Params};
use pendulum_control::tune::Tuning;
use pendulum_vision::rig::{GainsSpec, PlantSpec};
use serde::Deserialize;

/// A plant, the drive that pushes its cart, and the gains designed for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantModel {
    pub params: Params,
    pub motor: MotorModel,
    /// The `[gains]` given with the plant; None: the paper's.
    pub gains: Option<Tuning>,
}

impl PlantModel {
    /// The paper's plant, driven by two NXT motors.
    pub fn paper() -> Self {
        Self { params: Params::paper(), motor: MotorModel::nxt_pair(), gains: None }
    }

    /// The gains the controllers run with: the `[gains]` given, else the
    /// paper's.
    pub fn tuning(&self) -> Tuning {
        self.gains.unwrap_or_else(Tuning::paper)
    }

    /// The warning for a plant that is not the paper's run on the paper's
    /// gains, naming where to get its own.
    pub fn gains_warning(&self, source: &str) -> Option<String> {
        (self.gains.is_none() && self.params != Params::paper()).then(|| {
            format!("{source} has a [plant] but no [gains]: the controllers run the paper's gains on it (`pendulum calibrate plant` designs gains for a plant, `pendulum tune` for one written by hand)")
        })
    }
}

/// A `[gains]` table made into a tuning and checked.
pub fn tuning_from_spec(g: &GainsSpec, what: &str) -> Result<Tuning> {
    for (name, v) in [("kp", g.kp), ("kd", g.kd), ("ki", g.ki), ("kx", g.kx), ("kv", g.kv)] {
        let ok = if name == "ki" { v.is_finite() && v >= 0.0 } else { v.is_finite() && v > 0.0 };
        if !ok {
            bail!("{what} [gains]: {name} = {v} must be finite and {}", if name == "ki" { "≥ 0" } else { "> 0" });
        }
    }
    let position = PositionLoop { kx_rad_m: g.kx, kv_rad_s_m: g.kv, ..PositionLoop::default() };
    Ok(Tuning { pd: Gains { kp: g.kp, ki: 0.0, kd: g.kd }, pid: Gains { kp: g.kp, ki: g.ki, kd: g.kd }, position })
}

/// `v` to `digits` significant figures (0, NaN and ±∞ as they are).
pub fn significant(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let p = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * p).round() / p
}

/// The `[gains]` table of a tuning, with the poles it was placed at.
pub fn gains_spec(t: &Tuning, poles: &[f64]) -> GainsSpec {
    let r = |v: f64| significant(v, 5);
    GainsSpec { kp: r(t.pd.kp), kd: r(t.pd.kd), ki: r(t.pid.ki), kx: r(t.position.kx_rad_m), kv: r(t.position.kv_rad_s_m), poles: Some(poles.to_vec()) }
}

/// A `[plant]` table (or a `--params` file) made into the model and checked:
/// `what` names the source in the one-line error, with the field.
pub fn plant_from_spec(spec: &PlantSpec, what: &str) -> Result<PlantModel> {
    let mut params = Params::new(spec.M, spec.m, spec.b, spec.I, spec.l, spec.g);
    params.pivot_friction_n_m_s = spec.pivot_friction;
    params.cart_coulomb_n = spec.coulomb;
    params.cart_stiction_n = spec.stiction;
    params.track_half_length_m = spec.track_half_length;
    params.validate().with_context(|| what.to_string())?;
    let nxt = MotorModel::nxt_pair();
    let motor = MotorModel {
        torque_constant_n_m_a: spec.motor_kt.unwrap_or(nxt.torque_constant_n_m_a),
        back_emf_v_s_rad: spec.motor_ke.unwrap_or(nxt.back_emf_v_s_rad),
        resistance_ohm: spec.motor_r.unwrap_or(nxt.resistance_ohm),
        gear_ratio: spec.gear_ratio.unwrap_or(nxt.gear_ratio),
        wheel_radius_m: spec.wheel_radius.unwrap_or(nxt.wheel_radius_m),
        motors: spec.motors.unwrap_or(nxt.motors),
    };
    motor.validate().with_context(|| what.to_string())?;
    Ok(PlantModel { params, motor, gains: None })
}

/// The `[plant]` table that states a model, every drive key written out.
pub fn spec_of(model: &PlantModel) -> PlantSpec {
    let (p, d) = (&model.params, &model.motor);
    PlantSpec {
        M: p.cart_mass_kg,
        m: p.pend_mass_kg,
        l: p.com_length_m,
        I: p.inertia_kg_m2,
        b: p.cart_friction_n_s_m,
        g: p.gravity_m_s2,
        pivot_friction: p.pivot_friction_n_m_s,
        coulomb: p.cart_coulomb_n,
        stiction: p.cart_stiction_n,
        track_half_length: p.track_half_length_m,
        wheel_radius: Some(d.wheel_radius_m),
        motor_kt: Some(d.torque_constant_n_m_a),
        motor_ke: Some(d.back_emf_v_s_rad),
        motor_r: Some(d.resistance_ohm),
        gear_ratio: Some(d.gear_ratio),
        motors: Some(d.motors),
    }
}

/// Reads and validates a params file: the `[plant]` keys at the top level,
/// or a rig file with a `[plant]` table.
pub fn read_params(path: &Path) -> Result<PlantModel> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read params file {}", path.display()))?;
    let syntax = |e: toml::de::Error| anyhow::anyhow!("{}: {}", path.display(), one_line(&e.to_string()));
    let mut table: toml::Table = toml::from_str(&text).map_err(syntax)?;
    let gains = match table.remove("gains") {
        Some(g) => Some(GainsSpec::deserialize(g).map_err(|e| anyhow::anyhow!("{} [gains]: {}", path.display(), one_line(&e.to_string())))?),
        None => None,
    };
    let (spec, what) = match table.get("plant") {
        Some(plant) => (PlantSpec::deserialize(plant.clone()).map_err(|e| anyhow::anyhow!("{} [plant]: {}", path.display(), one_line(&e.to_string())))?, format!("{} [plant]", path.display())),
        None => (PlantSpec::deserialize(toml::Value::Table(table)).map_err(|e| anyhow::anyhow!("{}: {}", path.display(), one_line(&e.to_string())))?, format!("params file {}", path.display())),
    };
    let mut model = plant_from_spec(&spec, &what)?;
    model.gains = gains.map(|g| tuning_from_spec(&g, &path.display().to_string())).transpose()?;
    Ok(model)
}

/// The plant a rig states, or the paper's with the warning to print once
/// the run starts.
pub fn rig_plant(rig: &pendulum_vision::rig::Rig, rig_path: &Path) -> Result<(PlantModel, Option<String>)> {
    match &rig.plant {
        Some(spec) => {
            let mut model = plant_from_spec(spec, &format!("{} [plant]", rig_path.display()))?;
            model.gains = rig.gains.as_ref().map(|g| tuning_from_spec(g, &rig_path.display().to_string())).transpose()?;
            Ok((model, None))
        }
        None => Ok((
            PlantModel { gains: rig.gains.as_ref().map(|g| tuning_from_spec(g, &rig_path.display().to_string())).transpose()?, ..PlantModel::paper() },
            Some(format!("{} has no [plant] table: using the paper's plant and two NXT motors (give yours in the rig's [plant] table, or --params)", rig_path.display())),
        )),
    }
}

/// Collapses a multi-line parser message into one line.
pub fn one_line(s: &str) -> String {
    s.lines().map(str::trim).filter(|l| !l.is_empty() && !l.chars().all(|c| c == '|' || c == '^' || c == ' ')).collect::<Vec<_>>().join(" ")
}

/// Writes a file atomically (temporary + rename), with the path in any error.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<()> {
    pendulum_outputs::write_atomic(path, bytes).map_err(|e| write_error(path, e))
}

/// A command's outputs, committed all or nothing (see
/// [`pendulum_outputs::OutputSet`]), with the path in every error.
#[derive(Default)]
pub struct Outputs(pendulum_outputs::OutputSet);

impl Outputs {
    /// A temporary beside `dest` (same extension) to write `dest` into.
    pub fn stage(&mut self, dest: &Path) -> Result<std::path::PathBuf> {
        self.0.stage(dest).map_err(|e| write_error(dest, e))
    }

    /// Stages a whole buffer for `dest`.
    pub fn bytes(&mut self, dest: &Path, bytes: &[u8]) -> Result<()> {
        self.0.stage_bytes(dest, bytes).map_err(|e| write_error(dest, e))
    }

    /// Renames every staged output into place.
    pub fn commit(self) -> Result<()> {
        self.0.commit().map_err(|pendulum_outputs::OutputError { path, error }| anyhow::anyhow!("cannot write {}: {error}", path.display()))
    }
}

/// "cannot write PATH: why", naming the path once (an output error
/// already carries it).
pub fn write_error(path: &Path, e: pendulum_outputs::OutputError) -> anyhow::Error {
    anyhow::anyhow!("cannot write {}: {}", path.display(), e.error)
}

/// Two paths that name the same file: the same path once resolved, or the
/// same device and inode (a symlink or a hard link).
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => match (std::path::absolute(a), std::path::absolute(b)) {
            (Ok(x), Ok(y)) => x == y,
            _ => a == b,
        },
    }
}

/// Refuses, before any work, an output that would overwrite one of the
/// inputs (through any path, symlink or hard link), or another output.
/// `inputs` and `outputs` pair a flag's name with its path.
pub fn refuse_overwrite(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    for (i, (oflag, out)) in outputs.iter().enumerate() {
        if let Some((iflag, _)) = inputs.iter().find(|(_, input)| same_file(out, input)) {
            bail!("{oflag} {} is the {iflag} input: refusing to overwrite it", out.display());
        }
        if let Some((other, _)) = outputs[..i].iter().find(|(_, o)| same_file(out, o)) {
            bail!("{oflag} {} is also the {other} output", out.display());
        }
    }
    Ok(())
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
    if path.is_dir() {
        bail!("cannot write {}: it is a folder", path.display());
    }
    // a folder we cannot write to fails now, not after the work
    tempfile::Builder::new().prefix(".pendulum-check-").tempfile_in(dir).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

/// Formats a float for CSV: the shortest text that reads back as the same
/// value, `nan` for NaN. Rust's `{}` never uses an exponent, so 1e-16 would
/// come out as 0.0000000000000001; very small and very large magnitudes get
/// scientific notation instead (`1.054711873393899e-16`), which every CSV
/// reader parses.
pub fn csv_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v != 0.0 && v.is_finite() && !(1e-5..1e16).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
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

#[cfg(test)]
mod tests {
    use super::csv_f64;

    #[test]
    fn csv_numbers_are_short_and_read_back_exactly() {
        // the value `fuzzy eval` used to write as 0.0000000000000001054711873393899
        let tiny = 1.054711873393899e-16;
        assert_eq!(csv_f64(tiny), "1.054711873393899e-16");
        assert_eq!(csv_f64(-2.5e20), "-2.5e20");
        assert_eq!(csv_f64(0.1), "0.1");
        assert_eq!(csv_f64(-0.000125), "-0.000125");
        assert_eq!(csv_f64(12345.678), "12345.678");
        assert_eq!(csv_f64(0.0), "0");
        assert_eq!(csv_f64(f64::NAN), "nan");
        for v in [tiny, 1.0 / 3.0, 6.02214076e23, -1e-300, 9.999999e-6, 1e-5, 123456789.125] {
            assert_eq!(csv_f64(v).parse::<f64>().unwrap().to_bits(), v.to_bits(), "{v}");
        }
    }
}

/// Reads an image as grey through OpenCV, with what its decoder printed kept
/// off the terminal: libpng writes its own `libpng error: …` line to stderr
/// before OpenCV returns an empty image, so the decoder's words go into our
/// one-line error instead (and back to stderr when the image reads).
pub fn read_gray_image(path: &Path) -> Result<opencv::core::Mat> {
    use opencv::prelude::*;
    let (m, said) = with_stderr_captured(|| opencv::imgcodecs::imread(path, opencv::imgcodecs::IMREAD_GRAYSCALE));
    let m = m?;
    if m.empty() {
        let said = one_line(said.trim());
        if said.is_empty() {
            anyhow::bail!("{}: not an image OpenCV can read", path.display());
        }
        anyhow::bail!("{}: not an image OpenCV can read ({said})", path.display());
    }
    if !said.is_empty() {
        eprint!("{said}");
    }
    Ok(m)
}

/// Runs `f` with file descriptor 2 sent into an unnamed temporary file;
/// returns its result and what was written there. fd 2 comes back when `f`
/// returns or unwinds; a file, unlike a pipe, never fills and blocks a writer.
fn with_stderr_captured<T>(f: impl FnOnce() -> T) -> (T, String) {
    use std::io::{Read, Seek};
    use std::os::fd::AsRawFd;
    /// Puts the saved stderr back on fd 2.
    struct Restore(i32);
    impl Drop for Restore {
        fn drop(&mut self) {
            unsafe {
                libc::dup2(self.0, 2);
                libc::close(self.0);
            }
        }
    }
    let Ok(mut file) = tempfile::tempfile() else { return (f(), String::new()) };
    let saved = unsafe { libc::dup(2) };
    if saved < 0 || unsafe { libc::dup2(file.as_raw_fd(), 2) } < 0 {
        if saved >= 0 {
            unsafe { libc::close(saved) };
        }
        return (f(), String::new());
    }
    let restore = Restore(saved);
    let out = f();
    drop(restore);
    let mut said = String::new();
    if file.rewind().is_ok() {
        let _ = file.read_to_string(&mut said);
    }
    (out, said)
}

/// The out-of-range value an error carries, whichever crate's
/// `validate()` found it.
fn out_of_range(e: &anyhow::Error) -> Option<&pendulum_limits::OutOfRange> {
    use pendulum_limits::OutOfRange;
    e.chain().find_map(|c| {
        c.downcast_ref::<OutOfRange>()
            .or_else(|| match c.downcast_ref::<pendulum_control::ControlError>() {
                Some(pendulum_control::ControlError::OutOfRange(o)) => Some(o),
                _ => None,
            })
            .or_else(|| match c.downcast_ref::<pendulum_vision::VisionError>() {
                Some(pendulum_vision::VisionError::OutOfRange(o)) => Some(o),
                _ => None,
            })
            .or_else(|| match c.downcast_ref::<pendulum_datasets::DatasetError>() {
                Some(pendulum_datasets::DatasetError::OutOfRange(o)) => Some(o),
                _ => None,
            })
    })
}

/// A config's error told with the flag the user typed: an out-of-range
/// field that `flags` maps (field, flag, the flag's value per the field's)
/// is told as the flag ([`pendulum_limits::OutOfRange::as_flag`]); any
/// other error is left as it was.
pub fn as_flag_error(e: impl Into<anyhow::Error>, flags: &[(&str, &str, f64)]) -> anyhow::Error {
    let e = e.into();
    match out_of_range(&e).and_then(|o| o.as_flag(flags)) {
        Some(line) => anyhow::anyhow!(line),
        None => e,
    }
}
