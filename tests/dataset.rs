//! End-to-end: `pendulum dataset generate | export | preview` on real files,
//! the exported videos decoded by OpenCV.
mod common;
use common::*;
use opencv::prelude::*;
use opencv::videoio;

fn frames_in(path: &str) -> usize {
    let mut cap = videoio::VideoCapture::from_file(path, videoio::CAP_ANY).unwrap();
    assert!(cap.is_opened().unwrap(), "OpenCV opens {path}");
    let mut n = 0;
    let mut m = opencv::core::Mat::default();
    while cap.read(&mut m).unwrap() && !m.empty() {
        assert_eq!((m.cols(), m.rows()), (640, 480));
        n += 1;
    }
    n
}

#[test]
fn generate_export_and_preview() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let out = ok(&["dataset", "generate", "--preset", "noisy", "--seed", "4", "--frames", "30", "-o", &p("d.mcap")]);
    assert!(out.contains("30 frames"), "{out}");
    for (video, lossless) in [("v/clean.mkv", true), ("w/clean.avi", false), ("x/clean.mp4", false)] {
        ok(&["dataset", "export", &p("d.mcap"), "--video", &p(video)]);
        assert_eq!(frames_in(&p(video)), 30, "{video}");
        let side = std::path::Path::new(&p(video)).parent().unwrap().to_path_buf();
        let gt = std::fs::read_to_string(side.join("gt.csv")).unwrap();
        assert_eq!(gt.lines().next(), Some("frame,t,theta,omega,x,visible"));
        assert_eq!(gt.lines().count(), 31);
        assert!(side.join("rig.toml").exists());
        let _ = lossless;
    }
    // FFV1 is lossless: the first decoded frame equals the dataset's pixels
    ok(&["dataset", "export", &p("d.mcap"), "--video", &p("seq/frames/%05d.png")]);
    let png = opencv::imgcodecs::imread(&p("seq/frames/00000.png"), opencv::imgcodecs::IMREAD_GRAYSCALE).unwrap();
    let mut cap = videoio::VideoCapture::from_file(&p("v/clean.mkv"), videoio::CAP_ANY).unwrap();
    let mut m = opencv::core::Mat::default();
    cap.read(&mut m).unwrap();
    let mut g = opencv::core::Mat::default();
    opencv::imgproc::cvt_color_def(&m, &mut g, opencv::imgproc::COLOR_BGR2GRAY).unwrap();
    let diff = opencv::core::norm2_def(&png, &g).unwrap();
    assert_eq!(diff, 0.0, "lossless video equals the PNG frames");
    assert!(std::path::Path::new(&p("seq/gt.csv")).exists(), "sidecars go above the frames folder");
    assert_eq!(std::fs::read_dir(p("seq/frames")).unwrap().count(), 30);
    // the image-sequence pattern decodes through OpenCV's image-sequence backend
    assert_eq!(frames_in(&p("seq/frames/%05d.png")), 30);
    ok(&["dataset", "preview", &p("d.mcap"), "-o", &p("sheet.png")]);
    let sheet = opencv::imgcodecs::imread(&p("sheet.png"), opencv::imgcodecs::IMREAD_COLOR).unwrap();
    assert_eq!((sheet.cols(), sheet.rows()), (1280, 720), "4 × 3 tiles of 320 × 240");
}

#[test]
fn bad_dataset_input() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    assert!(fails(&["dataset", "generate", "--preset", "sunny", "-o", &p("a.mcap")]).contains("sunny"));
    assert!(fails(&["dataset", "generate", "--preset", "clean", "--frames", "0", "-o", &p("a.mcap")]).contains("frames"));
    assert!(fails(&["dataset", "generate", "--preset", "clean", "--motion", "dance", "-o", &p("a.mcap")]).contains("dance"));
    for (ms, what) in [("-1", "0 or more"), ("nan", "0 or more"), ("9", "longer than a frame at 120 fps")] {
        let e = fails(&["dataset", "generate", "--preset", "fast", "--exposure-ms", ms, "-o", &p("a.mcap")]);
        assert!(e.contains("--exposure-ms") && e.contains(what) && e.lines().count() == 1, "{ms}: {e}");
    }
    assert!(!std::path::Path::new(&p("a.mcap")).exists());
    std::fs::write(p("junk.mcap"), b"not an mcap file at all").unwrap();
    assert!(fails(&["dataset", "export", &p("junk.mcap"), "--video", &p("o/x.mkv")]).contains("junk.mcap"));
    ok(&["dataset", "generate", "--preset", "clean", "--frames", "5", "-o", &p("ok.mcap")]);
    let bytes = std::fs::read(p("ok.mcap")).unwrap();
    std::fs::write(p("cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let e = fails(&["dataset", "export", &p("cut.mcap"), "--video", &p("c/x.mkv")]);
    assert!(e.contains("cut.mcap") || e.contains("MCAP"), "{e}");
    assert!(!std::path::Path::new(&p("c/x.mkv")).exists(), "no partial video");
    assert!(fails(&["dataset", "export", &p("ok.mcap"), "--video", &p("x.gif")]).contains(".gif"));
}

/// `--exposure-ms` replaces the preset's exposure, and `eval` reads it
/// back from the dataset: `fast` without blur tracks better than with its
/// 3 ms, and each tag alone is unbiased while it swings fast.
#[test]
fn an_exposure_given_is_rendered_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let eval = |ms: &str| {
        let path = dir.path().join(format!("fast_{ms}.mcap"));
        ok(&["dataset", "generate", "--preset", "fast", "--frames", "240", "--exposure-ms", ms, "-o", path.to_str().unwrap()]);
        let v: serde_json::Value = serde_json::from_str(&ok(&["eval", path.to_str().unwrap(), "--per-tag", "--json"])).unwrap();
        v[0].clone()
    };
    let (sharp, blurred) = (eval("0"), eval("3"));
    let rms = |v: &serde_json::Value| v["theta_deg"]["raw_fit"]["rms"].as_f64().unwrap();
    assert!(rms(&sharp) < rms(&blurred), "raw θ RMS {} sharp, {} blurred", rms(&sharp), rms(&blurred));
    let fast = |v: &serde_json::Value, i: usize| v["per_tag_theta_deg"][i]["fast"]["mean"].as_f64().unwrap();
    assert!(fast(&sharp, 0).abs() < 0.001 && fast(&sharp, 1).abs() < 0.001, "{}", sharp["per_tag_theta_deg"]);
    // with the blur, the outer tag's own bias (−0.005° over 600 frames)
    assert!(fast(&blurred, 1) < -0.002, "{}", blurred["per_tag_theta_deg"]);
}

#[test]
fn generate_help_names_every_preset() {
    let help = ok(&["dataset", "generate", "--help"]);
    for p in pendulum_datasets::presets::PRESETS {
        assert!(help.contains(p), "`dataset generate --help` does not name the preset `{p}`");
    }
}
