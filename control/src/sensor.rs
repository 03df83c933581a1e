//! Sensor models that turn the true state into a [`Measurement`].

use crate::controller::Measurement;
use crate::error::{ControlError, Result};
use crate::plant::State;

/// Produces the controller's view of the plant at a control tick.
pub trait Sensor {
    /// Short name (`ideal`, `angle-sensor`, `vision`).
    fn name(&self) -> &str;
    /// The measurement available at `t_s` when the true state is `state`.
    fn measure(&mut self, t_s: f64, state: &State) -> Measurement;
    /// Sees the true state at every physics step (a camera integrates its
    /// exposure from these). The default ignores it.
    fn observe(&mut self, _t_s: f64, _state: &State) {}
}

/// Perfect, instantaneous θ, ω, x and v.
#[derive(Debug, Clone, Copy, Default)]
pub struct IdealSensor;

impl Sensor for IdealSensor {
    fn name(&self) -> &str {
        "ideal"
    }
    fn measure(&mut self, t_s: f64, s: &State) -> Measurement {
        Measurement { t_s, theta_rad: s.theta_rad, omega_rad_s: Some(s.omega_rad_s), x_m: Some(s.x_m), v_m_s: Some(s.v_m_s) }
    }
}

/// Configuration of the HiTechnic NXT angle sensor model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleSensorConfig {
    /// Quantisation step, degrees. The HiTechnic sensor reports whole
    /// degrees; a finer step models a better encoder. Default 1°.
    pub resolution_deg: f64,
    /// Constant offset added to the true angle, degrees (a mounting error).
    /// Default 0. It biases the balance point, which the position loop then
    /// has to fight.
    pub offset_deg: f64,
    /// Rate at which the sensor is polled, Hz; between samples the last value
    /// is held. Default 100 Hz (an NXT I²C poll per 10 ms control tick).
    pub sample_rate_hz: f64,
    /// Cart encoder resolution, m per count (NXT motor: 1° of a 28 mm wheel,
    /// 0.49 mm). Default [`NXT_ENCODER_M_PER_COUNT`].
    pub encoder_m_per_count: f64,
}

/// One degree of wheel rotation on a 28 mm-radius wheel, m.
pub const NXT_ENCODER_M_PER_COUNT: f64 = 2.0 * std::f64::consts::PI * 0.028 / 360.0;

impl Default for AngleSensorConfig {
    fn default() -> Self {
        Self { resolution_deg: 1.0, offset_deg: 0.0, sample_rate_hz: 100.0, encoder_m_per_count: NXT_ENCODER_M_PER_COUNT }
    }
}

impl AngleSensorConfig {
    /// Checks that the resolution, rate and encoder step are positive.
    pub fn validate(&self) -> Result<()> {
        if !(self.resolution_deg > 0.0 && self.sample_rate_hz > 0.0 && self.encoder_m_per_count > 0.0 && self.offset_deg.is_finite()) {
            return Err(ControlError::BadConfig { what: "angle sensor", reason: format!("{self:?}") });
        }
        Ok(())
    }
}

/// Quantises a value to the nearest multiple of `step`.
pub fn quantise(value: f64, step: f64) -> f64 {
    (value / step).round() * step
}

/// The HiTechnic angle sensor plus a quantised cart encoder. It reports no
/// angular velocity: the controller differentiates θ itself.
#[derive(Debug, Clone)]
pub struct AngleSensor {
    cfg: AngleSensorConfig,
    next_sample_s: f64,
    held_theta_rad: f64,
    prev_x: Option<(f64, f64)>,
}

impl AngleSensor {
    /// A sensor whose first sample is taken at the first call.
    pub fn new(cfg: AngleSensorConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self { cfg, next_sample_s: f64::NEG_INFINITY, held_theta_rad: 0.0, prev_x: None })
    }

    /// The angle the sensor reports for a true angle, rad.
    pub fn reading_rad(&self, theta_rad: f64) -> f64 {
        quantise(theta_rad.to_degrees() + self.cfg.offset_deg, self.cfg.resolution_deg).to_radians()
    }
}

impl Sensor for AngleSensor {
    fn name(&self) -> &str {
        "angle-sensor"
    }
    fn measure(&mut self, t_s: f64, s: &State) -> Measurement {
        // Tolerance against float drift of the tick clock: 1 µs.
        if t_s + 1e-6 >= self.next_sample_s {
            self.held_theta_rad = self.reading_rad(s.theta_rad);
            let period = 1.0 / self.cfg.sample_rate_hz;
            self.next_sample_s = if self.next_sample_s.is_finite() { self.next_sample_s + period } else { t_s + period };
        }
        let x = quantise(s.x_m, self.cfg.encoder_m_per_count);
        let v = match self.prev_x {
            Some((t0, x0)) if t_s > t0 => (x - x0) / (t_s - t0),
            _ => 0.0,
        };
        self.prev_x = Some((t_s, x));
        Measurement { t_s, theta_rad: self.held_theta_rad, omega_rad_s: None, x_m: Some(x), v_m_s: Some(v) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantises_to_whole_degrees_with_offset() {
        let s = AngleSensor::new(AngleSensorConfig { offset_deg: 0.3, ..Default::default() }).unwrap();
        assert_eq!(s.reading_rad(1.4f64.to_radians()).to_degrees().round(), 2.0);
        assert!((s.reading_rad(0.1f64.to_radians())).abs() < 1e-12);
    }

    #[test]
    fn holds_between_samples() {
        let mut s = AngleSensor::new(AngleSensorConfig { sample_rate_hz: 10.0, ..Default::default() }).unwrap();
        let a = s.measure(0.0, &State::at_angle(0.1));
        let b = s.measure(0.05, &State::at_angle(0.2));
        let c = s.measure(0.1, &State::at_angle(0.2));
        assert_eq!(a.theta_rad, b.theta_rad);
        assert!(c.theta_rad > b.theta_rad);
    }
}
