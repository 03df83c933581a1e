//! The NXT driver against the simulated brick of `tests/common/nxt_brick.rs`
//! over a real pseudo-terminal.

use super::nxt_brick::{spawn, BrickConfig, BrickLog, Received};
use super::*;
use crate::carts::pty;

fn options(query: &str) -> NxtOptions {
    let mut s = Spec::parse("nxt", &format!("/dev/null{query}")).unwrap();
    NxtOptions::from_spec(&mut s).unwrap()
}

fn start(cfg: BrickConfig, query: &str) -> (NxtCart, BrickLog, std::fs::File) {
    let (master, name, slave) = pty();
    let log = spawn(master, cfg);
    (NxtCart::open(&name, options(query)).unwrap(), log, slave)
}

/// Takes readings until `enough` holds; a deadline only bounds a failure.
fn collect(cart: &mut NxtCart, enough: impl Fn(&[CartReading]) -> bool) -> Vec<CartReading> {
    let mut all = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !enough(&all) {
        all.extend(cart.readings().unwrap());
        assert!(Instant::now() < deadline, "not enough readings: {all:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
    all
}

fn angles(r: &[CartReading]) -> Vec<f64> {
    r.iter().filter_map(|r| if let ReadingKind::AngleSensor { theta_rad } = r.kind { Some(theta_rad) } else { None }).collect()
}

fn positions(r: &[CartReading]) -> Vec<f64> {
    r.iter().filter_map(|r| if let ReadingKind::Encoder { x_m } = r.kind { Some(x_m) } else { None }).collect()
}

fn output_states(log: &[Received]) -> Vec<(bool, u8, OutputState)> {
    log.iter().filter(|r| r.opcode() == nxt::SET_OUTPUT_STATE).map(|r| {
        let (port, st) = nxt::parse_set_output_state(&r.telegram).unwrap();
        (r.wants_reply(), port, st)
    }).collect()
}

/// The run ends with the confirmed brake, one per motor, and nothing runs after the first brake.
fn assert_ends_braking(log: &[Received]) {
    let last: Vec<&Received> = log.iter().rev().take(2).collect();
    for r in &last {
        assert_eq!(r.telegram, nxt::set_output_state(r.telegram[2], &OutputState::brake(), true)[2..], "{:02X?}", r.telegram);
        assert_eq!(r.telegram[3..8], [0x00, 0x07, 0x01, 0x00, 0x20], "power 0, ON|BRAKE|REGULATED, speed regulation, turn 0, RUNNING");
        assert_eq!(r.status, Some(0));
    }
    let ports: Vec<u8> = last.iter().map(|r| r.telegram[2]).collect();
    assert!(ports.contains(&0) && ports.contains(&1), "both motors: {ports:?}");
    let states = output_states(log);
    let first_brake = states.iter().position(|(_, _, s)| s.is_brake()).expect("a brake");
    assert!(states[first_brake..].iter().all(|(_, _, s)| s.is_brake()), "nothing ran after the brake");
}

#[test]
fn motor_commands_ask_for_no_reply_and_the_stop_brakes() {
    let (mut cart, log, _slave) = start(BrickConfig { turnaround: Duration::from_millis(30), ..BrickConfig::default() }, "");
    cart.connect().unwrap();
    // 60 commands handed over back to back: none waits on the 30 ms link
    for i in 0..60 {
        cart.command(i as f64 * 0.1).unwrap();
    }
    let want = force_to_percent(5.9, 0.0).round() as i8;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !output_states(&log.lock().unwrap()).iter().any(|(_, _, s)| s.power == want) {
        assert!(Instant::now() < deadline, "the newest command never arrived");
        std::thread::sleep(Duration::from_millis(5));
    }
    cart.stop().unwrap();
    let log = log.lock().unwrap().clone();
    let states = output_states(&log);
    let running: Vec<_> = states.iter().filter(|(_, _, s)| !s.is_brake()).collect();
    assert!(!running.is_empty());
    for (reply, _, s) in &running {
        assert!(!reply, "a motor command asked for a reply");
        assert_eq!(*s, OutputState::run(s.power), "unregulated, braked PWM, running");
    }
    // each command is written at once, by the caller, whatever the sensor
    // thread is doing: one telegram per command and motor, in order
    assert_eq!(running.len(), 2 * 60, "{} telegrams for 60 commands", running.len());
    let powers: Vec<i8> = running.iter().map(|(_, _, s)| s.power).collect();
    assert!(powers.windows(2).all(|w| w[0] <= w[1]), "an older command went out after a newer one: {powers:?}");
    assert_eq!(powers.last(), Some(&want), "the newest command went out last");
    // the immediate brake (no reply) came before the confirmed one
    assert!(states.iter().any(|(reply, _, s)| !reply && s.is_brake()));
    assert_ends_braking(&log);
    cart.stop().unwrap();
    assert_ends_braking(&log);
}

#[test]
fn coast_only_when_asked() {
    let (mut cart, log, _slave) = start(BrickConfig::default(), "?stop=coast&angle=none");
    cart.connect().unwrap();
    cart.stop().unwrap();
    let last = log.lock().unwrap().last().cloned().unwrap();
    assert_eq!(nxt::parse_set_output_state(&last.telegram).unwrap().1, OutputState::coast());
}

#[test]
fn reads_succeed_on_fast_and_slow_links() {
    // a fast link polling every 1 ms into a (slowed) 20 ms I²C transaction
    // meets the pending window (30 pending polls take ≥ 30 ms, so it is waited
    // out); USB-fast and Bluetooth-slow links at the default period
    for (turnaround_ms, i2c_ms, query) in [(0, 20, "?poll_ms=1"), (0, 5, ""), (30, 5, "")] {
        let cfg = BrickConfig { turnaround: Duration::from_millis(turnaround_ms), i2c_transaction: Duration::from_millis(i2c_ms), ..BrickConfig::default() };
        let (mut cart, log, _slave) = start(cfg, query);
        let t0 = Instant::now();
        cart.connect().unwrap();
        cart.command(5.0).unwrap();
        let r = collect(&mut cart, |r| angles(r).len() >= 8 && positions(r).iter().any(|x| *x > 0.0));
        let a = angles(&r);
        assert!(a.iter().all(|a| (a.to_degrees() - 91.0).abs() < 1e-9), "{a:?}");
        for kind in [0, 1] {
            let ts: Vec<Instant> = r.iter().filter(|r| matches!(r.kind, ReadingKind::Encoder { .. }) == (kind == 0)).map(|r| r.t).collect();
            assert!(ts.windows(2).all(|w| w[0] < w[1]), "timestamps increase");
            assert!(ts.iter().all(|t| *t > t0 && *t <= Instant::now()));
        }
        cart.stop().unwrap();
        let log = log.lock().unwrap().clone();
        // the firmware's rules were kept: settled before the first LSWRITE, and
        // every LSREAD right after an LSGETSTATUS
        assert!(log.iter().all(|r| r.status != Some(nxt::STATUS_NOT_READY)), "an LSWRITE before the port settled");
        let first_write = log.iter().position(|r| r.opcode() == nxt::LS_WRITE).unwrap();
        assert!(log[..first_write].iter().any(|r| r.opcode() == nxt::GET_INPUT_VALUES));
        for (i, _) in log.iter().enumerate().filter(|(_, r)| r.opcode() == nxt::LS_READ) {
            assert_eq!(log[i - 1].opcode(), nxt::LS_GET_STATUS, "LSREAD without LSGETSTATUS before it");
        }
        let pending = log.iter().filter(|r| r.opcode() == nxt::LS_GET_STATUS && r.status == Some(nxt::STATUS_PENDING)).count();
        eprintln!("turnaround {turnaround_ms} ms, I2C {i2c_ms} ms, `{query}`: {} angle readings, {pending} LSGETSTATUS answered pending; {}", a.len(), cart.link_summary().unwrap());
        if i2c_ms == 20 {
            assert!(pending > 0, "the pending window was met and waited out");
        }
        assert_ends_braking(&log);
    }
}

#[test]
fn one_bus_glitch_is_survived() {
    let cfg = BrickConfig { turnaround: Duration::from_millis(5), glitches: vec![2], ..BrickConfig::default() };
    let (mut cart, log, _slave) = start(cfg, "");
    cart.connect().unwrap();
    let r = collect(&mut cart, |r| angles(r).len() >= 6);
    assert!(angles(&r).iter().all(|a| (a.to_degrees() - 91.0).abs() < 1e-9));
    cart.stop().unwrap();
    let errors = log.lock().unwrap().iter().filter(|r| r.status == Some(nxt::STATUS_BUS_ERROR)).count();
    assert!(errors >= 1, "the glitch happened");
    assert!(cart.link_summary().unwrap().contains(" 1 retried reads"), "{}", cart.link_summary().unwrap());
}

#[test]
fn an_error_that_persists_is_one_line_naming_opcode_and_status_with_the_motors_braked() {
    let cfg = BrickConfig { turnaround: Duration::from_millis(2), always: Some((nxt::LS_GET_STATUS, nxt::STATUS_BUS_ERROR)), ..BrickConfig::default() };
    let (mut cart, log, _slave) = start(cfg, "");
    cart.connect().unwrap();
    cart.command(3.0).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let e = loop {
        match cart.readings() {
            Err(e) => break e.to_string(),
            Ok(_) => assert!(Instant::now() < deadline, "the sensor was never declared lost"),
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    assert_eq!(e.lines().count(), 1, "{e}");
    for want in ["0xDD", "communication bus error", "0x0E", "LSGETSTATUS", "after 5 tries", "angle sensor on port 1", "motors braked"] {
        assert!(e.contains(want), "`{want}` in {e}");
    }
    assert!(cart.command(1.0).is_err(), "no command after the fault");
    {
        // the driver braked by itself, before anyone called stop()
        let l = log.lock().unwrap();
        assert!(output_states(&l).last().is_some_and(|(reply, _, s)| !reply && s.is_brake()), "{:?}", output_states(&l).last());
    }
    cart.stop().unwrap();
    assert_ends_braking(&log.lock().unwrap());
}

#[test]
fn a_silent_brick_is_reported() {
    let (_master, name, _slave) = pty();
    let mut cart = NxtCart::open(&name, options("")).unwrap();
    let e = cart.connect().unwrap_err().to_string();
    assert!(e.contains("no reply to opcode 0x06 (GETOUTPUTSTATE)"), "{e}");
}

/// Where the driver takes the velocity for the motor's back-EMF.
#[derive(Debug, Clone, Copy, PartialEq)]
enum BackEmf {
    /// None: the power is the force's voltage alone.
    Uncompensated,
    /// The encoder's last difference ([`Cart::command`], before issue #27).
    Encoder,
    /// The observer's velocity at the tick ([`Cart::command_at_velocity`]).
    Observer,
}

/// Delivered over commanded force at one frequency.
#[derive(Debug, Clone, Copy)]
struct Fidelity {
    hz: f64,
    gain: f64,
    phase_deg: f64,
}

/// Complex amplitude of `f(t)` at `hz` over the samples: least squares on
/// sin, cos and a constant.
fn phasor(samples: &[(f64, f64)], hz: f64) -> (f64, f64) {
    let w = std::f64::consts::TAU * hz;
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Vector3::<f64>::zeros();
    for &(t, y) in samples {
        let a = nalgebra::Vector3::new((w * t).sin(), (w * t).cos(), 1.0);
        ata += a * a.transpose();
        atb += a * y;
    }
    let c = ata.try_inverse().expect("enough samples") * atb;
    (c[0], c[1])
}

/// Drives the NXT driver with F = A·sin(2πft) at 100 Hz for a settling
/// period and then at least 2 s (two periods at 0.5 Hz), against the brick
/// with `turnaround` and the paper's cart-pole (the rod hanging, the NXT
/// pair at 9 V). The loop side is live's: the driver's encoder and angle
/// readings into the observer, its estimate at each tick. Compares the
/// force the brick's motors delivered with the commanded force as sent
/// (held between ticks, as the brick holds it).
fn fidelity(turnaround: Duration, emf: BackEmf, hz: f64, amp: f64) -> Fidelity {
    use pendulum_control::observer::{Observer, ObserverConfig, Reading, SensorReading};
    use pendulum_control::plant::{MotorModel, Params, Plant, State};
    let plant = Plant::new(Params::paper()).unwrap();
    let physics = super::nxt_brick::Physics { plant, motor: MotorModel::nxt_pair(), battery_v: crate::carts::BATTERY_V, initial: State::at_angle(std::f64::consts::PI) };
    let (master, name, _slave) = pty();
    let (_log, delivered) = super::nxt_brick::spawn_with_physics(master, BrickConfig { turnaround, physics: Some(physics), ..BrickConfig::default() });
    let mut cart = NxtCart::open(&name, options("")).unwrap();
    cart.connect().unwrap();
    let mut observer = Observer::new(plant, ObserverConfig::default()).unwrap();
    let t0 = Instant::now();
    let secs = |i: Instant| if i >= t0 { (i - t0).as_secs_f64() } else { -(t0 - i).as_secs_f64() };
    let settle = 1.0 / hz;
    let end = settle + (2.0 / hz).max(2.0);
    let mut commanded = Vec::new();
    let mut theta_last: Option<f64> = None;
    let tick = Duration::from_millis(10);
    let mut next = t0;
    loop {
        let now = Instant::now();
        let t = secs(now);
        if t > end {
            break;
        }
        for r in cart.readings().unwrap() {
            let reading = match r.kind {
                ReadingKind::Encoder { x_m } => Reading::Encoder { x_m, step_m: pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT },
                ReadingKind::AngleSensor { theta_rad } => {
                    // the hanging rod crosses the sensor's ±180°: kept continuous
                    let th = theta_last.map_or(theta_rad, |p| theta_rad + std::f64::consts::TAU * ((p - theta_rad) / std::f64::consts::TAU).round());
                    theta_last = Some(th);
                    Reading::AngleSensor { theta_rad: th, step_rad: 1f64.to_radians() }
                }
            };
            observer.on_reading(SensorReading { t_s: secs(r.t), reading }).unwrap();
        }
        let force = amp * (std::f64::consts::TAU * hz * t).sin();
        observer.on_command(t, force);
        match emf {
            BackEmf::Uncompensated => cart.command_at_velocity(force, 0.0),
            BackEmf::Encoder => cart.command(force),
            // as live does: the velocity halfway through the tick the force is held for
            BackEmf::Observer => cart.command_at_velocity(force, observer.estimate(t + 0.5 * tick.as_secs_f64()).map_or(0.0, |e| e.state.v_m_s)),
        }
        .unwrap();
        commanded.push((t, force));
        next += tick;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    cart.stop().unwrap();
    let steps: Vec<(f64, f64)> = delivered.lock().unwrap().iter().map(|d| (secs(d.at), d.force_n)).filter(|(t, _)| *t >= settle && *t <= end).collect();
    // the command in force at each step's middle, as sent
    let sent: Vec<(f64, f64)> = steps.iter().map(|&(t, _)| (t, commanded.iter().rev().find(|(tc, _)| *tc <= t - 0.5e-3).map_or(0.0, |c| c.1))).collect();
    let (ds, dc) = phasor(&steps.iter().map(|&(t, f)| (t - 0.5e-3, f)).collect::<Vec<_>>(), hz);
    let (cs, cc) = phasor(&sent.iter().map(|&(t, f)| (t - 0.5e-3, f)).collect::<Vec<_>>(), hz);
    let (d, c) = (nalgebra::Complex::new(ds, dc), nalgebra::Complex::new(cs, cc));
    let ratio = d / c;
    Fidelity { hz, gain: ratio.norm(), phase_deg: -ratio.arg().to_degrees() }
}

/// The actuator's fidelity (issue #27): delivered over commanded force for
/// sinusoids of 0.5, 1, 2 and 5 Hz, over an instant link and one that
/// answers each request 30 ms after it arrives, for each source of the
/// back-EMF's velocity. With the observer's velocity the gain is within
/// ±10 % and the phase within 10° at every frequency on both links, and
/// the Bluetooth-timed gain within 5 % of the instant one. The README's
/// table is this test's output (`cargo test --release --locked --bin
/// pendulum actuator_fidelity -- --nocapture`).
#[test]
fn actuator_fidelity() {
    let runs: Vec<(BackEmf, u64)> = [BackEmf::Observer, BackEmf::Encoder, BackEmf::Uncompensated].iter().flat_map(|&e| [0u64, 30].map(|ms| (e, ms))).collect();
    // amplitudes that keep the power under ~75 % with the back-EMF added
    let freqs = [(0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (5.0, 4.0)];
    let handles: Vec<_> = runs
        .iter()
        .map(|&(emf, ms)| std::thread::spawn(move || freqs.map(|(hz, amp)| fidelity(Duration::from_millis(ms), emf, hz, amp))))
        .collect();
    let results: Vec<((BackEmf, u64), [Fidelity; 4])> = runs.iter().copied().zip(handles.into_iter().map(|h| h.join().unwrap())).collect();
    eprintln!("| back-EMF velocity | link | 0.5 Hz | 1 Hz | 2 Hz | 5 Hz |\n|---|---|---|---|---|---|");
    for ((emf, ms), r) in &results {
        let cells: Vec<String> = r.iter().map(|f| format!("{:.3}, {:+.1}°", f.gain, f.phase_deg)).collect();
        eprintln!("| {emf:?} | {} | {} |", if *ms == 0 { "instant".to_string() } else { format!("reply {ms} ms after each request") }, cells.join(" | "));
    }
    let row = |emf: BackEmf, ms: u64| results.iter().find(|((e, m), _)| *e == emf && *m == ms).unwrap().1;
    for ms in [0, 30] {
        for f in row(BackEmf::Observer, ms) {
            assert!((f.gain - 1.0).abs() <= 0.1 && f.phase_deg.abs() <= 10.0, "{ms} ms link, {} Hz: gain {:.3}, phase {:.1}°", f.hz, f.gain, f.phase_deg);
        }
    }
    for (a, b) in row(BackEmf::Observer, 0).iter().zip(row(BackEmf::Observer, 30)) {
        assert!((b.gain / a.gain - 1.0).abs() <= 0.05, "{} Hz: Bluetooth gain {:.3} against {:.3} instant", a.hz, b.gain, a.gain);
    }
    // and the encoder's lagging difference is what issue #27 found
    assert!(row(BackEmf::Encoder, 30).iter().any(|f| f.gain < 0.8), "{:?}", row(BackEmf::Encoder, 30));
}
