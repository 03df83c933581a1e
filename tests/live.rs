//! End-to-end: `pendulum live` fed by a real-time GStreamer pipeline of
//! rendered frames, driving the `serial:` protocol against a simulated
//! board on a pseudo-terminal, and every safety stop.
mod common;
use common::*;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};

/// A pseudo-terminal pair: the master side for the fake board, the slave's path for the driver.
fn pty() -> (std::fs::File, String, std::fs::File) {
    let p = pendulum_sim::pty::open(None).expect("openpty");
    (p.master, p.path, p.slave)
}

// the CRC itself is checked against the CRC-8/SMBUS check value in the control crate
use pendulum_control::cart::crc8;

/// A board speaking the documented line protocol; records every body it receives.
fn fake_board(master: std::fs::File, answer: bool) -> Arc<Mutex<Vec<String>>> {
    fake_board_until(master, answer, usize::MAX)
}

/// The same board, falling silent after `replies` answers (a cable pulled mid-run).
fn fake_board_until(master: std::fs::File, answer: bool, replies: usize) -> Arc<Mutex<Vec<String>>> {
    let log = Arc::new(Mutex::new(Vec::new()));
    let l = log.clone();
    std::thread::spawn(move || {
        let mut w = master.try_clone().unwrap();
        let mut r = BufReader::new(master);
        let mut line = String::new();
        let mut counts = 0i64;
        loop {
            line.clear();
            match r.read_line(&mut line) {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
            let t = line.trim();
            let Some(inner) = t.strip_prefix('$') else { continue };
            let Some((body, crc)) = inner.rsplit_once('*') else { continue };
            let ok = u8::from_str_radix(crc, 16).ok() == Some(crc8(body.as_bytes()));
            l.lock().unwrap().push(if ok { body.to_string() } else { format!("BADCRC {body}") });
            if !answer || l.lock().unwrap().len() > replies {
                continue;
            }
            let reply = if !ok {
                "ERR CRC".to_string()
            } else if body == "V" {
                "V fakeboard 1".into()
            } else if let Some(mn) = body.strip_prefix("F ") {
                counts += mn.parse::<i64>().unwrap_or(0).signum();
                "OK F".into()
            } else if body == "E" {
                format!("E {counts} 489")
            } else if let Some(seq) = body.strip_prefix("H ") {
                format!("H {seq}")
            } else if body == "S" {
                "OK S".into()
            } else {
                "ERR ?".into()
            };
            let _ = w.write_all(format!("${reply}*{:02X}\n", crc8(reply.as_bytes())).as_bytes());
        }
    });
    log
}

fn pipeline(frames_dir: &Path) -> String {
    format!(
        "multifilesrc location={}/%05d.png index=0 caps=image/png,framerate=60/1 ! pngdec ! videoconvert ! video/x-raw,format=BGR ! appsink sync=true",
        frames_dir.display()
    )
}

/// A dataset exported as PNG frames; returns (frames dir, rig path, gt path).
fn frames(dir: &Path, preset: &str, motion: Option<&str>, n: &str) -> (std::path::PathBuf, String, std::path::PathBuf) {
    let ds = dir.join(format!("{preset}.mcap"));
    let mut args = vec!["dataset", "generate", "--preset", preset, "--seed", "3", "--frames", n, "-o", ds.to_str().unwrap()];
    if let Some(m) = motion {
        args.extend(["--motion", m]);
    }
    ok(&args);
    let out = dir.join(format!("{preset}/frames/%05d.png"));
    ok(&["dataset", "export", ds.to_str().unwrap(), "--video", out.to_str().unwrap()]);
    let side = dir.join(preset);
    (side.join("frames"), side.join("rig.toml").to_str().unwrap().to_string(), side.join("gt.csv"))
}

/// `live` with `args`. A replayed pipeline (a few seconds of frames) would
/// run out while `live` predicts the run, which it does once the cart has
/// answered: these runs skip the prediction (`--camera sim` runs keep it).
fn live(args: &[&str]) -> (bool, String) {
    let replayed = args.iter().any(|a| a.starts_with("multifilesrc"));
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(["live"]).args(args).args(replayed.then_some("--no-predict")).stdin(Stdio::null()).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).to_string())
}

#[test]
fn live_tracks_a_real_time_pipeline_and_drives_the_serial_cart() {
    let dir = tempfile::tempdir().unwrap();
    let (fdir, rig, gt) = frames(dir.path(), "clean", None, "120");
    let (master, name, _slave) = pty();
    let log = fake_board(master, true);
    let csv = dir.path().join("live.csv");
    let mcap = dir.path().join("live.mcap");
    let cart = format!("serial:{name}");
    // a generous watchdog: a loaded test machine can stall the pipeline for a moment
    // replayed frames that the cart does not move: its encoder is recorded, not fused
    let (ok_, err) = live(&["--camera", &pipeline(&fdir), "--rig", &rig, "--cart", &cart, "--controller", "pd", "--duration", "1.5", "--watchdog-ms", "2000", "--no-encoder", "--csv", csv.to_str().unwrap(), "--mcap", mcap.to_str().unwrap()]);
    assert!(ok_, "{err}");
    assert!(err.contains("duration reached"), "{err}");
    // OpenCV's GStreamer position is the clock at the read, not a capture stamp
    assert!(err.contains("stamped on arrival"), "{err}");
    let bodies = log.lock().unwrap().clone();
    assert_eq!(bodies.first().map(String::as_str), Some("V"), "hello before anything");
    assert!(bodies.iter().filter(|b| b.starts_with("F ")).count() > 20, "a force per frame");
    assert_eq!(bodies.last().map(String::as_str), Some("S"), "stop last: {:?}", &bodies[bodies.len().saturating_sub(3)..]);
    assert!(!bodies.iter().any(|b| b.starts_with("BADCRC")));
    // the live estimates match the truth as `track` does
    let truth: Vec<f64> = std::fs::read_to_string(gt).unwrap().lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse().unwrap()).collect();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut sq = 0.0;
    let mut n = 0;
    for l in text.lines().skip(1) {
        let v: Vec<&str> = l.split(',').collect();
        if v[5] == "1" {
            let k: usize = v[0].parse().unwrap();
            let th: f64 = v[2].parse().unwrap();
            sq += (th - truth[k]).to_degrees().powi(2);
            n += 1;
        }
    }
    assert!(n > 20, "{n} valid frames");
    let rms = (sq / n as f64).sqrt();
    assert!(rms < 0.05, "live θ RMS {rms:.4}°");
    let msgs = mcap_messages(&mcap);
    assert!(msgs.iter().filter(|m| m.0 == "/cart/command").count() > 20);
}

