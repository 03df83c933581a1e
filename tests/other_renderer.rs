//! End-to-end: accuracy on recordings made differently from our datasets.
//!
//! tests/scripts/render_other.py is a second renderer that shares nothing
//! with ours (numpy and Pillow, written from ../shared/interfaces.md): other
//! cameras, lens distortion, tag ids and layouts, motions, a cluttered
//! background, ray-sampled motion blur, sensor noise, JPEG or PNG frames.
//! Each clip is evaluated the way a user would (`pendulum eval DIR --fps`,
//! `pendulum track`), and tests/scripts/baseline.py runs the simple baseline
//! of issue #11 beside it on the same frames, from independent tools: the
//! AprilTag 3 detector's Python binding (two tag centres back-projected to
//! the rod plane) and a Savitzky–Golay derivative for ω.
//!
//! Both scripts run from the virtual environment `make pyenv` builds under
//! target/pyenv (tests/scripts/requirements.txt).
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/pyenv/bin/python");
    assert!(p.exists(), "{} is missing: run `make pyenv`, which installs numpy, Pillow and pupil-apriltags for this test", p.display());
    p
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts").join(name)
}

/// The AprilTag C library's tag36h11.c, from the apriltag-sys source cargo
/// fetched for our build: the renderer draws its tags from that code table.
/// The metadata is filtered to the host: a build fetches only the host's
/// crates, and an unfiltered offline `cargo metadata` wants every
/// platform's (rust-lang/cargo#8981).
fn tag36h11_source() -> PathBuf {
    let version = Command::new(env!("CARGO")).arg("-vV").output().expect("spawn cargo -vV");
    let version = String::from_utf8(version.stdout).unwrap();
    let host = version.lines().find_map(|l| l.strip_prefix("host: ")).expect("cargo -vV names the host");
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--locked", "--offline", "--filter-platform", host, "--manifest-path"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"))
        .output()
        .expect("spawn cargo metadata");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pkg = meta["packages"].as_array().unwrap().iter().find(|p| p["name"] == "apriltag-sys").expect("apriltag-sys in the dependency graph");
    let dir = Path::new(pkg["manifest_path"].as_str().unwrap()).parent().unwrap().to_path_buf();
    let c = dir.join("apriltag-src/tag36h11.c");
    assert!(c.is_file(), "{} is missing", c.display());
    c
}

struct Clip {
    _dir: tempfile::TempDir,
    path: PathBuf,
    fps: f64,
    ext: &'static str,
}

