//! End-to-end: `pendulum model` and `pendulum sim`, with real output files.
mod common;
use common::*;

#[test]
fn model_json_has_the_contract_shape_and_paper_poles() {
    let out = ok(&["model", "--preset", "paper", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["preset"], "paper");
    for k in ["M", "m", "b", "I", "l", "g"] {
        assert!(v["params"][k].is_number(), "{k}");
    }
    let mut poles: Vec<f64> = v["poles"].as_array().unwrap().iter().map(|p| p["re"].as_f64().unwrap()).collect();
    poles.sort_by(f64::total_cmp);
    for (g, w) in poles.iter().zip([-3.8844, -0.8989, 3.8286]) {
        assert!((g - w).abs() < 5e-5, "{poles:?}");
    }
    let zeros = v["zeros"].as_array().unwrap();
    assert_eq!(zeros.len(), 1);
    assert!(zeros[0]["re"].as_f64().unwrap().abs() < 1e-9);
}

#[test]
fn model_text_prints_b_as_a_column_without_negative_zeros() {
    let out = ok(&["model", "--preset", "paper"]);
    assert!(!out.contains("-0.00000"), "{out}");
    // four rows [A row] [B entry]; B = (0, 1/(M+m)·…, 0, −…) as a column
    let rows: Vec<&str> = out.lines().filter(|l| l.trim_start().starts_with('[')).collect();
    assert_eq!(rows.len(), 4, "{out}");
    let b: Vec<f64> = rows.iter().map(|r| r.rsplit('[').next().unwrap().trim_end_matches(']').trim().parse().unwrap()).collect();
    assert_eq!(b[0], 0.0);
    assert_eq!(b[2], 0.0);
    assert!(b[1] > 0.0 && b[3] < 0.0, "{b:?}");
    // a missing argument is named in the one-line error
    assert!(fails(&["track", "x.mkv"]).contains("--csv"));
}

#[test]
fn model_reads_a_params_file_and_rejects_a_malformed_one() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("rig.toml");
    std::fs::write(&good, "M = 0.5\nm = 0.2\nb = 0.1\nI = 0.006\nl = 0.3\ng = 9.8\n").unwrap();
    let v: serde_json::Value = serde_json::from_str(&ok(&["model", "--params", good.to_str().unwrap(), "--json"])).unwrap();
    let max = v["poles"].as_array().unwrap().iter().map(|p| p["re"].as_f64().unwrap()).fold(f64::MIN, f64::max);
    assert!((max - 5.5651).abs() < 5e-5, "the CTMS values give the CTMS poles");

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "M = 0.5\nm = 0.2\nb = 0.1\nI = 0.006\nl = 0.3\ng = 9.8\nmass = 3\n").unwrap();
    let e = fails(&["model", "--params", bad.to_str().unwrap()]);
    assert!(e.contains("mass"), "names the unknown key: {e}");
    std::fs::write(&bad, "M = -0.5\nm = 0.2\nb = 0.1\nI = 0.006\nl = 0.3\ng = 9.8\n").unwrap();
    assert!(fails(&["model", "--params", bad.to_str().unwrap()]).contains("M"));
    // a static friction under the sliding one, in one line naming it and the file
    std::fs::write(&bad, "M = 0.5\nm = 0.2\nb = 0.1\nI = 0.006\nl = 0.3\ng = 9.8\ncoulomb = 1.4\nstiction = 1.0\n").unwrap();
    let e = fails(&["model", "--params", bad.to_str().unwrap()]);
    assert!(e.contains("stiction") && e.contains("bad.toml") && e.lines().count() == 1, "{e}");
    std::fs::write(&good, "M = 0.5\nm = 0.2\nb = 0.1\nI = 0.006\nl = 0.3\ng = 9.8\ncoulomb = 1.4\nstiction = 2.1\n").unwrap();
    assert!(ok(&["model", "--params", good.to_str().unwrap()]).contains("static friction 2.1 N: left out of the linear model (every loop compensates it"));
    std::fs::write(&bad, "M = [").unwrap();
    fails(&["model", "--params", bad.to_str().unwrap()]);
    fails(&["model", "--params", dir.path().join("missing.toml").to_str().unwrap()]);
}