#[test]
fn every_safety_stop_stops_the_motors() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, rig, _) = frames(dir.path(), "clean", None, "40");
    let (fall, fall_rig, _) = frames(dir.path(), "far", Some("freefall"), "120");
    // the stream ends after 40 frames: a normal end, motors stopped, exit 0
    let (master, name, _slave) = pty();
    let log = fake_board(master, true);
    let cart = format!("serial:{name}");
    let (ok_, err) = live(&["--camera", &pipeline(&clean), "--rig", &rig, "--cart", &cart, "--controller", "pd", "--duration", "5"]);
    assert!(ok_, "the end of the stream is a normal end: {err}");
    assert!(err.contains("motors stopped: end of stream"), "{err}");
    assert_eq!(log.lock().unwrap().last().map(String::as_str), Some("S"));
    let cases: Vec<(String, String, Vec<String>, &str)> = vec![
        // the rod falls past 30°
        (pipeline(&fall), fall_rig.clone(), vec!["--duration".into(), "5".into(), "--watchdog-ms".into(), "2000".into()], "exceeds the 30.0° limit"),
        // the cart (random motion, ±0.1 m) passes a 1 cm track limit
        (pipeline(&clean), rig.clone(), vec!["--duration".into(), "5".into(), "--track-limit-m".into(), "0.01".into(), "--watchdog-ms".into(), "2000".into()], "track limit"),
    ];
    for (pipe, rig, extra, want) in &cases {
        let (master, name, _slave) = pty();
        let log = fake_board(master, true);
        let cart = format!("serial:{name}");
        let mut args = vec!["--camera", pipe.as_str(), "--rig", rig.as_str(), "--cart", cart.as_str(), "--controller", "pd"];
        args.extend(extra.iter().map(String::as_str));
        let (ok_, err) = live(&args);
        assert!(!ok_, "a safety stop is a failure exit");
        assert!(err.contains(want), "expected `{want}` in: {err}");
        let bodies = log.lock().unwrap().clone();
        assert_eq!(bodies.last().map(String::as_str), Some("S"), "{want}: the motors were stopped");
    }
    // the same stops on the NXT (over a 30 ms Bluetooth turnaround) and the EV3
    for (pipe, rig, extra, want) in &cases {
        let (master, name, _slave) = pty();
        let log = nxt_brick::spawn(master, nxt_brick::BrickConfig { turnaround: std::time::Duration::from_millis(30), ..Default::default() }).unwrap();
        let cart = format!("nxt:{name}");
        let mut args = vec!["--camera", pipe.as_str(), "--rig", rig.as_str(), "--cart", cart.as_str(), "--controller", "pd"];
        args.extend(extra.iter().map(String::as_str));
        let (ok_, err) = live(&args);
        assert!(!ok_ && err.contains(want), "nxt: expected `{want}` in: {err}");
        assert_nxt_ends_braking(&log.lock().unwrap(), want);
        let tree = ev3_tree(&[("motor0", "ev3-ports:outA"), ("motor1", "ev3-ports:outB")]);
        let cart = format!("ev3:{}", tree.path().join("tacho-motor").display());
        let mut args = vec!["--camera", pipe.as_str(), "--rig", rig.as_str(), "--cart", cart.as_str(), "--controller", "pd"];
        args.extend(extra.iter().map(String::as_str));
        let (ok_, err) = live(&args);
        assert!(!ok_ && err.contains(want), "ev3: expected `{want}` in: {err}");
        for m in ["motor0", "motor1"] {
            let read = |f: &str| std::fs::read_to_string(tree.path().join("tacho-motor").join(m).join(f)).unwrap();
            assert_eq!((read("stop_action").as_str(), read("command").as_str()), ("brake", "stop"), "ev3 {m}, {want}");
        }
    }
}

use pendulum_sim::nxt_brick;

/// The NXT run ended with the confirmed brake of both motors (power 0,
/// MOTORON|BRAKE|REGULATED, speed regulation, RUNNING) and nothing ran after the first brake.
fn assert_nxt_ends_braking(log: &[nxt_brick::Received], what: &str) {
    use pendulum_control::cart::nxt;
    let brake = |port| nxt::set_output_state(port, &nxt::OutputState::brake(), true)[2..].to_vec();
    let last: Vec<Vec<u8>> = log.iter().rev().take(2).map(|r| r.telegram.clone()).collect();
    assert!(last.contains(&brake(0)) && last.contains(&brake(1)), "{what}: last telegrams {last:02X?}");
    let states: Vec<nxt::OutputState> = log.iter().filter_map(|r| nxt::parse_set_output_state(&r.telegram)).map(|(_, s)| s).collect();
    let first = states.iter().position(|s| s.is_brake()).unwrap();
    assert!(states[first..].iter().all(|s| s.is_brake()), "{what}: a motor ran after the brake");
}

/// A fake ev3dev tacho-motor tree: (directory, address) of large motors.
/// A fake sysfs class directory: `tacho-motor/` with these motors, and
/// `power_supply/lego-ev3-battery/voltage_now` at 9 V beside it.
fn ev3_tree(motors: &[(&str, &str)]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let battery = dir.path().join("power_supply/lego-ev3-battery");
    std::fs::create_dir_all(&battery).unwrap();
    std::fs::write(battery.join("voltage_now"), "9000000\n").unwrap();
    for (name, address) in motors {
        let d = dir.path().join("tacho-motor").join(name);
        std::fs::create_dir_all(&d).unwrap();
        for (f, v) in [("address", *address), ("driver_name", "lego-ev3-l-motor"), ("count_per_rot", "360"), ("position", "0"), ("duty_cycle_sp", "0"), ("stop_action", "coast")] {
            std::fs::write(d.join(f), format!("{v}\n")).unwrap();
        }
    }
    dir
}

/// The issue-14 goal: a 60 fps camera loop over a 30 ms Bluetooth turnaround.
/// Asserted: no motor command asked for a reply, the readings arrive and are
/// recorded, the run ends braking. Measured and printed (run with
/// --nocapture): frames processed, stale frames, the command's cost, the
/// reading rates.
#[test]
fn live_keeps_a_60fps_loop_over_a_30ms_nxt_link() {
    use pendulum_control::cart::nxt;
    let dir = tempfile::tempdir().unwrap();
    let (fdir, rig, _) = frames(dir.path(), "clean", None, "240");
    let (master, name, _slave) = pty();
    let log = nxt_brick::spawn(master, nxt_brick::BrickConfig { turnaround: std::time::Duration::from_millis(30), ..Default::default() }).unwrap();
    let csv = dir.path().join("live.csv");
    let mcap = dir.path().join("live.mcap");
    let cart = format!("nxt:{name}");
    let (ok_, err) = live(&["--camera", &pipeline(&fdir), "--rig", &rig, "--cart", &cart, "--controller", "pd", "--duration", "3", "--watchdog-ms", "2000", "--no-encoder", "--csv", csv.to_str().unwrap(), "--mcap", mcap.to_str().unwrap()]);
    assert!(ok_ && err.contains("duration reached"), "{err}");
    let log = log.lock().unwrap().clone();
    let running: Vec<&nxt_brick::Received> = log.iter().filter(|r| nxt::parse_set_output_state(&r.telegram).is_some_and(|(_, s)| !s.is_brake())).collect();
    assert!(!running.is_empty() && running.iter().all(|r| !r.wants_reply()), "every motor command is a 0x80 telegram");
    assert_nxt_ends_braking(&log, "duration");
    // source frames skipped between processed ones, once the loop runs (the
    // first gap is the cart's connect, before any motor moves)
    let skipped = |csv: &std::path::Path| -> (usize, i64, i64) {
        let idx: Vec<i64> = std::fs::read_to_string(csv).unwrap().lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
        let gaps: Vec<i64> = idx.windows(2).map(|w| w[1] - w[0] - 1).collect();
        (idx.len(), gaps.first().copied().unwrap_or(0), gaps.iter().skip(1).sum())
    };
    let (rows, at_connect, in_loop) = skipped(&csv);
    let msgs = mcap_messages(&mcap);
    let times = |topic: &str| -> Vec<f64> {
        msgs.iter().filter(|m| m.0 == topic).map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap()["t"].as_f64().unwrap()).collect()
    };
    let rate = |t: &[f64]| (t.len() as f64 - 1.0) / (t.last().unwrap() - t.first().unwrap());
    let (enc, ang) = (times("/cart/encoder"), times("/pendulum/angle_sensor"));
    // generous floors (the goal is ≥ 15 Hz each over ~3 s): the readings flow and are recorded
    assert!(enc.len() >= 10 && ang.len() >= 10, "{} encoder, {} angle readings", enc.len(), ang.len());
    for m in msgs.iter().filter(|m| m.0 == "/pendulum/angle_sensor") {
        let v: serde_json::Value = serde_json::from_slice(&m.5).unwrap();
        assert!((v["theta"].as_f64().unwrap().to_degrees() - 91.0).abs() < 1e-9, "{v}");
    }
    // the battery: at connect and about once a second after (the brick answers 9 V)
    let battery: Vec<f64> = msgs.iter().filter(|m| m.0 == "/cart/battery").map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap()["volts"].as_f64().unwrap()).collect();
    assert!(battery.len() >= 3 && battery.iter().all(|&v| v == 9.0), "/cart/battery: {battery:?}");
    assert!(log.iter().filter(|r| r.opcode() == nxt::GET_BATTERY_LEVEL).count() >= 3);
    let summary = err.lines().find(|l| l.starts_with("nxt:")).unwrap_or("");
    let stale = err.lines().find(|l| l.starts_with("live:")).unwrap_or("");
    // the same pipeline with the in-process simulator: the frames this machine drops without any link
    let sim_csv = dir.path().join("sim.csv");
    let sim_mcap = dir.path().join("sim.mcap");
    let (ok_, sim_err) = live(&["--camera", &pipeline(&fdir), "--rig", &rig, "--cart", "sim", "--controller", "pd", "--duration", "3", "--watchdog-ms", "2000", "--no-encoder", "--csv", sim_csv.to_str().unwrap(), "--mcap", sim_mcap.to_str().unwrap()]);
    assert!(ok_, "{sim_err}");
    let sim = sim_err.lines().find(|l| l.starts_with("live:")).unwrap_or("");
    let (sim_rows, _, sim_in_loop) = skipped(&sim_csv);
    eprintln!(
        "MEASURED 30 ms turnaround: {rows} frames processed, {at_connect} skipped while the cart connected, {in_loop} skipped in the loop (sim cart: {sim_rows} processed, {sim_in_loop} skipped in the loop); {} motor telegrams; encoder {:.1} Hz, angle sensor {:.1} Hz\n  nxt: {stale}\n  {summary}\n  sim: {sim}",
        running.len(),
        rate(&enc),
        rate(&ang)
    );
}