fn render(scenario: &str, frames: usize, ext: &'static str) -> Clip {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(scenario);
    let out = Command::new(python())
        .arg(script("render_other.py"))
        .arg(&path)
        .args(["--scenario", scenario, "--frames", &frames.to_string(), "--tag36h11"])
        .arg(tag36h11_source())
        .output()
        .expect("spawn render_other.py");
    assert!(out.status.success(), "render_other.py {scenario}: {}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let fps: f64 = stdout.lines().last().and_then(|l| l.strip_prefix("fps=")).expect("fps= on the last line").parse().unwrap();
    Clip { _dir: dir, path, fps, ext }
}

/// `pendulum eval DIR --fps --json`: the tracker against the clip's truth.
fn eval(clip: &Clip) -> serde_json::Value {
    let out = ok(&["eval", clip.path.to_str().unwrap(), "--fps", &clip.fps.to_string(), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let v = v.as_array().map_or(v.clone(), |a| a[0].clone());
    assert!(v.get("per_tag_theta_deg").is_none(), "the per-tag fits only when asked");
    v
}

/// `pendulum track` on the frames, then the baseline beside it.
fn baseline(clip: &Clip) -> serde_json::Value {
    let csv = clip.path.join("ours.csv");
    let pattern = clip.path.join(format!("frames/%05d.{}", clip.ext));
    ok(&["track", pattern.to_str().unwrap(), "--rig", clip.path.join("rig.toml").to_str().unwrap(), "--fps", &clip.fps.to_string(), "--csv", csv.to_str().unwrap()]);
    let out = Command::new(python()).arg(script("baseline.py")).arg(&clip.path).args(["--fps", &clip.fps.to_string(), "--json", "--track"]).arg(&csv).output().expect("spawn baseline.py");
    assert!(out.status.success(), "baseline.py: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn f(v: &serde_json::Value, path: &[&str]) -> f64 {
    path.iter().fold(v, |v, k| &v[*k]).as_f64().unwrap_or_else(|| panic!("{path:?} is not a number in {v}"))
}

/// What one clip must show.
struct Expect {
    /// Least share of the visible frames with a measurement.
    detection: f64,
    /// Largest smoothed θ RMS, degrees.
    theta_deg: f64,
    /// Largest smoothed ω RMS, °/s.
    omega_deg_s: f64,
}

/// Checks one clip: the measured share of the visible frames, θ and ω
/// within their bounds, and both better than the baseline's on the frames
/// both measured.
fn check(scenario: &str, clip: &Clip, e: Expect) {
    let r = eval(clip);
    let b = baseline(clip);
    let theta = f(&r, &["theta_deg", "smoothed", "rms"]);
    let omega = f(&r, &["omega_deg_s", "smoothed_rms"]);
    let detection = f(&r, &["detection_rate"]);
    let (ours_c, base_c) = (f(&b, &["common_ours_theta_rms_deg"]), f(&b, &["common_baseline_theta_rms_deg"]));
    let (ours_w, base_w) = (f(&b, &["common_ours_omega_rms_deg_s"]), f(&b, &["common_baseline_omega_rms_deg_s"]));
    eprintln!(
        "{scenario}: detection {detection:.4}, θ RMS {theta:.4}° (bias {:+.4}°), ω {omega:.3}°/s, x {:.3} mm; on the {} frames both measured: θ {ours_c:.4}° against the baseline's {base_c:.4}°, ω {ours_w:.3} against {base_w:.3}°/s (SG window {}); the baseline measured {} of {} visible frames",
        f(&r, &["theta_bias_deg"]),
        r["x_mm_rms"].as_f64().unwrap_or(f64::NAN),
        b["common"],
        b["baseline_best_window"],
        b["baseline_valid"],
        b["visible"]
    );
    assert!(detection >= e.detection, "{scenario}: {detection} of the visible frames measured, under {}", e.detection);
    assert!(theta <= e.theta_deg, "{scenario}: θ RMS {theta}° over {}°", e.theta_deg);
    assert!(omega <= e.omega_deg_s, "{scenario}: ω RMS {omega}°/s over {}°/s", e.omega_deg_s);
    assert!(b["common"].as_u64().unwrap() >= 20, "{scenario}: too few frames both measured to compare: {b}");
    assert!(ours_c < base_c, "{scenario}: θ {ours_c}° is not better than the baseline's {base_c}°");
    assert!(ours_w < base_w, "{scenario}: ω {ours_w}°/s is not better than the baseline's {base_w}°/s");
}

/// An 800×600 camera, off-centre, with barrel and tangential distortion,
/// tilted and rolled, at 50 fps with 4 ms exposures; three rod tags and a
/// cart tag of ids our presets never use; quality-90 JPEG frames (4:2:0).
/// The goals of issue #11 (θ ≤ 0.01°, ω ≤ 0.5°/s).
#[test]
fn jpeg_frames_from_a_distorting_lens_at_50_fps() {
    let clip = render("sway50", 100, "jpg");
    check("sway50", &clip, Expect { detection: 1.0, theta_deg: 0.01, omega_deg_s: 0.5 });
}

/// Our `fast` preset's envelope made by the other renderer: ±40° swings at
/// 1.8 Hz with a 5.3 Hz ripple (up to ~520°/s) at 120 fps, 3 ms exposures,
/// a cart tag beside the pivot. The goals of issue #11 for `fast` (θ ≤
/// 0.02°, ω ≤ 0.5°/s). And the rig's `gamma`: the same frames tracked as
/// if the camera were linear (the rig without it, in the same run) come
/// out worse, because a blurred edge's centre and the deblurring hold in
/// linear light only.
#[test]
fn fast_swings_at_120_fps() {
    let clip = render("whip120", 150, "png");
    check("whip120", &clip, Expect { detection: 1.0, theta_deg: 0.02, omega_deg_s: 0.5 });
    let rig = std::fs::read_to_string(clip.path.join("rig.toml")).unwrap();
    assert!(rig.lines().any(|l| l == "gamma = 2.2"), "the renderer's rig names its gamma: {rig}");
    let linear = clip.path.join("rig-as-linear.toml");
    std::fs::write(&linear, rig.lines().filter(|l| !l.starts_with("gamma")).collect::<Vec<_>>().join("\n")).unwrap();
    let out = ok(&["eval", clip.path.to_str().unwrap(), "--fps", &clip.fps.to_string(), "--rig", linear.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let v = v.as_array().map_or(v.clone(), |a| a[0].clone());
    // each over its own valid frames: the linear reading measures fewer (it
    // loses the most blurred), which only makes this check harder to pass
    let (as_linear, with_gamma) = (f(&v, &["theta_deg", "smoothed", "rms"]), f(&v, &["true_rig_theta_deg", "rms"]));
    eprintln!("whip120: θ RMS {with_gamma:.4}° with the rig's gamma, {as_linear:.4}° taken as linear");
    assert!(with_gamma < as_linear, "θ {with_gamma}° with the gamma is not better than {as_linear}° without");
}

/// The same scene and swings at 60 fps (issue #24): up to ~8.7° between
/// frames, 1.5° of blur at the peaks. Every frame measured: before the
/// tracker searched the whole frame at its own decimation until two frames
/// had given a speed, the crops around the first measurement missed the
/// next three frames at ~460°/s. Its first half (180 frames, which start at
/// the swing's fastest) gives θ 0.0104°, ω 0.45°/s today: the bounds are
/// that with a margin (docs/results.md has the whole clip's, on three
/// seeds). ω was 0.74°/s when the smoother's two models were averaged from
/// the first frame, while both filters were still loose.
///
/// The two-tag θ bias of such swings is each tag's own blurred image:
/// `eval --per-tag` fits each rod tag alone, the pivot's x held at the
/// truth. While the rod swings fast (|ω| ≥ 300°/s) the outer tag (id 14)
/// reads −0.012° (the mean of 65 frames, ±0.004°) and the inner (id 9)
/// +0.002° today; rendered with no exposure (`whip60sharp`), both read
/// within 0.001°. At rest (38 frames, ±0.001°) neither is biased beyond
/// its noise.
#[test]
fn fast_swings_at_60_fps() {
    let clip = render("whip60", 180, "png");
    check("whip60", &clip, Expect { detection: 1.0, theta_deg: 0.014, omega_deg_s: 0.6 });
    let (blurred, sharp) = (per_tag(&clip), per_tag(&render("whip60sharp", 180, "png")));
    let mean = |tags: &[serde_json::Value], id: u64, bin: &str| {
        let t = tags.iter().find(|t| t["id"] == id).unwrap_or_else(|| panic!("tag {id}: {tags:?}"));
        assert!(t[bin]["n"].as_u64().unwrap() >= 30, "tag {id} {bin}: {t}");
        t[bin]["mean"].as_f64().unwrap()
    };
    assert!(mean(&blurred, 14, "fast") < -0.005, "the outer tag blurred: {blurred:?}");
    for (tags, what) in [(&blurred, "blurred"), (&sharp, "sharp")] {
        for id in [9, 14] {
            assert!(mean(tags, id, "at_rest").abs() < 0.004, "tag {id} at rest, {what}: {tags:?}");
        }
    }
    for id in [9, 14] {
        assert!(mean(&sharp, id, "fast").abs() < 0.002, "tag {id} swinging fast, no blur: {sharp:?}");
    }
}

/// `pendulum eval DIR --fps --per-tag --json`: each rod tag's own θ errors.
fn per_tag(clip: &Clip) -> Vec<serde_json::Value> {
    let out = ok(&["eval", clip.path.to_str().unwrap(), "--fps", &clip.fps.to_string(), "--per-tag", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    v[0]["per_tag_theta_deg"].as_array().expect("per_tag_theta_deg with --per-tag").clone()
}

/// The same swings at 100 fps, dim (55 % of the light) and three times as
/// noisy, with smaller tags (27 px) and no cart tag: beyond what the
/// tracker was built for. Taken as linear light (before the rig's `gamma`)
/// it lost the top tag above ~200°/s and both above ~420°/s (72 % of the
/// frames measured). The bounds are today's figures with a margin (docs/results.md),
/// not goals; the baseline, from the same frames, must still lose on the
/// frames both measured.
#[test]
fn dim_noisy_fast_swings_at_100_fps() {
    let clip = render("whip100", 150, "png");
    check("whip100", &clip, Expect { detection: 0.95, theta_deg: 0.05, omega_deg_s: 4.0 });
}

/// A rolling shutter as the convention states it (row r of H exposed at
/// t_mid + (r/H − 0.5)·readout), made by the other renderer: 640×480 at
/// 60 fps, the camera 1 m from the rig, rod tags at s = 0.20 and 0.45 m
/// (175 rows apart), a 25 ms readout. Tracked with the rig's `readout_ms`
/// and without it (the same frames, in the same run): stated, the θ bias
/// is at most 0.015° and under a tenth of the one left without, and the x
/// error is no worse (issue #26's goals).
fn rolling_shutter(scenario: &str) {
    let clip = render(scenario, 180, "png");
    let rig = std::fs::read_to_string(clip.path.join("rig.toml")).unwrap();
    assert!(rig.lines().any(|l| l == "readout_ms = 25.0"), "the renderer's rig names its readout: {rig}");
    let global = clip.path.join("rig-global.toml");
    std::fs::write(&global, rig.lines().filter(|l| !l.starts_with("readout_ms")).collect::<Vec<_>>().join("\n")).unwrap();
    let stated = eval(&clip);
    let out = ok(&["eval", clip.path.to_str().unwrap(), "--fps", &clip.fps.to_string(), "--rig", global.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let unstated = v.as_array().map_or(v.clone(), |a| a[0].clone());
    let (bias, bias_global) = (f(&stated, &["theta_bias_deg"]), f(&unstated, &["theta_bias_deg"]));
    let (x, x_global) = (f(&stated, &["x_mm_rms"]), f(&unstated, &["x_mm_rms"]));
    eprintln!(
        "{scenario}: θ bias {bias:+.4}° with the readout, {bias_global:+.4}° without; x RMS {x:.3} against {x_global:.3} mm; θ RMS {:.4}° against {:.4}°",
        f(&stated, &["theta_deg", "smoothed", "rms"]),
        f(&unstated, &["theta_deg", "smoothed", "rms"])
    );
    assert!(f(&stated, &["detection_rate"]) == 1.0 && f(&unstated, &["detection_rate"]) == 1.0);
    assert!(bias_global.abs() > 0.03, "{scenario}: the shear should bias θ without the readout, got {bias_global}°");
    assert!(bias.abs() <= 0.015 && bias.abs() < 0.1 * bias_global.abs(), "{scenario}: θ bias {bias}° with the readout against {bias_global}° without");
    assert!(x <= x_global, "{scenario}: x RMS {x} mm with the readout against {x_global} mm without");
}

/// The cart sliding at a constant 0.08 m/s, the rod upright: the shear
/// tilts it by −0.167° by hand (the tags 9.1 ms apart, 0.73 mm of travel
/// over 0.25 m).
#[test]
fn a_rolling_shutter_on_a_sliding_cart() {
    rolling_shutter("slide60");
}

/// The rod turning at a constant 4°/s through upright, the cart still.
#[test]
fn a_rolling_shutter_on_a_turning_rod() {
    rolling_shutter("turn60");
}