#[test]
fn a_rigs_plant_table_is_the_plant_of_every_verb_and_a_bad_one_is_named() {
    // the rig's [plant] (interfaces.md §2): the same numbers as a params file
    let dir = tempfile::tempdir().unwrap();
    let flat = dir.path().join("heavy.toml");
    let plant = "M = 1.0\nm = 0.1215\nl = 0.403\nI = 0.00151\nb = 0.7672\ng = 9.8\n";
    std::fs::write(&flat, plant).unwrap();
    let rig = dir.path().join("rig.toml");
    let example = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig.toml")).unwrap();
    std::fs::write(&rig, format!("{example}\n[plant]\n{plant}wheel_radius = 0.021\ngear_ratio = 1.67\n")).unwrap();
    let poles = |p: &std::path::Path| -> Vec<f64> {
        let v: serde_json::Value = serde_json::from_str(&ok(&["model", "--params", p.to_str().unwrap(), "--json"])).unwrap();
        assert_eq!(v["params"]["M"], 1.0);
        v["poles"].as_array().unwrap().iter().map(|p| p["re"].as_f64().unwrap()).collect()
    };
    assert_eq!(poles(&flat), poles(&rig));
    // and not the paper's: 4.98 against 3.83
    assert!(poles(&rig).iter().any(|p| (p - 4.9781).abs() < 1e-3), "{:?}", poles(&rig));
    // sim, compare and sweep read it too
    let json = dir.path().join("s.json");
    ok(&["sim", "--params", rig.to_str().unwrap(), "--controller", "pd", "--theta0", "0.05", "--duration", "3", "--json", json.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["preset"].as_str(), Some(rig.to_str().unwrap()));
    assert_eq!(v["balanced"], true);
    ok(&["compare", "--params", rig.to_str().unwrap(), "--duration", "3"]);
    ok(&["sweep", "--params", rig.to_str().unwrap(), "--fps", "60", "--transfer-ms", "20", "--duration", "2"]);
    // a plant with NaN, zero or negative masses or lengths, or a drive that
    // cannot push, is refused in one line naming the field and the file
    for (bad, field) in [("M = nan", "`M`"), ("m = 0.0", "`m`"), ("l = -0.4", "`l`"), ("I = -1.0", "`I`"), ("b = nan", "`b`"), ("wheel_radius = 0.0", "`wheel_radius`"), ("motor_r = -6.7", "`motor_r`")] {
        let key = bad.split(' ').next().unwrap();
        let table: String = format!("{plant}wheel_radius = 0.021\n").lines().filter(|l| !l.starts_with(&format!("{key} "))).map(|l| format!("{l}\n")).collect();
        std::fs::write(&rig, format!("{example}\n[plant]\n{table}{bad}\n")).unwrap();
        for verb in [&["model", "--params"][..], &["sim", "--params"], &["demo", "--out", dir.path().join("demo").to_str().unwrap(), "--params"]] {
            let mut args = verb.to_vec();
            args.push(rig.to_str().unwrap());
            let e = fails(&args);
            assert!(e.contains(field) && e.contains("rig.toml [plant]"), "{args:?}: {e}");
        }
    }
    std::fs::write(&rig, format!("{example}\n[plant]\n{plant}wheels = 4\n")).unwrap();
    assert!(fails(&["model", "--params", rig.to_str().unwrap()]).contains("wheels"));
    // a rig with a [plant] is still a rig for tracking
    std::fs::write(&rig, format!("{example}\n[plant]\n{plant}")).unwrap();
    ok(&["dataset", "generate", "--preset", "clean", "--seed", "1", "--frames", "3", "-o", dir.path().join("d.mcap").to_str().unwrap()]);
    ok(&["dataset", "export", dir.path().join("d.mcap").to_str().unwrap(), "--video", dir.path().join("v/frames/%05d.png").to_str().unwrap()]);
    let exported = std::fs::read_to_string(dir.path().join("v/rig.toml")).unwrap();
    std::fs::write(&rig, format!("{exported}\n[plant]\n{plant}")).unwrap();
    let csv = dir.path().join("t.csv");
    ok(&["track", dir.path().join("v/frames/%05d.png").to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    let valid = std::fs::read_to_string(&csv).unwrap().lines().skip(1).filter(|l| l.split(',').nth(5) == Some("1")).count();
    assert_eq!(valid, 3, "every frame tracked with the [plant] table in the rig");
}

#[test]
fn bad_sim_input_fails_cleanly_without_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("t.csv");
    let c = csv.to_str().unwrap();
    assert!(fails(&["sim", "--preset", "moon", "--csv", c]).contains("moon"));
    assert!(fails(&["sim", "--duration", "-1", "--csv", c]).contains("duration"));
    assert!(fails(&["sim", "--disturbance", "kick:1@2", "--csv", c]).contains("disturbance"));
    assert!(fails(&["sim", "--frobnicate"]).contains("frobnicate"));
    assert!(fails(&["sim", "--rate", "0"]).contains("rate"));
    // nonsense that once hung, aborted or reported a balanced run
    for (flag, value) in [("--duration", "1e12"), ("--duration", "nan"), ("--dt", "1e-12"), ("--theta0", "1e300"), ("--force-noise", "nan"), ("--force-noise", "-1")] {
        let e = fails(&["sim", flag, value, "--csv", c]);
        assert!(e.contains(flag), "{flag} {value}: {e}");
    }
    let e = fails(&["sim", "--sensor", "vision", "--transfer-ms", "inf", "--csv", c]);
    assert!(e.contains("--transfer-ms"), "{e}");
    assert!(entries(dir.path()).is_empty(), "no output files: {:?}", entries(dir.path()));
    // an output folder that does not exist
    let e = fails(&["sim", "--duration", "1", "--csv", dir.path().join("no/such/t.csv").to_str().unwrap()]);
    assert!(e.contains("t.csv"), "{e}");
}

#[test]
fn uncontrolled_csv_follows_the_nonlinear_plant() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("traj.csv");
    ok(&["sim", "--controller", "none", "--theta0", "0.1", "--duration", "2", "--csv", csv.to_str().unwrap()]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,theta,omega,x,v,force"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 200, "one row per 10 ms control step");
    assert_eq!(rows[0][1], 0.1);
    assert!(rows.iter().all(|r| r[5] == 0.0), "force is 0");
    // the rod falls and swings through hanging (|θ| > π/2)
    assert!(rows.iter().any(|r| r[1].abs() > std::f64::consts::FRAC_PI_2));
    // energy-like check: the frictionless-pivot rod never rises above its start
    // height while the cart (with friction) only loses energy: cos θ ≤ cos θ0 + ε
    assert!(rows.iter().all(|r| r[1].cos() <= 0.1f64.cos() + 1e-6));
}

#[test]
fn pd_run_writes_json_csv_mcap_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let (json, csv, mcap, svg) = (p("s.json"), p("t.csv"), p("r.mcap"), p("r.svg"));
    ok(&[
        "sim", "--controller", "pd", "--sensor", "angle-sensor", "--duration", "6", "--theta0", "0.0873",
        "--disturbance", "impulse:0.4@3", "--json", &json, "--csv", &csv, "--mcap", &mcap, "--plot", &svg,
    ]);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for k in ["controller", "sensor", "duration_s", "balanced", "theta_rms_deg", "theta_max_deg", "x_max_m", "settling_time_s", "overshoot_pct", "estimate_rms_deg", "frames", "frames_valid"] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    assert_eq!(v["controller"], "pd");
    assert_eq!(v["sensor"], "angle-sensor");
    assert_eq!(v["balanced"], true);
    assert!((v["duration_s"].as_f64().unwrap() - 6.0).abs() < 1e-9);
    // 1° quantisation: the reading error is uniform in ±0.5°, RMS 0.29°
    let est = v["estimate_rms_deg"].as_f64().unwrap();
    assert!((0.15..0.45).contains(&est), "{est}");

    let rows = std::fs::read_to_string(&csv).unwrap().lines().count() - 1;
    assert_eq!(rows, 600);

    let msgs = mcap_messages(std::path::Path::new(&mcap));
    let count = |t: &str| msgs.iter().filter(|m| m.0 == t).count();
    assert_eq!(count("/pendulum/truth"), 600);
    assert_eq!(count("/pendulum/angle_sensor"), 600);
    assert_eq!(count("/pendulum/estimate"), 600);
    assert_eq!(count("/cart/command"), 600);
    for m in &msgs {
        assert_eq!(m.2, "jsonschema");
        assert_eq!(m.3, "json");
        let body: serde_json::Value = serde_json::from_slice(&m.5).unwrap();
        let t = body["t"].as_f64().unwrap();
        assert_eq!(m.4, (t * 1e9).round() as u64, "log time is the sample time");
    }
    let cmd: serde_json::Value = serde_json::from_slice(&msgs.iter().find(|m| m.0 == "/cart/command").unwrap().5).unwrap();
    assert!(cmd["gains"]["kp"].as_f64().unwrap() > 0.0);
    let svg_text = std::fs::read_to_string(&svg).unwrap();
    assert!(svg_text.starts_with("<svg") && svg_text.contains("polyline"), "an SVG with lines");
    assert_eq!(entries(dir.path()), vec!["r.mcap", "r.svg", "s.json", "t.csv"], "no temporaries left");
}

#[test]
fn uncontrolled_run_is_not_balanced() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("s.json");
    ok(&["sim", "--controller", "none", "--theta0", "0.05", "--duration", "3", "--json", json.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["balanced"], false);
    assert!(v["estimate_rms_deg"].is_null());
}

#[test]
fn compare_reproduces_pd_beating_pid_on_the_paper_preset() {
    let v: serde_json::Value = serde_json::from_str(&ok(&["compare", "--json"])).unwrap();
    let rows = v.as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["controller"].as_str().unwrap()).collect();
    assert_eq!(names, ["pd", "pid", "fuzzy", "fuzzy-pid", "fuzzy-pid-paper"]);
    for r in rows {
        assert_eq!(r["initial_angle"]["balanced"], true, "{r}");
        assert_eq!(r["impulse"]["balanced"], true, "{r}");
        assert!(r["max_impulse_n_s"].as_f64().unwrap() >= 0.5, "each recovers from the table's own impulse: {r}");
    }
    let settle = |i: usize| rows[i]["initial_angle"]["settling_time_s"].as_f64().unwrap();
    assert!(settle(0) < settle(1), "PD settles faster than PID, as in the paper");
    assert!(fails(&["compare", "--theta0", "0"]).contains("theta0"));
    // the impulse comes at 1 s: a shorter run could not show recovery
    assert!(fails(&["compare", "--duration", "1"]).contains("--duration"));
    assert!(fails(&["compare", "--duration", "1e12"]).contains("--duration"));
}