/// `live`'s clock at the first frame's arrival, s (its `TIME_LEAD_S`): a
/// run of D s ends at LEAD_S + D.
const LEAD_S: f64 = 1.0;

/// `/pendulum/truth` of a live recording, the physics' dense stream (not
/// the frames' own truths, which carry `frame`): (t, θ) in the loop's time.
fn truth(mcap: &Path) -> Vec<(f64, f64)> {
    series(mcap, "/pendulum/truth", "theta")
}

/// (t, `field`) of each message on `topic`; of a truth, its dense stream
/// only (the frames' own truths carry `frame`).
fn series(mcap: &Path, topic: &str, field: &str) -> Vec<(f64, f64)> {
    mcap_messages(mcap)
        .iter()
        .filter(|m| m.0 == topic)
        .filter_map(|m| {
            let v: serde_json::Value = serde_json::from_slice(&m.5).unwrap();
            v["frame"].is_null().then(|| (v["t"].as_f64().unwrap(), v[field].as_f64().unwrap()))
        })
        .collect()
}

/// RMS of θ, degrees, over the samples of `th` after `after_s`.
fn theta_rms_deg(th: &[(f64, f64)], after_s: f64) -> f64 {
    let late: Vec<f64> = th.iter().filter(|p| p.0 > after_s).map(|p| p.1.to_degrees()).collect();
    (late.iter().map(|v| v * v).sum::<f64>() / late.len() as f64).sqrt()
}

/// The last `/cart/command` of a recording: the stop, with its reason.
fn last_command(mcap: &Path) -> serde_json::Value {
    let msgs = mcap_messages(mcap);
    let m = msgs.iter().rev().find(|m| m.0 == "/cart/command").expect("commands were recorded");
    serde_json::from_slice(&m.5).unwrap()
}

#[test]
fn live_balances_the_simulated_rig_through_webcam_latency() {
    // the whole live path in real time: the rig rendered on its own thread,
    // frames delivered 40 ms after mid-exposure with 5 % lost, a push at 5 s
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("sim.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "sim", "--controller", "fuzzy-pid", "--latency-ms", "40", "--sim-drop-rate", "0.05",
        "--sim-disturbance", "impulse:0.3@5", "--duration", "10", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_, "{err}");
    assert!(err.contains("duration reached"), "{err}");
    assert!(err.contains("capture-stamped"), "the simulated camera's capture stamps are used: {err}");
    // before any motor moved, what the simulator predicts for this setup
    let predicted = err.lines().position(|l| l.starts_with("predicted for this plant, fuzzy-pid, the camera at 60 fps, 40 ms latency, 5 % of frames lost and the cart's link as measured (encoder read at every tick; forces as commanded)"));
    let ended = err.lines().position(|l| l.starts_with("live: "));
    assert!(predicted.is_some() && predicted < ended, "{err}");
    assert!(err.contains("θ RMS") && err.contains("N·s either way recovered"), "{err}");
    let th = truth(&mcap);
    assert!(th.last().unwrap().0 > LEAD_S + 9.5, "truth recorded to the end: {:?}", th.last());
    let worst = th.iter().map(|p| p.1.abs()).fold(0.0, f64::max).to_degrees();
    let rms = theta_rms_deg(&th, LEAD_S + 8.0);
    // it stays up through the push (the 30° limit would have stopped it) and settles
    assert!(worst < 15.0, "max |θ| {worst:.2}°");
    assert!(rms < 1.0, "θ RMS over the last 2 s {rms:.3}°");
    let frames = mcap_messages(&mcap).iter().filter(|m| m.0 == "/camera/image").count();
    assert!(frames > 400 && frames < 590, "{frames} of 600 frames delivered with 5 % dropped");
    let stop = last_command(&mcap);
    assert_eq!(stop["stop"], true, "{stop}");
}

#[test]
fn live_adds_the_dither_to_what_the_cart_gets_and_records_the_gain_learnt() {
    // the rod upright, so the controller's own force barely moves: the
    // commands' tick-to-tick steps are the dither's ±0.3 N, 20 ms apart
    // (an encoder's counts would kick it: none is fused)
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("d.mcap");
    let (ok_, err) = live(&["--camera", "sim", "--cart", "sim", "--sim-theta0", "0", "--no-encoder", "--gain-walk", "0.001", "--dither", "0.3", "--duration", "4", "--no-predict", "--mcap", mcap.to_str().unwrap()]);
    assert!(ok_ && err.contains("duration reached"), "{err}");
    let dither = pendulum_control::step::Dither { amplitude_n: 0.3, hold_s: pendulum_control::step::DEFAULT_DITHER_HOLD_S, seed: 0 };
    let commands: Vec<(f64, f64)> = series(&mcap, "/cart/command", "force").into_iter().filter(|c| c.0 > LEAD_S + 0.5).collect();
    assert!(commands.len() > 200, "{} commands", commands.len());
    let steps = |f: &dyn Fn(&(f64, f64)) -> f64| commands.windows(2).map(|w| (f(&w[1]) - f(&w[0])).abs()).sum::<f64>();
    let sent = steps(&|c| c.1);
    let less_dither = steps(&|c| c.1 - dither.at(c.0));
    // the commands less the dither the step adds are the controller's,
    // smoother (it answers the dither's push on the rod, so not smooth:
    // 40 N of steps against 94 N); a dither missing, or another one, would
    // add its steps instead
    assert!(less_dither < 0.6 * sent, "the cart got the dither: {less_dither:.2} N of steps without it, {sent:.2} N with");
    let gains = series(&mcap, "/pendulum/state", "actuator_gain");
    let learnt = gains.last().unwrap().1;
    assert!(learnt.is_finite() && learnt != 1.0 && (learnt - 1.0).abs() < 0.3, "learnt {learnt}");
    let th = truth(&mcap);
    assert!(th.iter().all(|p| p.1.abs() < 2f64.to_radians()), "stayed up");
    // through a motor driver it says the learnt gain is not to be relied on
    let (ok_, err) = live(&["--camera", "sim", "--cart", "nxt:sim?link=instant", "--gain-walk", "0.001", "--dither", "0.3", "--duration", "1", "--no-predict"]);
    assert!(ok_ && err.contains("--dither through nxt:sim's motor driver: the learnt gain is recorded, but it still drifts low there"), "{err}");
}

