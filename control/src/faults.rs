//! What the observer's fault detection reports, and the monitor behind it.
//!
//! Every channel of every reading is tested by its innovation before it is
//! fused: the residual against the prediction, over its standard deviation
//! (the square root of H P Hᵀ + R). A channel beyond
//! [`crate::observer::ObserverConfig::gate_sigma`] waits for the next
//! reading of the same channel. If that one fails on the same side too,
//! both are believed: fused, and the window replayed from the first, so a
//! real push the model did not expect costs one reading's delay and no
//! error. A lone outlier (a tag fit that jumps for one frame) stays out.
//!
//! A cart sensor (encoder, angle sensor, gyro) that disagrees persistently
//! is dropped: [`FAULT_COUNT`] failures among its last [`FAULT_WINDOW`]
//! tests. The encoder is also tested through the camera's cart x: while the
//! encoder is fused the estimate follows it, so a slipping wheel shows as
//! the camera's x moving away from the estimate. The camera's tags are
//! absolute and a wheel can slip, so on that disagreement the encoder is
//! the one dropped. A dropped sensor's readings are still tested against
//! the estimate; it is taken back once it has agreed for [`READMIT_S`]
//! (and at least [`READMIT_COUNT`] readings). An encoder counts from
//! wherever it stood, so while it is dropped its offset to the world's x
//! is learnt again from each reading that disagrees.

use std::collections::VecDeque;

/// A sensor the observer fuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SensorId {
    /// The camera's fit.
    Camera,
    /// The cart's motor encoder.
    Encoder,
    /// An absolute angle sensor.
    AngleSensor,
    /// A gyro.
    Gyro,
}

impl SensorId {
    /// The name in `/pendulum/fault` and in messages.
    pub fn name(&self) -> &'static str {
        match self {
            SensorId::Camera => "camera",
            SensorId::Encoder => "encoder",
            SensorId::AngleSensor => "angle_sensor",
            SensorId::Gyro => "gyro",
        }
    }
}

/// One quantity of a reading, gated on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// The camera's θ, rad.
    CameraTheta,
    /// The camera's cart x, m.
    CameraX,
    /// The encoder's x, m (with its learnt offset to the world's x).
    Encoder,
    /// The angle sensor's θ, rad.
    AngleSensor,
    /// The gyro's ω, rad/s.
    Gyro,
}

impl Channel {
    /// How many channels there are.
    pub const COUNT: usize = 5;

    /// 0 to [`Channel::COUNT`] − 1.
    pub fn index(&self) -> usize {
        *self as usize
    }

    /// The name in `/pendulum/innovation`.
    pub fn name(&self) -> &'static str {
        match self {
            Channel::CameraTheta => "camera_theta",
            Channel::CameraX => "camera_x",
            Channel::Encoder => "encoder",
            Channel::AngleSensor => "angle_sensor",
            Channel::Gyro => "gyro",
        }
    }

    /// Whether a reading of this channel that fails its gate after a quiet
    /// spell may be fused at once with its residual clipped to the gate,
    /// while it waits for the next reading to confirm it: a direct sensor's
    /// (the encoder, the angle sensor, the gyro), whose readings do not jump
    /// alone (they fail persistently, and are dropped for it), and which see
    /// a push first. A camera fit can jump for one frame: it is held out
    /// until confirmed.
    pub fn clipped_while_unconfirmed(&self) -> bool {
        !matches!(self, Channel::CameraTheta | Channel::CameraX)
    }

    /// The sensor the channel belongs to.
    pub fn sensor(&self) -> SensorId {
        match self {
            Channel::CameraTheta | Channel::CameraX => SensorId::Camera,
            Channel::Encoder => SensorId::Encoder,
            Channel::AngleSensor => SensorId::AngleSensor,
            Channel::Gyro => SensorId::Gyro,
        }
    }
}

/// The innovation of one channel of a reading, as it was tested when the
/// reading arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// The time the reading describes, s.
    pub t_s: f64,
    /// Which quantity.
    pub channel: Channel,
    /// Measured minus predicted, in the channel's unit.
    pub residual: f64,
    /// The residual's predicted standard deviation, same unit.
    pub std: f64,
    /// Whether the channel was fused (false: gated out, or its sensor dropped).
    pub fused: bool,
}

impl Innovation {
    /// The normalised innovation squared, (residual / std)².
    pub fn nis(&self) -> f64 {
        (self.residual / self.std).powi(2)
    }
}

/// A sensor dropped (`active`) or taken back by the observer.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultEvent {
    /// The time of the reading that decided it, s.
    pub t_s: f64,
    /// The sensor.
    pub sensor: SensorId,
    /// One line on why.
    pub reason: String,
    /// True when the sensor is dropped, false when it is taken back.
    pub active: bool,
}