#[test]
fn compare_on_the_papers_transfer_function() {
    // the paper's Θ(s)/F(s) alone: PD leaves a pole at +0.107 s⁻¹, so it never
    // holds the 2 % band; the PID's integral does
    let v: serde_json::Value = serde_json::from_str(&ok(&["compare", "--plant", "tf", "--json", "--robustness-steps", "0"])).unwrap();
    let rows = v.as_array().unwrap();
    let settle = |i: usize| rows[i]["initial_angle"]["settling_time_s"].clone();
    assert!(settle(0).is_null(), "PD does not settle on Θ(s)/F(s): {}", rows[0]);
    let pid = settle(1).as_f64().unwrap();
    assert!(pid > 2.0 && pid < 5.0, "PID settles: {pid}");
    assert!(rows[0]["initial_angle"]["x_max_m"].as_f64().unwrap() > 1.0, "the PD's cart drifts away");
    assert!(fails(&["compare", "--plant", "tf", "--sensor", "vision"]).contains("--plant tf"));
}

#[test]
fn vision_in_the_loop_balances_and_records_images() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    ok(&["sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--duration", "3", "--json", &p("s.json"), "--mcap", &p("r.mcap")]);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("s.json")).unwrap()).unwrap();
    assert_eq!(v["sensor"], "vision");
    assert_eq!(v["balanced"], true);
    assert_eq!(v["frames"], 180, "60 fps for 3 s");
    assert!(v["frames_valid"].as_u64().unwrap() >= 178);
    // the observer's estimate (what the controller acted on) is far better than 1° quantisation
    assert!(v["estimate_rms_deg"].as_f64().unwrap() < 0.15, "{}", v["estimate_rms_deg"]);
    assert!(v["estimate_omega_rms_deg_s"].as_f64().unwrap() < 10.0, "{}", v["estimate_omega_rms_deg_s"]);
    assert!(v["observer"]["readings"].as_u64().unwrap() >= 178);
    let msgs = mcap_messages(std::path::Path::new(&p("r.mcap")));
    let images = msgs.iter().filter(|m| m.0 == "/camera/image").count();
    assert!(images >= 178, "{images} camera frames recorded");
    assert!(msgs.iter().any(|m| m.0 == "/camera/image" && m.1 == "foxglove.CompressedImage"));
    // each frame with its own estimate at its stamp, the observer on /pendulum/state
    let at = |topic: &str| msgs.iter().filter(|m| m.0 == topic).map(|m| m.4).collect::<Vec<u64>>();
    assert_eq!(at("/camera/image"), at("/pendulum/estimate"), "a frame and its estimate share one stamp");
    assert!(at("/pendulum/state").len() >= 170, "the observer at its ticks");
    // the loop's state carries the cart's velocity, which follows the truth's
    let json_of = |topic: &str| msgs.iter().filter(|m| m.0 == topic).map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap()).collect::<Vec<_>>();
    let truth: std::collections::HashMap<u64, f64> = json_of("/pendulum/truth").iter().map(|t| ((t["t"].as_f64().unwrap() * 1e3).round() as u64, t["v"].as_f64().unwrap())).collect();
    let errors: Vec<f64> = json_of("/pendulum/state").iter().filter_map(|s| truth.get(&((s["t"].as_f64().unwrap() * 1e3).round() as u64)).map(|v| s["v"].as_f64().unwrap() - v)).collect();
    assert!(errors.len() >= 170, "{} states matched to the truth", errors.len());
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(rms < 0.05, "the state's v is {rms} m/s RMS off the truth's");
}

