//! The loop as one sans-io session, modelled on quinn-proto's connection:
//! the caller hands it what happened (`handle_*`) with its own clock's
//! time, and polls it for what to do (`poll_command`) and for what to
//! record (`poll_event`). `sim`, `compare`, `sweep`, `demo` and `live` all
//! drive a [`LoopSession`]; they differ in their clock, their frame source
//! and their cart.
//!
//! Inside, a [`ControlStep`] (observer, controller, supervisor) does the
//! work; the session turns its outcomes into events in the order they
//! happened:
//! - [`LoopEvent::Reading`] for each reading handed in, and
//!   [`LoopEvent::CartReading`] for each of a cart's own (before the
//!   observer reading it makes, when the session fuses it);
//! - [`LoopEvent::Innovation`] for each of the observer's tests of one,
//!   and [`LoopEvent::Fault`] for each sensor dropped or taken back;
//! - [`LoopEvent::Command`] for each tick's command (with the estimate it
//!   acted on), or [`LoopEvent::Stopped`] once, when the motors must stop.
//!
//! A caller drains [`LoopSession::poll_event`] after each handle (a
//! recording keeps what it wants, the rest is dropped): the queue holds
//! only what has not been polled yet.

use std::collections::VecDeque;

use crate::cart::ReadingKind;
use crate::controller::Controller;
use crate::error::Result;
use crate::faults::{FaultEvent, Innovation};
use crate::observer::{Observer, Reading, SensorReading};
use crate::plant::Plant;
use crate::safety::StopReason;
use crate::step::{ControlOutput, ControlStep, StepConfig, Tick};

/// What the session did, for a recording, a log or a live view.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopEvent {
    /// A reading handed in.
    Reading {
        /// The reading, stamped with the time it describes.
        reading: SensorReading,
        /// When it arrived, on the caller's clock, s.
        arrived_s: f64,
    },
    /// A reading of the cart's own sensors, on the caller's clock.
    CartReading {
        /// What was measured.
        kind: ReadingKind,
        /// When it was sampled (the driver's best estimate), s.
        t_s: f64,
        /// When it arrived, s.
        arrived_s: f64,
    },
    /// The observer's test of one channel of a reading.
    Innovation(Innovation),
    /// A sensor dropped or taken back.
    Fault(FaultEvent),
    /// A tick's command and the estimate it acted on.
    Command(ControlOutput),
    /// The motors stopped; every later tick stops them too.
    Stopped {
        /// The tick that stopped them, s.
        t_s: f64,
        /// Why.
        reason: StopReason,
    },
}

/// The control loop's state machine: readings and ticks in, commands and
/// events out. See the module documentation.
#[derive(Debug)]
pub struct LoopSession {
    step: ControlStep,
    command: Option<Tick>,
    events: VecDeque<LoopEvent>,
    /// Whether the stop has been told as an event.
    stop_told: bool,
    /// The cart encoder's step, m, when its readings are fused.
    encoder_step_m: Option<f64>,
}

impl LoopSession {
    /// A session for `plant` with `controller`, armed at `t0_s` (the
    /// watchdog counts from there).
    pub fn new(plant: Plant, controller: Box<dyn Controller>, cfg: &StepConfig, t0_s: f64) -> Result<Self> {
        Ok(Self { step: ControlStep::new(plant, controller, cfg, t0_s)?, command: None, events: VecDeque::new(), stop_told: false, encoder_step_m: None })
    }

    /// Fuses the cart encoder's readings, of `step_m` a count, into the
    /// estimate (a push shows there at once, long before the camera's
    /// frame of it arrives). Without this they are only told as events, as
    /// the cart's angle sensor and battery always are: a 1° angle sensor is
    /// recorded beside the camera, not fused with it.
    pub fn fuse_encoder(mut self, step_m: f64) -> Self {
        self.encoder_step_m = Some(step_m);
        self
    }