#[test]
fn every_safety_stop_of_the_simulated_rig_sends_a_stop() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(Vec<&str>, &str, bool)> = vec![
        (vec!["--sim-disturbance", "impulse:4@1", "--track-limit-m", "5"], "exceeds the 30.0° limit", false),
        // (the prediction, judged by that limit, would refuse to start)
        (vec!["--track-limit-m", "0.005", "--sim-disturbance", "impulse:0.3@0.5", "--no-predict"], "track limit", false),
        (vec!["--sim-freeze-s", "1"], "watchdog", false),
        (vec![], "duration reached", true),
    ];
    for (k, (extra, want, success)) in cases.into_iter().enumerate() {
        let mcap = dir.path().join(format!("{k}.mcap"));
        let mut args = vec!["--camera", "sim", "--cart", "sim", "--latency-ms", "40", "--duration", "3", "--mcap", mcap.to_str().unwrap()];
        args.extend(extra);
        let (ok_, err) = live(&args);
        assert_eq!(ok_, success, "{want}: {err}");
        assert!(err.contains(want), "expected `{want}` in: {err}");
        let stop = last_command(&mcap);
        assert_eq!(stop["stop"], true, "{want}: {stop}");
        assert!(stop["reason"].as_str().unwrap().contains(want), "{stop}");
    }
    // a signal mid-run
    let mcap = dir.path().join("signal.mcap");
    let child = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(["live", "--camera", "sim", "--cart", "sim", "--duration", "30", "--mcap", mcap.to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(last_command(&mcap)["stop"], true);
}

#[test]
fn live_refuses_invalid_safety_settings_before_anything_moves() {
    for (flag, value) in [("--theta-limit-deg", "inf"), ("--theta-limit-deg", "nan"), ("--track-limit-m", "inf"), ("--track-limit-m", "0"), ("--watchdog-ms", "inf"), ("--watchdog-ms", "-5"), ("--duration", "nan"), ("--duration", "-1"), ("--latency-ms", "nan"), ("--latency-ms", "-3")] {
        let e = fails(&["live", "--camera", "sim", "--cart", "sim", flag, value]);
        assert!(e.contains(flag), "{flag} {value}: {e}");
    }
    let e = fails(&["live", "--camera", "sim", "--cart", "serial:/dev/null"]);
    assert!(e.contains("--cart sim"), "{e}");
}

#[test]
fn sigterm_and_errors_stop_the_motors() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, rig, _) = frames(dir.path(), "clean", None, "240");
    // SIGTERM, and SIGINT (what Ctrl-C sends)
    for signal in [libc::SIGTERM, libc::SIGINT] {
        let (master, name, _slave) = pty();
        let log = fake_board(master, true);
        let cart = format!("serial:{name}");
        let child = Command::new(env!("CARGO_BIN_EXE_pendulum"))
            .args(["live", "--camera", &pipeline(&clean), "--rig", &rig, "--cart", &cart, "--controller", "pd", "--duration", "30", "--watchdog-ms", "2000", "--no-predict"])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1500));
        unsafe { libc::kill(child.id() as i32, signal) };
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "signal {signal}: {err}");
        assert!(err.contains("interrupted"), "{err}");
        assert_eq!(log.lock().unwrap().last().map(String::as_str), Some("S"), "signal {signal}");
    }
    // a board that stops answering mid-run: an error, and a stop attempt
    let (master, name, _slave) = pty();
    let log = fake_board(master, false);
    let cart = format!("serial:{name}");
    let (ok_, err) = live(&["--camera", &pipeline(&clean), "--rig", &rig, "--cart", &cart, "--duration", "3"]);
    assert!(!ok_);
    assert!(err.contains("does not answer"), "{err}");
    assert!(log.lock().unwrap().iter().all(|b| !b.starts_with("F ")), "no force before the cart answered");
    // a board that answers 60 lines (forces, encoder polls, heartbeats), then
    // falls silent mid-run: an error exit, and a stop attempt
    let (master, name, _slave) = pty();
    let log = fake_board_until(master, true, 60);
    let cart = format!("serial:{name}");
    let (ok_, err) = live(&["--camera", &pipeline(&clean), "--rig", &rig, "--cart", &cart, "--controller", "pd", "--duration", "3", "--watchdog-ms", "2000"]);
    assert!(!ok_);
    assert!(err.contains("motors stopped: error") && err.contains("no answer"), "{err}");
    // the driver's fault is kept as the error it was, said once
    assert!(!err.contains("cart: cart:"), "{err}");
    let bodies = log.lock().unwrap().clone();
    assert!(bodies.len() > 60 && bodies.iter().filter(|b| b.starts_with("F ")).count() >= 20, "ran before the fault: {}", bodies.len());
    assert_eq!(bodies.last().map(String::as_str), Some("S"), "the stop was still sent after the error");
    // an NXT whose bus keeps failing: retried, then one error line naming opcode and status, motors braked
    let (master, name, _slave) = pty();
    let cfg = nxt_brick::BrickConfig { turnaround: std::time::Duration::from_millis(30), always: Some((0x0E, 0xDD)), ..Default::default() };
    let log = nxt_brick::spawn(master, cfg).unwrap();
    let cart = format!("nxt:{name}");
    let (ok_, err) = live(&["--camera", &pipeline(&clean), "--rig", &rig, "--cart", &cart, "--controller", "pd", "--duration", "3", "--watchdog-ms", "2000"]);
    assert!(!ok_);
    let line = err.lines().find(|l| l.starts_with("error:")).unwrap_or_default();
    assert!(line.contains("NXT error status 0xDD (communication bus error) for opcode 0x0E (LSGETSTATUS) after 5 tries") && line.contains("motors braked"), "{err}");
    assert_eq!(line.matches("motors braked").count(), 1, "the driver's fault said once: {line}");
    assert_nxt_ends_braking(&log.lock().unwrap(), "bus error");
}

