//! The simulated rig in real time, for `pendulum live --camera sim --cart sim`.
//!
//! [`LiveRig`] integrates the cart-pole on its own thread against the wall
//! clock (1 ms RK4 steps) under the force the cart was last commanded. Its
//! [`LiveRig::camera`] is a [`FrameSource`] like a real camera: a render
//! thread exposes each frame when its exposure has ended (the state at
//! mid-exposure), and `next_frame` hands it over only once the camera's
//! latency has passed, so the loop sees exactly what a webcam would give it.
//! Its [`LiveRig::cart`] is the matching [`Cart`]. The rod is held at its
//! initial angle until the first command, as a hand lets it go.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use pendulum_control::cart::{Cart, CartReading, ReadingKind};
use pendulum_control::physics::Drive;
use pendulum_control::plant::{Battery, MotorModel, Plant, State};
use pendulum_control::sim::Disturbance;
use pendulum_vision::rig::Rig;
use pendulum_vision::source::{Frame, FrameSource};

use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::Result;
use pendulum_datasets::rng::Rng;
use crate::camera::{state_at, CameraSim, CameraTiming, MAX_TRANSFER_S};

/// The simulated camera's timing.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveCameraConfig {
    /// Frame rate, Hz (> 0). Default 60.
    pub fps: f64,
    /// Exposure, s (≤ the frame interval). Default 2 ms.
    pub exposure_s: f64,
    /// From mid-exposure to delivery, s: the webcam's latency. Default 40 ms.
    pub latency_s: f64,
    /// Fraction of frames lost, [0, 1). Default 0.
    pub drop_rate: f64,
    /// The camera stops delivering (a stalled USB camera) this many seconds
    /// after the run's start ([`LiveRig::start_run_at`], else the release);
    /// None never. Default None.
    pub freeze_after_s: Option<f64>,
    /// Seed of the drops and the sensor noise. Default 0.
    pub seed: u64,
}

impl Default for LiveCameraConfig {
    fn default() -> Self {
        Self { fps: 60.0, exposure_s: 0.002, latency_s: 0.04, drop_rate: 0.0, freeze_after_s: None, seed: 0 }
    }
}

impl LiveCameraConfig {
    /// Checks every field: finite, in range.
    pub fn validate(&self) -> Result<()> {
        let check = |field, value: f64, allowed, ok| pendulum_limits::check("simulated camera", field, value, allowed, ok);
        check("fps", self.fps, "(0, ∞) Hz", self.fps > 0.0 && self.fps.is_finite())?;
        check("exposure_s", self.exposure_s, "[0, the frame interval] s", self.exposure_s >= 0.0 && self.exposure_s <= 1.0 / self.fps)?;
        check("latency_s", self.latency_s, "[half the exposure, 0.4] s", self.latency_s >= 0.5 * self.exposure_s && self.latency_s <= MAX_TRANSFER_S)?;
        check("drop_rate", self.drop_rate, "[0, 1)", (0.0..1.0).contains(&self.drop_rate))?;
        if let Some(f) = self.freeze_after_s {
            check("freeze_after_s", f, "[0, ∞) s", f >= 0.0 && f.is_finite())?;
        }
        Ok(())
    }
}

/// Physics states kept for the camera, s.
const HISTORY_S: f64 = 1.0;
/// The physics step, s.
const PHYSICS_DT_S: f64 = 1e-3;

struct Physics {
    /// The plant under the drives the cart set, each from its wall time
    /// on (s from t0): a step that a command falls inside is split there,
    /// so a command acts when it was sent, not from the physics' last
    /// whole step (up to 1 ms early). The simulator steps the same.
    core: pendulum_control::physics::Physics,
    /// When the rod was let go (s from t0).
    released_at: Option<f64>,
    /// When the run started (s from t0; [`LiveRig::start_run`], else the
    /// release): the disturbances and the camera's stall count from here.
    started_at: Option<f64>,
    /// A hand holds the rod at its initial angle; only the cart moves.
    hold_rod: bool,
    disturbances: Vec<Disturbance>,
    history: VecDeque<(f64, State)>,
}