    /// A reading of the cart's own sensors, sampled at `t_s` (give or take
    /// `t_std_s`, RMS) and arrived at `arrived_s`. It is told as an event,
    /// and an encoder's is then handed to the observer as
    /// [`Self::handle_reading`] does, when the session fuses it.
    pub fn handle_cart_reading(&mut self, kind: ReadingKind, t_s: f64, t_std_s: f64, arrived_s: f64) -> Result<()> {
        self.events.push_back(LoopEvent::CartReading { kind, t_s, arrived_s });
        match (kind, self.encoder_step_m) {
            (ReadingKind::Encoder { x_m }, Some(step_m)) => self.handle_reading(SensorReading::within(t_s, t_std_s, Reading::Encoder { x_m, step_m }), arrived_s),
            _ => Ok(()),
        }
    }

    /// A reading that arrived at `arrived_s`, describing the time in its
    /// stamp. An invalid reading (NaN, negative noise) is an error, is not
    /// applied and gives no event.
    pub fn handle_reading(&mut self, reading: SensorReading, arrived_s: f64) -> Result<()> {
        self.step.on_measurement(reading, arrived_s)?;
        self.events.push_back(LoopEvent::Reading { reading, arrived_s });
        self.take_observed();
        Ok(())
    }

    /// The control tick at `now_s`: the command for the cart (or the stop)
    /// is then ready in [`Self::poll_command`], and told as an event.
    pub fn handle_timeout(&mut self, now_s: f64) {
        let tick = self.step.on_tick(now_s);
        self.take_observed();
        match &tick {
            Tick::Command(out) => self.events.push_back(LoopEvent::Command(*out)),
            Tick::Stop(reason) if !self.stop_told => {
                self.stop_told = true;
                self.events.push_back(LoopEvent::Stopped { t_s: now_s, reason: reason.clone() });
            }
            Tick::Stop(_) => {}
        }
        self.command = Some(tick);
    }

    /// What the last tick asks of the cart, once: a force (with the
    /// velocity to compensate a motor's back-EMF at), or the stop.
    pub fn poll_command(&mut self) -> Option<Tick> {
        self.command.take()
    }

    /// The next thing that happened, oldest first.
    pub fn poll_event(&mut self) -> Option<LoopEvent> {
        self.events.pop_front()
    }

    /// Stops for an outside reason (signal, error, end of stream,
    /// duration), unless already stopped; returns the reason in force.
    pub fn trip(&mut self, reason: StopReason) -> &StopReason {
        self.step.trip(reason)
    }

    /// The cart's motor drive as its driver sees it: see
    /// [`ControlStep::set_drive`].
    pub fn set_drive(&mut self, drive: Option<crate::plant::MotorDrive>) {
        self.step.set_drive(drive);
    }

    /// The reason, once stopped.
    pub fn stopped(&self) -> Option<&StopReason> {
        self.step.stopped()
    }

    /// The observer (for its statistics and estimates).
    pub fn observer(&self) -> &Observer {
        self.step.observer()
    }

