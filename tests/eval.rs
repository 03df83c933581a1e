//! End-to-end: `pendulum eval` on generated datasets; the accuracy goals of
//! the vision issue checked on small (seeded, deterministic) datasets.
mod common;
use common::*;

#[test]
fn eval_reports_accuracy_beside_the_angle_sensor() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    for preset in ["clean", "occlusion"] {
        ok(&["dataset", "generate", "--preset", preset, "--seed", "9", "--frames", "150", "-o", &p(&format!("{preset}.mcap"))]);
    }
    let out = ok(&["eval", &p("clean.mcap"), &p("occlusion.mcap"), "--json", "--plot", &p("err.svg")]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let clean = &v[0];
    assert!(clean["detection_rate"].as_f64().unwrap() >= 0.995);
    let th = &clean["theta_deg"]["smoothed"];
    assert!(th["rms"].as_f64().unwrap() <= 0.02, "{th}");
    assert_eq!(th["over_1deg"], 0);
    assert!(clean["omega_deg_s"]["smoothed_rms"].as_f64().unwrap() <= 2.0);
    // the smoother beats finite differences of the raw fits
    assert!(clean["omega_deg_s"]["smoothed_rms"].as_f64().unwrap() < clean["omega_deg_s"]["finite_difference_rms"].as_f64().unwrap());
    // causal lag under one frame
    assert!(clean["causal_lag_ms"].as_f64().unwrap().abs() < clean["frame_interval_ms"].as_f64().unwrap());
    // the 1° sensor: quantisation error is uniform in ±0.5°, RMS ≈ 0.29°
    let s = clean["angle_sensor_deg"]["rms"].as_f64().unwrap();
    assert!((0.2..0.4).contains(&s), "{s}");
    assert!(th["rms"].as_f64().unwrap() * 10.0 < s, "an order of magnitude better than the sensor");
    let occ = &v[1];
    assert!(occ["visible_frames"].as_u64().unwrap() < 150);
    // frames not fully visible may still have one tag: any valid angle there must be right
    assert!(occ["hidden_frames_theta_err_max_deg"].as_f64().map_or(true, |e| e < 0.5));
    assert!(std::fs::read_to_string(p("err.svg")).unwrap().contains("polyline"));
    // another rig runs beside the true one: the same rig gives the same error,
    // a rig whose pivot height is 1 mm off gives a worse one
    ok(&["dataset", "export", &p("clean.mcap"), "--video", &p("x/v.mkv")]);
    let same: serde_json::Value = serde_json::from_str(&ok(&["eval", &p("clean.mcap"), "--rig", &p("x/rig.toml"), "--json"])).unwrap();
    assert_eq!(same[0]["true_rig_theta_deg"]["rms"], same[0]["theta_deg"]["smoothed"]["rms"]);
    let rig = std::fs::read_to_string(p("x/rig.toml")).unwrap();
    let moved = rig.replace("tvec = [0.0, 0.25, 1.0]", "tvec = [0.0, 0.251, 1.0]");
    assert_ne!(moved, rig, "the rig file has the example tvec");
    std::fs::write(p("moved.toml"), moved).unwrap();
    let off: serde_json::Value = serde_json::from_str(&ok(&["eval", &p("clean.mcap"), "--rig", &p("moved.toml"), "--json"])).unwrap();
    let (with, truth) = (off[0]["theta_deg"]["smoothed"]["rms"].as_f64().unwrap(), off[0]["true_rig_theta_deg"]["rms"].as_f64().unwrap());
    assert!(with > 2.0 * truth, "{with} vs {truth}");
    let table = ok(&["eval", &p("clean.mcap"), "--rig", &p("moved.toml")]);
    assert!(table.contains("θ RMS with the true rig"), "{table}");
    // a table by default
    let table = ok(&["eval", &p("clean.mcap")]);
    assert!(table.starts_with("| dataset |") && table.contains("| clean |"), "{table}");
}

#[test]
fn eval_rejects_what_is_not_a_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    ok(&["sim", "--duration", "1", "--mcap", &p("sim.mcap")]);
    // what is missing, and how to make a dataset instead
    let e = fails(&["eval", &p("sim.mcap")]);
    assert!(e.contains("no `rig.toml` attachment") && e.contains("ground truth") && e.contains("pendulum dataset generate --preset"), "{e}");
    assert!(fails(&["eval", &p("nothing.mcap")]).contains("nothing.mcap"));
    std::fs::create_dir(p("empty")).unwrap();
    assert!(fails(&["eval", &p("empty")]).contains("no .mcap"));
}

