//! End-to-end: `pendulum track` on exported synthetic videos (lossless and
//! lossy), image sequences, MCAP datasets and a hand-built ROS 2 bag, and on
//! bad input.
mod common;
use common::*;
use opencv::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
    let rows = lines.map(|l| l.split(',').map(|v| if v == "nan" { f64::NAN } else { v.parse().unwrap() }).collect()).collect();
    (header, rows)
}

/// θ error RMS (deg) of valid rows against gt.csv, and the valid fraction.
fn compare(track: &Path, gt: &Path) -> (f64, f64) {
    let (h, rows) = read_csv(track);
    assert_eq!(&h[..6], ["frame", "t", "theta", "omega", "x", "valid"]);
    let (_, truth) = read_csv(gt);
    assert_eq!(rows.len(), truth.len(), "one row per input frame");
    let mut sq = 0.0;
    let mut n = 0;
    for (r, g) in rows.iter().zip(&truth) {
        assert_eq!(r[0], g[0], "frames in order");
        if r[5] == 1.0 {
            sq += (r[2] - g[2]).to_degrees().powi(2);
            n += 1;
        }
    }
    ((sq / n.max(1) as f64).sqrt(), n as f64 / rows.len() as f64)
}

fn dataset(dir: &Path, preset: &str, frames: &str) -> String {
    let p = dir.join(format!("{preset}.mcap"));
    ok(&["dataset", "generate", "--preset", preset, "--seed", "2", "--frames", frames, "-o", p.to_str().unwrap()]);
    p.to_str().unwrap().to_string()
}