struct Shared {
    t0: Instant,
    physics: Mutex<Physics>,
    stop: AtomicBool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Physics> {
        self.physics.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The drive from now on, s from t0 (and the rod let go, if `release`).
    fn set_drive(&self, drive: Drive, release: bool) {
        self.advance();
        let now = self.t0.elapsed().as_secs_f64();
        let mut p = self.lock();
        p.core.set_drive_at(now, drive);
        if release && p.released_at.is_none() {
            p.released_at = Some(now);
            p.started_at.get_or_insert(now);
        }
    }

    /// The state at the wall clock: integrated to the last whole step, and
    /// carried the rest of the way (under 1 ms) at its rates.
    fn state_now(&self) -> State {
        self.advance();
        let now = self.t0.elapsed().as_secs_f64();
        let p = self.lock();
        let (s, dt) = (p.core.state(), (now - p.core.t_s()).max(0.0));
        if p.released_at.is_none() {
            return s;
        }
        let omega = if p.hold_rod { 0.0 } else { s.omega_rad_s };
        State { x_m: s.x_m + s.v_m_s * dt, theta_rad: s.theta_rad + omega * dt, ..s }
    }

    /// Integrates up to the wall clock.
    fn advance(&self) {
        let now = self.t0.elapsed().as_secs_f64();
        let mut p = self.lock();
        while p.core.t_s() + PHYSICS_DT_S <= now {
            let t = p.core.t_s();
            let push: f64 = match p.started_at.filter(|_| p.released_at.is_some()) {
                Some(r) => p.disturbances.iter().map(|d| d.force_n(t - r, PHYSICS_DT_S)).sum(),
                None => 0.0,
            };
            let (hold_rod, released) = (p.hold_rod, p.released_at.is_some());
            p.core.step(t, PHYSICS_DT_S, push, hold_rod, released);
            let entry = (p.core.t_s(), p.core.state());
            p.history.push_back(entry);
            while p.history.front().is_some_and(|h| h.0 < entry.0 - HISTORY_S) {
                p.history.pop_front();
            }
        }
    }
}

/// The simulated rig: the plant on its own thread, with a camera and a cart.
pub struct LiveRig {
    shared: Arc<Shared>,
    physics: Option<std::thread::JoinHandle<()>>,
}

impl LiveRig {
    /// Starts the physics thread: `plant` from `initial`, held until the
    /// first command; `disturbances` act at their times after the run's
    /// start ([`LiveRig::start_run_at`], else the release).
    /// With `hold_rod` a hand keeps the rod at its initial angle throughout
    /// (for timing the camera against the encoder with the cart moving).
    pub fn start(plant: Plant, initial: State, disturbances: Vec<Disturbance>, hold_rod: bool) -> Self {
        let core = pendulum_control::physics::Physics::new(plant, initial, 0.0, 1.0);
        let physics = Physics { core, released_at: None, started_at: None, hold_rod, disturbances, history: VecDeque::from([(0.0, initial)]) };
        let shared = Arc::new(Shared { t0: Instant::now(), physics: Mutex::new(physics), stop: AtomicBool::new(false) });
        let s = shared.clone();
        let handle = std::thread::spawn(move || {
            while !s.stop.load(Ordering::Relaxed) {
                s.advance();
                std::thread::sleep(Duration::from_micros(500));
            }
        });
        Self { shared, physics: Some(handle) }
    }

    /// Lets the plant go now, with no command: for a recording with the
    /// motors off (a free swing).
    pub fn release(&self) {
        self.shared.advance();
        let now = self.shared.t0.elapsed().as_secs_f64();
        let mut p = self.shared.lock();
        p.released_at.get_or_insert(now);
        p.started_at.get_or_insert(now);
    }

    /// The run starts at `t_s` (s from [`LiveRig::t0`]; the exposure of the
    /// loop's first frame): the disturbances and the camera's stall count
    /// from here (else from the release). Set up before it, while the rod
    /// is held, takes what time it takes.
    pub fn start_run_at(&self, t_s: f64) {
        self.shared.lock().started_at.get_or_insert(t_s);
    }

    /// The instant the rig's time counts from.
    pub fn t0(&self) -> Instant {
        self.shared.t0
    }

    /// The true states since `after_s` (s from [`LiveRig::t0`]), ms apart.
    pub fn truth_since(&self, after_s: f64) -> Vec<(f64, State)> {
        self.shared.lock().history.iter().filter(|h| h.0 > after_s).copied().collect()
    }

    /// The true state at `t_s` (s from [`LiveRig::t0`], within the last
    /// second), interpolated as the camera renders it.
    pub fn truth_at(&self, t_s: f64) -> State {
        state_at(&self.shared.lock().history, t_s)
    }

    /// The cart of this rig.
    pub fn cart(&self) -> LiveCart {
        LiveCart { shared: self.shared.clone(), stopped: false }
    }

    /// The rig's motors, for a simulated motor controller (a brick) that
    /// drives them by voltage and reads the true state back.
    pub fn motors(&self) -> RigMotors {
        RigMotors { shared: self.shared.clone() }
    }

