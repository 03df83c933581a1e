//! The JSON topics of interfaces.md §5, each a typed serde struct defined
//! once: every writer (sim, live, track, dataset generate, the live view)
//! and every reader (dataset export and eval, calibrate latency, tests)
//! goes through these types, so a field cannot be spelt two ways.
//!
//! `t` is the sample's time in seconds, on the same base as the log time
//! (`t · 1e9` ns). Non-finite numbers are written as JSON `null` and read
//! back as NaN.

use serde::de::DeserializeOwned;
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize};

/// A JSON topic of the contract: name and JSON schema.
#[derive(Debug, Clone, Copy)]
pub struct JsonTopic {
    /// Topic name.
    pub topic: &'static str,
    /// Schema name shown in Foxglove.
    pub schema_name: &'static str,
    /// The JSON schema, derived from the message type by schemars.
    schema: fn() -> String,
}

impl JsonTopic {
    /// The JSON schema text (JSON Schema 2020-12, derived from the
    /// message's own type: its fields, their types and their docs).
    pub fn schema(&self) -> String {
        (self.schema)()
    }
}

/// The JSON schema of `M`, as text. A non-finite number is written as
/// `null`, so every such field's type is `["number", "null"]`.
/// A number that is written `null` when it is not finite (serde_json's
/// way), and is still always there.
struct NumberOrNull;

impl JsonSchema for NumberOrNull {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "NumberOrNull".into()
    }
    fn inline_schema() -> bool {
        true
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "type": ["number", "null"], "format": "double" })
    }
}

/// Nested types (a command's gains) are inlined, not referenced, for
/// readers that do not follow `$ref`.
fn schema_of<M: JsonSchema>() -> String {
    let generator = schemars::generate::SchemaSettings::draft2020_12().with(|s| s.inline_subschemas = true).into_generator();
    generator.into_root_schema_for::<M>().as_value().to_string()
}

/// A message type of one JSON topic.
pub trait JsonMessage: Serialize + DeserializeOwned {
    /// Its topic and schema.
    const TOPIC: JsonTopic;
}

/// The image topic (`foxglove.RawImage` or `foxglove.CompressedImage`).
pub const IMAGE_TOPIC: &str = "/camera/image";

/// JSON `null` (a non-finite number as serde_json writes it) reads as NaN.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// `/pendulum/truth`: the simulated or rendered state. Datasets add the
/// frame it belongs to and whether every rod tag is visible.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Truth {
    /// Time, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// θ, rad.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub theta: f64,
    /// ω, rad/s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub omega: f64,
    /// Cart position, m.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub x: f64,
    /// Cart velocity, m/s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub v: f64,
    /// Datasets: the 0-based frame this is the mid-exposure truth of.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    /// Datasets: every rod tag's printed area is in the image, uncovered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub visible: Option<bool>,
}

impl JsonMessage for Truth {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/pendulum/truth",
        schema_name: "pendulum.Truth",
        schema: schema_of::<Truth>,
    };
}

/// `/pendulum/angle_sensor`: an encoder or angle-sensor reading of θ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AngleSensor {
    /// Time, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// θ, rad.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub theta: f64,
}

impl JsonMessage for AngleSensor {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/pendulum/angle_sensor",
        schema_name: "pendulum.AngleSensor",
        schema: schema_of::<AngleSensor>,
    };
}

/// `/pendulum/gyro`: the simulated rate gyro.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Gyro {
    /// Time, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// ω, rad/s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub omega: f64,
}

impl JsonMessage for Gyro {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/pendulum/gyro",
        schema_name: "pendulum.Gyro",
        schema: schema_of::<Gyro>,
    };
}

/// `/cart/encoder`: the cart's position encoder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Encoder {
    /// Time, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// Cart position, m.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub x: f64,
}

impl JsonMessage for Encoder {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/cart/encoder",
        schema_name: "pendulum.Encoder",
        schema: schema_of::<Encoder>,
    };
}

/// `/cart/battery`: the cart's battery, where the cart reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Battery {
    /// Time, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// Voltage, V.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub volts: f64,
}

impl JsonMessage for Battery {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/cart/battery",
        schema_name: "pendulum.Battery",
        schema: schema_of::<Battery>,
    };
}

