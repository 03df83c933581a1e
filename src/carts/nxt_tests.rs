//! The NXT driver against the simulated brick (`pendulum_sim::nxt_brick`)
//! over a real pseudo-terminal.

use pendulum_sim::nxt_brick::{self, BrickConfig, BrickLog, Received};
use super::*;
use crate::carts::pty;
use pendulum_control::ControlError;

fn options(query: &str) -> NxtOptions {
    let mut s = Spec::parse("nxt", &format!("/dev/null{query}")).unwrap();
    NxtOptions::from_spec(&mut s).unwrap()
}

fn start(cfg: BrickConfig, query: &str) -> (NxtCart, BrickLog, std::fs::File) {
    let (master, name, slave) = pty().unwrap();
    let log = nxt_brick::spawn(master, cfg).unwrap();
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
    let want = force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), 5.9, 0.0, crate::carts::BATTERY_V).round() as i8;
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
    let err = loop {
        match cart.readings() {
            Err(e) => break e,
            Ok(_) => assert!(Instant::now() < deadline, "the sensor was never declared lost"),
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    // typed: which sensor was lost
    assert!(matches!(&err, ControlError::Cart(CartError::SensorLost { sensor: CartSensor::AngleSensor, .. })), "{err:?}");
    let e = err.to_string();
    assert_eq!(e.lines().count(), 1, "{e}");
    for want in ["0xDD", "communication bus error", "0x0E", "LSGETSTATUS", "after 5 tries", "angle sensor on port 1", "motors braked"] {
        assert!(e.contains(want), "`{want}` in {e}");
    }
    // later calls give the same fault, not a new one
    assert!(matches!(cart.command(1.0), Err(ControlError::Cart(CartError::SensorLost { .. }))), "no command after the fault");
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
    let (_master, name, _slave) = pty().unwrap();
    let mut cart = NxtCart::open(&name, options("")).unwrap();
    let e = cart.connect().unwrap_err().to_string();
    // the first thing connect asks is the battery
    assert!(e.contains("no reply to opcode 0x0B (GETBATTERYLEVEL)"), "{e}");
}

/// The NXT's actuator fidelity (issue #27): [`crate::carts::fidelity`]
/// through this driver, against the brick driving the paper's cart-pole
/// (the rod hanging) through its DC motor model at 9 V, over an instant
/// link and one that answers each request 30 ms after it arrives, and over
/// that link at 7.4 V (the driver reads GETBATTERYLEVEL and scales), and
/// over one whose replies arrive in bursts on a 50 ms grid. The
/// README's table is this test's output (`cargo test --release --locked
/// --bin pendulum actuator_fidelity -- --nocapture`).
#[test]
fn actuator_fidelity_nxt() {
    use crate::carts::fidelity::{check, run_all, Link, Rig, Strict};
    use pendulum_control::plant::{MotorModel, Params, Plant, State};
    let links = [Link::Instant, Link::Bluetooth, Link::BluetoothAt7V4, Link::Bursts];
    let results = run_all(&links, |link| {
        let plant = Plant::new(Params::paper()).unwrap();
        let physics = nxt_brick::Physics { plant, motor: MotorModel::nxt_pair(), initial: State::at_angle(std::f64::consts::PI) };
        let (turnaround, battery_mv, reply_every) = match link {
            Link::Instant => (Duration::ZERO, 9000, None),
            Link::Bluetooth => (Duration::from_millis(30), 9000, None),
            Link::BluetoothAt7V4 => (Duration::from_millis(30), 7400, None),
            Link::Bursts => (Duration::from_millis(30), 9000, Some(Duration::from_millis(50))),
        };
        let (master, name, slave) = pty().unwrap();
        let (_log, delivered) = nxt_brick::spawn_with_physics(master, BrickConfig { turnaround, reply_every, battery_mv, physics: Some(physics), ..BrickConfig::default() }).unwrap();
        let mut cart = NxtCart::open(&name, options("")).unwrap();
        cart.connect().unwrap();
        // the brick's 1 ms steps, at their middles
        let read = move || delivered.lock().unwrap().iter().map(|d| (d.at - Duration::from_micros(500), d.force_n)).collect::<Vec<_>>();
        // the rod's angle comes through the driver, from the HiTechnic sensor
        Rig { cart: Box::new(cart), delivered: Box::new(read), angle: None, keep: Box::new(slave) }
    });
    check("nxt", &results, &links, Strict::Goals);
}

/// A battery the brick reports under 6 V (0 V is what a brick with a bad
/// contact answers) is refused at connect with one line, before any
/// motor telegram; a good one is read again about once a second while the
/// cart runs, and reported as a reading.
#[test]
fn the_battery_is_read_at_connect_and_every_second_and_a_flat_one_refused() {
    for mv in [0u16, 5900] {
        let (mut cart, log, _slave) = start(BrickConfig { battery_mv: mv, ..BrickConfig::default() }, "");
        let err = cart.connect().unwrap_err();
        // typed: what failed, and the voltage read
        assert!(matches!(&err, ControlError::Cart(CartError::Battery { volts, .. }) if (*volts - f64::from(mv) / 1e3).abs() < 1e-9), "{err:?}");
        let e = err.to_string();
        assert!(e.contains(&format!("the battery reads {:.3} V, under the 6 V", f64::from(mv) / 1e3)) && !e.contains('\n'), "{e}");
        assert!(log.lock().unwrap().iter().all(|r| r.opcode() == nxt::GET_BATTERY_LEVEL), "only the battery was asked");
    }
    let (mut cart, log, _slave) = start(BrickConfig { battery_mv: 7400, ..BrickConfig::default() }, "");
    cart.connect().unwrap();
    let volts = |r: &[CartReading]| r.iter().filter_map(|r| if let ReadingKind::Battery { volts } = r.kind { Some(volts) } else { None }).collect::<Vec<_>>();
    let all = collect(&mut cart, |r| volts(r).len() >= 3);
    assert!(volts(&all).iter().all(|&v| v == 7.4), "{:?}", volts(&all));
    cart.command(5.9).unwrap();
    cart.stop().unwrap();
    // the power is the force's voltage as a share of 7.4 V
    let (_, _, st) = output_states(&log.lock().unwrap()).into_iter().find(|(_, _, s)| !s.is_brake()).unwrap();
    assert_eq!(st.power, force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), 5.9, 0.0, 7.4).round() as i8);
    assert!(force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), 5.9, 0.0, 7.4) > force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), 5.9, 0.0, 9.0) * 1.2);
    assert!(cart.link_summary().unwrap().contains("battery 7.400 V"), "{}", cart.link_summary().unwrap());
}