#[test]
fn bad_setups_fail_before_the_motors_are_enabled() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, rig, _) = frames(dir.path(), "clean", None, "30");
    let (master, name, _slave) = pty();
    let log = fake_board(master, true);
    let cart = format!("serial:{name}");
    let e = fails(&["live", "--camera", "videotestsrc ! nosuchelement ! appsink", "--rig", &rig, "--cart", &cart]);
    assert!(e.contains("camera") || e.contains("pipeline"), "{e}");
    let small = std::fs::read_to_string(&rig).unwrap().replace("width = 640", "width = 320");
    let small_rig = dir.path().join("small.toml");
    std::fs::write(&small_rig, small).unwrap();
    let e = fails(&["live", "--camera", &pipeline(&clean), "--rig", small_rig.to_str().unwrap(), "--cart", &cart]);
    assert!(e.contains("rig mismatch"), "{e}");
    assert!(fails(&["live", "--camera", &pipeline(&clean), "--rig", &rig, "--cart", "warp:drive"]).contains("unknown --cart"));
    // a typo in a cart's option is refused with the command line, before
    // any camera opens (none exists at /dev/video99)
    let e = fails(&["live", "--camera", "/dev/video99", "--rig", &rig, "--cart", "nxt:/dev/rfcomm0?stop=cost"]);
    assert!(e.contains("--cart") && e.contains("stop=cost: expected brake or coast") && !e.contains("video99") && !e.contains("For more information"), "{e}");
    // an NXT over USB that is not plugged in (this machine has none)
    let e = fails(&["live", "--camera", &pipeline(&clean), "--rig", &rig, "--cart", "nxt:usb?serial=00165309ABCD"]);
    assert!(e.contains("no NXT with serial 00165309ABCD on USB"), "{e}");
    // an EV3 with a motor on outA only: a one-line error, nothing written
    let tree = ev3_tree(&[("motor0", "ev3-ports:outA")]);
    let e = fails(&["live", "--camera", &pipeline(&clean), "--rig", &rig, "--cart", &format!("ev3:{}", tree.path().join("tacho-motor").display())]);
    assert!(e.contains("no motor on outB"), "{e}");
    assert!(!tree.path().join("tacho-motor/motor0/command").exists(), "the EV3 motor was never commanded");
    assert!(log.lock().unwrap().is_empty(), "the cart was never commanded: {:?}", log.lock().unwrap());
    // gains too weak to hold the rod (kp 5 N/rad for a 0.7 kg cart-pole):
    // the prediction says it falls, and the cart is never commanded
    let weak = dir.path().join("weak-gains.toml");
    let plant = "\n[plant]\nM = 0.5\nm = 0.2\nl = 0.3\nI = 0.006\nb = 0.1\n\n[gains]\nkp = 5.0\nkd = 0.5\nki = 0.0\nkx = 0.1\nkv = 0.1\n";
    std::fs::write(&weak, std::fs::read_to_string(&rig).unwrap() + plant).unwrap();
    let mcap = dir.path().join("weak.mcap");
    let e = fails(&["live", "--camera", &pipeline(&clean), "--rig", weak.to_str().unwrap(), "--cart", &cart, "--latency-ms", "20", "--mcap", mcap.to_str().unwrap()]);
    assert!(e.contains("predicted for this plant") && e.contains("the rod falls or the cart reaches live's ±0.4 m and 30° limits within 10 s of a 3° release, so no motor moves") && e.contains("--no-predict"), "{e}");
    assert!(!mcap.exists(), "no recording of a run that never started");
    // a 0.5 s recording played in real time ends while the prediction runs
    // (printed, as it balances): the error says to skip it
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(["live", "--camera", &pipeline(&clean), "--rig", &rig, "--cart", &cart, "--latency-ms", "20"]).stdin(Stdio::null()).output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    let last = e.lines().last().unwrap_or_default();
    assert!(!out.status.success() && last.starts_with("error: ") && last.contains("the stream ended while the prediction ran") && last.contains("--no-predict"), "{e}");
    // the board answered (its version, encoder reads, heartbeats) and was
    // stopped, but never given a force
    let l = log.lock().unwrap();
    assert!(l.first().is_some_and(|c| c == "V") && !l.iter().any(|c| c.starts_with("F ")) && l.last().is_some_and(|c| c == "S"), "{l:?}");
}

/// Reads one server→client WebSocket frame (unmasked); returns (opcode, payload).
fn ws_frame(s: &mut std::net::TcpStream) -> (u8, Vec<u8>) {
    use std::io::Read;
    let mut h = [0u8; 2];
    s.read_exact(&mut h).unwrap();
    let mut len = (h[1] & 0x7f) as u64;
    if len == 126 {
        let mut b = [0u8; 2];
        s.read_exact(&mut b).unwrap();
        len = u16::from_be_bytes(b) as u64;
    } else if len == 127 {
        let mut b = [0u8; 8];
        s.read_exact(&mut b).unwrap();
        len = u64::from_be_bytes(b);
    }
    let mut payload = vec![0u8; len as usize];
    s.read_exact(&mut payload).unwrap();
    (h[0] & 0x0f, payload)
}

