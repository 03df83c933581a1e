//! End-to-end: `pendulum live --view` watched by Foxglove's own client
//! library, `@foxglove/ws-protocol` from npm (installed by `make jsenv`
//! under target/jsenv; tests/scripts/view-client/view_client.cjs). The
//! client connects on 127.0.0.1, subscribes to the image, the estimate and
//! the command, and reports each message's log time and own stamp: they
//! must be one time base, the Unix clock, and the images' header stamps
//! their log times.
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Messages of each topic the client collects.
const COUNT: usize = 20;

fn jsenv() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/jsenv/node_modules");
    assert!(p.join("@foxglove/ws-protocol").is_dir(), "{} is missing: run `make jsenv`, which installs @foxglove/ws-protocol with npm", p.display());
    p
}

fn unix_now_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64()
}

fn ns(v: &serde_json::Value) -> f64 {
    v.as_str().and_then(|s| s.parse::<u64>().ok()).unwrap_or_else(|| panic!("not a ns string: {v}")) as f64
}

#[test]
fn foxglove_client_receives_images_and_estimates_on_one_unix_time_base() {
    let modules = jsenv();
    let before = unix_now_s();
    let mut live = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        // the simulated rig balancing; a lenient watchdog for a loaded machine
        .args(["live", "--camera", "sim", "--cart", "sim", "--watchdog-ms", "2000", "--view", "--view-port", "0", "--duration", "60"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn pendulum live");
    let mut stderr = BufReader::new(live.stderr.take().unwrap());
    let mut port = None;
    let mut seen = String::new();
    for line in (&mut stderr).lines() {
        let line = line.unwrap();
        seen += &line;
        seen.push('\n');
        if let Some(p) = line.split("ws://127.0.0.1:").nth(1) {
            port = Some(p.trim().to_string());
            break;
        }
    }
    let Some(port) = port else {
        let _ = live.kill();
        panic!("live --view printed no ws:// address: {seen}");
    };
    // the rest of live's stderr, read so that it never blocks
    let rest = std::thread::spawn(move || stderr.lines().map_while(Result::ok).collect::<Vec<_>>().join("\n"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/view-client/view_client.cjs");
    let out = Command::new("node").arg(&script).args([port.as_str(), &COUNT.to_string()]).env("NODE_PATH", &modules).output().expect("run node");
    // stop live as Ctrl-C would: the motors stop and it exits
    unsafe { libc::kill(live.id() as i32, libc::SIGINT) };
    let status = live.wait().unwrap();
    let live_err = rest.join().unwrap();
    let after = unix_now_s();
    assert!(out.status.success(), "view_client failed: {}\nlive: {live_err}", String::from_utf8_lossy(&out.stderr));
    assert!(status.code().is_some(), "live did not exit on SIGINT: {status:?}\n{live_err}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["library"], "@foxglove/ws-protocol");
    let topics = &report["topics"];
    let images = topics["/camera/image"].as_array().unwrap();
    let estimates = topics["/pendulum/estimate"].as_array().unwrap();
    let commands = topics["/cart/command"].as_array().unwrap();
    assert!(images.len() >= COUNT && estimates.len() >= COUNT && commands.len() >= COUNT, "{report}");
    assert_eq!(images[0]["schema"], "foxglove.CompressedImage");
    assert_eq!((estimates[0]["encoding"].as_str(), estimates[0]["schema"].as_str()), (Some("json"), Some("pendulum.Estimate")));
    // every stamp is Unix time within the run, not seconds since its start (1970)
    let within_run = |t_s: f64| t_s >= before - 1.0 && t_s <= after + 1.0;
    for m in images {
        let (stamp, log) = (ns(&m["stamp_ns"]), ns(&m["log_time_ns"]));
        assert_eq!(stamp, log, "an image's header stamp is its log time: {m}");
        assert!(within_run(stamp * 1e-9), "image stamp {} s is not in the run [{before}, {after}]", stamp * 1e-9);
    }
    for m in estimates.iter().chain(commands) {
        let (t, log) = (m["t"].as_f64().unwrap(), ns(&m["log_time_ns"]));
        // t (s) and the log time (ns) are the same instant: f64 holds Unix ns to ~0.25 µs
        assert!((t * 1e9 - log).abs() < 1e3, "t {t} s vs log time {log} ns: {m}");
        assert!(within_run(t), "t = {t} s is not in the run [{before}, {after}]");
    }
    // a frame and its own estimate share one stamp exactly (Foxglove lines
    // them up): every image but those the client took before subscribing to
    // the estimates has its estimate's log time equal to its header stamp
    let exact = |v: &serde_json::Value| v.as_str().map(str::to_string).unwrap_or_else(|| v.to_string());
    let estimate_times: std::collections::BTreeSet<String> = estimates.iter().map(|m| exact(&m["log_time_ns"])).collect();
    let paired = images.iter().filter(|m| estimate_times.contains(&exact(&m["stamp_ns"]))).count();
    assert!(paired + 2 >= images.len(), "{paired} of {} images have an estimate with their stamp: {report}", images.len());
    // and the images and estimates interleave on that one clock
    let first_image = ns(&images[0]["log_time_ns"]) * 1e-9;
    let last_estimate = estimates.last().unwrap()["t"].as_f64().unwrap();
    assert!(last_estimate > first_image, "estimates after the first image: {last_estimate} vs {first_image}");
    eprintln!("MEASURED: estimate {} ms after its frame's image at p50 (TCP_NODELAY on the view's sockets)", report["estimate_after_image_ms_p50"]);
}