#[test]
fn track_exported_videos_and_the_dataset_itself() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = dataset(d, "clean", "60");
    // (output, RMS bound in degrees): FFV1 and PNG are lossless, MJPG and
    // MPEG-4 lose detail (their bound is 10× looser, still 5× under the 1° sensor)
    for (video, bound) in [("a/v.mkv", 0.03), ("b/frames/%05d.png", 0.03), ("c/v.avi", 0.2), ("e/v.mp4", 0.2)] {
        let out = d.join(video);
        ok(&["dataset", "export", &ds, "--video", out.to_str().unwrap()]);
        let side = if video.contains('%') { out.parent().unwrap().parent().unwrap().to_path_buf() } else { out.parent().unwrap().to_path_buf() };
        let csv = side.join("track.csv");
        let msg = ok(&["track", out.to_str().unwrap(), "--rig", side.join("rig.toml").to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
        assert!(msg.contains("60 frames"), "{msg}");
        let (rms, valid) = compare(&csv, &side.join("gt.csv"));
        assert!(valid >= 0.98, "{video}: valid {valid}");
        assert!(rms < bound, "{video}: θ RMS {rms:.4}° (bound {bound})");
    }
    // the MCAP dataset directly, causal, with MCAP and annotated outputs
    let side = d.join("a");
    let csv = d.join("m.csv");
    let mcap = d.join("est.mcap");
    let ann = d.join("ann.mkv");
    ok(&["track", &ds, "--rig", side.join("rig.toml").to_str().unwrap(), "--csv", csv.to_str().unwrap(), "--causal", "--mcap", mcap.to_str().unwrap(), "--annotate", ann.to_str().unwrap()]);
    let (rms, valid) = compare(&csv, &side.join("gt.csv"));
    assert!(rms < 0.03 && valid >= 0.98, "{rms} {valid}");
    let msgs = mcap_messages(&mcap);
    assert_eq!(msgs.iter().filter(|m| m.0 == "/pendulum/estimate").count(), 60);
    let first: serde_json::Value = serde_json::from_slice(&msgs[0].5).unwrap();
    for k in ["t", "theta", "omega", "x", "valid", "latency_ms"] {
        assert!(first.get(k).is_some(), "{k}");
    }
    let mut cap = opencv::videoio::VideoCapture::from_file(ann.to_str().unwrap(), opencv::videoio::CAP_ANY).unwrap();
    assert_eq!(cap.get(opencv::videoio::CAP_PROP_FRAME_COUNT).unwrap() as usize, 60);
    let mut m = opencv::core::Mat::default();
    assert!(cap.read(&mut m).unwrap() && m.channels() == 3, "annotated frames are colour");
}

#[derive(serde::Serialize)]
struct Time {
    sec: i32,
    nanosec: u32,
}
#[derive(serde::Serialize)]
struct Header {
    stamp: Time,
    frame_id: String,
}
#[derive(serde::Serialize)]
struct RosImage {
    header: Header,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: Vec<u8>,
}

const IMAGE_MSG: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

#[test]
fn track_a_hand_built_ros2_bag() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = dataset(d, "clean", "40");
    let frames = d.join("seq/frames/%05d.png");
    ok(&["dataset", "export", &ds, "--video", frames.to_str().unwrap()]);
    let gt = std::fs::read_to_string(d.join("seq/gt.csv")).unwrap();
    let times: Vec<f64> = gt.lines().skip(1).map(|l| l.split(',').nth(1).unwrap().parse().unwrap()).collect();
    // a ROS 2 bag: sensor_msgs/msg/Image in CDR, bgr8, header stamps = frame times
    let bag = d.join("bag.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&bag).unwrap())).unwrap();
        let schema = w.add_schema("sensor_msgs/msg/Image", "ros2msg", IMAGE_MSG.as_bytes()).unwrap();
        let ch = w.add_channel(schema, "/camera/image_raw", "cdr", &BTreeMap::new()).unwrap();
        for (k, t) in times.iter().enumerate() {
            let img = opencv::imgcodecs::imread(d.join(format!("seq/frames/{k:05}.png")).to_str().unwrap(), opencv::imgcodecs::IMREAD_COLOR).unwrap();
            let data = img.data_bytes().unwrap().to_vec();
            let ns = (t * 1e9).round() as u64;
            let msg = RosImage {
                header: Header { stamp: Time { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }, frame_id: "camera".into() },
                height: 480,
                width: 640,
                encoding: "bgr8".into(),
                is_bigendian: 0,
                step: 640 * 3,
                data,
            };
            let bytes = cdr::serialize::<_, _, cdr::CdrLe>(&msg, cdr::Infinite).unwrap();
            w.write_to_known_channel(&mcap::records::MessageHeader { channel_id: ch, sequence: k as u32, log_time: ns + 5_000_000, publish_time: ns }, &bytes).unwrap();
        }
        w.finish().unwrap();
    }
    let csv = d.join("bag.csv");
    ok(&["track", bag.to_str().unwrap(), "--rig", d.join("seq/rig.toml").to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    let (rms, valid) = compare(&csv, &d.join("seq/gt.csv"));
    assert!(rms < 0.03 && valid >= 0.97, "{rms} {valid}");
    // timestamps come from the message headers, not the (5 ms late) log times
    let (_, rows) = read_csv(&csv);
    for (r, t) in rows.iter().zip(&times) {
        assert!((r[1] - t).abs() < 1e-6, "{} vs {t}", r[1]);
    }
}

#[test]
fn occlusion_gives_no_fabricated_angles() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = dataset(d, "occlusion", "240");
    let out = d.join("o/v.mkv");
    ok(&["dataset", "export", &ds, "--video", out.to_str().unwrap()]);
    let csv = d.join("o.csv");
    ok(&["track", &ds, "--rig", d.join("o/rig.toml").to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    let (_, rows) = read_csv(&csv);
    let (_, truth) = read_csv(&d.join("o/gt.csv"));
    let mut invalid = 0;
    for (r, g) in rows.iter().zip(&truth) {
        if r[5] == 1.0 {
            let err = (r[2] - g[2]).to_degrees().abs();
            assert!(err < 0.5, "frame {}: a valid angle {err:.3}° off", r[0]);
        } else {
            invalid += 1;
        }
    }
    assert!(invalid > 10, "the occluder hides both tags in some frames: {invalid} invalid");
}

#[test]
fn bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = dataset(d, "clean", "20");
    let rig = d.join("rig.toml");
    ok(&["dataset", "export", &ds, "--video", d.join("v.mkv").to_str().unwrap()]);
    let csv = d.join("t.csv");
    let c = csv.to_str().unwrap();
    let r = rig.to_str().unwrap();
    assert!(fails(&["track", d.join("missing.mkv").to_str().unwrap(), "--rig", r, "--csv", c]).contains("missing.mkv"));
    std::fs::write(d.join("text.mkv"), "this is not a video").unwrap();
    assert!(fails(&["track", d.join("text.mkv").to_str().unwrap(), "--rig", r, "--csv", c]).contains("text.mkv"));
    let bytes = std::fs::read(&ds).unwrap();
    std::fs::write(d.join("cut.mcap"), &bytes[..bytes.len() / 3]).unwrap();
    let e = fails(&["track", d.join("cut.mcap").to_str().unwrap(), "--rig", r, "--csv", c]);
    assert!(e.contains("cut.mcap"), "{e}");
    assert!(!csv.exists(), "no partial CSV");
    assert!(fails(&["track", &ds, "--rig", d.join("nope.toml").to_str().unwrap(), "--csv", c]).contains("nope.toml"));
    assert!(fails(&["track", d.join("v.mkv").to_str().unwrap(), "--rig", r, "--csv", c, "--fps", "0"]).contains("frame rate"));
    // a rig whose tags never appear: a warning and valid = 0 throughout
    let other = std::fs::read_to_string(&rig).unwrap().replace("id = 0", "id = 20").replace("id = 1\n", "id = 21\n").replace("id = 10", "id = 30");
    let rig2 = d.join("other.toml");
    std::fs::write(&rig2, other).unwrap();
    let out = pendulum(&["track", d.join("v.mkv").to_str().unwrap(), "--rig", rig2.to_str().unwrap(), "--csv", c]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("warning: no tag of the rig"));
    let (_, rows) = read_csv(&csv);
    assert_eq!(rows.len(), 20);
    assert!(rows.iter().all(|r| r[5] == 0.0 && r[2].is_nan()));
    // a rig 8 mm off: every fit is rejected, and the end of the run says why
    let broken = std::fs::read_to_string(&rig).unwrap().replace("tvec = [0.0, 0.25, 1.0]", "tvec = [0.0, 0.258, 1.0]");
    assert!(broken.contains("0.258"), "the rig has the example tvec");
    std::fs::write(d.join("broken.toml"), broken).unwrap();
    let out = pendulum(&["track", &ds, "--rig", d.join("broken.toml").to_str().unwrap(), "--csv", c]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("20 of 20 frames gave no measurement: 20 fits rejected for an RMS residual of") && err.contains("above the 1.5 px limit"), "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
}

#[test]
fn a_dataset_carries_its_rig() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = dataset(d, "clean", "20");
    ok(&["dataset", "export", &ds, "--video", d.join("v.mkv").to_str().unwrap()]);
    let (with, without) = (d.join("with.csv"), d.join("without.csv"));
    ok(&["track", &ds, "--rig", d.join("rig.toml").to_str().unwrap(), "--csv", with.to_str().unwrap()]);
    // no --rig: the rig.toml attached to the dataset, and the output says so
    let out = ok(&["track", &ds, "--csv", without.to_str().unwrap()]);
    assert!(out.contains("rig: the `rig.toml` attached to"), "{out}");
    assert_eq!(std::fs::read_to_string(&with).unwrap(), std::fs::read_to_string(&without).unwrap());
    // a video carries no rig: --rig is asked for
    let e = fails(&["track", d.join("v.mkv").to_str().unwrap(), "--csv", without.to_str().unwrap()]);
    assert!(e.contains("--rig RIG.toml is needed"), "{e}");
    // an MCAP recording without the attachment
    let sim = d.join("sim.mcap");
    ok(&["sim", "--duration", "0.5", "--mcap", sim.to_str().unwrap()]);
    let e = fails(&["track", sim.to_str().unwrap(), "--csv", without.to_str().unwrap()]);
    assert!(e.contains("no `rig.toml` attachment"), "{e}");
    // a missing rig file is named once, with the OS's reason once
    let e = fails(&["track", &ds, "--rig", d.join("nope.toml").to_str().unwrap(), "--csv", without.to_str().unwrap()]);
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
}

#[test]
fn edge_tracking_is_never_worse_than_the_detector_and_can_be_turned_off() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // the occluder sweeps over the tags: edge tracking must hand every
    // partly covered tag back to the detector, never bend to the bar
    let ds = dataset(d, "occlusion", "180");
    let out = d.join("o/v.mkv");
    ok(&["dataset", "export", &ds, "--video", out.to_str().unwrap()]);
    let (gt, rig) = (d.join("o/gt.csv"), d.join("o/rig.toml"));
    let tracked = |csv: &Path, extra: &[&str]| {
        let mut args = vec!["track", out.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()];
        args.extend_from_slice(extra);
        let msg = ok(&args);
        let n: usize = msg.split(" tracked from their edges").next().and_then(|h| h.rsplit(' ').next()).and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("{msg}"));
        n
    };
    let (a, b) = (d.join("edges.csv"), d.join("detector.csv"));
    let (n_edges, n_none) = (tracked(&a, &[]), tracked(&b, &["--no-edge-tracking"]));
    assert_eq!(n_none, 0);
    assert!(n_edges >= 90, "{n_edges} of 180 frames tracked from their edges");
    let ((rms_a, valid_a), (rms_b, valid_b)) = (compare(&a, &gt), compare(&b, &gt));
    eprintln!("θ RMS {rms_a:.4}° on {valid_a:.3} of the frames with edge tracking, {rms_b:.4}° on {valid_b:.3} without");
    // the detector alone carries a one-tag frame just after the bar 0.19°
    // off (the cart tag's offset not learned yet); with the detector's
    // corners refined by their edges that frame is 0.003° off
    assert!(rms_a < 0.01 && rms_b < 0.03 && rms_a <= rms_b, "{rms_a:.4}° / {rms_b:.4}°");
    assert!((valid_a - valid_b).abs() <= 0.02, "valid fractions {valid_a:.3} and {valid_b:.3}");
    let ((_, ra), (_, rb), (_, rg)) = (read_csv(&a), read_csv(&b), read_csv(&gt));
    for ((x, y), g) in ra.iter().zip(&rb).zip(&rg) {
        if x[5] == 1.0 {
            assert!((x[2] - g[2]).to_degrees().abs() < 0.5, "frame {}: {:.4}° off", x[0], (x[2] - g[2]).to_degrees());
        }
        // on no frame is edge tracking much further from the truth
        if x[5] == 1.0 && y[5] == 1.0 {
            let (ea, eb) = ((x[2] - g[2]).to_degrees().abs(), (y[2] - g[2]).to_degrees().abs());
            assert!(ea < eb + 0.01, "frame {}: {ea:.4}° off with edge tracking, {eb:.4}° without", x[0]);
        }
    }
}

/// Runs the binary with `args` and returns its peak resident memory, KiB
/// (its own `wait4` rusage: other tests' children do not count).
fn peak_rss_kib(args: &[&str]) -> i64 {
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_pendulum")).args(args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32);
    assert!(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0, "{args:?}: status {status}");
    usage.ru_maxrss
}

#[test]
fn track_annotate_memory_does_not_grow_with_the_video() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    // 40 s at 60 fps: the growth issue #24 measured (85 KB a frame, 153 MB
    // at 60 frames) would put it past 350 MB; bounded, it peaks at 150–220 MB
    // (FFmpeg's Matroska cluster, a few frames, glibc's arenas: noisy)
    let ds = p("c.mcap");
    ok(&["dataset", "generate", "--preset", "clean", "--frames", "2400", "--seed", "3", "-o", &ds]);
    let peak = peak_rss_kib(&["track", &ds, "--csv", &p("c.csv"), "--annotate", &p("c.mkv")]);
    assert!(peak < 300 * 1024, "peak memory {} MiB over 2400 frames", peak / 1024);
}
