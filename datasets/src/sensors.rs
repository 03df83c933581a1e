//! Sensor models recorded beside the frames, each at its own rate.

use pendulum_control::observer::{Reading, SensorReading};
use pendulum_control::sensor::{angle_sensor_rad, quantise};

use crate::rng::Rng;
use crate::trajectory::Trajectory;

/// The HiTechnic NXT angle sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct AngleSensorModel {
    /// Reporting step, degrees (the HiTechnic sensor reports whole degrees). Default 1.
    pub resolution_deg: f64,
    /// Mounting offset added to the reading, degrees. Default 0.
    pub offset_deg: f64,
    /// Sample rate, Hz. Default 100.
    pub rate_hz: f64,
}

impl Default for AngleSensorModel {
    fn default() -> Self {
        Self { resolution_deg: 1.0, offset_deg: 0.0, rate_hz: 100.0 }
    }
}

/// A MEMS rate gyro on the rod.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroModel {
    /// Rate noise density, °/s/√Hz (white noise of σ = density·√rate per sample). Default 0.015.
    pub noise_density_dps_rthz: f64,
    /// Constant bias, °/s. Default 0.5.
    pub bias_dps: f64,
    /// Bias random walk, °/s/√s. Default 0.02.
    pub bias_drift_dps_rts: f64,
    /// Saturation, ±°/s. Default 440 (the HiTechnic gyro's range).
    pub range_dps: f64,
    /// Sample rate, Hz (300–1000 for the parts we model). Default 300.
    pub rate_hz: f64,
}

impl Default for GyroModel {
    fn default() -> Self {
        Self { noise_density_dps_rthz: 0.015, bias_dps: 0.5, bias_drift_dps_rts: 0.02, range_dps: 440.0, rate_hz: 300.0 }
    }
}

/// The cart's wheel encoder.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderModel {
    /// Metres per count. Default: 1° of a 28 mm wheel.
    pub m_per_count: f64,
    /// Sample rate, Hz. Default 100.
    pub rate_hz: f64,
}

impl Default for EncoderModel {
    fn default() -> Self {
        Self { m_per_count: pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT, rate_hz: 100.0 }
    }
}

/// The three sensors, sampled in time order.
#[derive(Debug, Clone)]
pub struct SensorSuite {
    /// Angle sensor.
    pub angle: AngleSensorModel,
    /// Gyro.
    pub gyro: GyroModel,
    /// Encoder.
    pub encoder: EncoderModel,
    rng: Rng,
    drift_dps: f64,
    next: [u64; 3],
}

impl SensorSuite {
    /// A suite with its own noise stream from `seed`.
    pub fn new(angle: AngleSensorModel, gyro: GyroModel, encoder: EncoderModel, seed: u64) -> Self {
        Self { angle, gyro, encoder, rng: Rng::new(seed, 0x5e45), drift_dps: 0.0, next: [0; 3] }
    }

    /// Every reading with time in [.., until_s), in time order, as the
    /// loop's observer takes them (each with its step or noise).
    pub fn advance(&mut self, traj: &dyn Trajectory, until_s: f64, out: &mut Vec<SensorReading>) {
        loop {
            let times = [
                self.next[0] as f64 / self.angle.rate_hz,
                self.next[1] as f64 / self.gyro.rate_hz,
                self.next[2] as f64 / self.encoder.rate_hz,
            ];
            let (k, t) = times.iter().enumerate().fold((0, f64::INFINITY), |b, (i, &t)| if t < b.1 { (i, t) } else { b });
            if t >= until_s {
                return;
            }
            let s = traj.state(t);
            let reading = match k {
                0 => Reading::AngleSensor { theta_rad: angle_sensor_rad(s.theta_rad, self.angle.resolution_deg, self.angle.offset_deg), step_rad: self.angle.resolution_deg.to_radians() },
                1 => {
                    let g = &self.gyro;
                    let dt = 1.0 / g.rate_hz;
                    self.drift_dps += g.bias_drift_dps_rts * dt.sqrt() * self.rng.gaussian();
                    let std_dps = g.noise_density_dps_rthz * g.rate_hz.sqrt();
                    let noise = std_dps * self.rng.gaussian();
                    let dps = (s.omega_rad_s.to_degrees() + g.bias_dps + self.drift_dps + noise).clamp(-g.range_dps, g.range_dps);
                    Reading::Gyro { omega_rad_s: dps.to_radians(), std_rad_s: std_dps.to_radians() }
                }
                _ => Reading::Encoder { x_m: quantise(s.x_m, self.encoder.m_per_count), step_m: self.encoder.m_per_count },
            };
            out.push(SensorReading::at(t, reading));
            self.next[k] += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Sines;

    #[test]
    fn rates_order_and_models() {
        let traj = Sines { theta: vec![(0.2, 0.5, 0.0)], x: vec![(0.1, 0.3, 0.0)] };
        let mut s = SensorSuite::new(AngleSensorModel::default(), GyroModel::default(), EncoderModel::default(), 1);
        let mut out = Vec::new();
        s.advance(&traj, 1.0, &mut out);
        let count = |f: fn(&Reading) -> bool| out.iter().filter(|r| f(&r.reading)).count();
        assert_eq!(count(|r| matches!(r, Reading::AngleSensor { .. })), 100);
        assert_eq!(count(|r| matches!(r, Reading::Gyro { .. })), 300);
        assert_eq!(count(|r| matches!(r, Reading::Encoder { .. })), 100);
        assert!(out.windows(2).all(|w| w[0].t_s <= w[1].t_s));
        for r in &out {
            if let Reading::AngleSensor { theta_rad, .. } = r.reading {
                let deg = theta_rad.to_degrees();
                assert!((deg - deg.round()).abs() < 1e-9, "whole degrees");
            }
        }
        // saturation
        let fast = Sines { theta: vec![(1.0, 5.0, 0.0)], x: vec![] };
        let mut s = SensorSuite::new(AngleSensorModel::default(), GyroModel::default(), EncoderModel::default(), 1);
        out.clear();
        s.advance(&fast, 1.0, &mut out);
        assert!(out.iter().all(|r| !matches!(r.reading, Reading::Gyro { omega_rad_s, .. } if omega_rad_s.to_degrees().abs() > 440.0 + 1e-9)));
    }
}
