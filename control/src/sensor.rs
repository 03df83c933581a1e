//! Sensor models that turn the true state into timestamped
//! [`SensorReading`]s for the observer.

use crate::error::{ControlError, Result};
use crate::observer::{Reading, SensorReading};
use crate::plant::State;

/// Produces readings of the plant as a loop would receive them.
pub trait Sensor {
    /// Short name (`ideal`, `angle-sensor`, `vision`).
    fn name(&self) -> &str;
    /// Appends to `out` the readings that have arrived by the control tick
    /// at `t_s`, each stamped with the time it describes; `state` is the
    /// true state at `t_s`.
    fn poll(&mut self, t_s: f64, state: &State, out: &mut Vec<SensorReading>);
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
    fn poll(&mut self, t_s: f64, s: &State, out: &mut Vec<SensorReading>) {
        out.push(SensorReading::at(t_s, Reading::FullState(*s)));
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

/// What an absolute angle sensor of `resolution_deg` steps, mounted
/// `offset_deg` off, reports for a true `theta_rad`, rad (the HiTechnic
/// sensor: whole degrees). The one model of it: the loop's
/// [`AngleSensor`] and the datasets' recorded sensor both read through it.
pub fn angle_sensor_rad(theta_rad: f64, resolution_deg: f64, offset_deg: f64) -> f64 {
    quantise(theta_rad.to_degrees() + offset_deg, resolution_deg).to_radians()
}

/// Quantises a value to the nearest multiple of `step`.
pub fn quantise(value: f64, step: f64) -> f64 {
    (value / step).round() * step
}

/// The HiTechnic angle sensor plus a quantised cart encoder. It reports no
/// angular velocity: the observer estimates ω from the model.
#[derive(Debug, Clone)]
pub struct AngleSensor {
    cfg: AngleSensorConfig,
    next_sample_s: f64,
}

impl AngleSensor {
    /// A sensor whose first sample is taken at the first call.
    pub fn new(cfg: AngleSensorConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self { cfg, next_sample_s: f64::NEG_INFINITY })
    }

    /// The angle the sensor reports for a true angle, rad.
    pub fn reading_rad(&self, theta_rad: f64) -> f64 {
        angle_sensor_rad(theta_rad, self.cfg.resolution_deg, self.cfg.offset_deg)
    }
}

impl Sensor for AngleSensor {
    fn name(&self) -> &str {
        "angle-sensor"
    }
    fn poll(&mut self, t_s: f64, s: &State, out: &mut Vec<SensorReading>) {
        // Tolerance against float drift of the tick clock: 1 µs.
        if t_s + 1e-6 >= self.next_sample_s {
            let reading = Reading::AngleSensor { theta_rad: self.reading_rad(s.theta_rad), step_rad: self.cfg.resolution_deg.to_radians() };
            out.push(SensorReading::at(t_s, reading));
            let period = 1.0 / self.cfg.sample_rate_hz;
            self.next_sample_s = if self.next_sample_s.is_finite() { self.next_sample_s + period } else { t_s + period };
        }
        let step_m = self.cfg.encoder_m_per_count;
        out.push(SensorReading::at(t_s, Reading::Encoder { x_m: quantise(s.x_m, step_m), step_m }));
    }
}

/// The cart's motor encoder alone: x quantised to its count, every tick.
#[derive(Debug, Clone, Copy)]
pub struct CartEncoder {
    /// One count, m (> 0).
    pub step_m: f64,
    /// A wheel slipping for a while (a fault to test the observer with).
    pub slip: Option<Slip>,
    /// (true x, counted x) at the last reading, while a slip is set.
    counted: Option<(f64, f64)>,
}

/// A wheel that slips: from `start_s` for `duration_s` the encoder counts
/// `factor` of the cart's true travel, and counts all of it again after.
/// The travel it missed stays missed, as on a real cart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slip {
    /// When it starts, s.
    pub start_s: f64,
    /// How long it lasts, s.
    pub duration_s: f64,
    /// The share of the travel counted meanwhile (0.5: half).
    pub factor: f64,
}

