//! End-to-end accuracy of `pendulum track` on recordings made in ways our
//! presets are not: every container `dataset export` writes (FFV1 `.mkv`
//! with millisecond stamps, MJPG `.avi`, mp4v `.mp4`, PNG sequence, and
//! H.264 `.mp4` re-encoded by libx264), other
//! frame rates (50 and 120 fps), another cart-tag layout, and a rig whose
//! cart tags are a millimetre off. Each dataset is rendered by `dataset
//! generate`, tracked by the binary, and compared with the exported gt.csv.
mod common;
use common::*;
use std::path::{Path, PathBuf};

/// θ RMS goal on `clean` in any container, degrees (the goal; we
/// measure 0.0056–0.0058° on 600 frames, the bound leaves room for the
/// shorter clips here and for the smoother's start-up).
const THETA_RMS_GOAL_DEG: f64 = 0.01;
/// Largest time error on a container with millisecond stamps, ms: the raw
/// stamps are up to 0.5 ms off, the fitted line within 0.1 ms of the truth.
const MS_STAMP_ERR_MAX_MS: f64 = 0.1;
/// A 1 mm error in a cart tag's dx may move θ by at most this, degrees.
const CART_DX_THETA_MAX_DEG: f64 = 0.002;

struct Row {
    t: f64,
    theta: f64,
    valid: bool,
}

fn read(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t, theta) = (col("t"), col("theta"));
    let valid = header.iter().position(|h| *h == "valid").or_else(|| header.iter().position(|h| *h == "visible")).unwrap();
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| if x == "nan" { f64::NAN } else { x.parse().unwrap() }).collect();
            Row { t: v[t], theta: v[theta], valid: v[valid] == 1.0 }
        })
        .collect()
}

/// (θ RMS °, largest |t error| ms, valid fraction) of a track against gt.csv.
fn score(track: &Path, gt: &Path) -> (f64, f64, f64) {
    let (rows, truth) = (read(track), read(gt));
    assert_eq!(rows.len(), truth.len(), "one row per frame");
    let (mut sq, mut n, mut t_max) = (0.0, 0usize, 0.0f64);
    for (r, g) in rows.iter().zip(&truth) {
        assert!(r.t.is_finite(), "t is never NaN");
        t_max = t_max.max((r.t - g.t).abs() * 1e3);
        if r.valid {
            sq += (r.theta - g.theta).to_degrees().powi(2);
            n += 1;
        }
    }
    ((sq / n.max(1) as f64).sqrt(), t_max, n as f64 / rows.len() as f64)
}

fn generate(dir: &Path, name: &str, extra: &[&str]) -> String {
    let p = dir.join(format!("{name}.mcap"));
    let mut args = vec!["dataset", "generate", "--preset", "clean", "--seed", "5", "--frames", "150", "-o", p.to_str().unwrap()];
    args.extend_from_slice(extra);
    ok(&args);
    p.to_str().unwrap().to_string()
}

