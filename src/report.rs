//! The JSON reports the verbs print or write, as typed structs: `sim`'s
//! summary ([`SimReport`], also `demo`'s `summary.json`), `eval`'s rows
//! ([`EvalReport`]), `sweep`'s ([`SweepRow`]), `compare`'s
//! ([`CompareRow`]) and `model`'s ([`ModelReport`]). The printed tables read
//! the same structs.
//!
//! Fields are declared in alphabetical order, the order in which the
//! reports have always listed their keys. A number that is not finite (a
//! settling time never reached, an RMS of no samples) is written as `null`,
//! as serde_json writes every NaN.

use pendulum_control::metrics::RunSummary;
use pendulum_control::faults::FaultEvent;
use pendulum_control::observer::ObserverStats;
use pendulum_datasets::eval::ErrorStats;
use serde::Serialize;

/// `sim --json`: one run's summary.
#[derive(Debug, Clone, Serialize)]
pub struct SimReport {
    /// The observer's actuator gain at the end (1 unless `--gain-walk`
    /// lets it learn); null without an observer.
    pub actuator_gain: Option<f64>,
    pub balanced: bool,
    /// With the camera: blur sub-frames rendered per frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blur_subframes_mean: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera_fps: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera_latency_ms: Option<f64>,
    pub control_rate_hz: f64,
    pub controller: String,
    /// As given (`impulse:0.5@7`).
    pub disturbances: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drop_rate: Option<f64>,
    pub duration_s: f64,
    /// Null with the ideal sensor, or with no controller.
    pub estimate_omega_rms_deg_s: Option<f64>,
    /// Null with the ideal sensor, or with no controller.
    pub estimate_rms_deg: Option<f64>,
    pub faults: Vec<FaultRow>,
    pub force_max_n: f64,
    /// Null without the camera.
    pub frames: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames_delivered: Option<usize>,
    /// Null without the camera.
    pub frames_valid: Option<usize>,
    /// The angle loop's gains at its first tick with an estimate, and the
    /// range a scheduling controller swept; null with no controller.
    pub gains: Option<GainsRow>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observer: Option<ObserverRow>,
    pub overshoot_pct: f64,
    pub preset: String,
    pub rise_time_s: f64,
    pub sensor: String,
    pub settling_time_s: f64,
    pub steady_state_error_deg: f64,
    /// Why the safety supervisor stopped the motors, if it did.
    pub stop_reason: Option<String>,
    pub stopped: bool,
    pub theta0_rad: f64,
    pub theta_max_deg: f64,
    pub theta_rms_deg: f64,
    pub x_max_m: f64,
}

/// A sensor the observer dropped or took back.
#[derive(Debug, Clone, Serialize)]
pub struct FaultRow {
    /// True when dropped, false when taken back.
    pub active: bool,
    pub reason: String,
    pub sensor: String,
    pub t: f64,
}

impl From<&FaultEvent> for FaultRow {
    fn from(f: &FaultEvent) -> Self {
        Self { active: f.active, reason: f.reason.clone(), sensor: f.sensor.name().to_string(), t: f.t_s }
    }
}

/// The angle loop's gains over a run.
#[derive(Debug, Clone, Serialize)]
pub struct GainsRow {
    pub kd: f64,
    /// [least, largest].
    pub kd_range: [f64; 2],
    pub ki: f64,
    pub kp: f64,
    /// [least, largest].
    pub kp_range: [f64; 2],
}

/// What the observer was fed.
#[derive(Debug, Clone, Serialize)]
pub struct ObserverRow {
    /// Readings applied.
    pub readings: usize,
    pub rejected: usize,
    pub replayed: usize,
    pub too_old: usize,
}

impl From<ObserverStats> for ObserverRow {
    fn from(o: ObserverStats) -> Self {
        Self { readings: o.applied, rejected: o.rejected, replayed: o.replayed, too_old: o.too_old }
    }
}

/// `eval --json`: one dataset's row.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub angle_sensor_deg: ErrorRow,
    /// Each cart tag's offset from the rig, mm; null for a tag never seen.
    pub cart_offsets_mm: Vec<Option<OffsetRow>>,
    pub causal_lag_ms: f64,
    pub dataset: String,
    /// Null when no frame has every rod tag in view.
    pub detection_rate: Option<f64>,
    pub edge_tracked_frames: usize,
    pub frame_interval_ms: f64,
    pub frames: usize,
    pub full_frame_searches: usize,
    pub hidden_frames_theta_err_max_deg: f64,
    pub latency_ms: Percentiles,
    pub omega_deg_s: OmegaRow,
    /// With `--per-tag`: each rod tag alone, x held at the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub per_tag_theta_deg: Option<Vec<TagThetaRow>>,
    /// The dataset's preset, when its metadata names one.
    pub preset: Option<String>,
    pub t_err_ms: StampRow,
    pub theta_bias_deg: f64,
    pub theta_deg: ThetaRow,
    /// With `--rig`: the dataset's true rig on the same frames.
    pub true_rig_theta_deg: Option<ErrorRow>,
    pub valid_on_hidden_frames: usize,
    pub visible_frames: usize,
    pub x_mm_rms: f64,
}

/// Errors against the truth.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ErrorRow {
    pub max: f64,
    pub n: usize,
    /// Errors above 1°, the NXT angle sensor's resolution.
    pub over_1deg: usize,
    pub p99: f64,
    pub rms: f64,
}

impl From<ErrorStats> for ErrorRow {
    fn from(s: ErrorStats) -> Self {
        Self { max: s.max, n: s.n, over_1deg: s.over_threshold, p99: s.p99, rms: s.rms }
    }
}

