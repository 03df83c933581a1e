//! End-to-end: `pendulum calibrate camera | rig` on rendered views with known truth.
mod common;
use common::*;
use nalgebra::{Rotation3, Vector3};
use pendulum_datasets::board::{render_board, Chessboard};
use pendulum_vision::camera::CameraModel;

fn save(path: &std::path::Path, px: &[u8], h: i32) {
    use opencv::prelude::*;
    let m = opencv::core::Mat::from_slice(px).unwrap().reshape(1, h).unwrap().try_clone().unwrap();
    assert!(opencv::imgcodecs::imwrite(path.to_str().unwrap(), &m, &opencv::core::Vector::new()).unwrap());
}

/// Renders `n` views of a 9×6, 30 mm board as view00.png… into `dir`.
fn render_views(dir: &std::path::Path, n: usize) -> CameraModel {
    let truth = CameraModel::new(640, 480, [695.0, 702.0, 318.5, 243.0], [-0.18, 0.04, 0.0, 0.0, 0.0], [0.0; 3], [0.0; 3]);
    let board = Chessboard { cols: 9, rows: 6, square_m: 0.03 };
    for k in 0..n {
        let a = k as f64 / n as f64 * std::f64::consts::TAU;
        let r = Rotation3::from_euler_angles(0.5 * a.sin(), 0.5 * a.cos(), 0.25 * (2.0 * a).sin());
        let c = Vector3::new(0.08 * (3.0 * a).cos(), 0.06 * (2.0 * a).sin(), 0.5 + 0.05 * a.cos());
        let t = c - r * Vector3::new(0.15, 0.105, 0.0);
        save(&dir.join(format!("view{k:02}.png")), &render_board(&truth, &board, &r, &t, 8).unwrap(), 480);
    }
    truth
}

fn check_intrinsics(file: &std::path::Path) {
    let c = pendulum_calib::intrinsics::read_yaml(file).unwrap();
    assert!((c.k[0] / 695.0 - 1.0).abs() < 0.003 && (c.k[1] / 702.0 - 1.0).abs() < 0.003, "{:?}", c.k);
    assert!((c.k[2] - 318.5).abs() < 1.0 && (c.k[3] - 243.0).abs() < 1.0, "{:?}", c.k);
    assert!((c.dist[0] + 0.18).abs() < 0.01, "{:?}", c.dist);
    assert_eq!((c.width, c.height), (640, 480));
}

#[test]
fn camera_intrinsics_from_a_video_and_a_live_pipeline() {
    let dir = tempfile::tempdir().unwrap();
    let views = dir.path().join("views");
    std::fs::create_dir(&views).unwrap();
    render_views(&views, 12);
    // a lossless video: each view held for 5 frames, plus blurred copies that must be dropped
    let video = dir.path().join("board.mkv");
    {
        use opencv::prelude::*;
        let cc = opencv::videoio::VideoWriter::fourcc('F', 'F', 'V', '1').unwrap();
        let mut w = opencv::videoio::VideoWriter::new(video.to_str().unwrap(), cc, 30.0, opencv::core::Size::new(640, 480), false).unwrap();
        for k in 0..12 {
            let m = opencv::imgcodecs::imread(views.join(format!("view{k:02}.png")).to_str().unwrap(), opencv::imgcodecs::IMREAD_GRAYSCALE).unwrap();
            let mut blur = opencv::core::Mat::default();
            opencv::imgproc::gaussian_blur_def(&m, &mut blur, opencv::core::Size::new(0, 0), 2.5).unwrap();
            for _ in 0..5 {
                w.write(&m).unwrap();
            }
            w.write(&blur).unwrap();
        }
        w.release().unwrap();
    }
    let cam = dir.path().join("video.yaml");
    let out = ok(&["calibrate", "camera", video.to_str().unwrap(), "--board", "chess:9x6:0.03", "-o", cam.to_str().unwrap(), "--fix-k3", "--zero-tangent", "--max-views", "12"]);
    assert!(out.contains("views used"), "{out}");
    check_intrinsics(&cam);
    // a camera: the views through a real-time GStreamer pipeline, one every 0.5 s
    let pipe = format!("multifilesrc location={}/view%02d.png index=0 caps=image/png,framerate=2/1 ! pngdec ! videoconvert ! video/x-raw,format=BGR ! appsink sync=true", views.display());
    let cam2 = dir.path().join("live.yaml");
    ok(&["calibrate", "camera", &pipe, "--board", "chess:9x6:0.03", "-o", cam2.to_str().unwrap(), "--fix-k3", "--zero-tangent", "--max-views", "12"]);
    check_intrinsics(&cam2);
    // a pipeline that cannot start: one line saying so, no GStreamer-CRITICAL blocks
    let bad = format!("multifilesrc location={}/missing%02d.png index=0 caps=image/png,framerate=2/1 ! pngdec ! videoconvert ! video/x-raw,format=BGR ! appsink", views.display());
    let e = fails(&["calibrate", "camera", &bad, "--board", "chess:9x6:0.03", "-o", cam2.to_str().unwrap()]);
    assert!(e.contains("cannot be opened") && !e.contains("CRITICAL"), "{e}");
}

