//! Whole-process wall time of `pendulum track` against a speed peer on the
//! same file, side by side: the peer is this bench's own binary run as
//! `track_vs_peer peer VIDEO RIG`, which decodes with OpenCV (FFmpeg, BGR,
//! then cvtColor to grey) and runs full-frame AprilTag at decimate 2 and
//! the rig fit on every frame, on one thread.
//!
//! `cargo bench --bench track_vs_peer` renders the clip it times (1,200
//! frames of the `occlusion` preset, 640×480, textured wall, a bar sweeping
//! over the tags, exported as MJPG `.avi`) unless `PENDULUM_SPEED_CLIP` names
//! a video (its `rig.toml` beside it). Runs alternate, 3 of each
//! (`PENDULUM_SPEED_RUNS`), and the medians are compared.
//!
//! `PENDULUM_SPEED_CODEC=h264` re-encodes the clip as H.264 `.mp4`
//! (libx264 through OpenCV's writer, B-frames and all) and adds a third
//! process to each round: `pendulum track` with GStreamer's plugins out of
//! sight, so that H.264 goes through FFmpeg's BGR instead of straight to
//! grey.
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use pendulum_vision::detect::{Backend, Detector, DetectorConfig};
use pendulum_vision::fit::{fit, FitConfig};
use pendulum_vision::rig::Rig;

/// The speed peer: decode + full-frame AprilTag (decimate 2) + fit, one thread.
fn peer(video: &str, rig: &Path) -> usize {
    let rig = Rig::load(rig).expect("the rig");
    let cam = rig.camera_model();
    let mut det = Detector::new(DetectorConfig { backend: Backend::AprilTag, decimate: 2.0, threads: 1, ..DetectorConfig::default() }).expect("a detector");
    let mut cap = videoio::VideoCapture::from_file(video, videoio::CAP_FFMPEG).expect("the video");
    let (mut bgr, mut gray, mut n, mut fitted) = (Mat::default(), Mat::default(), 0, 0);
    while cap.read(&mut bgr).unwrap_or(false) && !bgr.empty() {
        imgproc::cvt_color_def(&bgr, &mut gray, imgproc::COLOR_BGR2GRAY).expect("grey");
        let dets = det.detect(&gray, None).expect("detections");
        fitted += fit(&rig, &cam, &dets, None, &FitConfig::default()).is_ok() as usize;
        n += 1;
    }
    println!("peer: {n} frames, {fitted} fitted");
    n
}