#[test]
fn view_serves_the_live_scene_to_foxglove_on_loopback() {
    use std::io::Read;
    let dir = tempfile::tempdir().unwrap();
    let (clean, rig, _) = frames(dir.path(), "clean", None, "300");
    // a free port on loopback
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let child = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(["live", "--camera", &pipeline(&clean), "--rig", &rig, "--cart", "sim", "--no-encoder", "--duration", "4", "--watchdog-ms", "2000", "--no-predict", "--view", "--view-port", &port.to_string()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // connect once the server is up
    let mut stream = None;
    for _ in 0..100 {
        if let Ok(s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
            stream = Some(s);
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let mut s = stream.expect("the view server listens on 127.0.0.1");
    s.set_read_timeout(Some(std::time::Duration::from_secs(5))).unwrap();
    let req = format!("GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n");
    s.write_all(req.as_bytes()).unwrap();
    let mut head = Vec::new();
    let mut b = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        s.read_exact(&mut b).unwrap();
        head.push(b[0]);
    }
    let head = String::from_utf8_lossy(&head).to_string();
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    // text frames: serverInfo, then channel advertisements
    let mut topics = String::new();
    for _ in 0..10 {
        let (op, payload) = ws_frame(&mut s);
        if op == 1 {
            topics += &String::from_utf8_lossy(&payload);
        }
        if topics.contains("/camera/image") && topics.contains("/pendulum/estimate") && topics.contains("/cart/command") {
            break;
        }
    }
    assert!(topics.contains("serverInfo"), "{topics}");
    for t in ["/camera/image", "/pendulum/estimate", "/cart/command"] {
        assert!(topics.contains(t), "advertised {t}: {topics}");
    }
    drop(s);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains(&format!("ws://127.0.0.1:{port}")), "{err}");
}

/// The rig a live recording was made with (its `rig.toml` attachment), read
/// back with the mcap crate's own record reader.
fn recorded_rig(mcap: &Path) -> String {
    let bytes = std::fs::read(mcap).unwrap();
    for record in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Attachment { header, data, .. } = record.unwrap() {
            if header.name == "rig.toml" {
                return String::from_utf8(data.into_owned()).unwrap();
            }
        }
    }
    panic!("no rig.toml attachment in {}", mcap.display());
}

#[test]
fn live_runs_the_users_plant_and_records_which_one() {
    // a heavier cart with a shorter rod (M +25 %, m ×2.4, l −38 %): the
    // simulated rig, the observer and the recording all take it
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("heavy.toml");
    std::fs::write(&params, "M = 1.0\nm = 0.1215\nl = 0.403\nI = 0.00151\nb = 0.7672\ng = 9.8\nwheel_radius = 0.021\n").unwrap();
    let mcap = dir.path().join("heavy.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "sim", "--params", params.to_str().unwrap(), "--controller", "fuzzy-pid", "--latency-ms", "30",
        "--sim-drop-rate", "0.05", "--duration", "6", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_ && err.contains("duration reached"), "{err}");
    let th = truth(&mcap);
    let rms = theta_rms_deg(&th, 3.0);
    assert!(rms < 1.0, "θ RMS after 3 s {rms:.3}°");
    let rig: toml::Table = toml::from_str(&recorded_rig(&mcap)).unwrap();
    let plant = rig["plant"].as_table().expect("the recording's rig states its plant");
    assert_eq!(plant["M"].as_float(), Some(1.0));
    assert_eq!(plant["wheel_radius"].as_float(), Some(0.021));
    assert!(plant["motor_r"].as_float().is_some(), "the drive's defaults are written out: {plant:?}");
    // a rig without a [plant] runs the paper's plant and says so, in one line
    let rig_file = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig.toml");
    let (ok_, err) = live(&["--camera", "sim", "--cart", "sim", "--rig", rig_file, "--duration", "1"]);
    assert!(ok_, "{err}");
    assert_eq!(err.lines().filter(|l| l.contains("has no [plant] table")).count(), 1, "{err}");
    // a bad plant stops the run before the camera or the cart start
    std::fs::write(&params, "M = 1.0\nm = 0.0\nl = 0.403\nI = 0.00151\nb = 0.7672\n").unwrap();
    let e = fails(&["live", "--camera", "sim", "--cart", "sim", "--params", params.to_str().unwrap()]);
    assert!(e.contains("`m`") && e.contains("heavy.toml"), "{e}");
}

#[test]
fn the_loop_balances_through_the_nxt_driver_and_a_simulated_brick_for_20_s() {
    // hardware in the loop (issue #22): the real NXT driver over a pty to a
    // simulated brick whose motors drive the rendered rig. From 3°, 60 fps,
    // 30 ms latency, 5 % of frames lost, fuzzy-PID, 20 s each.
    let dir = tempfile::tempdir().unwrap();
    let heavy = dir.path().join("heavy.toml");
    std::fs::write(&heavy, "M = 1.0\nm = 0.1215\nl = 0.403\nI = 0.00151\nb = 0.7672\ng = 9.8\n").unwrap();
    // and with a LEGO drive train's friction: 1.4 N sliding, 2.8 N to start
    // the cart from rest, stated (told only the 1.4 N, the cart ran off its
    // track in 18 s in each of three runs: docs/results.md)
    let sticky = dir.path().join("sticky.toml");
    std::fs::write(&sticky, format!("{}coulomb = 1.4\nstiction = 2.8\n", std::fs::read_to_string(&heavy).unwrap())).unwrap();
    let cases: [(&str, &str, Option<&Path>, f64); 5] = [
        ("instant", "nxt:sim?link=instant", None, 9.0),
        ("bluetooth", "nxt:sim?link=bluetooth", None, 9.0),
        ("7.4 V over bluetooth", "nxt:sim?link=bluetooth&battery=7.4", None, 7.4),
        ("a heavier cart with a shorter rod, 7.8 V over bluetooth", "nxt:sim?link=bluetooth&battery=7.8", Some(&heavy), 7.8),
        ("that cart with sliding and static friction, stated", "nxt:sim?link=bluetooth&battery=7.8", Some(&sticky), 7.8),
    ];
    for (name, cart, params, volts) in cases {
        let mcap = dir.path().join("hil.mcap");
        let _ = std::fs::remove_file(&mcap);
        let mut args = vec![
            "--camera", "sim", "--cart", cart, "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05",
            "--sim-theta0", "0.0524", "--duration", "20", "--mcap", mcap.to_str().unwrap(),
        ];
        if let Some(p) = params {
            args.extend(["--params", p.to_str().unwrap()]);
        }
        let (ok_, err) = live(&args);
        assert!(ok_ && err.contains("duration reached"), "{name}: {err}");
        // what the motors can do, said before they move
        let top = format!("live: the motors at {volts:.2} V push the cart with up to {:.1} N from rest and reach {:.2} m/s", 2.0 * 0.317 * volts / (6.69 * 0.028), volts / 0.468 * 0.028);
        assert!(err.contains(&top), "{name}: {top}: {err}");
        let friction = "live: the plant's 1.40 N of dry friction (`coulomb`) (rising to the static 2.80 N near rest, over 20 mm/s) is compensated in each command";
        assert_eq!(err.contains(friction), params == Some(sticky.as_path()), "{name}: {err}");
        // the prediction simulated the link as the driver measured it: the
        // brick's turnaround and battery
        let predicted = err.lines().find(|l| l.starts_with("predicted for this plant")).unwrap_or_default();
        let link = predicted.split("(encoder every ").nth(1).unwrap_or_default();
        let ms: Vec<f64> = link.split(" ms").take(2).map(|v| v.trim_start_matches(", ").parse().unwrap_or(f64::NAN)).collect();
        assert_eq!(ms.len(), 2, "{name}: {predicted}");
        let (period, late) = (ms[0], ms[1]);
        if cart.contains("instant") {
            assert!(period < 15.0 && late < 5.0, "{name}: {predicted}");
        } else {
            assert!((28.0..40.0).contains(&period) && (28.0..40.0).contains(&late), "{name}: {predicted}");
        }
        assert!(link.contains(&format!("motors at {volts:.2} V)")), "{name}: {predicted}");
        let th = truth(&mcap);
        assert!(th.last().unwrap().0 > LEAD_S + 19.5, "{name}: truth to the end");
        let rms = theta_rms_deg(&th, f64::NEG_INFINITY);
        let late_rms = theta_rms_deg(&th, LEAD_S + 10.0);
        assert!(rms <= 0.5, "{name}: θ RMS over 20 s {rms:.3}°");
        assert!(late_rms <= 0.2, "{name}: θ RMS over the last 10 s {late_rms:.3}°");
        // the brick's timing reached the driver: ~100 Hz polls on an instant
        // link, ~32 Hz over a 30 ms turnaround; and its battery
        let msgs = mcap_messages(&mcap);
        let encoder = msgs.iter().filter(|m| m.0 == "/cart/encoder").count() as f64 / 20.0;
        if cart.contains("instant") {
            assert!(encoder > 70.0, "{name}: {encoder:.0} Hz of encoder readings");
        } else {
            assert!(encoder > 25.0 && encoder < 36.0, "{name}: {encoder:.0} Hz of encoder readings");
        }
        let battery: Vec<f64> = msgs.iter().filter(|m| m.0 == "/cart/battery").map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap()["volts"].as_f64().unwrap()).collect();
        assert!(battery.len() >= 15 && battery.iter().all(|v| (v - volts).abs() < 1e-9), "{name}: {battery:?}");
        assert!(!msgs.iter().any(|m| m.0 == "/pendulum/fault"), "{name}: no sensor dropped");
    }
    // a tired battery: 7.4 V through 2.5 Ω (six alkaline cells near their
    // end), which sags as the motors pull and which the driver's model
    // takes for an ideal 7.4 V; a 2 N·s push 8 s in is still recovered
    let mcap = dir.path().join("tired.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "nxt:sim?link=bluetooth&battery=7.4&battery_ohm=2.5", "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05",
        "--sim-theta0", "0.0524", "--duration", "20", "--sim-disturbance", "impulse:2@8", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_ && err.contains("duration reached"), "a tired battery: {err}");
    let th = truth(&mcap);
    let late_rms = theta_rms_deg(&th, LEAD_S + 14.0);
    assert!(th.last().unwrap().0 > LEAD_S + 19.5 && late_rms <= 0.2, "a tired battery: θ RMS over the last 6 s {late_rms:.3}°");
    assert!(fails(&["live", "--camera", "sim", "--cart", "nxt:sim?battery_ohm=7"]).contains("battery_ohm=7"));
    // a hand's 3.5 N·s pushes either way at 7.4 V, 6 s and 13 s in, the cart
    // still off centre from the release and from the first push: recovered
    // (4 N·s is at the edge, `live` predicting 4.50: with seed 0 the
    // second 4 N·s push was lost in one of two CI runs, and with
    // --no-predict by the code both with and without the drive's limit
    // told; seeds 1 and 2 recovered both).
    // Every such run was lost at the track limit before: the tracker lost
    // the blurred tags for 3–5 frames after a push, and the observer, its
    // estimate swung past the truth by the encoder's clipped reading, kept
    // the camera's first frame after the push out as an outlier
    let mcap = dir.path().join("pushed.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "nxt:sim?link=bluetooth&battery=7.4", "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05",
        "--sim-theta0", "0.0524", "--duration", "17", "--sim-disturbance", "impulse:3.5@6", "--sim-disturbance", "impulse:-3.5@13", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_ && err.contains("duration reached"), "3.5 N·s pushes: {err}");
    let th = truth(&mcap);
    let late_rms = theta_rms_deg(&th, LEAD_S + 15.0);
    assert!(th.last().unwrap().0 > LEAD_S + 16.5 && late_rms <= 0.5, "3.5 N·s pushes: θ RMS over the last 2 s {late_rms:.3}°");
    let after_pushes = mcap_messages(&mcap)
        .iter()
        .filter(|m| m.0 == "/pendulum/estimate")
        .map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap())
        .filter(|v| [6.0, 13.0].iter().any(|p| (LEAD_S + p - 0.05..LEAD_S + p + 0.25).contains(&v["t"].as_f64().unwrap())))
        .map(|v| v["valid"].as_bool().unwrap())
        .collect::<Vec<_>>();
    assert!(after_pushes.len() >= 30 && after_pushes.iter().all(|v| *v), "the tags through each push: {after_pushes:?}");
    // each push sends the cart past what 7.4 V drives against the motors'
    // back-EMF: the commands there record the force the drive delivers at
    // their hold velocity (what the observer was told), which the motor
    // model gives at full power; no command the drive delivers records one
    let beyond = commands_beyond_the_drive(&mcap, 7.4, 2.0);
    assert!(beyond >= 5, "{beyond} commands beyond the drive");
    // a Bluetooth link that falls silent for 200 ms every 3 s, both ways
    // (the brick hears nothing and answers nothing meanwhile, its motors at
    // their last power): the loop balances through it, and the driver's
    // summary says how far apart its readings came at most. Silent for 400
    // ms, the driver gives up 300 ms into it, in one line, motors braked
    let mcap = dir.path().join("stalled.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "nxt:sim?link=bluetooth&battery=7.4&stall_ms=200&stall_every_ms=3000", "--controller", "fuzzy-pid", "--latency-ms", "30",
        "--sim-drop-rate", "0.05", "--sim-theta0", "0.0524", "--duration", "12", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_ && err.contains("duration reached"), "200 ms silences: {err}");
    let th = truth(&mcap);
    let rms = theta_rms_deg(&th, f64::NEG_INFINITY);
    assert!(th.last().unwrap().0 > LEAD_S + 11.5 && rms <= 0.5, "200 ms silences: θ RMS {rms:.3}°");
    let apart: f64 = err.split(" Hz, at most ").nth(1).and_then(|r| r.split(" ms apart").next()).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
    assert!((200.0..330.0).contains(&apart), "the longest silence seen: {apart} ms: {err}");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "nxt:sim?link=bluetooth&battery=7.4&stall_ms=400&stall_every_ms=3000", "--controller", "fuzzy-pid", "--latency-ms", "30",
        "--sim-drop-rate", "0.05", "--sim-theta0", "0.0524", "--duration", "8",
    ]);
    let line = err.lines().find(|l| l.starts_with("error:")).unwrap_or_default();
    assert!(!ok_ && line.contains("the link fell silent for 300 ms") && line.matches("motors braked").count() == 1, "400 ms silences: {err}");
    for (bad, says) in [("stall_ms=0", "stall_ms=0"), ("stall_ms=200&stall_every_ms=300", "stall_every_ms=300"), ("stall_every_ms=3000", "needs stall_ms")] {
        let e = fails(&["live", "--camera", "sim", "--cart", &format!("nxt:sim?{bad}")]);
        assert!(e.contains(says) && e.lines().count() == 1, "{bad}: {e}");
    }
    // a link that delays every telegram 40 ms on its way to the brick, the
    // observer told (`--actuator-delay-ms 40`, as `calibrate plant` finds
    // it): the controller acts on the state its command will meet. It fell
    // in 3 s when the back-EMF was compensated at the velocity before the
    // command acted
    let mcap = dir.path().join("delayed.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "nxt:sim?link=bluetooth&delay_ms=40", "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05",
        "--sim-theta0", "0.0524", "--duration", "20", "--actuator-delay-ms", "40", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_ && err.contains("duration reached"), "40 ms one-way: {err}");
    let th = truth(&mcap);
    let rms = theta_rms_deg(&th, f64::NEG_INFINITY);
    assert!(th.last().unwrap().0 > LEAD_S + 19.5 && rms <= 0.5, "40 ms one-way: θ RMS over 20 s {rms:.3}°");
    assert!(fails(&["live", "--camera", "sim", "--cart", "nxt:sim?delay_ms=-3"]).contains("delay_ms=-3"));
    // the brick needs the rendered rig, and the rig a brick it knows
    assert!(fails(&["live", "--camera", "/dev/video9", "--rig", concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig.toml"), "--cart", "nxt:sim"]).contains("--camera sim"));
    assert!(fails(&["live", "--camera", "sim", "--cart", "nxt:sim?link=carrier-pigeon"]).contains("link=carrier-pigeon"));
    assert!(fails(&["live", "--camera", "sim", "--cart", "nxt:sim?battery=0"]).contains("0.000 V"));
}

#[test]
fn a_replayed_video_with_the_carts_encoder_fused_drops_the_encoder_and_follows_the_frames() {
    // the frames show a cart that moves; the cart at hand (`sim`) does not
    // move with them, so its encoder disagrees with the camera's cart x.
    // Issue #22 found the estimate past 30° within 2 s this way.
    let dir = tempfile::tempdir().unwrap();
    let (fdir, rig, gt) = frames(dir.path(), "clean", None, "240");
    let mcap = dir.path().join("replay.mcap");
    let (ok_, err) = live(&["--camera", &pipeline(&fdir), "--rig", &rig, "--cart", "sim", "--controller", "pd", "--duration", "3.5", "--watchdog-ms", "2000", "--mcap", mcap.to_str().unwrap()]);
    assert!(ok_ && err.contains("duration reached"), "{err}");
    assert!(err.lines().any(|l| l.contains("WARN") && l.contains("encoder: ") && l.ends_with("dropped")), "{err}");
    let msgs = mcap_messages(&mcap);
    let faults: Vec<serde_json::Value> = msgs.iter().filter(|m| m.0 == "/pendulum/fault").map(|m| serde_json::from_slice(&m.5).unwrap()).collect();
    assert!(faults.first().is_some_and(|f| f["sensor"] == "encoder" && f["active"] == true), "{faults:?}");
    // the loop's observer (the frames' own estimates are on /pendulum/estimate)
    let est_max = msgs.iter().filter(|m| m.0 == "/pendulum/state").map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap()["theta"].as_f64().unwrap_or(0.0).abs()).fold(0.0, f64::max);
    let true_max = std::fs::read_to_string(gt).unwrap().lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap().abs()).fold(0.0, f64::max);
    assert!((est_max - true_max).to_degrees().abs() < 1.0, "the estimate's largest |θ| {:.2}° against the frames' {:.2}°", est_max.to_degrees(), true_max.to_degrees());
}