/// The issue-15 case: a video that holds each of 8 poses for 30 frames
/// (each frame with its own sensor noise, as a camera gives) must be
/// calibrated from 8 views, one per pose, not from 40 copies of them.
#[test]
fn a_video_of_held_poses_gives_one_view_per_pose() {
    use opencv::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let views = dir.path().join("views");
    std::fs::create_dir(&views).unwrap();
    let poses = 8;
    render_views(&views, poses);
    let video = dir.path().join("held.mkv");
    let cc = opencv::videoio::VideoWriter::fourcc('F', 'F', 'V', '1').unwrap();
    let mut w = opencv::videoio::VideoWriter::new(video.to_str().unwrap(), cc, 30.0, opencv::core::Size::new(640, 480), false).unwrap();
    let mut seed = 12345u64;
    for k in 0..poses {
        let m = opencv::imgcodecs::imread(views.join(format!("view{k:02}.png")).to_str().unwrap(), opencv::imgcodecs::IMREAD_GRAYSCALE).unwrap();
        for _ in 0..30 {
            // ±2 grey levels of noise, different in every frame
            let mut px = m.data_bytes().unwrap().to_vec();
            for p in px.iter_mut() {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                *p = (*p as i32 + ((seed >> 33) % 5) as i32 - 2).clamp(0, 255) as u8;
            }
            let noisy = opencv::core::Mat::from_slice(&px).unwrap().reshape(1, 480).unwrap().try_clone().unwrap();
            w.write(&noisy).unwrap();
        }
    }
    w.release().unwrap();
    let cam = dir.path().join("held.yaml");
    let out = ok(&["calibrate", "camera", video.to_str().unwrap(), "--board", "chess:9x6:0.03", "-o", cam.to_str().unwrap(), "--fix-k3", "--zero-tangent"]);
    let used: usize = out.split(" views used").next().and_then(|n| n.trim().parse().ok()).unwrap_or_else(|| panic!("{out}"));
    assert!(used <= poses && used >= 5, "{used} views from {poses} poses: {out}");
    let per_view = out.lines().filter(|l| l.trim_start().starts_with("frame ")).count();
    assert_eq!(per_view, used, "{out}");
    check_intrinsics(&cam);
}

