//! End-to-end: `pendulum calibrate latency` on live recordings of the
//! simulated rig whose camera latency is known, and its errors.
mod common;
use common::*;

/// Records the simulated rig for 5 s, its camera rendering `rig`, with the
/// cart moved back and forth (the rod held), frames stamped with
/// `assumed_ms` while the camera really delivers them `true_ms` after
/// mid-exposure.
fn record(dir: &std::path::Path, rig: &str, name: &str, assumed_ms: &str, true_ms: &str, excite: bool) -> std::path::PathBuf {
    record_through(dir, rig, name, assumed_ms, true_ms, excite, "sim")
}

/// [`record`], with the cart `cart` (`sim`, or a simulated NXT brick).
fn record_through(dir: &std::path::Path, rig: &str, name: &str, assumed_ms: &str, true_ms: &str, excite: bool, cart: &str) -> std::path::PathBuf {
    let mcap = dir.join(name);
    let mut args = vec!["live", "--camera", "sim", "--cart", cart, "--rig", rig, "--sim-hold-rod", "--latency-ms", assumed_ms, "--sim-latency-ms", true_ms, "--duration", "5", "--mcap", mcap.to_str().unwrap()];
    // back and forth by ±8 cm, or by ±0.1 mm: as good as not at all
    args.extend(["--excite", if excite { "0.08@1" } else { "0.0001@1" }]);
    ok(&args);
    mcap
}

/// The clean preset's rig as a file: the simulated camera renders it and the calibration reads it.
fn rig(dir: &std::path::Path) -> String {
    let ds = dir.join("one.mcap");
    ok(&["dataset", "generate", "--preset", "clean", "--frames", "2", "-o", ds.to_str().unwrap()]);
    ok(&["dataset", "export", ds.to_str().unwrap(), "--video", dir.join("one/frames/%05d.png").to_str().unwrap()]);
    dir.join("one/rig.toml").to_str().unwrap().to_string()
}

#[test]
fn a_known_camera_latency_is_recovered_within_two_milliseconds() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(dir.path());
    for (assumed, truth) in [("30", 55.0), ("80", 20.0)] {
        let rec = record(dir.path(), &rig, &format!("rec{assumed}.mcap"), assumed, &truth.to_string(), true);
        let out = dir.path().join(format!("calibrated{assumed}.toml"));
        let said = ok(&["calibrate", "latency", rec.to_str().unwrap(), "--rig", &rig, "-o", out.to_str().unwrap()]);
        let text = std::fs::read_to_string(&out).unwrap();
        let v: toml::Value = toml::from_str(&text).unwrap();
        let got = v["camera"]["latency_ms"].as_float().unwrap();
        assert!((got - truth).abs() <= 2.0, "true {truth} ms, calibrated {got} ms: {said}");
        // what the fit rests on, counted
        assert!(said.contains("check: the cart's tags give its x in") && said.contains(&format!("frames of {}", rec.display())), "{said}");
        // the rest of the rig is the input's
        let input: toml::Value = toml::from_str(&std::fs::read_to_string(&rig).unwrap()).unwrap();
        assert_eq!(v["tags"], input["tags"]);
    }
}

#[test]
fn the_latency_is_recovered_through_the_nxt_driver_over_a_bluetooth_link() {
    // the encoder read by the real NXT driver from a simulated brick that
    // answers each request 30 ms after it arrives (~32 readings a second)
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(dir.path());
    let rec = record_through(dir.path(), &rig, "bt.mcap", "30", "55", true, "nxt:sim?link=bluetooth");
    let out = dir.path().join("bt.toml");
    let said = ok(&["calibrate", "latency", rec.to_str().unwrap(), "--rig", &rig, "-o", out.to_str().unwrap()]);
    let v: toml::Value = toml::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let got = v["camera"]["latency_ms"].as_float().unwrap();
    assert!((got - 55.0).abs() <= 2.0, "true 55 ms, calibrated {got} ms: {said}");
}

#[test]
fn a_recording_without_motion_or_encoder_is_refused_and_no_rig_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(dir.path());
    let out = dir.path().join("out.toml");
    // the cart held still
    let still = record(dir.path(), &rig, "still.mcap", "40", "40", false);
    let e = fails(&["calibrate", "latency", still.to_str().unwrap(), "--rig", &rig, "-o", out.to_str().unwrap()]);
    assert!(e.contains("hardly moved"), "{e}");
    // a simulator recording has no encoder and says nothing of its stamps
    let sim = dir.path().join("sim.mcap");
    ok(&["sim", "--duration", "1", "--mcap", sim.to_str().unwrap()]);
    let e = fails(&["calibrate", "latency", sim.to_str().unwrap(), "--rig", &rig, "-o", out.to_str().unwrap()]);
    assert!(e.contains("rig.toml attachment"), "{e}");
    // a recording with the rig but no encoder
    let bare = dir.path().join("bare.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&bare).unwrap())).unwrap();
        let data = std::fs::read(&rig).unwrap();
        w.attach(&mcap::Attachment { log_time: 0, create_time: 0, name: "rig.toml".into(), media_type: "application/toml".into(), data: data.into() }).unwrap();
        w.finish().unwrap();
    }
    let e = fails(&["calibrate", "latency", bare.to_str().unwrap(), "--rig", &rig, "-o", out.to_str().unwrap()]);
    assert!(e.contains("/cart/encoder"), "{e}");
    assert!(!out.exists(), "no rig written");
    assert_eq!(entries(dir.path()).iter().filter(|n| n.contains(".part")).count(), 0);
}

#[test]
fn the_latency_recipe_runs_as_written_on_the_built_in_rig() {
    // issue #25: the rod is neither held nor limited (it falls and swings
    // through 180° while the cart moves), the built-in rig needs no file
    // (the recording carries it), and the run says its stop once
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("shake.mcap");
    let out = pendulum(&["live", "--camera", "sim", "--cart", "sim", "--excite", "0.08@1", "--duration", "5", "--mcap", rec.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{err}");
    assert_eq!(err.matches("motors stopped").count(), 1, "{err}");
    assert!(err.contains("duration reached"), "{err}");
    let cal = dir.path().join("rig.toml");
    let said = ok(&["calibrate", "latency", rec.to_str().unwrap(), "-o", cal.to_str().unwrap()]);
    let v: toml::Value = toml::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    // the built-in rig's simulated camera delivers 40 ms after mid-exposure
    let got = v["camera"]["latency_ms"].as_float().unwrap();
    assert!((got - 40.0).abs() <= 2.0, "true 40 ms, calibrated {got} ms: {said}");
}