    /// The observer's tests and faults since the last handle, as events.
    fn take_observed(&mut self) {
        let observer = self.step.observer_mut();
        let innovations = observer.take_innovations();
        let faults = observer.take_events();
        self.events.extend(innovations.into_iter().map(LoopEvent::Innovation));
        self.events.extend(faults.into_iter().map(LoopEvent::Fault));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
    use crate::observer::Reading;
    use crate::plant::{Params, State};
    use crate::safety::SafetyConfig;

    fn session() -> LoopSession {
        let pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let cfg = StepConfig { safety: SafetyConfig { theta_limit_rad: 0.5, ..SafetyConfig::default() }, ..StepConfig::default() };
        LoopSession::new(Plant::new(Params::paper()).unwrap(), Box::new(pd), &cfg, 0.0).unwrap()
    }

    fn events(s: &mut LoopSession) -> Vec<LoopEvent> {
        std::iter::from_fn(|| s.poll_event()).collect()
    }

    #[test]
    fn a_reading_then_a_tick_give_their_events_in_order_and_one_command() {
        let mut s = session();
        // the whole state starts the estimate; a frame 10 ms on is tested against it
        s.handle_reading(SensorReading::at(0.0, Reading::FullState(State::at_angle(0.05))), 0.0).unwrap();
        let frame = Reading::Camera { theta_rad: 0.05, x_m: Some(0.0), theta_var_rad2: 1e-8, x_var_m2: 1e-8, theta_x_cov: 0.0 };
        s.handle_reading(SensorReading::at(0.01, frame), 0.04).unwrap();
        s.handle_timeout(0.04);
        let ev = events(&mut s);
        assert!(matches!(ev.first(), Some(LoopEvent::Reading { arrived_s, .. }) if *arrived_s == 0.0), "{ev:?}");
        assert!(matches!(ev.get(1), Some(LoopEvent::Reading { reading, arrived_s }) if reading.t_s == 0.01 && *arrived_s == 0.04), "{ev:?}");
        assert!(ev.iter().skip(2).any(|e| matches!(e, LoopEvent::Innovation(i) if i.t_s == 0.01)), "the frame's test, after it: {ev:?}");
        let Some(LoopEvent::Command(out)) = ev.last() else { panic!("{ev:?}") };
        // 0.05 rad forward: the PD pushes the cart under it
        assert!(out.command.force_n > 1.0, "{out:?}");
        assert_eq!(s.poll_command(), Some(Tick::Command(*out)));
        assert_eq!(s.poll_command(), None, "a command is polled once");
        assert!(events(&mut s).is_empty());
    }

    #[test]
    fn the_stop_is_one_event_and_every_later_tick_stops() {
        let mut s = session();
        s.handle_reading(SensorReading::at(0.01, Reading::FullState(State::at_angle(0.8))), 0.01).unwrap();
        s.handle_timeout(0.01);
        s.handle_timeout(0.02);
        let stops: Vec<_> = events(&mut s).into_iter().filter(|e| matches!(e, LoopEvent::Stopped { .. })).collect();
        assert_eq!(stops.len(), 1, "{stops:?}");
        assert!(matches!(&stops[0], LoopEvent::Stopped { t_s, reason: StopReason::ThetaLimit { .. } } if *t_s == 0.01), "{stops:?}");
        assert!(matches!(s.poll_command(), Some(Tick::Stop(StopReason::ThetaLimit { .. }))));
    }

    #[test]
    fn a_cart_reading_is_told_and_only_a_fused_encoder_reaches_the_observer() {
        let angle = ReadingKind::AngleSensor { theta_rad: 0.3 };
        let encoder = ReadingKind::Encoder { x_m: 0.01 };
        for fused in [false, true] {
            let s = session();
            let mut s = if fused { s.fuse_encoder(1e-4) } else { s };
            s.handle_reading(SensorReading::at(0.0, Reading::FullState(State::at_angle(0.0))), 0.0).unwrap();
            events(&mut s);
            s.handle_cart_reading(angle, 0.01, 0.0, 0.02).unwrap();
            s.handle_cart_reading(encoder, 0.015, 0.005, 0.03).unwrap();
            let ev = events(&mut s);
            assert_eq!(ev[0], LoopEvent::CartReading { kind: angle, t_s: 0.01, arrived_s: 0.02 });
            assert_eq!(ev[1], LoopEvent::CartReading { kind: encoder, t_s: 0.015, arrived_s: 0.03 });
            let reading = SensorReading::within(0.015, 0.005, Reading::Encoder { x_m: 0.01, step_m: 1e-4 });
            let observed = ev.iter().any(|e| matches!(e, LoopEvent::Reading { reading: r, .. } if *r == reading));
            assert_eq!(observed, fused, "{ev:?}");
            // the angle sensor's 0.3 rad never reaches the estimate
            s.handle_timeout(0.03);
            let Some(Tick::Command(out)) = s.poll_command() else { panic!() };
            assert!(out.estimate.unwrap().state.theta_rad.abs() < 0.01, "{out:?}");
        }
    }

    #[test]
    fn a_bad_reading_is_an_error_and_no_event() {
        let mut s = session();
        let bad = SensorReading::at(f64::NAN, Reading::FullState(State::at_angle(0.0)));
        assert!(s.handle_reading(bad, 0.0).is_err());
        assert!(events(&mut s).is_empty());
    }
}