#[test]
fn camera_intrinsics_from_a_folder_of_board_images() {
    let dir = tempfile::tempdir().unwrap();
    let imgs = dir.path().join("views");
    std::fs::create_dir(&imgs).unwrap();
    render_views(&imgs, 16);
    // an image without a board is skipped and counted
    save(&imgs.join("blank.png"), &vec![128u8; 640 * 480], 480);
    let cam = dir.path().join("cam.yaml");
    let ros = dir.path().join("cam_ros.yaml");
    let out = ok(&["calibrate", "camera", imgs.to_str().unwrap(), "--board", "chess:9x6:0.03", "-o", cam.to_str().unwrap(), "--ros", ros.to_str().unwrap(), "--fix-k3", "--zero-tangent"]);
    assert!(out.contains("images without a board skipped") && !out.contains("blank.png:"), "{out}");
    assert!(out.contains("RMS reprojection error"));
    for file in [&cam, &ros] {
        check_intrinsics(file);
    }
    let text = std::fs::read_to_string(&cam).unwrap();
    assert!(text.contains("camera_matrix") && text.contains("distortion_coefficients") && text.contains("image_width"));
    // too few views: says how many are missing
    let few = dir.path().join("few");
    std::fs::create_dir(&few).unwrap();
    for k in 0..3 {
        std::fs::copy(imgs.join(format!("view{k:02}.png")), few.join(format!("v{k}.png"))).unwrap();
    }
    let e = fails(&["calibrate", "camera", few.to_str().unwrap(), "--board", "chess:9x6:0.03", "-o", dir.path().join("x.yaml").to_str().unwrap()]);
    assert!(e.contains("3 usable views, 5 needed (2 more)"), "{e}");
    assert!(fails(&["calibrate", "camera", imgs.to_str().unwrap(), "--board", "chess:9x6", "-o", cam.to_str().unwrap()]).contains("--board"));
    // the board's squares counted instead of its inner corners: the hint says so
    let e = fails(&["calibrate", "camera", few.to_str().unwrap(), "--board", "chess:10x7:0.03", "-o", dir.path().join("x.yaml").to_str().unwrap()]);
    assert!(e.contains("inner corners") && e.contains("chess:9x6"), "{e}");
}

/// A 50 mm board of COLS × ROWS inner corners hung on the front plane, its
/// first inner corner at (−0.2, 0.5) and 20 mm in front of the pivot axis,
/// seen by a camera yawed and pitched a little; `turned`: the board hung
/// turned 180° in its plane (its black corner square at the bottom right).
/// Runs `calibrate rig` on the view: its output and the true camera.
fn calibrate_rig_on(dir: &std::path::Path, cols: usize, rows: usize, turned: bool, origin: (f64, f64)) -> (std::process::Output, std::path::PathBuf, CameraModel, pendulum_vision::rig::Rig) {
    let rig = pendulum_vision::rig::Rig::from_toml(pendulum_vision::rig::EXAMPLE_RIG, std::path::Path::new("r.toml")).unwrap();
    let (rv, tv) = pendulum_vision::camera::look_at(nalgebra::Point3::new(0.12, -0.95, 0.33), nalgebra::Point3::new(0.0, 0.0, 0.22));
    let cam = CameraModel::new(640, 480, [700.0, 700.0, 320.0, 240.0], [-0.1, 0.02, 0.0, 0.0, 0.0], rv, tv);
    let sq = 0.05;
    let board = Chessboard { cols, rows, square_m: sq };
    let (x0, z0, offset) = (-0.2, 0.5, 0.02);
    // board frame: x → +X, y → −Z, z → +Y; its outer corner a square beyond the first inner corner
    let mut r_wb = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0));
    let mut o_b = Vector3::new(x0 - sq, -offset, z0 + sq);
    if turned {
        // turned about its own centre, in its plane (about world Y)
        let centre = o_b + Vector3::new(0.5 * (cols + 1) as f64 * sq, 0.0, -0.5 * (rows + 1) as f64 * sq);
        let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
        r_wb = turn * r_wb;
        o_b = centre + turn * (o_b - centre);
    }
    let r_cb = cam.r_cam_world * r_wb;
    let t_cb = cam.r_cam_world * o_b + cam.t_cam_world;
    let img = dir.join("board.png");
    save(&img, &render_board(&cam, &board, &r_cb, &t_cb, 8).unwrap(), 480);
    let cal = dir.join("cam.yaml");
    let intr = pendulum_calib::intrinsics::Intrinsics { width: 640, height: 480, k: [700.0, 700.0, 320.0, 240.0], dist: [-0.1, 0.02, 0.0, 0.0, 0.0] };
    std::fs::write(&cal, pendulum_calib::intrinsics::opencv_yaml(&intr).unwrap()).unwrap();
    let template = dir.join("template.toml");
    std::fs::write(&template, rig.to_toml()).unwrap();
    let out = dir.join("rig.toml");
    let _ = std::fs::remove_file(&out);
    let spec = format!("chess:{cols}x{rows}:{sq}");
    let run = pendulum(&["calibrate", "rig", img.to_str().unwrap(), "--calib", cal.to_str().unwrap(), "--rig-template", template.to_str().unwrap(), "--board", &spec, "--board-origin", &format!("{},{}", origin.0, origin.1), "--board-offset", &offset.to_string(), "-o", out.to_str().unwrap()]);
    (run, out, cam, rig)
}