#[test]
fn the_camera_loop_survives_webcam_latency_with_drops() {
    // 60 fps, 50 ms transfer, 5 % of frames lost, a push at 5 s: the observer
    // predicts every late frame to the tick with the model and the encoder
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("s.json");
    ok(&["sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--transfer-ms", "50", "--drop-rate", "0.05", "--duration", "8", "--disturbance", "impulse:0.5@5", "--json", j.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    assert_eq!(v["balanced"], true, "{v}");
    assert_eq!(v["stopped"], false, "{v}");
    let delivered = v["frames_delivered"].as_u64().unwrap();
    assert!((430..475).contains(&delivered), "about 5 % of 480 frames lost: {delivered}");
    assert!(v["theta_rms_deg"].as_f64().unwrap() < 1.0, "{v}");
}

/// The camera in the loop through a rolling shutter (a 25 ms readout at
/// 60 fps, the rig saying so): each band of rows drawn at its own time,
/// each frame leaving the camera after its last row. Fuzzy-PID balances,
/// and the estimate is within issue #26's 20 % of a global shutter's at
/// the same latency from mid-exposure (docs/results.md's table has the
/// figures: 1.05–1.15× over three seeds of 20 s, 1.08× here).
#[test]
fn a_rolling_shutter_in_the_loop_costs_the_estimate_little() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| {
        let json = dir.path().join("s.json");
        let mut args = vec!["sim", "--sensor", "vision", "--controller", "fuzzy-pid", "--duration", "10", "--theta0", "0.0524", "--drop-rate", "0.05", "--json", json.to_str().unwrap()];
        args.extend_from_slice(extra);
        ok(&args);
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["balanced"], true, "{extra:?}: {v}");
        v["estimate_rms_deg"].as_f64().unwrap()
    };
    let rolling = run(&["--readout-ms", "25", "--transfer-ms", "8"]);
    // the same latency from mid-exposure: 1 + 12.5 + 8 ms
    let global = run(&["--transfer-ms", "20.5"]);
    eprintln!("estimate RMS {rolling:.4}° through the rolling shutter, {global:.4}° through a global one");
    assert!(rolling < 1.2 * global, "{rolling}° against {global}°");
    let e = fails(&["sim", "--sensor", "vision", "--readout-ms", "nan"]);
    assert!(e.contains("--readout-ms"), "{e}");
}

