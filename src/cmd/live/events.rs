//! What the session did, recorded: its events drained into the sinks and
//! the status after each turn.

use anyhow::Result;
use pendulum_control::session::{LoopEvent, LoopSession};
use pendulum_control::step::ControlOutput;
use pendulum_recordings::messages as msg;

use super::driver::Driver;
use super::open::Opened;
use super::sinks::Sinks;
use super::status::Status;

impl Driver {
    /// Records what the session did since the last turn: the cart's
    /// readings, one line per sensor dropped or taken back, the observer's
    /// tests, and each tick's state, command and (simulated) truth.
    pub(super) fn record(&self, o: &Opened, session: &mut LoopSession, sinks: &mut Sinks, status: &mut Status) -> Result<()> {
        let (mut faults, mut innovations, mut ticks) = (Vec::new(), Vec::new(), Vec::new());
        while let Some(event) = session.poll_event() {
            match event {
                LoopEvent::Fault(f) => faults.push(f),
                LoopEvent::Innovation(i) => innovations.push(i),
                LoopEvent::Command(out) => ticks.push(out),
                LoopEvent::CartReading { kind, t_s, .. } => {
                    status.reading(&kind);
                    sinks.cart_reading(t_s, &kind)?;
                }
                // a frame is recorded with its image, after this
                LoopEvent::Reading { .. } | LoopEvent::Stopped { .. } => {}
            }
        }
        sinks.observed(&faults, &innovations)?;
        for out in &ticks {
            let estimate = out.estimate.map(|e| msg::Estimate::observed(&e, self.latency_s * 1e3));
            let sim = o.sim_rig.as_ref().map(|r| (r, self.clock));
            sinks.tick(out.t_s, estimate.as_ref(), (!self.motors_off).then_some(&command_message(o, out)), sim)?;
        }
        Ok(())
    }

}

/// The command as recorded: the force sent, its gains, and the velocity
/// its back-EMF was compensated at when the cart's driver does that.
pub(super) fn command_message(o: &Opened, out: &ControlOutput) -> msg::Command {
    let hold_velocity = out.hold_velocity_m_s.filter(|_| o.cart.compensates_back_emf());
    msg::Command { hold_velocity, delivered: out.delivered(), ..msg::Command::force(out.t_s, out.command.force_n, out.command.gains.map(msg::Gains::from)) }
}

