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