#[test]
fn a_slipping_wheel_is_dropped_taken_back_and_recorded_and_the_loop_stays_up() {
    // the encoder counts half the cart's travel from 3 s to 5 s; a push at
    // 3.5 s makes the cart travel. 60 fps, 30 ms latency, 5 % drops.
    let dir = tempfile::tempdir().unwrap();
    // `walk`: the encoder offset's random walk, the default's when None
    let run = |gate: &str, walk: Option<&str>, name: &str| {
        let json = dir.path().join(format!("{name}.json"));
        let mcap = dir.path().join(format!("{name}.mcap"));
        let mut args = vec![
            "sim", "--controller", "pd", "--sensor", "vision", "--theta0", "0.05", "--duration", "8", "--drop-rate", "0.05", "--transfer-ms", "30",
            "--encoder-slip", "3:2:0.5", "--disturbance", "impulse:0.3@3.5", "--gate-sigma", gate,
            "--json", json.to_str().unwrap(), "--mcap", mcap.to_str().unwrap(),
        ];
        args.extend(walk.map(|w| ["--encoder-walk", w]).into_iter().flatten());
        let out = pendulum(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (v, String::from_utf8_lossy(&out.stderr).to_string(), mcap)
    };
    let (v, stderr, mcap) = run("5", None, "gated");
    assert_eq!(v["balanced"], true, "{v}");
    assert!(v["theta_rms_deg"].as_f64().unwrap() < 1.0, "{v}");
    let faults = v["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 2, "{faults:?}");
    let (drop, back) = (&faults[0], &faults[1]);
    assert_eq!((drop["sensor"].as_str(), drop["active"].as_bool()), (Some("encoder"), Some(true)));
    assert_eq!((back["sensor"].as_str(), back["active"].as_bool()), (Some("encoder"), Some(false)));
    let (t_drop, t_back) = (drop["t"].as_f64().unwrap(), back["t"].as_f64().unwrap());
    assert!(t_drop > 3.5 && t_drop < 5.0 && t_back > 5.0, "{faults:?}");
    // one warning line each, naming the sensor and the time
    assert_eq!(stderr.lines().filter(|l| l.contains("WARN") && l.contains("encoder:")).count(), 2, "{stderr}");
    // the recording has both faults and every reading's test
    let msgs = mcap_messages(&mcap);
    let recorded: Vec<serde_json::Value> = msgs.iter().filter(|m| m.0 == "/pendulum/fault").map(|m| serde_json::from_slice(&m.5).unwrap()).collect();
    assert_eq!(recorded.len(), 2);
    assert_eq!(recorded[0]["t"].as_f64(), Some(t_drop));
    assert_eq!(recorded[1]["active"], false);
    let tests: Vec<serde_json::Value> = msgs.iter().filter(|m| m.0 == "/pendulum/innovation").map(|m| serde_json::from_slice(&m.5).unwrap()).collect();
    let dropped_readings = tests.iter().filter(|t| t["channel"] == "encoder" && t["fused"] == false && t["t"].as_f64().unwrap() > t_drop && t["t"].as_f64().unwrap() < t_back).count();
    assert!(dropped_readings > 50, "{dropped_readings} encoder readings left out while dropped");
    assert!(tests.iter().any(|t| t["channel"] == "camera_theta") && tests.iter().any(|t| t["channel"] == "camera_x"));
    // without the gate, and with the encoder's offset fixed (no walk), the
    // slipping wheel drives the estimate and the rod falls
    let (ungated, ..) = run("inf", Some("0"), "ungated");
    assert_eq!(ungated["balanced"], false, "{ungated}");
    assert!(ungated["faults"].as_array().unwrap().is_empty());
    // with the offset let walk against the camera's x (the default), the
    // slip goes into the offset even ungated: the rod stays up
    let (refined, ..) = run("inf", None, "refined");
    assert_eq!(refined["balanced"], true, "{refined}");
    assert!(refined["faults"].as_array().unwrap().is_empty());
}

#[test]
fn a_cart_that_gets_less_force_than_commanded_still_balances_and_the_gain_is_reported() {
    // a 7.4 V battery the motor model takes for 9 V: the cart gets 0.82 of
    // every force. Camera in the loop, 60 fps, 30 ms, with pushes.
    let dir = tempfile::tempdir().unwrap();
    let run = |gain: &str, walk: &str| {
        let json = dir.path().join(format!("g{gain}_{walk}.json"));
        ok(&[
            "sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--theta0", "0.05", "--duration", "12", "--transfer-ms", "30",
            "--actuator-gain", gain, "--gain-walk", walk, "--disturbance", "impulse:0.3@4", "--disturbance", "impulse:-0.3@8", "--json", json.to_str().unwrap(),
        ]);
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["balanced"], true, "{v}");
        (v["actuator_gain"].as_f64().unwrap(), v["force_max_n"].as_f64().unwrap())
    };
    let (exact, force_exact) = run("1", "0");
    let (held, force_weak) = run("0.82", "0");
    assert_eq!((exact, held), (1.0, 1.0), "without a walk the observer's gain stays 1");
    assert!((force_weak - force_exact).abs() > 0.1, "the weaker actuator changes the run: {force_weak} N against {force_exact} N at most");
    let (learnt, _) = run("0.82", "0.001");
    assert!(learnt != 1.0 && learnt.is_finite(), "with a walk it is learnt (and reported): {learnt}");
    // learnt from the camera alone (the encoder's count biased it upward,
    // 1.19 for 1 and 1.14 for 0.82 after these 12 s): on its way down, and
    // near 1 for 1 (measured 0.952 and 1.042)
    assert!(learnt < 1.0, "the gain of a weak actuator is learnt below 1: {learnt}");
    let (kept, _) = run("1", "0.001");
    assert!((kept - 1.0).abs() < 0.1, "an actuator that delivers what it is told stays near 1: {kept}");
    assert!(fails(&["sim", "--actuator-gain", "0", "--json", dir.path().join("x.json").to_str().unwrap()]).contains("--actuator-gain"));
    assert!(fails(&["sim", "--gain-walk=-1", "--json", dir.path().join("x.json").to_str().unwrap()]).contains("--gain-walk"));
}

#[test]
fn a_dither_lets_the_gain_be_learnt_while_balancing() {
    // the loop above, 60 s with 5 % of frames lost: without a dither the
    // learnt gain drifts with the loop's own force (0.924 for 1, 0.797 for
    // 0.7 at the end); with a ±0.3 N dither that alone informs it, it ends
    // within a few percent of the truth (0.981 and 0.706)
    let dir = tempfile::tempdir().unwrap();
    let run = |gain: &str, dither: &str, extra: &[&str]| {
        let json = dir.path().join(format!("g{gain}_{dither}_{}.json", extra.len()));
        let mut args = vec![
            "sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--theta0", "0.05", "--duration", "60", "--transfer-ms", "30", "--drop-rate", "0.05",
            "--actuator-gain", gain, "--gain-walk", "0.001", "--dither", dither, "--disturbance", "impulse:0.3@4", "--disturbance", "impulse:-0.3@8", "--json", json.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        ok(&args);
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["balanced"], true, "{v}");
        v["actuator_gain"].as_f64().unwrap()
    };
    let (weak, full, undithered) = (run("0.7", "0.3", &[]), run("1", "0.3", &[]), run("0.7", "0", &[]));
    assert!((weak - 0.7).abs() < 0.035, "learnt {weak} for 0.7");
    assert!((full - 1.0).abs() < 0.035, "learnt {full} for 1");
    assert!((undithered - 0.7).abs() > 2.0 * (weak - 0.7).abs(), "without the dither {undithered}, with it {weak}, for 0.7");
    // through the NXT pair's motors on a 7.8 V battery, as the NXT driver
    // drives them: a whole percent of power, the back-EMF compensated at the
    // observer's velocity. Undithered, the learner reads the drive's
    // damping as a gain (0.80 for 1); dithered, 0.988
    let (driven, driven_undithered) = (run("1", "0.3", &["--battery", "7.8"]), run("1", "0", &["--battery", "7.8"]));
    assert!((driven - 1.0).abs() < 0.035 && (driven_undithered - 1.0).abs() > 0.1, "driven: learnt {driven} dithered, {driven_undithered} not, for 1");
    for (flag, value) in [("--dither", "-1"), ("--dither", "nan"), ("--dither", "inf"), ("--dither", "3"), ("--dither-hold-ms", "0"), ("--dither-hold-ms", "inf")] {
        let err = fails(&["sim", "--gain-walk", "0.001", "--dither", "0.3", flag, value, "--json", dir.path().join("x.json").to_str().unwrap()]);
        assert!(err.contains(flag) && err.lines().count() == 1, "{flag} {value}: {err}");
    }
    for value in ["0", "nan", "13"] {
        let err = fails(&["sim", "--battery", value, "--json", dir.path().join("x.json").to_str().unwrap()]);
        assert!(err.contains("--battery") && err.lines().count() == 1, "--battery {value}: {err}");
    }
    // a dither teaches only a gain that may learn
    let err = fails(&["sim", "--dither", "0.3", "--json", dir.path().join("x.json").to_str().unwrap()]);
    assert!(err.contains("--dither") && err.contains("--gain-walk"), "{err}");
}

#[test]
fn the_encoders_count_is_what_makes_the_settled_loop_chatter() {
    // issue #22's oddity: an NXT count (0.49 mm) fused every tick makes the
    // settled loop's force chatter; a fine encoder, or none, does not
    let dir = tempfile::tempdir().unwrap();
    let settled_force = |extra: &[&str]| {
        let csv = dir.path().join("t.csv");
        let mut args = vec!["sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--theta0", "0.0524", "--duration", "20", "--transfer-ms", "8", "--csv", csv.to_str().unwrap()];
        args.extend_from_slice(extra);
        ok(&args);
        let f: Vec<f64> = std::fs::read_to_string(&csv).unwrap().lines().skip(1).filter_map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (v[0] > 10.0).then_some(v[5])
        }).collect();
        (f.iter().map(|x| x * x).sum::<f64>() / f.len() as f64).sqrt()
    };
    let (nxt, fine, none) = (settled_force(&[]), settled_force(&["--encoder-step-mm", "0.01"]), settled_force(&["--no-encoder"]));
    assert!(nxt > 3.0 * fine && nxt > 3.0 * none, "settled force RMS: NXT count {nxt:.3} N, 10 µm {fine:.3} N, none {none:.3} N");
    assert!(fails(&["sim", "--sensor", "vision", "--encoder-step-mm", "0", "--json", dir.path().join("x.json").to_str().unwrap()]).contains("--encoder-step-mm"));
    for bad in ["-1", "500", "nan"] {
        assert!(fails(&["sim", "--command-delay-ms", bad, "--json", dir.path().join("x.json").to_str().unwrap()]).contains("--command-delay-ms"), "{bad}");
    }
}

