//! What the loop says as it runs: a status line a second on a terminal, or
//! under `--check` a report a second whatever stderr is, and a verdict.

use std::collections::BTreeSet;

use pendulum_control::cart::ReadingKind;
use pendulum_control::plant::State;
use pendulum_vision::tracker::StateEstimate;

use super::check::Check;
use super::plan::Plan;
use super::TIME_LEAD_S;
use crate::cli::LiveArgs;

pub(super) struct Status {
    /// `--check`'s report and verdict.
    check: Option<Check>,
    /// A status line a second: stderr is a terminal.
    lines: bool,
    next_s: f64,
    frames: usize,
    valid: usize,
    tags: BTreeSet<u32>,
    latency_ms: f64,
}

impl Status {
    pub fn new(a: &LiveArgs, plan: &Plan) -> Self {
        let rig = &plan.rig;
        let rig_name = &plan.rig_name;
        let latency_source = match (a.latency_ms, plan.simulated && a.rig.is_none()) {
            (Some(l), _) => format!("{l} ms (--latency-ms)"),
            (None, true) => format!("{:.0} ms (the built-in rig's)", rig.camera.latency_ms),
            (None, false) if rig.camera.latency_ms > 0.0 => format!("{} ms ({rig_name}'s latency_ms)", rig.camera.latency_ms),
            (None, false) => format!("0 ms ({rig_name} gives none: never measured)"),
        };
        let latency_measured = a.latency_ms.is_some() || rig.camera.latency_ms > 0.0;
        Self {
            check: a.check.then(|| Check::new(rig, latency_source, latency_measured)),
            lines: std::io::IsTerminal::is_terminal(&std::io::stderr()),
            next_s: TIME_LEAD_S + 1.0,
            frames: 0,
            valid: 0,
            tags: BTreeSet::new(),
            latency_ms: plan.settings.latency_s * 1e3,
        }
    }

    /// A reading of the cart's sensors.
    pub fn reading(&mut self, kind: &ReadingKind) {
        if let Some(c) = self.check.as_mut() {
            c.reading(kind);
        }
    }

    /// A frame handled at `now` (the run's clock), with its fit, the force
    /// sent and the observer's state.
    pub fn frame(&mut self, now: f64, est: Option<&StateEstimate>, force: f64, state: Option<State>) {
        if let Some(c) = self.check.as_mut() {
            c.frame(est);
            if now >= self.next_s {
                eprintln!("{}", c.line(now - TIME_LEAD_S));
                self.next_s += 1.0;
            }
            return;
        }
        if !self.lines {
            return;
        }
        self.frames += 1;
        self.valid += usize::from(est.is_some_and(|e| e.valid));
        self.tags.extend(est.iter().flat_map(|e| e.detections.iter().map(|d| d.id)));
        if now >= self.next_s {
            let seen = if self.tags.is_empty() { "none".to_string() } else { self.tags.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(",") };
            eprintln!(
                "t {:5.1} s  θ {}  x {}  F {force:+6.2} N  {} fps ({} valid)  tags {seen}  latency {:.0} ms",
                now - TIME_LEAD_S,
                state.map_or("—".to_string(), |e| format!("{:+6.2}°", e.theta_rad.to_degrees())),
                state.map_or("—".to_string(), |e| format!("{:+.3} m", e.x_m)),
                self.frames,
                self.valid,
                self.latency_ms,
            );
            (self.frames, self.valid) = (0, 0);
            self.tags.clear();
            self.next_s += 1.0;
        }
    }

    /// `--check`'s verdict, with the command to run next.
    pub fn verdict(&self, next: &str) -> Option<Result<String, String>> {
        self.check.as_ref().map(|c| c.verdict(next))
    }
}