/// Each frame's own truth in a `live --mcap` recording of the simulated rig:
/// the `/pendulum/truth` messages that carry its ordinal, (t, θ).
fn frame_truths(rec: &std::path::Path) -> std::collections::BTreeMap<u64, (f64, f64)> {
    mcap_messages(rec)
        .into_iter()
        .filter(|m| m.0 == "/pendulum/truth")
        .filter_map(|m| {
            let v: serde_json::Value = serde_json::from_slice(&m.5).unwrap();
            Some((v["frame"].as_u64()?, (v["t"].as_f64().unwrap(), v["theta"].as_f64().unwrap())))
        })
        .collect()
}

#[test]
fn eval_pairs_a_live_recording_by_mid_exposure_and_agrees_with_track() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    // the simulated camera delivers 60 ms after mid-exposure; one run stamps
    // its frames with that, the other with 45 ms (15 ms late)
    for (name, assumed) in [("right.mcap", "60"), ("late.mcap", "45")] {
        ok(&["live", "--camera", "sim", "--cart", "sim", "--sim-latency-ms", "60", "--latency-ms", assumed, "--sim-theta0", "0.05", "--duration", "3", "--mcap", &p(name)]);
    }
    let eval = |name: &str| -> serde_json::Value { serde_json::from_str::<serde_json::Value>(&ok(&["eval", &p(name), "--json"])).unwrap()[0].clone() };
    let right = eval("right.mcap");
    let t_err = right["t_err_ms"]["rms"].as_f64().unwrap();
    assert!(t_err < 2.0, "stamped with the true latency: {t_err} ms off");
    let late = eval("late.mcap");
    let t_err = late["t_err_ms"]["mean"].as_f64().unwrap();
    assert!((t_err - 15.0).abs() < 2.0, "stamped 15 ms late: eval says {t_err} ms");
    // a frame and its own estimate share one log time exactly; the loop's
    // observer is on /pendulum/state, at its ticks
    let msgs = mcap_messages(std::path::Path::new(&p("right.mcap")));
    let at = |topic: &str| msgs.iter().filter(|m| m.0 == topic).map(|m| m.4).collect::<Vec<u64>>();
    let (images, estimates) = (at("/camera/image"), at("/pendulum/estimate"));
    assert!(images.len() > 150 && images == estimates, "{} images, {} estimates, not at the same stamps", images.len(), estimates.len());
    assert!(at("/pendulum/state").len() > 150);
    // the first frames keep their own times: the clock leaves room before the first arrival
    let truth = frame_truths(std::path::Path::new(&p("right.mcap")));
    assert!(truth.len() > 150, "{} frames with their own truth", truth.len());
    assert!(truth[&0].0 > 0.5 && truth[&1].0 > truth[&0].0, "{:?} {:?}", truth[&0], truth[&1]);
    // eval's θ error is what `track` gives against the same truths
    let eval_rms = right["theta_deg"]["smoothed"]["rms"].as_f64().unwrap();
    assert!(eval_rms > 0.0 && eval_rms < 0.05, "{eval_rms}°");
    ok(&["track", &p("right.mcap"), "--csv", &p("track.csv")]);
    let csv = std::fs::read_to_string(p("track.csv")).unwrap();
    let mut sq = Vec::new();
    let mut times = Vec::new();
    for line in csv.lines().skip(1) {
        let v: Vec<&str> = line.split(',').collect();
        let (frame, t, theta, valid): (u64, f64, f64, bool) = (v[0].parse().unwrap(), v[1].parse().unwrap(), v[2].parse().unwrap(), v[5] == "1");
        let (t_true, theta_true) = truth[&frame];
        assert!((t - t_true).abs() < 2e-3, "frame {frame}: track's t {t} s, its mid-exposure {t_true} s");
        times.push(t);
        if valid {
            sq.push((theta - theta_true).to_degrees().powi(2));
        }
    }
    assert!(times.windows(2).all(|w| w[1] > w[0]), "track's times rise from the first frame");
    let track_rms = (sq.iter().sum::<f64>() / sq.len() as f64).sqrt();
    assert!((eval_rms / track_rms - 1.0).abs() < 0.10, "eval {eval_rms:.5}° against track {track_rms:.5}°");
}