#[test]
fn a_battery_that_sags_through_its_internal_resistance_recovers_less_of_a_push() {
    // 7.4 V through 2.5 Ω (six tired alkaline cells): the driver, knowing
    // only the voltage, sends the same power, and the motors deliver less
    // the harder they pull (57 % at full power, stalled). A 3 N·s push is
    // still recovered, the cart travelling about a third further (0.16 m
    // against 0.22 m today); 4 N·s is lost where a fresh 7.4 V recovers it
    let dir = tempfile::tempdir().unwrap();
    let run = |ohm: &str, push: &str| {
        let json = dir.path().join(format!("r{ohm}_{push}.json"));
        let disturbance = format!("impulse:{push}@1");
        ok(&["sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--theta0", "0", "--duration", "5", "--battery", "7.4", "--battery-ohm", ohm, "--disturbance", &disturbance, "--json", json.to_str().unwrap()]);
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (v["balanced"].as_bool().unwrap(), v["x_max_m"].as_f64().unwrap())
    };
    let (fresh, tired) = (run("0", "3"), run("2.5", "3"));
    assert!(fresh.0 && tired.0, "{fresh:?} {tired:?}");
    assert!(tired.1 > 1.2 * fresh.1, "the cart travels {} m on a tired battery, {} m on a fresh one", tired.1, fresh.1);
    assert_eq!((run("0", "4").0, run("2.5", "4").0), (true, false));
    // the fresh battery's 4 N·s push sends the cart past what 7.4 V drives
    // against the back-EMF: its recording has, on those commands, the
    // force delivered at their hold velocity (what the observer was told),
    // full power's; the force-driven cart's has none
    let pushed = |args: &[&str]| {
        let mcap = dir.path().join("delivered.mcap");
        ok(&[&["sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--theta0", "0", "--duration", "5", "--disturbance", "impulse:4@1", "--mcap", mcap.to_str().unwrap()], args].concat());
        mcap
    };
    // the paper's cart, its drive in a params file: two NXT motors as the
    // default, or one, which the drive then has (the loop's gains are the
    // paper's either way)
    let one = dir.path().join("one.toml");
    let paper = "M = 0.8\nm = 0.05061\nl = 0.65\nI = 0.00164\nb = 0.7672\ng = 9.8\n";
    std::fs::write(&one, format!("{paper}motors = 1\n")).unwrap();
    let two = dir.path().join("two.toml");
    std::fs::write(&two, paper).unwrap();
    for (params, motors) in [(None, 2.0), (Some(&two), 2.0), (Some(&one), 1.0)] {
        let mut args = vec!["--battery", "7.4"];
        args.extend(params.iter().flat_map(|p| ["--params", p.to_str().unwrap()]));
        let beyond = commands_beyond_the_drive(&pushed(&args), 7.4, motors);
        assert!(beyond >= 5, "{motors} motors: {beyond} commands beyond the drive");
    }
    let forced = mcap_messages(&pushed(&[]));
    let forced: Vec<serde_json::Value> = forced.iter().filter(|m| m.0 == "/cart/command").map(|m| serde_json::from_slice(&m.5).unwrap()).collect();
    assert!(forced.len() > 100 && forced.iter().all(|c| c["delivered"].is_null() && c["hold_velocity"].is_null()), "{} commands", forced.len());
    for value in ["-0.1", "nan", "5.5"] {
        let err = fails(&["sim", "--battery", "7.4", "--battery-ohm", value, "--json", dir.path().join("x.json").to_str().unwrap()]);
        assert!(err.contains("--battery-ohm") && err.lines().count() == 1, "--battery-ohm {value}: {err}");
    }
    let err = fails(&["sim", "--battery-ohm", "1", "--json", dir.path().join("x.json").to_str().unwrap()]);
    assert!(err.contains("--battery"), "{err}");
}