fn assert_pose(out: &std::path::Path, cam: &CameraModel) {
    let got = pendulum_vision::rig::Rig::load(out).unwrap();
    let r_got = Rotation3::new(Vector3::from(got.camera.rvec));
    let angle = (r_got.inverse() * cam.r_cam_world).angle().to_degrees();
    assert!(angle < 0.1, "rotation off by {angle:.4}°");
    let dt = (Vector3::from(got.camera.tvec) - cam.t_cam_world).norm();
    assert!(dt < 0.002, "translation off by {:.2} mm", dt * 1e3);
}

#[test]
fn rig_extrinsics_from_a_board_on_the_front_plane() {
    let dir = tempfile::tempdir().unwrap();
    let (run, out, cam, rig) = calibrate_rig_on(dir.path(), 9, 6, false, (-0.2, 0.5));
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("black corner square") && stdout.contains("every rig tag projects into the image"), "{stdout}");
    assert_pose(&out, &cam);
    let got = pendulum_vision::rig::Rig::load(&out).unwrap();
    assert_eq!(got.tags, rig.tags, "the template's pendulum and tags are kept");
}

#[test]
fn a_board_hung_turned_is_refused_or_settled() {
    let dir = tempfile::tempdir().unwrap();
    // 9 × 6 inner corners: its black corner square marks the first corner,
    // so the turned board is seen to be turned, and refused
    let (run, out, _, _) = calibrate_rig_on(dir.path(), 9, 6, true, (-0.2, 0.5));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("turned 180°") && err.contains("black corner square"), "{err}");
    assert!(!out.exists(), "no rig is written");
    // 8 × 6: the same board either way round; settled by the camera standing upright
    for turned in [false, true] {
        let (run, out, cam, _) = calibrate_rig_on(dir.path(), 8, 6, turned, (-0.2, 0.5));
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(run.status.success(), "turned {turned}: {}", String::from_utf8_lossy(&run.stderr));
        assert!(stdout.contains("symmetric board"), "{stdout}");
        assert_pose(&out, &cam);
    }
    // an origin 2 m off: the pose fits the board, but the rig's tags land outside the image
    let (run, out, _, _) = calibrate_rig_on(dir.path(), 9, 6, false, (1.8, 0.5));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("rod tag") && err.contains("outside the image") && err.contains("--board-origin (1.8,0.5)"), "{err}");
    assert!(!out.exists(), "no rig is written");
}

#[test]
fn pivot_and_zero_angle_from_swing_and_rest_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    // the `far` camera sees the rod both upright and hanging
    ok(&["dataset", "generate", "--preset", "far", "--motion", "freefall", "--seed", "1", "--frames", "300", "-o", &p("swing.mcap")]);
    ok(&["dataset", "generate", "--preset", "far", "--motion", "hang", "--seed", "1", "--frames", "20", "-o", &p("rest.mcap")]);
    let truth = pendulum_datasets::presets::Preset::by_name("far").unwrap().rig;
    // a rig whose world origin is 8 mm below the pivot and turned by 0.6°
    // (its cart tags where they really are), and whose cart tag dx is 10 mm off
    let mut wrong = pendulum_calib::pivot::corrected_rig(&truth, (0.0, -0.008), 0.6f64.to_radians());
    wrong.cart_tags[0].dz += 0.008;
    wrong.cart_tags[0].dx += 0.010;
    std::fs::write(p("wrong.toml"), wrong.to_toml()).unwrap();
    let out = ok(&["calibrate", "pivot", &p("swing.mcap"), "--rest", &p("rest.mcap"), "--rig", &p("wrong.toml"), "-o", &p("rig.toml")]);
    assert!(out.contains("pivot at"), "{out}");
    let got = pendulum_vision::rig::Rig::load(std::path::Path::new(&p("rig.toml"))).unwrap();
    let (ct, cg) = (truth.camera_model(), got.camera_model());
    // the pivot: where the corrected world origin sits in the true world
    let pivot = ct.r_cam_world.inverse() * (cg.t_cam_world - ct.t_cam_world);
    assert!(pivot.norm() < 0.001, "pivot off by {:.3} mm", pivot.norm() * 1e3);
    let angle = (cg.r_cam_world.inverse() * ct.r_cam_world).angle().to_degrees();
    assert!(angle < 0.05, "zero angle off by {angle:.4}°");
    // a template whose tag size is wrong is flagged
    let mut bad = truth.clone();
    bad.tags[0].size = 0.038;
    std::fs::write(p("bad.toml"), bad.to_toml()).unwrap();
    let out = pendulum(&["calibrate", "pivot", &p("swing.mcap"), "--rig", &p("bad.toml"), "-o", &p("rig2.toml")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("tag 0 measures") && err.contains("size = 38.00 mm"), "{err}");
    assert!(!err.contains("tag 1 measures"), "the right tag is not flagged: {err}");
    let (dx, dz) = (got.cart_tags[0].dx - truth.cart_tags[0].dx, got.cart_tags[0].dz - truth.cart_tags[0].dz);
    assert!(dx.abs() < 0.001 && dz.abs() < 0.001, "cart tag offsets off by {:.2}, {:.2} mm", dx * 1e3, dz * 1e3);
}