    /// The camera of this rig, rendering `rig`'s view: the simulator's
    /// camera ([`CameraSim`], its motion blur included) against the wall
    /// clock.
    pub fn camera(&self, rig: &Rig, cfg: LiveCameraConfig) -> Result<LiveCamera> {
        cfg.validate()?;
        let effects = ImageEffects { exposure_s: cfg.exposure_s, ..ImageEffects::default() };
        // the latency is from mid-exposure, the transfer from the exposure's end
        let timing = CameraTiming { fps: cfg.fps, transfer_s: cfg.latency_s - 0.5 * cfg.exposure_s, drop_rate: cfg.drop_rate, ..CameraTiming::default() };
        let mut camera = CameraSim::new(rig, effects, timing, Rng::new(cfg.seed, 0x11fe), false)?;
        let queue = Arc::new((Mutex::new(VecDeque::new()), Condvar::new()));
        let (q, shared, stop) = (queue.clone(), self.shared.clone(), Arc::new(AtomicBool::new(false)));
        let stop_render = stop.clone();
        let freeze_after_s = cfg.freeze_after_s;
        let handle = std::thread::spawn(move || render_loop(&shared, &mut camera, freeze_after_s, &q, &stop_render));
        Ok(LiveCamera { queue, stop, render: Some(handle), index: 0 })
    }
}

impl Drop for LiveRig {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.physics.take() {
            let _ = h.join();
        }
    }
}

type Queue = (Mutex<VecDeque<(Instant, Frame)>>, Condvar);

/// Exposes each frame once its exposure has ended on the wall clock and
/// queues it for delivery when the camera has it ready (mid-exposure plus
/// the latency), unless it is lost or the camera has stalled.
fn render_loop(shared: &Shared, camera: &mut CameraSim, freeze_after_s: Option<f64>, queue: &Queue, stop: &AtomicBool) {
    let mut delivered = 0usize;
    let fps = camera.timing().fps;
    for k in 0usize.. {
        if stop.load(Ordering::Relaxed) || shared.stop.load(Ordering::Relaxed) {
            return;
        }
        let start = k as f64 / fps;
        let end = camera.exposed_by_s(k);
        let wait = end + PHYSICS_DT_S - shared.t0.elapsed().as_secs_f64();
        if wait > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(wait));
        }
        shared.advance();
        // the stall counts from the run's start, as the disturbances do
        let (started_at, window) = {
            let p = shared.lock();
            // the states around the exposure, out of the lock while it renders
            let window: VecDeque<(f64, State)> = p.history.iter().filter(|h| h.0 >= start - 2.0 * PHYSICS_DT_S && h.0 <= end + 2.0 * PHYSICS_DT_S).copied().collect();
            (p.started_at, window)
        };
        let mid = camera.mid_exposure_s(k);
        if freeze_after_s.is_some_and(|f| started_at.is_some_and(|r| mid - r > f)) {
            continue;
        }
        let Some(e) = camera.expose(k, &|t| state_at(&window, t)) else { continue };
        let deliver_at = shared.t0 + Duration::from_secs_f64(e.ready_s);
        let (lock, ready) = queue;
        let mut q = lock.lock().unwrap_or_else(|p| p.into_inner());
        // stamped with the delivery order; the loop puts its own time on it
        q.push_back((deliver_at, Frame { index: delivered, ..e.frame }));
        delivered += 1;
        ready.notify_all();
    }
}

/// The simulated camera: frames arrive after the configured latency.
pub struct LiveCamera {
    queue: Arc<Queue>,
    stop: Arc<AtomicBool>,
    render: Option<std::thread::JoinHandle<()>>,
    index: usize,
}

impl FrameSource for LiveCamera {
    /// Its frames carry capture stamps: the true mid-exposure on the rig's clock.
    fn capture_stamped(&self) -> bool {
        true
    }

    /// Blocks until the next frame is due. Its `t_s` is the true
    /// mid-exposure on the rig's clock, a capture stamp (as a V4L2 buffer
    /// time is): `live` uses it only to remove the delivery jitter.
    fn next_frame(&mut self) -> Option<pendulum_vision::Result<Frame>> {
        let (lock, ready) = &*self.queue;
        let mut q = lock.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some(&(due, _)) = q.front() {
                let now = Instant::now();
                if due <= now {
                    let (_, mut f) = q.pop_front()?;
                    f.index = self.index;
                    self.index += 1;
                    return Some(Ok(f));
                }
                q = ready.wait_timeout(q, due - now).unwrap_or_else(|p| p.into_inner()).0;
            } else {
                if self.render.as_ref().is_none_or(|h| h.is_finished()) {
                    return None;
                }
                q = ready.wait_timeout(q, Duration::from_millis(50)).unwrap_or_else(|p| p.into_inner()).0;
            }
        }
    }
}

impl Drop for LiveCamera {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.render.take() {
            let _ = h.join();
        }
    }
}