/// Wall and CPU (user + system) time of a child process, s.
fn timed(cmd: &mut Command) -> (f64, f64) {
    let cpu = || {
        let mut r: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: getrusage fills the struct it is given
        unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut r) };
        let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        tv(r.ru_utime) + tv(r.ru_stime)
    };
    let (c0, t0) = (cpu(), Instant::now());
    let out = cmd.output().expect("the process runs");
    let wall = t0.elapsed().as_secs_f64();
    assert!(out.status.success(), "{:?}: {}", cmd, String::from_utf8_lossy(&out.stderr));
    (wall, cpu() - c0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn clip(dir: &Path, bin: &str) -> (PathBuf, PathBuf) {
    if let Ok(v) = std::env::var("PENDULUM_SPEED_CLIP") {
        let v = PathBuf::from(v);
        let rig = v.with_file_name("rig.toml");
        return (v, rig);
    }
    let mcap = dir.join("occ.mcap");
    let video = dir.join("occ.avi");
    for args in [vec!["dataset", "generate", "--preset", "occlusion", "--frames", "1200", "-o", mcap.to_str().unwrap()], vec!["dataset", "export", mcap.to_str().unwrap(), "--video", video.to_str().unwrap()]] {
        let out = Command::new(bin).args(&args).output().expect("pendulum runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    (video, dir.join("rig.toml"))
}

/// `video` re-encoded as H.264 in MP4 beside it.
fn to_h264(video: &Path) -> PathBuf {
    let out = video.with_extension("h264.mp4");
    let mut cap = videoio::VideoCapture::from_file(video.to_str().unwrap(), videoio::CAP_FFMPEG).expect("the clip");
    let size = opencv::core::Size::new(cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap() as i32, cap.get(videoio::CAP_PROP_FRAME_HEIGHT).unwrap() as i32);
    let fps = cap.get(videoio::CAP_PROP_FPS).unwrap();
    let cc = videoio::VideoWriter::fourcc('a', 'v', 'c', '1').unwrap();
    let mut w = videoio::VideoWriter::new(out.to_str().unwrap(), cc, fps, size, true).expect("an H.264 writer");
    assert!(w.is_opened().unwrap(), "OpenCV's FFmpeg has no H.264 encoder");
    let mut m = Mat::default();
    while cap.read(&mut m).unwrap_or(false) && !m.empty() {
        w.write(&m).unwrap();
    }
    w.release().unwrap();
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("peer") {
        peer(&args[2], Path::new(&args[3]));
        return;
    }
    let bin = env!("CARGO_BIN_EXE_pendulum");
    let dir = tempfile::tempdir().expect("a temporary folder");
    let (video, rig) = clip(dir.path(), bin);
    let h264 = std::env::var("PENDULUM_SPEED_CODEC").is_ok_and(|c| c == "h264");
    let video = if h264 { to_h264(&video) } else { video };
    let no_plugins = dir.path().join("no-plugins");
    std::fs::create_dir_all(&no_plugins).unwrap();
    let hidden = |c: &mut Command| {
        c.env("GST_PLUGIN_SYSTEM_PATH_1_0", &no_plugins).env("GST_PLUGIN_PATH_1_0", &no_plugins).env("GST_REGISTRY_1_0", dir.path().join("registry.bin"));
    };
    if h264 {
        // the third process does fall back, and says so
        let mut c = Command::new(bin);
        c.args(["track", video.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", dir.path().join("check.csv").to_str().unwrap()]);
        hidden(&mut c);
        let out = c.output().expect("pendulum runs");
        assert!(String::from_utf8_lossy(&out.stderr).contains("decoded through FFmpeg's BGR"), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let runs: usize = std::env::var("PENDULUM_SPEED_RUNS").ok().and_then(|r| r.parse().ok()).unwrap_or(3);
    let me = std::env::current_exe().expect("this bench's path");
    let (mut ours, mut theirs, mut bgr) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..runs {
        let csv = dir.path().join(format!("track{k}.csv"));
        let track = || {
            let mut c = Command::new(bin);
            c.args(["track", video.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
            c
        };
        ours.push(timed(&mut track()));
        theirs.push(timed(Command::new(&me).args(["peer", video.to_str().unwrap(), rig.to_str().unwrap()])));
        if h264 {
            let mut c = track();
            hidden(&mut c);
            bgr.push(timed(&mut c));
        }
    }
    let (ow, oc) = (median(ours.iter().map(|r| r.0).collect()), median(ours.iter().map(|r| r.1).collect()));
    let (pw, pc) = (median(theirs.iter().map(|r| r.0).collect()), median(theirs.iter().map(|r| r.1).collect()));
    println!("{}: {runs} runs each, medians", video.display());
    println!("| process | wall (s) | CPU user+sys (s) |\n|---|---|---|");
    println!("| `pendulum track` | {ow:.2} | {oc:.2} |");
    println!("| speed peer (OpenCV decode + full-frame AprilTag, decimate 2, one thread) | {pw:.2} | {pc:.2} |");
    if h264 {
        let (bw, bc) = (median(bgr.iter().map(|r| r.0).collect()), median(bgr.iter().map(|r| r.1).collect()));
        println!("| `pendulum track`, H.264 through FFmpeg's BGR (GStreamer's plugins hidden) | {bw:.2} | {bc:.2} |");
        println!("ours through BGR / peer: wall {:.2}, CPU {:.2}", bw / pw, bc / pc);
    }
    println!("ours / peer: wall {:.2}, CPU {:.2}", ow / pw, oc / pc);
    println!("all runs (wall, CPU): ours {ours:.2?}, peer {theirs:.2?}, ours through BGR {bgr:.2?}");
}