/// Exports `ds` as `video` under `dir`, tracks it with `rig` (default: the
/// exported one); returns the folder with gt.csv and the track CSV's path.
fn export_and_track(ds: &str, dir: &Path, video: &str, rig: Option<&Path>) -> (PathBuf, PathBuf, String) {
    let out = dir.join(video);
    ok(&["dataset", "export", ds, "--video", out.to_str().unwrap()]);
    let side = if video.contains('%') { out.parent().unwrap().parent().unwrap().to_path_buf() } else { out.parent().unwrap().to_path_buf() };
    let csv = side.join(format!("track-{}.csv", rig.is_some()));
    let rig = rig.map_or(side.join("rig.toml"), Path::to_path_buf);
    let o = pendulum(&["track", out.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (side, csv, String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn clean_in_every_container_and_at_other_frame_rates() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = generate(d, "clean", &[]);
    // (video, largest time error allowed, ms): MJPG and mp4 stamps are exact
    // (frame / fps), PNG sequences are frame / 60 fps, FFV1 in Matroska is
    // rounded to 1 ms and fitted
    for (video, t_bound) in [("mkv/v.mkv", MS_STAMP_ERR_MAX_MS), ("avi/v.avi", 1e-3), ("mp4/v.mp4", 1e-3), ("png/frames/%05d.png", 1e-3)] {
        let (side, csv, _) = export_and_track(&ds, d, video, None);
        let (rms, t_err, valid) = score(&csv, &side.join("gt.csv"));
        println!("{video}: θ RMS {rms:.4}°, t error max {t_err:.4} ms, valid {valid}");
        assert!(valid >= 0.98, "{video}: valid {valid}");
        assert!(rms <= THETA_RMS_GOAL_DEG, "{video}: θ RMS {rms:.4}° (goal {THETA_RMS_GOAL_DEG})");
        assert!(t_err <= t_bound, "{video}: t error {t_err:.4} ms (bound {t_bound})");
    }
    for fps in ["50", "120"] {
        let ds = generate(d, &format!("clean{fps}"), &["--fps", fps]);
        let (side, csv, _) = export_and_track(&ds, d, &format!("fps{fps}/v.mkv"), None);
        let (rms, t_err, valid) = score(&csv, &side.join("gt.csv"));
        println!("{fps} fps .mkv: θ RMS {rms:.4}°, t error max {t_err:.4} ms");
        assert!(valid >= 0.98 && rms <= THETA_RMS_GOAL_DEG && t_err <= MS_STAMP_ERR_MAX_MS, "{fps} fps: θ RMS {rms}, t error {t_err} ms, valid {valid}");
    }
    // an image sequence at another rate needs --fps; without it, 60 fps
    let seq = d.join("fps120/frames/%05d.png");
    ok(&["dataset", "export", &d.join("clean120.mcap").to_string_lossy(), "--video", seq.to_str().unwrap()]);
    let csv = d.join("seq120.csv");
    ok(&["track", seq.to_str().unwrap(), "--rig", d.join("fps120/rig.toml").to_str().unwrap(), "--csv", csv.to_str().unwrap(), "--fps", "120"]);
    let (rms, t_err, _) = score(&csv, &d.join("fps120/gt.csv"));
    assert!(rms <= THETA_RMS_GOAL_DEG && t_err < 1e-3, "120 fps sequence: θ RMS {rms}, t error {t_err} ms");
    ok(&["track", seq.to_str().unwrap(), "--rig", d.join("fps120/rig.toml").to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    let rows = read(&csv);
    assert!((rows[60].t - rows[0].t - 1.0).abs() < 1e-9, "60 frames are 1 s apart by default: {}", rows[60].t - rows[0].t);
}

/// Re-encodes a video as H.264 in MP4 (libx264 through OpenCV's writer, at
/// its defaults: B-frames, lossy), as phones and webcam software write them.
fn to_h264(src: &Path, out: &Path) {
    use opencv::prelude::*;
    use opencv::videoio;
    let mut cap = videoio::VideoCapture::from_file(src.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
    let (w, h) = (cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap() as i32, cap.get(videoio::CAP_PROP_FRAME_HEIGHT).unwrap() as i32);
    let cc = videoio::VideoWriter::fourcc('a', 'v', 'c', '1').unwrap();
    let mut wr = videoio::VideoWriter::new(out.to_str().unwrap(), cc, 60.0, opencv::core::Size::new(w, h), true).unwrap();
    assert!(wr.is_opened().unwrap());
    let mut m = opencv::core::Mat::default();
    while cap.read(&mut m).unwrap() && !m.empty() {
        wr.write(&m).unwrap();
    }
    wr.release().unwrap();
}

/// Runs `track` with GStreamer's plugins out of sight, so that H.264 takes
/// FFmpeg's BGR path.
fn track_without_gstreamer_plugins(video: &Path, rig: &Path, csv: &Path, scratch: &Path) -> String {
    let empty = scratch.join("no-plugins");
    std::fs::create_dir_all(&empty).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(["track", video.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()])
        .env("GST_PLUGIN_SYSTEM_PATH_1_0", &empty)
        .env("GST_PLUGIN_PATH_1_0", &empty)
        .env("GST_REGISTRY_1_0", scratch.join("registry.bin"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `clean` (150 frames) exported as FFV1 and re-encoded as `h264.mp4` in
/// `d`, with its rig and gt.csv beside it: (video, rig, gt).
fn clean_h264(d: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let ds = generate(d, "clean", &[]);
    ok(&["dataset", "export", &ds, "--video", d.join("v.mkv").to_str().unwrap()]);
    let video = d.join("h264.mp4");
    to_h264(&d.join("v.mkv"), &video);
    (video, d.join("rig.toml"), d.join("gt.csv"))
}

/// `track VIDEO --rig RIG --csv CSV`, which must succeed; its stderr.
fn track_ok(video: &Path, rig: &Path, csv: &Path) -> String {
    let o = pendulum(&["track", video.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn clean_in_h264_straight_to_grey_as_through_bgr() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (video, rig, gt) = clean_h264(d);
    let grey = d.join("grey.csv");
    let stderr = track_ok(&video, &rig, &grey);
    assert!(!stderr.contains("warning"), "{stderr}");
    let bgr = d.join("bgr.csv");
    let stderr = track_without_gstreamer_plugins(&video, &rig, &bgr, d);
    assert!(stderr.contains("H.264 or HEVC is decoded through FFmpeg's BGR"), "{stderr}");
    let (rms_grey, t_grey, valid_grey) = score(&grey, &gt);
    let (rms_bgr, t_bgr, valid_bgr) = score(&bgr, &gt);
    println!("H.264: GStreamer's luma θ RMS {rms_grey:.4}°, t error {t_grey:.4} ms; FFmpeg's BGR θ RMS {rms_bgr:.4}°, t error {t_bgr:.4} ms");
    assert!(valid_grey >= 0.98 && valid_bgr >= 0.98, "valid {valid_grey}, {valid_bgr}");
    assert!(rms_grey <= THETA_RMS_GOAL_DEG && rms_bgr <= THETA_RMS_GOAL_DEG, "θ RMS {rms_grey}°, {rms_bgr}° (goal {THETA_RMS_GOAL_DEG})");
    assert!(t_grey <= 1e-3 && t_bgr <= 1e-3, "t error {t_grey} ms, {t_bgr} ms");
    // the same frames, the same grey to rounding: the same angles, closely
    let (a, b) = (read(&grey), read(&bgr));
    let worst = a.iter().zip(&b).filter(|(x, y)| x.valid && y.valid).map(|(x, y)| (x.theta - y.theta).to_degrees().abs()).fold(0.0, f64::max);
    println!("largest |Δθ| between the two paths {worst:.5}°");
    assert!(worst < 0.005, "the two decodes disagree by {worst}°");
}

#[test]
fn a_damaged_h264_file_ends_at_its_damage_as_through_bgr() {
    // a tenth of the file zeroed, 40 % in (FFmpeg's MP4 keeps its index at
    // the end). Past the damage a decoder conceals: old content moved by
    // damaged references, the rod where it was a second ago, which the
    // tracker would measure (~10° off here). GStreamer's decoder drops the
    // frame it fails on and goes on quietly, so the grey path ends at its
    // first failure, as FFmpeg's does, with a warning.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (intact, rig, gt) = clean_h264(d);
    let mut bytes = std::fs::read(&intact).unwrap();
    let n = bytes.len();
    bytes[n * 4 / 10..n / 2].fill(0);
    let video = d.join("damaged.mp4");
    std::fs::write(&video, bytes).unwrap();
    let grey = d.join("grey.csv");
    let stderr = track_ok(&video, &rig, &grey);
    assert!(stderr.contains("the decoder reports damage after") && stderr.contains("truncated or damaged"), "{stderr}");
    let bgr = d.join("bgr.csv");
    let stderr = track_without_gstreamer_plugins(&video, &rig, &bgr, d);
    assert!(stderr.contains("decoded through FFmpeg's BGR"), "{stderr}");
    let (rows, rows_bgr) = (read(&grey), read(&bgr));
    println!("damaged H.264: {} rows through GStreamer, {} through FFmpeg's BGR", rows.len(), rows_bgr.len());
    assert!(rows.len() >= 20 && rows.len() < 150 && rows.len().abs_diff(rows_bgr.len()) <= 12, "{} rows, {} through BGR", rows.len(), rows_bgr.len());
    assert!(rows.windows(2).all(|w| w[1].t > w[0].t), "t rises");
    // every frame given out is the frame it claims to be
    let truth = read(&gt);
    let (mut sq, mut m) = (0.0, 0);
    for r in rows.iter().filter(|r| r.valid) {
        let k = ((r.t - truth[0].t) * 60.0).round() as usize;
        assert!((truth[k].t - r.t).abs() < 1e-6, "row at {} s on gt's frame {k}", r.t);
        sq += (r.theta - truth[k].theta).to_degrees().powi(2);
        m += 1;
    }
    let rms = (sq / m as f64).sqrt();
    println!("θ RMS on its {m} measured frames {rms:.4}°");
    assert!(m as f64 >= 0.9 * rows.len() as f64 && rms <= THETA_RMS_GOAL_DEG, "{m} measured, θ RMS {rms}°");
}

#[test]
fn a_cart_tag_a_millimetre_off_does_not_move_theta() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // another cart-tag layout: two tags, left and right of the pivot, lower down
    let rig = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/two_cart_tags.toml")).unwrap();
    let true_rig = d.join("true.toml");
    std::fs::write(&true_rig, &rig).unwrap();
    let ds = generate(d, "two", &["--rig", true_rig.to_str().unwrap()]);
    // the same rig, but its first cart tag's dx 1 mm too far right
    let wrong = d.join("wrong.toml");
    std::fs::write(&wrong, rig.replacen("dx = -0.07", "dx = -0.069", 1)).unwrap();
    assert_ne!(std::fs::read_to_string(&wrong).unwrap(), rig);
    let (side, good, err) = export_and_track(&ds, d, "two/v.mkv", Some(&true_rig));
    assert!(!err.contains("sits"), "the true rig gives no warning: {err}");
    let out = d.join("two/v.mkv");
    let track = |rig: &Path, csv: &Path| {
        let o = pendulum(&["track", out.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let bad = side.join("wrong.csv");
    track(&wrong, &bad);
    let (a, b) = (read(&good), read(&bad));
    let worst = a.iter().zip(&b).filter(|(p, q)| p.valid && q.valid).map(|(p, q)| (p.theta - q.theta).to_degrees().abs()).fold(0.0, f64::max);
    println!("largest θ change from 1 mm of cart-tag dx: {worst:.6}°");
    assert!(worst < CART_DX_THETA_MAX_DEG, "θ moved by {worst}°");
    let (rms, _, valid) = score(&bad, &side.join("gt.csv"));
    assert!(rms <= THETA_RMS_GOAL_DEG && valid >= 0.98, "θ RMS {rms}, valid {valid}");
    // both cart tags 1 mm off (measured from a wrong reference): each reported, θ still unmoved
    let both = d.join("both.toml");
    std::fs::write(&both, rig.replacen("dx = -0.07", "dx = -0.069", 1).replacen("dx = 0.07", "dx = 0.071", 1)).unwrap();
    let csv = side.join("both.csv");
    let err = track(&both, &csv);
    for id in [20, 21] {
        // "cart tag 20 sits -1.10 mm (± 0.01) …": 1 mm, plus the ~0.1 mm the true rig shows too
        let mm: f64 = err.split(&format!("warning: cart tag {id} sits ")).nth(1).and_then(|r| r.split(' ').next()).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("no warning for tag {id}: {err}"));
        assert!((mm + 1.0).abs() < 0.2, "tag {id}: {mm} mm");
    }
    let c = read(&csv);
    let worst = a.iter().zip(&c).filter(|(p, q)| p.valid && q.valid).map(|(p, q)| (p.theta - q.theta).to_degrees().abs()).fold(0.0, f64::max);
    assert!(worst < CART_DX_THETA_MAX_DEG, "θ moved by {worst}°");
}

#[test]
fn a_rolling_shutter_in_the_rig_removes_its_skew_and_lag() {
    // `stress` reads its rows over 9.6 ms (its rig says so); tracked with
    // the rig's readout the corners are moved to the frame's time, tracked
    // as if the shutter were global they are sheared and late
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("stress.mcap");
    ok(&["dataset", "generate", "--preset", "stress", "--seed", "2", "--frames", "240", "-o", ds.to_str().unwrap()]);
    ok(&["dataset", "export", ds.to_str().unwrap(), "--video", dir.path().join("stress.mkv").to_str().unwrap()]);
    let rig = std::fs::read_to_string(dir.path().join("rig.toml")).unwrap();
    assert!(rig.lines().any(|l| l.starts_with("readout_ms = 9.6")), "{rig}");
    let global = dir.path().join("global.toml");
    std::fs::write(&global, rig.lines().filter(|l| !l.starts_with("readout_ms")).collect::<Vec<_>>().join("\n")).unwrap();
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", ds.to_str().unwrap(), "--json"];
        args.extend_from_slice(extra);
        let v: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
        let v = if v.is_array() { v[0].clone() } else { v };
        (v["theta_deg"]["smoothed"]["rms"].as_f64().unwrap(), v["causal_lag_ms"].as_f64().unwrap())
    };
    let (rolling, rolling_lag) = eval(&[]);
    let (global_rms, global_lag) = eval(&["--rig", global.to_str().unwrap()]);
    assert!(rolling < 0.7 * global_rms, "θ RMS {rolling}° with the readout against {global_rms}° without");
    assert!(rolling_lag.abs() < 0.5 * global_lag.abs() && global_lag.abs() > 4.0, "lag {rolling_lag} ms with the readout against {global_lag} ms without");
}

#[test]
fn blur_aware_detection_finds_the_smeared_tag_of_a_fast_swing() {
    // `fast` (±45° at 2 Hz, 120 fps, 3 ms exposures): at over 400°/s the top
    // tag smears by ~10 px and the crops lose it; with the blur its predicted
    // motion gives undone, it is found again, so the raw fit rests on both
    // rod tags and the whole frame need not be searched
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("fast.mcap");
    ok(&["dataset", "generate", "--preset", "fast", "--seed", "3", "--frames", "240", "-o", ds.to_str().unwrap()]);
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", ds.to_str().unwrap(), "--json"];
        args.extend_from_slice(extra);
        let v: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
        let v = if v.is_array() { v[0].clone() } else { v };
        (v["theta_deg"]["raw_fit"]["rms"].as_f64().unwrap(), v["full_frame_searches"].as_u64().unwrap(), v["omega_deg_s"]["smoothed_rms"].as_f64().unwrap())
    };
    let (raw, searches, omega) = eval(&[]);
    let (raw_blind, searches_blind, omega_blind) = eval(&["--no-deblur"]);
    eprintln!("fast: raw θ RMS {raw:.4}° / {raw_blind:.4}° without, full-frame searches {searches} / {searches_blind}, ω {omega:.2} / {omega_blind:.2}°/s");
    assert!(raw < 0.7 * raw_blind, "raw θ RMS {raw}° deblurred against {raw_blind}° blind");
    assert!(searches * 4 < searches_blind, "{searches} full-frame searches against {searches_blind}");
    assert!(omega < omega_blind, "ω RMS {omega} against {omega_blind} °/s");
    // `track` finds the dataset's exposure in its metadata, as `eval` does
    let searches_of = |extra: &[&str]| {
        let csv = dir.path().join("t.csv");
        let mut args = vec!["track", ds.to_str().unwrap(), "--csv", csv.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = pendulum(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
        let n = text.split(" full-frame searches").next().and_then(|head| head.rsplit(' ').next()).and_then(|n| n.parse::<u64>().ok());
        n.unwrap_or_else(|| panic!("no search count in: {text}"))
    };
    let (track_searches, track_blind) = (searches_of(&[]), searches_of(&["--no-deblur"]));
    assert!((track_searches, track_blind) == (searches, searches_blind), "track: {track_searches} / {track_blind}, eval: {searches} / {searches_blind}");
}