#[test]
fn pivot_refuses_a_swing_it_cannot_use_and_names_the_step_to_redo() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let gen = |preset: &str, motion: &str, frames: &str, out: &str| ok(&["dataset", "generate", "--preset", preset, "--motion", motion, "--seed", "2", "--frames", frames, "-o", &p(out)]);
    let far = pendulum_datasets::presets::Preset::by_name("far").unwrap().rig;
    std::fs::write(p("far.toml"), far.to_toml()).unwrap();
    let redo = "record the swing again";
    let refused = |swing: &str, rest: Option<&str>, rig: &str| {
        let mut args = vec!["calibrate", "pivot", swing];
        if let Some(r) = rest {
            args.extend(["--rest", r]);
        }
        let out = p("rig.toml");
        args.extend(["--rig", rig, "-o", &out]);
        let e = fails(&args);
        assert!(!std::path::Path::new(&out).exists(), "no rig is written: {e}");
        e
    };
    // the rod left hanging still
    gen("far", "hang", "40", "hang.mcap");
    let e = refused(&p("hang.mcap"), None, &p("far.toml"));
    assert!(e.contains("hardly swung") && e.contains(redo), "{e}");
    // the rod rocked about upright (what balancing records): never through the bottom
    gen("far", "random", "120", "upright.mcap");
    let e = refused(&p("upright.mcap"), None, &p("far.toml"));
    assert!(e.contains("does not pass through the bottom") && e.contains(redo), "{e}");
    // the `clean` camera sees the rod upright only: falling, it leaves the view
    gen("clean", "freefall", "200", "out_of_view.mcap");
    let clean = pendulum_datasets::presets::Preset::by_name("clean").unwrap().rig;
    std::fs::write(p("clean.toml"), clean.to_toml()).unwrap();
    let e = refused(&p("out_of_view.mcap"), None, &p("clean.toml"));
    assert!(e.contains("leaves the camera's view") && e.contains(redo), "{e}");
    // a good swing, with a rig whose tag 1 sits 3 cm from where it says
    gen("far", "freefall", "200", "swing.mcap");
    let mut wrong_s = far.clone();
    wrong_s.tags[1].s += 0.03;
    std::fs::write(p("wrong_s.toml"), wrong_s.to_toml()).unwrap();
    let e = refused(&p("swing.mcap"), None, &p("wrong_s.toml"));
    assert!(e.contains("tag 1 circles the fitted pivot") && e.contains("disagree with the rig"), "{e}");
    // a rest recording that is not the rod hanging
    let e = refused(&p("swing.mcap"), Some(&p("upright.mcap")), &p("far.toml"));
    assert!(e.contains("from straight down") && e.contains("hanging still"), "{e}");
    // and the good swing passes, checked by tracking it again
    let out = ok(&["calibrate", "pivot", &p("swing.mcap"), "--rig", &p("far.toml"), "-o", &p("rig.toml")]);
    assert!(out.contains("check: the new rig tracks") && out.contains("wrote"), "{out}");
}