/// Tests a cart sensor is judged on.
pub const FAULT_WINDOW: usize = 10;
/// Failures among the last [`FAULT_WINDOW`] tests that drop a cart sensor.
pub const FAULT_COUNT: usize = 6;
/// How long a dropped sensor must agree before it is taken back, s.
pub const READMIT_S: f64 = 1.0;
/// The fewest agreeing readings before a dropped sensor is taken back.
pub const READMIT_COUNT: usize = 10;

/// A dropped sensor on its way back.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Readmit {
    /// When its current run of agreeing readings began.
    pub since_s: Option<f64>,
    /// Readings in that run.
    pub agreeing: usize,
    /// The sum of their residuals.
    pub residuals: f64,
    /// Their smallest and largest residual.
    pub range: (f64, f64),
}

impl Default for Readmit {
    fn default() -> Self {
        Self { since_s: None, agreeing: 0, residuals: 0.0, range: (f64::INFINITY, f64::NEG_INFINITY) }
    }
}

/// The state of one cart sensor.
#[derive(Debug, Clone, Default)]
pub(crate) struct Watch {
    /// The last tests, true where it failed.
    recent: VecDeque<bool>,
    /// Some while the sensor is dropped.
    pub dropped: Option<Readmit>,
}

impl Watch {
    /// Records a test of a fused sensor; true when this one drops it.
    pub fn test(&mut self, failed: bool) -> bool {
        if self.dropped.is_some() {
            return false;
        }
        if self.recent.len() == FAULT_WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back(failed);
        if self.recent.iter().filter(|&&f| f).count() >= FAULT_COUNT {
            self.recent.clear();
            self.dropped = Some(Readmit::default());
            return true;
        }
        false
    }

    /// Records a dropped sensor's reading at `t_s` with its residual. A
    /// run agrees while every reading `agrees` and its residuals stay
    /// within `spread` of each other (a wheel still slipping while the
    /// cart creeps drifts). When this one takes the sensor back, returns the
    /// mean residual of the run (an encoder's offset is corrected by it).
    pub fn retest(&mut self, t_s: f64, agrees: bool, residual: f64, spread: f64) -> Option<f64> {
        let r = self.dropped.as_mut()?;
        let range = (r.range.0.min(residual), r.range.1.max(residual));
        if !agrees || range.1 - range.0 > spread {
            *r = Readmit::default();
            return None;
        }
        r.range = range;
        let since = *r.since_s.get_or_insert(t_s);
        r.agreeing += 1;
        r.residuals += residual;
        if t_s - since >= READMIT_S && r.agreeing >= READMIT_COUNT {
            let mean = r.residuals / r.agreeing as f64;
            self.dropped = None;
            return Some(mean);
        }
        None
    }

    /// Drops the sensor (another test found it wrong).
    pub fn drop_now(&mut self) {
        self.recent.clear();
        self.dropped = Some(Readmit::default());
    }

    /// True while dropped.
    pub fn is_dropped(&self) -> bool {
        self.dropped.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sensor_is_dropped_on_persistent_failures_and_taken_back_after_agreeing() {
        let mut w = Watch::default();
        // isolated failures do not drop it
        for k in 0..50 {
            assert!(!w.test(k % 3 == 0));
        }
        for _ in 0..FAULT_WINDOW {
            assert!(!w.test(false));
        }
        let drops: Vec<bool> = (0..FAULT_COUNT).map(|_| w.test(true)).collect();
        assert_eq!(drops.iter().filter(|&&d| d).count(), 1);
        assert!(*drops.last().unwrap() && w.is_dropped());
        // agreeing for less than READMIT_S does not bring it back; one
        // disagreement restarts the run (times exact in binary)
        let dt = 0.125;
        for k in 1..=5 {
            assert!(w.retest(k as f64 * dt, true, 9.0, 1.0).is_none());
        }
        assert!(w.retest(6.0 * dt, false, 9.0, 1.0).is_none());
        // the run restarts at 7·dt: 1 s later is its 9th reading, but 10 are needed
        let back: Vec<Option<f64>> = (7..40).map(|k| w.retest(k as f64 * dt, true, if k % 2 == 0 { 1.0 } else { 2.0 }, 1.0)).collect();
        assert_eq!(back.iter().position(|b| b.is_some()), Some(9));
        assert_eq!(back[9], Some(1.5), "the mean residual of the agreeing run");
        assert!(!w.is_dropped());
        // residuals that drift apart by more than the spread restart the run
        w.test(true);
        for _ in 0..FAULT_COUNT {
            w.test(true);
        }
        assert!(w.is_dropped());
        let drifting = (0..40).map(|k| w.retest(10.0 + k as f64 * dt, true, k as f64 * 0.3, 1.0)).find(|b| b.is_some());
        assert_eq!(drifting, None);
    }
}
