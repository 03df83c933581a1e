//! `live --check`: the camera, the tags and the cart looked at without
//! moving a motor, a report a second, and a verdict with the next step.

use std::collections::BTreeSet;

use pendulum_control::cart::ReadingKind;
use pendulum_vision::rig::Rig;
use pendulum_vision::tracker::StateEstimate;

/// Share of frames the rod must be fitted in for the check to pass.
pub const MIN_VALID_SHARE: f64 = 0.9;

/// What the check has seen, over the run and over the last second.
pub struct Check {
    rod_tags: BTreeSet<u32>,
    cart_tags: BTreeSet<u32>,
    latency: String,
    latency_measured: bool,
    frames: usize,
    valid: usize,
    seen: BTreeSet<u32>,
    second: Second,
    encoder: Option<f64>,
    encoder_readings: usize,
    battery: Option<f64>,
    angle: Option<f64>,
}

/// The last second's counts.
#[derive(Default)]
struct Second {
    frames: usize,
    valid: usize,
    seen: BTreeSet<u32>,
    theta: Option<f64>,
    x: Option<f64>,
    rms_px: Vec<f64>,
}

fn ids(set: &BTreeSet<u32>) -> String {
    if set.is_empty() {
        "none".into()
    } else {
        set.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(",")
    }
}

impl Check {
    /// A check of `rig`'s tags; `latency` says the latency in use and
    /// where it came from.
    pub fn new(rig: &Rig, latency: String, latency_measured: bool) -> Self {
        Self {
            rod_tags: rig.tags.iter().map(|t| t.id).collect(),
            cart_tags: rig.cart_tags.iter().map(|t| t.id).collect(),
            latency,
            latency_measured,
            frames: 0,
            valid: 0,
            seen: BTreeSet::new(),
            second: Second::default(),
            encoder: None,
            encoder_readings: 0,
            battery: None,
            angle: None,
        }
    }

    /// One frame's estimate (None: the tracker gave none).
    pub fn frame(&mut self, est: Option<&StateEstimate>) {
        self.frames += 1;
        self.second.frames += 1;
        let Some(e) = est else { return };
        for d in &e.detections {
            self.seen.insert(d.id);
            self.second.seen.insert(d.id);
        }
        if e.valid {
            self.valid += 1;
            self.second.valid += 1;
            self.second.theta = Some(e.theta_rad);
            self.second.x = e.x_m.is_finite().then_some(e.x_m);
            if let Some(m) = &e.measurement {
                self.second.rms_px.push(m.rms_px);
            }
        }
    }

    /// One of the cart's readings.
    pub fn reading(&mut self, kind: &ReadingKind) {
        match *kind {
            ReadingKind::Encoder { x_m } => {
                self.encoder = Some(x_m);
                self.encoder_readings += 1;
            }
            ReadingKind::Battery { volts } => self.battery = Some(volts),
            ReadingKind::AngleSensor { theta_rad } => self.angle = Some(theta_rad),
        }
    }

    /// The last second in one line, and a fresh second.
    pub fn line(&mut self, t_s: f64) -> String {
        let s = std::mem::take(&mut self.second);
        let all: BTreeSet<u32> = self.rod_tags.union(&self.cart_tags).copied().collect();
        let missing: BTreeSet<u32> = all.difference(&s.seen).copied().collect();
        let rms = if s.rms_px.is_empty() { "—".to_string() } else { format!("{:.2} px", s.rms_px.iter().sum::<f64>() / s.rms_px.len() as f64) };
        format!(
            "check t {t_s:4.1} s  {} fps ({} fitted)  tags seen {} missing {}  θ {}  x {}  fit residual {rms}  latency {}  encoder {}  battery {}  angle sensor {}",
            s.frames,
            s.valid,
            ids(&s.seen),
            ids(&missing),
            s.theta.map_or("—".into(), |t| format!("{:+.2}°", t.to_degrees())),
            s.x.map_or("—".into(), |x| format!("{x:+.3} m")),
            self.latency,
            self.encoder.map_or("—".into(), |x| format!("{x:+.4} m")),
            self.battery.map_or("—".into(), |v| format!("{v:.2} V")),
            self.angle.map_or("—".into(), |a| format!("{:.0}°", a.to_degrees())),
        )
    }

    /// The verdict: Ok with the next step, or Err with what to fix first.
    pub fn verdict(&self, next: &str) -> Result<String, String> {
        let mut problems = Vec::new();
        let never: BTreeSet<u32> = self.rod_tags.difference(&self.seen).copied().collect();
        if !never.is_empty() {
            problems.push(format!("rod tag{} {} never seen: put the rod in view, and check the tags are tag36h11 printed at the rig's size", if never.len() > 1 { "s" } else { "" }, ids(&never)));
        }
        let cart_never: BTreeSet<u32> = self.cart_tags.difference(&self.seen).copied().collect();
        if !cart_never.is_empty() {
            problems.push(format!("cart tag{} {} never seen: the camera must see the cart over the whole track", if cart_never.len() > 1 { "s" } else { "" }, ids(&cart_never)));
        }
        let share = if self.frames == 0 { 0.0 } else { self.valid as f64 / self.frames as f64 };
        if self.frames == 0 {
            problems.push("no frame arrived".into());
        } else if share < MIN_VALID_SHARE {
            problems.push(format!("the rod was fitted in {:.0} % of {} frames ({:.0} % needed): light it evenly and keep it in view", share * 100.0, self.frames, MIN_VALID_SHARE * 100.0));
        }
        if self.encoder_readings == 0 {
            problems.push("the cart sent no encoder reading: check its motors' ports (`motors=`)".into());
        }
        if !self.latency_measured {
            problems.push("the camera's latency was never measured: record `live --excite 0.08@1 --mcap shake.mcap` and run `pendulum calibrate latency shake.mcap -o rig.toml`".into());
        }
        if problems.is_empty() {
            Ok(format!("check passed: the rod fitted in {:.0} % of {} frames, every tag seen, {} encoder readings{}; next: {next}", share * 100.0, self.frames, self.encoder_readings, self.battery.map_or(String::new(), |v| format!(", battery {v:.2} V"))))
        } else {
            Err(format!("check failed: {}", problems.join("; ")))
        }
    }
}