/// `/pendulum/fault`: a sensor the observer dropped (`active`) or took back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Fault {
    /// Time of the reading that decided it, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// `camera`, `encoder`, `angle_sensor` or `gyro`.
    pub sensor: String,
    /// One line on why.
    pub reason: String,
    /// True when dropped, false when taken back.
    pub active: bool,
}

impl JsonMessage for Fault {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/pendulum/fault",
        schema_name: "pendulum.Fault",
        schema: schema_of::<Fault>,
    };
}

impl From<&pendulum_control::faults::FaultEvent> for Fault {
    fn from(e: &pendulum_control::faults::FaultEvent) -> Self {
        Self { t: e.t_s, sensor: e.sensor.name().into(), reason: e.reason.clone(), active: e.active }
    }
}

/// `/pendulum/innovation`: one channel of a reading tested against the
/// observer's prediction when it arrived.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Innovation {
    /// The time the reading describes, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// `camera_theta`, `camera_x`, `encoder`, `angle_sensor` or `gyro`.
    pub channel: String,
    /// Measured minus predicted (rad, m or rad/s).
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub residual: f64,
    /// The residual's predicted standard deviation, same unit.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub std: f64,
    /// (residual / std)².
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub nis: f64,
    /// Whether it was fused.
    pub fused: bool,
}

impl JsonMessage for Innovation {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/pendulum/innovation",
        schema_name: "pendulum.Innovation",
        schema: schema_of::<Innovation>,
    };
}

impl From<&pendulum_control::faults::Innovation> for Innovation {
    fn from(i: &pendulum_control::faults::Innovation) -> Self {
        Self { t: i.t_s, channel: i.channel.name().into(), residual: i.residual, std: i.std, nis: i.nis(), fused: i.fused }
    }
}

/// `/pendulum/estimate`: the estimated state. θ, ω and x are `null` when
/// nothing could be estimated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Estimate {
    /// Time, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// θ, rad.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub theta: f64,
    /// ω, rad/s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub omega: f64,
    /// Cart position, m.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub x: f64,
    /// Whether this time's image gave a measurement.
    pub valid: bool,
    /// The camera's latency, ms from mid-exposure to arrival (sim); the
    /// frame's processing time (track, and live's per-frame estimate).
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub latency_ms: f64,
    /// sim and live: ms the observer predicted past its newest reading.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon_ms: Option<f64>,
    /// sim and live, the loop's state: the cart's velocity, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v: Option<f64>,
    /// sim and live: the observer's actuator gain (force delivered per
    /// force commanded; 1 unless it is learnt).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator_gain: Option<f64>,
}

impl Estimate {
    /// The loop's observer at a tick (sim's and live's `/pendulum/state`),
    /// the camera's latency being `latency_ms`.
    pub fn observed(e: &pendulum_control::observer::ObservedState, latency_ms: f64) -> Self {
        let st = e.state;
        Self { t: e.t_s, theta: st.theta_rad, omega: st.omega_rad_s, x: st.x_m, valid: true, latency_ms, horizon_ms: Some(e.horizon_s * 1e3), v: Some(st.v_m_s), actuator_gain: Some(e.actuator_gain) }
    }
}

impl JsonMessage for Estimate {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/pendulum/estimate",
        schema_name: "pendulum.Estimate",
        schema: schema_of::<Estimate>,
    };
}

/// `/pendulum/state` (live): the loop's observer at each control tick, the
/// state the controller acted on, predicted to the tick from every reading
/// so far. `/pendulum/estimate` in a live recording is each frame's own
/// estimate instead, stamped with the frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(transparent)]
pub struct LoopState(pub Estimate);

impl JsonMessage for LoopState {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/pendulum/state",
        schema_name: "pendulum.LoopState",
        schema: schema_of::<LoopState>,
    };
}

/// A PID's gains at one instant (gain-scheduled controllers change them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Gains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain.
    pub kd: f64,
}

impl From<pendulum_control::pid::Gains> for Gains {
    fn from(g: pendulum_control::pid::Gains) -> Self {
        Self { kp: g.kp, ki: g.ki, kd: g.kd }
    }
}