/// One rod tag's own θ errors, °: at rest and swinging fast.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TagThetaRow {
    pub id: u32,
    pub s_m: f64,
    pub at_rest: BinRow,
    pub fast: BinRow,
}

/// A mean and an RMS error, °, over `n` frames.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BinRow {
    pub mean: f64,
    pub n: usize,
    pub rms: f64,
}

impl From<&pendulum_datasets::eval::TagThetaErrors> for TagThetaRow {
    fn from(t: &pendulum_datasets::eval::TagThetaErrors) -> Self {
        let bin = |b: pendulum_datasets::eval::BinErrors| BinRow { mean: b.mean_deg, n: b.n, rms: b.rms_deg };
        Self { id: t.id, s_m: t.s_m, at_rest: bin(t.at_rest), fast: bin(t.fast) }
    }
}

/// A cart tag's offset, mm.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct OffsetRow {
    pub offset: f64,
    pub std: f64,
}

/// Per-frame processing time, ms.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
}

/// ω's RMS error, °/s.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct OmegaRow {
    pub causal_rms: f64,
    pub finite_difference_rms: f64,
    pub smoothed_rms: f64,
}

/// The time stamps' error, ms.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StampRow {
    pub max: f64,
    pub mean: f64,
    pub rms: f64,
}

/// θ's errors, °.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ThetaRow {
    pub causal: ErrorRow,
    pub raw_fit: ErrorRow,
    pub smoothed: ErrorRow,
}

/// `sweep --json`: one run.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub balanced: bool,
    pub controller: String,
    pub fps: f64,
    /// Half the exposure plus the transfer, ms.
    pub latency_ms: f64,
    pub theta_rms_deg: f64,
    pub transfer_ms: f64,
}

/// `compare --json`: one controller.
#[derive(Debug, Clone, Serialize)]
pub struct CompareRow {
    pub controller: String,
    /// Released from `--impulse`'s push.
    pub impulse: ResponseRow,
    /// Released from `--theta0`.
    pub initial_angle: ResponseRow,
    /// The largest impulse recovered from, N·s.
    pub max_impulse_n_s: f64,
}

/// One run of `compare`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ResponseRow {
    pub balanced: bool,
    pub force_max_n: f64,
    pub overshoot_pct: f64,
    pub settling_time_s: f64,
    pub theta_rms_deg: f64,
    pub x_max_m: f64,
}

impl From<&RunSummary> for ResponseRow {
    fn from(s: &RunSummary) -> Self {
        Self {
            balanced: s.balanced,
            force_max_n: s.force_max_n,
            overshoot_pct: s.response.overshoot_pct,
            settling_time_s: s.response.settling_time_s,
            theta_rms_deg: s.theta_rms_deg,
            x_max_m: s.x_max_m,
        }
    }
}

/// `model --json`: the linearised model.
#[derive(Debug, Clone, Serialize)]
pub struct ModelReport {
    /// Θ(s)/F(s)'s denominator, highest power first.
    pub den: Vec<f64>,
    pub gain: f64,
    /// Θ(s)/F(s)'s numerator, highest power first.
    pub num: Vec<f64>,
    pub params: ParamsRow,
    pub poles: Vec<ComplexRow>,
    pub preset: String,
    pub zeros: Vec<ComplexRow>,
}

/// The plant's parameters under the paper's names (SI units).
#[derive(Debug, Clone, Copy, Serialize)]
#[allow(non_snake_case)]
pub struct ParamsRow {
    pub I: f64,
    pub M: f64,
    pub b: f64,
    pub g: f64,
    pub l: f64,
    pub m: f64,
}

/// A pole or a zero.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ComplexRow {
    pub im: f64,
    pub re: f64,
}

impl From<&nalgebra::Complex<f64>> for ComplexRow {
    fn from(z: &nalgebra::Complex<f64>) -> Self {
        Self { im: z.im, re: z.re }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys of a JSON object, in the order written.
    fn keys(text: &str) -> Vec<String> {
        // a row of numbers and booleans: every key is a quoted word before a colon
        text.trim_matches(|c| c == '{' || c == '}').split(',').map(|kv| kv.split(':').next().unwrap().trim_matches('"').to_string()).collect()
    }

    /// A not-a-number is written as null, and the keys come out sorted, as
    /// they did when the reports were built as `serde_json::Value`s.
    #[test]
    fn reports_write_nan_as_null_with_keys_sorted() {
        let row = ResponseRow { balanced: true, force_max_n: 1.5, overshoot_pct: f64::NAN, settling_time_s: f64::INFINITY, theta_rms_deg: 0.25, x_max_m: 0.1 };
        let text = serde_json::to_string(&row).unwrap();
        assert_eq!(text, r#"{"balanced":true,"force_max_n":1.5,"overshoot_pct":null,"settling_time_s":null,"theta_rms_deg":0.25,"x_max_m":0.1}"#);
        let p = serde_json::to_string(&ParamsRow { I: 1.0, M: 2.0, b: 3.0, g: 4.0, l: 5.0, m: 6.0 }).unwrap();
        let e = serde_json::to_string(&ErrorRow { max: 1.0, n: 2, over_1deg: 0, p99: 1.0, rms: 0.5 }).unwrap();
        let s = serde_json::to_string(&SweepRow { balanced: false, controller: "pd".into(), fps: 60.0, latency_ms: 9.0, theta_rms_deg: f64::NAN, transfer_ms: 8.0 }).unwrap();
        let o = serde_json::to_string(&ObserverRow { readings: 1, rejected: 2, replayed: 3, too_old: 4 }).unwrap();
        for text in [p, e, s, o] {
            let k = keys(&text);
            assert!(k.windows(2).all(|w| w[0] < w[1]), "{text}");
        }
    }
}