#[test]
fn live_says_what_it_sees_once_a_second_on_a_terminal_and_warns_of_an_unmeasured_latency() {
    // on a terminal (util-linux's `script` gives the run one): a status line a second
    let bin = env!("CARGO_BIN_EXE_pendulum");
    let out = Command::new("script")
        .args(["-qec", &format!("{bin} live --camera sim --cart sim --duration 2.5 --no-predict"), "/dev/null"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}");
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with("t ") && l.contains(" fps (")).collect();
    assert_eq!(lines.len(), 2, "{text}");
    for l in &lines {
        assert!(l.contains("θ ") && l.contains(" N ") && l.contains("tags 0,1,10") && l.contains("latency 40 ms"), "{l}");
    }
    // not on a pipe
    let (ok_, err) = live(&["--camera", "sim", "--cart", "sim", "--duration", "1.2", "--no-predict"]);
    assert!(ok_ && !err.contains(" fps ("), "{err}");
    // a rig that never had its latency measured, on a camera that has one
    let rig = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig.toml");
    let (ok_, err) = live(&["--camera", "sim", "--cart", "sim", "--rig", rig, "--sim-latency-ms", "30", "--duration", "1", "--no-predict"]);
    assert!(ok_, "{err}");
    assert_eq!(err.lines().filter(|l| l.contains("gives no camera latency") && l.contains("calibrate latency")).count(), 1, "{err}");
    let (_, err) = live(&["--camera", "sim", "--cart", "sim", "--rig", rig, "--latency-ms", "30", "--sim-latency-ms", "30", "--duration", "1", "--no-predict"]);
    assert!(!err.contains("gives no camera latency"), "{err}");
}

