//! The simulator, driven in real time: each call integrates the plant from
//! the previous call's wall-clock time to now.

use std::time::{Duration, Instant};

use pendulum_control::cart::{Cart, CartReading, ReadingKind};
use pendulum_control::plant::{Params, Plant, State};

/// The `paper` plant, integrated in real time; its encoder is exact.
pub struct SimCart {
    plant: Plant,
    state: State,
    force_n: f64,
    last: Option<Instant>,
}

impl SimCart {
    /// The `paper` plant, upright, at rest.
    pub fn new() -> Self {
        Self { plant: Plant { params: Params::paper() }, state: State::default(), force_n: 0.0, last: None }
    }

    fn advance(&mut self) -> Instant {
        let now = Instant::now();
        if let Some(t0) = self.last {
            let mut left = (now - t0).as_secs_f64();
            while left > 0.0 {
                let dt = left.min(1e-3);
                self.state = self.plant.rk4_step(&self.state, self.force_n, dt);
                left -= dt;
            }
        }
        self.last = Some(now);
        now
    }
}

impl Cart for SimCart {
    fn name(&self) -> &str {
        "sim"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        self.advance();
        Ok(())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        self.advance();
        self.force_n = force_n;
        Ok(())
    }
    /// One encoder reading, at the time of the call.
    fn readings(&mut self) -> pendulum_control::Result<Vec<CartReading>> {
        let t = self.advance();
        Ok(vec![CartReading { kind: ReadingKind::Encoder { x_m: self.state.x_m }, t, t_uncertainty: Duration::ZERO }])
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        self.advance();
        self.force_n = 0.0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_cart_runs_in_real_time() {
        let mut c = SimCart::new();
        c.connect().unwrap();
        c.command(2.0).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let r = c.readings().unwrap();
        let ReadingKind::Encoder { x_m } = r[0].kind else { panic!("{r:?}") };
        assert!(x_m > 0.0, "the force moved the cart: {x_m}");
    }
}