impl Slip {
    /// Checks the times are finite and ≥ 0 and the factor finite.
    pub fn validate(&self) -> Result<()> {
        if !(self.start_s.is_finite() && self.start_s >= 0.0 && self.duration_s.is_finite() && self.duration_s > 0.0 && self.factor.is_finite()) {
            return Err(ControlError::BadConfig { what: "encoder slip", reason: format!("{self:?}: the start must be ≥ 0 s, the duration > 0 s and the factor finite") });
        }
        Ok(())
    }
}

impl Default for CartEncoder {
    fn default() -> Self {
        Self { step_m: NXT_ENCODER_M_PER_COUNT, slip: None, counted: None }
    }
}

impl CartEncoder {
    /// The NXT encoder with a wheel that slips.
    pub fn slipping(slip: Slip) -> Result<Self> {
        slip.validate()?;
        Ok(Self { slip: Some(slip), ..Self::default() })
    }
}

impl Sensor for CartEncoder {
    fn name(&self) -> &str {
        "encoder"
    }
    fn poll(&mut self, t_s: f64, s: &State, out: &mut Vec<SensorReading>) {
        let x = match self.slip {
            None => s.x_m,
            Some(slip) => {
                let (last, counted) = self.counted.unwrap_or((s.x_m, s.x_m));
                let share = if t_s >= slip.start_s && t_s < slip.start_s + slip.duration_s { slip.factor } else { 1.0 };
                let now = counted + share * (s.x_m - last);
                self.counted = Some((s.x_m, now));
                now
            }
        };
        out.push(SensorReading::at(t_s, Reading::Encoder { x_m: quantise(x, self.step_m), step_m: self.step_m }));
    }
}

/// A sensor read over a request/reply link on a driver's own thread, as
/// [`crate::cart::EncoderLink::Polled`] measures one: a request every
/// `period_s` (at the physics step's resolution), sampled as it goes out,
/// its reading stamped then and declared uncertain in time by `t_std_s`
/// (the observer weighs it so), and handed to the loop at its first tick
/// `delay_s` later.
#[derive(Debug, Clone)]
pub struct Polled<S> {
    /// The sensor read.
    pub inner: S,
    period_s: f64,
    delay_s: f64,
    t_std_s: f64,
    next_s: f64,
    /// Readings in flight: when each arrives, and the reading.
    in_flight: std::collections::VecDeque<(f64, SensorReading)>,
    scratch: Vec<SensorReading>,
}

impl<S: Sensor> Polled<S> {
    /// Checks that the period is > 0 and the delay and noise ≥ 0, all finite.
    pub fn new(inner: S, period_s: f64, delay_s: f64, t_std_s: f64) -> Result<Self> {
        if !(period_s > 0.0 && period_s.is_finite() && delay_s >= 0.0 && delay_s.is_finite() && t_std_s >= 0.0 && t_std_s.is_finite()) {
            return Err(ControlError::BadConfig { what: "polled sensor", reason: format!("period {period_s} s must be > 0, delay {delay_s} s and timing noise {t_std_s} s ≥ 0") });
        }
        Ok(Self { inner, period_s, delay_s, t_std_s, next_s: 0.0, in_flight: Default::default(), scratch: Vec::new() })
    }
}

impl<S: Sensor> Sensor for Polled<S> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn observe(&mut self, t_s: f64, s: &State) {
        self.inner.observe(t_s, s);
        // a physics step's rounding must not skip a request
        if t_s + 1e-9 >= self.next_s {
            self.scratch.clear();
            self.inner.poll(t_s, s, &mut self.scratch);
            for r in self.scratch.drain(..) {
                self.in_flight.push_back((t_s + self.delay_s, SensorReading { t_std_s: self.t_std_s, ..r }));
            }
            // on the period's own grid: a step's rounding does not slow it
            self.next_s = (self.next_s + self.period_s).max(t_s);
        }
    }
    fn poll(&mut self, t_s: f64, _s: &State, out: &mut Vec<SensorReading>) {
        while let Some(&(arrives, r)) = self.in_flight.front() {
            if arrives > t_s + 1e-9 {
                break;
            }
            out.push(r);
            self.in_flight.pop_front();
        }
    }
}