#[test]
fn live_check_reports_each_second_moves_no_motor_and_gives_a_verdict() {
    // issue #25: the camera, the tags and the cart, rehearsed without motors
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("check.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(["live", "--camera", "sim", "--cart", "sim", "--check", "--duration", "3", "--mcap", mcap.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("check passed") && stdout.contains("next: `pendulum live"), "{stdout}");
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("check t")).collect();
    assert!(lines.len() >= 2, "a report a second: {stderr}");
    assert!(lines.iter().all(|l| l.contains("missing none") && l.contains("latency 40 ms (the built-in rig's)") && l.contains("encoder")), "{stderr}");
    // no motor moved: no command but the stop, and the rod held where it was
    let commands: Vec<serde_json::Value> = mcap_messages(&mcap).iter().filter(|m| m.0 == "/cart/command").map(|m| serde_json::from_slice(&m.5).unwrap()).collect();
    assert!(commands.iter().all(|c| c["stop"].is_boolean()), "{commands:?}");
    let th = truth(&mcap);
    assert!(th.iter().all(|p| (p.1 - 0.05).abs() < 1e-12), "the rod moved");
    // a rig whose latency was never measured: the verdict says what to do, non-zero
    let rig_file = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(["live", "--camera", "sim", "--cart", "sim", "--rig", rig_file, "--check", "--duration", "2"]).stdin(Stdio::null()).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    let last = stderr.lines().last().unwrap();
    assert!(last.contains("check failed") && last.contains("calibrate latency"), "{stderr}");
    // --check moves no motor, so it cannot excite
    let e = fails(&["live", "--camera", "sim", "--cart", "sim", "--check", "--excite", "0.05@1"]);
    assert!(e.contains("--check"), "{e}");
}

#[test]
fn a_watchdog_stop_names_the_tags_not_seen_and_says_its_reason_once() {
    let (ok_, err) = live(&["--camera", "sim", "--cart", "sim", "--latency-ms", "40", "--duration", "3", "--sim-freeze-s", "1"]);
    assert!(!ok_, "{err}");
    assert!(err.contains("watchdog") && err.contains("tags 0, 1 and 10 not seen for"), "{err}");
    assert_eq!(err.matches("motors stopped").count(), 1, "{err}");
}

/// (t, x) of a topic's messages.
fn xs(mcap: &Path, topic: &str) -> Vec<(f64, f64)> {
    series(mcap, topic, "x")
}

#[test]
fn the_nxt_driver_counts_travel_with_the_rigs_own_wheel() {
    // a cart on 21 mm wheels: a rig that says so reads the true travel, one
    // that leaves the wheel out (the NXT's 28 mm) reads 4/3 of it
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small.toml");
    let default = dir.path().join("default.toml");
    std::fs::write(&small, "M = 0.8\nm = 0.05061\nl = 0.65\nI = 0.00164\nb = 0.7672\ng = 9.8\nwheel_radius = 0.021\n").unwrap();
    std::fs::write(&default, "M = 0.8\nm = 0.05061\nl = 0.65\nI = 0.00164\nb = 0.7672\ng = 9.8\n").unwrap();
    for (params, want) in [(&small, 1.0), (&default, 0.028 / 0.021)] {
        let mcap = dir.path().join("wheel.mcap");
        let _ = std::fs::remove_file(&mcap);
        let (ok_, err) = live(&[
            "--camera", "sim", "--cart", "nxt:sim?link=instant", "--params", params.to_str().unwrap(), "--sim-params", small.to_str().unwrap(),
            "--controller", "none", "--excite", "0.05@1", "--sim-hold-rod", "--duration", "3", "--mcap", mcap.to_str().unwrap(),
        ]);
        assert!(ok_, "{err}");
        let (enc, truth) = (xs(&mcap, "/cart/encoder"), xs(&mcap, "/pendulum/truth"));
        let at = |t: f64| {
            let i = truth.partition_point(|p| p.0 < t).clamp(1, truth.len() - 1);
            let (a, b) = (truth[i - 1], truth[i]);
            a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)
        };
        // the slope of the encoder's travel against the true travel
        let pairs: Vec<(f64, f64)> = enc.iter().filter(|e| e.0 > truth[0].0 && e.0 < truth[truth.len() - 1].0).map(|e| (at(e.0), e.1)).collect();
        let (mx, my) = (pairs.iter().map(|p| p.0).sum::<f64>() / pairs.len() as f64, pairs.iter().map(|p| p.1).sum::<f64>() / pairs.len() as f64);
        let slope = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / pairs.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
        let travel = pairs.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max) - pairs.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        assert!(travel > 0.03, "the cart moved {travel} m");
        assert!((slope / want - 1.0).abs() < 0.02, "{}: encoder/true travel {slope:.4}, expected {want:.4}", params.display());
    }
}

#[test]
fn the_loop_balances_through_the_ev3_driver_on_a_fake_sysfs_tree_for_20_s() {
    // hardware in the loop for the EV3 (issue #22): the real driver writes
    // duty_cycle_sp and reads position on a fake ev3dev tree whose motors
    // drive the rendered rig, on a 7.4 V battery
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("ev3.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "ev3:sim?battery=7.4", "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05",
        "--sim-theta0", "0.0524", "--duration", "20", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_ && err.contains("duration reached"), "{err}");
    assert!(err.contains("ev3: ") && err.contains("position reads"), "the EV3 driver ran: {err}");
    let th = truth(&mcap);
    assert!(th.last().unwrap().0 > LEAD_S + 19.5, "truth to the end");
    let rms = theta_rms_deg(&th, f64::NEG_INFINITY);
    assert!(rms <= 0.5, "θ RMS over 20 s {rms:.3}°");
    let volts: Vec<f64> = mcap_messages(&mcap).iter().filter(|m| m.0 == "/cart/battery").map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap()["volts"].as_f64().unwrap()).collect();
    assert!(!volts.is_empty() && volts.iter().all(|v| (v - 7.4).abs() < 1e-6), "{volts:?}");
    // the encoder's travel is the cart's
    let (enc, tr) = (xs(&mcap, "/cart/encoder"), xs(&mcap, "/pendulum/truth"));
    let last = enc.last().unwrap();
    let near = tr.iter().min_by(|a, b| (a.0 - last.0).abs().total_cmp(&(b.0 - last.0).abs())).unwrap();
    assert!((last.1 - near.1).abs() < 0.003, "encoder {last:?} against truth {near:?}");
    // a tired battery, 7.4 V through 2.5 Ω: `voltage_now` reads it under the
    // motors' load (below 7.4 V as they pull, above as they brake), and a
    // 2 N·s push is still recovered
    let mcap = dir.path().join("ev3-tired.mcap");
    let (ok_, err) = live(&[
        "--camera", "sim", "--cart", "ev3:sim?battery=7.4&battery_ohm=2.5", "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05",
        "--sim-theta0", "0.0524", "--duration", "10", "--sim-disturbance", "impulse:2@4", "--mcap", mcap.to_str().unwrap(),
    ]);
    assert!(ok_ && err.contains("duration reached"), "a tired battery: {err}");
    let th = truth(&mcap);
    let late_rms = theta_rms_deg(&th, LEAD_S + 8.0);
    assert!(th.last().unwrap().0 > LEAD_S + 9.5 && late_rms <= 0.2, "a tired battery: θ RMS over the last 2 s {late_rms:.3}°");
    let volts: Vec<(f64, f64)> = mcap_messages(&mcap)
        .iter()
        .filter(|m| m.0 == "/cart/battery")
        .map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap())
        .map(|v| (v["t"].as_f64().unwrap(), v["volts"].as_f64().unwrap()))
        .collect();
    // within 2 V of it, but in the half second after the push, when the
    // pushed cart's back-EMF drives current back into the cells (one CI run
    // read 9.46 V there)
    let calm = |t: f64| !(LEAD_S + 3.9..LEAD_S + 4.5).contains(&t);
    assert!(volts.len() >= 8 && volts.iter().any(|v| (v.1 - 7.4).abs() >= 0.005) && volts.iter().filter(|v| calm(v.0)).all(|v| (v.1 - 7.4).abs() < 2.0), "{volts:?}");
    assert!(fails(&["live", "--camera", "sim", "--cart", "ev3:sim?battery_ohm=9"]).contains("battery_ohm=9"));
}