#[test]
fn the_tracker_keeps_the_tags_through_a_push() {
    // a 3.5 N·s push sends the cart off at 2.5 m/s, blurred, and its motors
    // brake it within 50 ms: the crops sat where the cart had been, a
    // decimated whole-frame search missed the blurred tags, and then the
    // crops followed the push's speed past the braking cart. Seeds 1 and 6
    // lost 4 frames each just after the push; the first whole-frame search
    // of a loss is now at the detector's own resolution
    let dir = tempfile::tempdir().unwrap();
    for seed in ["1", "6"] {
        let mcap = dir.path().join(format!("push{seed}.mcap"));
        ok(&[
            "sim", "--controller", "fuzzy-pid", "--sensor", "vision", "--theta0", "0.0524", "--battery", "7.4", "--disturbance", "impulse:3.5@6", "--duration", "7",
            "--transfer-ms", "29", "--drop-rate", "0.05", "--seed", seed, "--mcap", mcap.to_str().unwrap(),
        ]);
        let after: Vec<(f64, bool)> = mcap_messages(&mcap)
            .iter()
            .filter(|m| m.0 == "/pendulum/estimate")
            .map(|m| serde_json::from_slice::<serde_json::Value>(&m.5).unwrap())
            .map(|v| (v["t"].as_f64().unwrap(), v["valid"].as_bool().unwrap()))
            .filter(|(t, _)| (6.0..6.25).contains(t))
            .collect();
        // 15 frames, less the 5 % dropped
        assert!(after.len() >= 11 && after.iter().all(|f| f.1), "seed {seed}: {after:?}");
    }
}