/// The rig's cart: a command sets the force from now on. The encoder
/// reports the true x in NXT counts (0.49 mm).
pub struct LiveCart {
    shared: Arc<Shared>,
    stopped: bool,
}

impl Cart for LiveCart {
    fn name(&self) -> &str {
        "sim"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        Ok(())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        let f = if self.stopped { 0.0 } else { force_n };
        self.shared.set_drive(Drive::Force(f), true);
        Ok(())
    }
    /// One encoder reading, at the time of the call.
    fn readings(&mut self) -> pendulum_control::Result<Vec<CartReading>> {
        let step = pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT;
        let x_m = pendulum_control::sensor::quantise(self.shared.state_now().x_m, step);
        Ok(vec![CartReading { kind: ReadingKind::Encoder { x_m }, t: Instant::now(), t_uncertainty: Duration::ZERO }])
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        self.stopped = true;
        self.shared.set_drive(Drive::Force(0.0), false);
        Ok(())
    }
}

/// The rig's motors as a simulated motor controller sees them: a terminal
/// voltage set from a given moment on (the rod is let go when they first
/// run), and the true state now.
#[derive(Clone)]
pub struct RigMotors {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for RigMotors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RigMotors")
    }
}

impl RigMotors {
    /// From now on the motors (`model`: all driven motors together) get
    /// `duty` (±1) of `battery` by PWM, its internal resistance shared
    /// between them ([`Battery::source_ohm`]). The first duty that is not
    /// 0 lets the rod go (a driver brakes while it connects).
    pub fn set_pwm(&self, model: &MotorModel, battery: &Battery, duty: f64) {
        let duty = if duty.is_finite() { duty } else { 0.0 };
        let (model, volts) = (*model, battery.open_v * duty);
        self.shared.set_drive(Drive::Motors { model, volts, source_ohm: battery.source_ohm(&model, duty) }, volts != 0.0);
    }

    /// From now on the motors are braked: shorted, drawing nothing from
    /// the battery.
    pub fn brake(&self, model: &MotorModel) {
        self.shared.set_drive(Drive::Motors { model: *model, volts: 0.0, source_ohm: 0.0 }, false);
    }

    /// From now on the motors float: no force.
    pub fn float(&self) {
        self.shared.set_drive(Drive::Floating, false);
    }

    /// The true state, integrated to now.
    pub fn state(&self) -> State {
        self.shared.state_now()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_control::plant::Params;

    #[test]
    fn the_cart_alone_moves_in_real_time_under_its_command() {
        // as `--cart sim` uses it: the rig dropped, the cart integrating on each call
        let mut cart = LiveRig::start(Plant::new(Params::paper()).unwrap(), State::default(), vec![], false).cart();
        cart.connect().unwrap();
        cart.command(2.0).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let r = cart.readings().unwrap();
        let ReadingKind::Encoder { x_m } = r[0].kind else { panic!("{r:?}") };
        assert!(x_m > 0.0, "the force moved the cart: {x_m}");
    }

    #[test]
    fn frames_arrive_after_the_latency_with_the_state_at_mid_exposure() {
        let rig = pendulum_datasets::presets::loop_rig();
        let live = LiveRig::start(Plant::new(Params::paper()).unwrap(), State::at_angle(0.05), vec![], false);
        let mut cart = live.cart();
        cart.command(0.0).unwrap(); // release the rod: it falls
        let cfg = LiveCameraConfig { latency_s: 0.05, ..LiveCameraConfig::default() };
        let mut cam = live.camera(&rig, cfg).unwrap();
        let mut tracker = pendulum_vision::tracker::Tracker::new(&rig, pendulum_vision::tracker::TrackerConfig { smoother_lag: 0, ..Default::default() }).unwrap();
        for _ in 0..6 {
            let f = cam.next_frame().unwrap().unwrap();
            let arrived = live.t0().elapsed().as_secs_f64();
            // never early; a loaded machine may be late, so no upper bound here
            assert!(arrived >= f.t_s + 0.05 - 1e-3, "arrived {arrived} for mid-exposure {}", f.t_s);
            let est = tracker.process(&f).unwrap().pop().unwrap();
            let truth = state_at(&live.shared.lock().history, f.t_s);
            assert!(est.valid);
            assert!((est.theta_rad - truth.theta_rad).abs() < 0.2f64.to_radians(), "{} vs {}", est.theta_rad, truth.theta_rad);
        }
        assert!(LiveCameraConfig { drop_rate: 1.0, ..LiveCameraConfig::default() }.validate().is_err());
        assert!(LiveCameraConfig { latency_s: f64::NAN, ..LiveCameraConfig::default() }.validate().is_err());
    }
}