/// `/cart/command`: the force sent to the cart. A live run's last message
/// is the stop, with `stop` and `reason`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Command {
    /// Time, s.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub t: f64,
    /// Force along +X, N.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "NumberOrNull")]
    pub force: f64,
    /// The controller's gains, when it has them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains: Option<Gains>,
    /// The final message of a live run: whether the cart confirmed the stop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<bool>,
    /// Why the motors were stopped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The velocity a motor-driven cart's back-EMF was compensated at,
    /// m/s (the observer's): the force delivered is off by the motor's
    /// damping times this minus the cart's true velocity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_velocity: Option<f64>,
    /// The force a motor drive delivers, N, where it cannot deliver the
    /// command (its battery against the back-EMF at the hold velocity):
    /// what the loop's observer was told the cart got. Absent while the
    /// drive delivers the command.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delivered: Option<f64>,
}

impl Command {
    /// A force command, with the gains that produced it.
    pub fn force(t: f64, force: f64, gains: Option<Gains>) -> Self {
        Self { t, force, gains, stop: None, reason: None, hold_velocity: None, delivered: None }
    }
}

impl JsonMessage for Command {
    const TOPIC: JsonTopic = JsonTopic {
        topic: "/cart/command",
        schema_name: "pendulum.Command",
        schema: schema_of::<Command>,
    };
}

/// Every JSON topic, for readers that list them.
pub const JSON_TOPICS: [JsonTopic; 9] = [Truth::TOPIC, AngleSensor::TOPIC, Gyro::TOPIC, Encoder::TOPIC, Battery::TOPIC, Estimate::TOPIC, Command::TOPIC, Fault::TOPIC, Innovation::TOPIC];

/// Decodes one message of `M`'s topic; `path` and `log_time_ns` name it in
/// the error.
pub fn decode<M: JsonMessage>(path: &std::path::Path, log_time_ns: u64, data: &[u8]) -> crate::Result<M> {
    serde_json::from_slice(data).map_err(|error| crate::RecordingError::Json { path: path.to_path_buf(), topic: M::TOPIC.topic, schema: M::TOPIC.schema_name, log_time_ns, error })
}

/// Seconds to MCAP nanoseconds (negative and NaN times clamp to 0).
pub fn seconds_to_ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_numbers_round_trip_as_null() {
        let e = Estimate { t: 1.5, theta: f64::NAN, omega: f64::INFINITY, x: 0.25, valid: false, latency_ms: f64::NAN, horizon_ms: None, v: None, actuator_gain: None };
        let text = serde_json::to_string(&e).unwrap();
        assert_eq!(text, r#"{"t":1.5,"theta":null,"omega":null,"x":0.25,"valid":false,"latency_ms":null}"#);
        let back: Estimate = serde_json::from_str(&text).unwrap();
        assert!(back.theta.is_nan() && back.omega.is_nan() && back.x == 0.25 && !back.valid);
    }

    #[test]
    fn optional_fields_are_left_out_and_read_back() {
        let c = Command::force(0.5, -1.25, Some(Gains { kp: 1.0, ki: 0.0, kd: 0.5 }));
        assert_eq!(serde_json::to_string(&c).unwrap(), r#"{"t":0.5,"force":-1.25,"gains":{"kp":1.0,"ki":0.0,"kd":0.5}}"#);
        let t: Truth = serde_json::from_str(r#"{"t":0,"theta":0.1,"omega":0,"x":0,"v":0}"#).unwrap();
        assert_eq!((t.frame, t.visible), (None, None));
        let err = decode::<Truth>(std::path::Path::new("r.mcap"), 7, br#"{"t":0}"#).unwrap_err();
        assert_eq!(err.to_string(), "r.mcap: a /pendulum/truth message at 7 ns is not a valid pendulum.Truth");
    }

    #[test]
    fn every_schema_is_json_that_requires_what_the_type_always_writes() {
        for t in JSON_TOPICS {
            let v: serde_json::Value = serde_json::from_str(&t.schema()).unwrap();
            let required: Vec<&str> = v["required"].as_array().unwrap().iter().map(|r| r.as_str().unwrap()).collect();
            assert!(required.contains(&"t"), "{}", t.topic);
            for r in required {
                assert!(v["properties"].get(r).is_some(), "{}: {r}", t.topic);
            }
        }
    }
}