/// Two sensors read together (a camera and the cart's encoder, say); the
/// name is the first one's.
#[derive(Debug, Clone)]
pub struct Both<A, B>(pub A, pub B);

impl<A: Sensor, B: Sensor> Sensor for Both<A, B> {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn poll(&mut self, t_s: f64, s: &State, out: &mut Vec<SensorReading>) {
        self.0.poll(t_s, s, out);
        self.1.poll(t_s, s, out);
    }
    fn observe(&mut self, t_s: f64, s: &State) {
        self.0.observe(t_s, s);
        self.1.observe(t_s, s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_polled_encoder_samples_on_its_period_and_arrives_late() {
        let mut p = Polled::new(CartEncoder::default(), 0.031, 0.030, 0.017).unwrap();
        let mut got = Vec::new();
        // a cart at 1 m/s, physics every 1 ms, ticks every 10 ms
        for k in 0..=100 {
            let t = k as f64 * 1e-3;
            let s = State { x_m: t, ..State::default() };
            p.observe(t, &s);
            if k % 10 == 0 {
                let mut out = Vec::new();
                p.poll(t, &s, &mut out);
                got.extend(out.into_iter().map(|r| (t, r)));
            }
        }
        // requests at 0, 31, 62, 93 ms; each handed over at the first tick ≥ 30 ms after
        let stamps: Vec<(f64, f64)> = got.iter().map(|(tick, r)| (*tick, r.t_s)).collect();
        assert_eq!(stamps.len(), 3, "{stamps:?}");
        for ((tick, stamp), (want_tick, want_stamp)) in stamps.iter().zip([(0.03, 0.0), (0.07, 0.031), (0.1, 0.062)]) {
            assert!((tick - want_tick).abs() < 1e-9 && (stamp - want_stamp).abs() < 1e-9, "{stamps:?}");
        }
        for (_, r) in &got {
            let Reading::Encoder { x_m, .. } = r.reading else { panic!("{r:?}") };
            // the position where it was sampled, to a count
            assert!((x_m - r.t_s).abs() <= NXT_ENCODER_M_PER_COUNT, "{r:?}");
            assert_eq!(r.t_std_s, 0.017);
        }
        assert!(Polled::new(CartEncoder::default(), 0.0, 0.0, 0.0).is_err());
    }

    #[test]
    fn quantises_to_whole_degrees_with_offset() {
        let s = AngleSensor::new(AngleSensorConfig { offset_deg: 0.3, ..Default::default() }).unwrap();
        assert_eq!(s.reading_rad(1.4f64.to_radians()).to_degrees().round(), 2.0);
        assert!((s.reading_rad(0.1f64.to_radians())).abs() < 1e-12);
    }

    #[test]
    fn samples_the_angle_at_its_rate_and_the_encoder_every_tick() {
        let mut s = AngleSensor::new(AngleSensorConfig { sample_rate_hz: 10.0, ..Default::default() }).unwrap();
        let mut out = Vec::new();
        for k in 0..=10 {
            s.poll(k as f64 * 0.01, &State::at_angle(0.1 + 0.01 * k as f64), &mut out);
        }
        let angles: Vec<_> = out.iter().filter_map(|r| match r.reading { Reading::AngleSensor { theta_rad, .. } => Some((r.t_s, theta_rad)), _ => None }).collect();
        assert_eq!(angles.len(), 2, "at 0 s and 0.1 s: {angles:?}");
        assert_eq!(angles[0].1.to_degrees().round(), 6.0);
        assert_eq!(angles[1].1.to_degrees().round(), 11.0);
        assert_eq!(out.iter().filter(|r| matches!(r.reading, Reading::Encoder { .. })).count(), 11);
    }
}
