//! End-to-end: `pendulum track` on ROS 2 bags written by independent tools,
//! the Python `rosbags` library (rosbag2 folders, mcap and sqlite3 storage,
//! rosbag2's compression modes) and the official `mcap-ros2-support` writer
//! (lone .mcap files with uncompressed, lz4 or zstd chunks), each tracked
//! against the same frames as a PNG sequence; and on broken bags.
//!
//! The writers run from the virtual environment `make pyenv` builds under
//! target/pyenv (tests/scripts/requirements.txt); tests/scripts/write_bags.py
//! says what each bag holds.
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// θ of a bag and of the PNG sequence it was written from. The bag carries
/// the same pixels (raw, or PNG which is lossless) and timestamps 1000 s
/// later with the same spacing, so the tracker sees the same input; 1e-6 rad
/// is the bound: far above what the shifted, ns-rounded times cost
/// (2e-10 rad measured) and far below a real difference in the pixels (one
/// grey level on every other pixel moves θ by 2.6e-5 rad: the negative
/// control below; JPEG at quality 90 by 4.7e-5 rad).
const THETA_TOL_RAD: f64 = 1e-6;
/// write_bags.py's STAMP_BASE_S: header stamps are this + the frame's t.
const STAMP_BASE_S: f64 = 1000.0;
const FRAMES: usize = 40;

fn python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/pyenv/bin/python");
    assert!(p.exists(), "{} is missing: run `make pyenv`, which installs the rosbags and mcap-ros2-support writers this test uses", p.display());
    p
}

type Rows = Vec<Vec<f64>>;

fn read_csv(path: &Path) -> Rows {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines().skip(1).map(|l| l.split(',').map(|v| if v == "nan" { f64::NAN } else { v.parse().unwrap() }).collect()).collect()
}

/// Frames rendered by our renderer, exported as PNGs, and tracked as such.
struct Frames {
    dir: tempfile::TempDir,
    rig: PathBuf,
    gt_t: Vec<f64>,
    png_rows: Rows,
}

impl Frames {
    fn new(frames: usize) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let ds = d.join("clean.mcap");
        ok(&["dataset", "generate", "--preset", "clean", "--seed", "4", "--frames", &frames.to_string(), "-o", ds.to_str().unwrap()]);
        ok(&["dataset", "export", ds.to_str().unwrap(), "--video", d.join("seq/frames/%05d.png").to_str().unwrap()]);
        let gt_t: Vec<f64> = read_csv(&d.join("seq/gt.csv")).iter().map(|r| r[1]).collect();
        let rig = d.join("seq/rig.toml");
        // the sequence's index/fps timestamps have the dataset's spacing
        let fps = ((frames - 1) as f64 / (gt_t[frames - 1] - gt_t[0])).to_string();
        let csv = d.join("png.csv");
        ok(&["track", d.join("seq/frames/%05d.png").to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--csv", csv.to_str().unwrap(), "--fps", &fps]);
        let png_rows = read_csv(&csv);
        assert_eq!(png_rows.len(), frames);
        Self { dir, rig, gt_t, png_rows }
    }

    fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }

    /// Runs write_bags.py for CASEs (NAME:LAYOUT:COMPRESSION:ENCODING) into bags/.
    fn write_bags(&self, cases: &[&str]) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/write_bags.py");
        let out = Command::new(python())
            .arg(script)
            .args([self.path("seq/frames"), self.path("seq/gt.csv"), self.path("bags")])
            .args(cases)
            .output()
            .expect("spawn python");
        assert!(out.status.success(), "write_bags.py failed: {}", String::from_utf8_lossy(&out.stderr));
    }

    /// `pendulum track INPUT` (relative to bags/), its rows.
    fn track(&self, input: &str, fps: Option<&str>) -> Rows {
        let csv = self.path("track.csv");
        let input = self.path("bags").join(input);
        let mut args = vec!["track", input.to_str().unwrap(), "--rig", self.rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()];
        if let Some(f) = fps {
            args.extend(["--fps", f]);
        }
        let msg = ok(&args);
        assert!(msg.contains(&format!("{} frames", self.gt_t.len())), "{input:?}: {msg}");
        read_csv(&csv)
    }
}

/// Largest |Δθ| (rad) between two tracks, with the valid flags equal.
fn max_theta_diff(name: &str, rows: &Rows, reference: &Rows) -> f64 {
    assert_eq!(rows.len(), reference.len(), "{name}: one row per frame");
    let mut worst: f64 = 0.0;
    for (r, p) in rows.iter().zip(reference) {
        assert_eq!(r[0], p[0], "{name}: frames in order");
        assert_eq!(r[5], p[5], "{name}: frame {}: valid differs", r[0]);
        if r[5] == 1.0 {
            worst = worst.max((r[2] - p[2]).abs());
        }
    }
    worst
}

/// Timestamps are the header stamps, not the (3 ms later) log times.
fn assert_header_stamps(name: &str, rows: &Rows, gt_t: &[f64]) {
    for (r, t) in rows.iter().zip(gt_t) {
        assert!((r[1] - (STAMP_BASE_S + t)).abs() < 1e-6, "{name}: frame {}: t {} is not the header stamp {}", r[0], r[1], STAMP_BASE_S + t);
    }
}

#[test]
fn every_bag_layout_tracks_like_the_png_sequence() {
    let f = Frames::new(FRAMES);
    assert!(f.png_rows.iter().filter(|r| r[5] == 1.0).count() >= FRAMES - 1, "the clean preset is tracked in (nearly) every frame");
    // writer case → what `track` is pointed at (relative to bags/)
    let cases: &[(&str, &[&str])] = &[
        // rosbags: rosbag2 folders with mcap storage
        ("dir_mcap:dir-mcap:none:mono8", &["dir_mcap", "dir_mcap/metadata.yaml"]),
        ("dir_mcap_zstd:dir-mcap:zstd:rgb8", &["dir_mcap_zstd", "dir_mcap_zstd/dir_mcap_zstd.mcap"]),
        ("dir_mcap_file:dir-mcap:file:png", &["dir_mcap_file"]),
        ("dir_mcap_message:dir-mcap:message:bgr8", &["dir_mcap_message"]),
        ("split_mcap:split-mcap:zstd:mono8", &["split_mcap"]),
        // rosbags: rosbag2 folders with sqlite3 storage
        ("dir_db3:dir-sqlite3:none:bgr8", &["dir_db3", "dir_db3/dir_db3.db3"]),
        ("dir_db3_file:dir-sqlite3:file:mono8", &["dir_db3_file", "dir_db3_file/dir_db3_file.db3.zstd"]),
        ("dir_db3_message:dir-sqlite3:message:png", &["dir_db3_message"]),
        ("split_db3:split-sqlite3:none:rgb8", &["split_db3"]),
        // mcap-ros2-support: lone .mcap files
        ("mcap_none:mcap:none:bgr8", &["mcap_none.mcap"]),
        ("mcap_lz4:mcap:lz4:rgb8", &["mcap_lz4.mcap"]),
        ("mcap_zstd:mcap:zstd:png", &["mcap_zstd.mcap"]),
        ("mcap_zstd_mono:mcap:zstd:mono8", &["mcap_zstd_mono.mcap"]),
    ];
    let mut specs: Vec<&str> = cases.iter().map(|c| c.0).collect();
    specs.extend(["db3_jpeg:dir-sqlite3:none:jpeg", "swapped:mcap:none:rgb8-as-bgr8"]);
    f.write_bags(&specs);
    for (spec, inputs) in cases {
        for input in *inputs {
            let rows = f.track(input, None);
            let d = max_theta_diff(input, &rows, &f.png_rows);
            eprintln!("{spec:40} track {input:40} max |Δθ| vs PNG {d:.2e} rad");
            assert!(d <= THETA_TOL_RAD, "{spec} → track {input}: θ differs from the PNG sequence by {d:.3e} rad");
            assert_header_stamps(input, &rows, &f.gt_t);
        }
    }
    // JPEG is lossy: the bag is compared with its own JPEG frames tracked as
    // an image sequence (both decoded by OpenCV's libjpeg, so the same pixels)
    let fps = ((FRAMES - 1) as f64 / (f.gt_t[FRAMES - 1] - f.gt_t[0])).to_string();
    let jpeg_seq = f.track("db3_jpeg-jpeg/%05d.jpg", Some(&fps));
    let rows = f.track("db3_jpeg/db3_jpeg.db3", None);
    let d = max_theta_diff("db3_jpeg", &rows, &jpeg_seq);
    let lossy = max_theta_diff("db3_jpeg vs png", &rows, &f.png_rows);
    eprintln!("JPEG bag: max |Δθ| vs its JPEG frames {d:.2e} rad, vs the PNGs {lossy:.2e} rad");
    assert!(d <= THETA_TOL_RAD, "JPEG bag vs its JPEG frames: {d:.3e} rad");
    assert_header_stamps("db3_jpeg", &rows, &f.gt_t);
    assert!(lossy > THETA_TOL_RAD, "JPEG's loss shows in θ ({lossy:.3e} rad), so the exact matches above are not by chance");
    // negative control: rgb8 pixels labelled bgr8 make a different grey image
    // (write_bags.py's colour()), and the comparison sees it
    let swapped = f.track("swapped.mcap", None);
    let valid_differs = swapped.iter().zip(&f.png_rows).any(|(a, b)| a[5] != b[5]);
    let d = if valid_differs { f64::INFINITY } else { max_theta_diff("swapped", &swapped, &f.png_rows) };
    eprintln!("rgb8 labelled bgr8: max |Δθ| vs PNG {d:.2e} rad");
    assert!(d > THETA_TOL_RAD, "swapped channels must not track like the PNGs (Δθ {d:.3e} rad)");
}

#[test]
fn broken_bags_get_one_line_naming_the_file() {
    let f = Frames::new(6);
    f.write_bags(&["split:split-mcap:none:mono8", "db3z:dir-sqlite3:file:mono8", "chunks:dir-mcap:zstd:mono8", "yuv:dir-sqlite3:none:yuv422", "good:dir-sqlite3:none:mono8"]);
    let bags = f.path("bags");
    let csv = f.path("bad.csv");
    let track = |input: &Path, extra: &[&str]| {
        let mut args = vec!["track", input.to_str().unwrap(), "--rig", f.rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()];
        args.extend(extra);
        let e = fails(&args);
        eprintln!("{e}");
        assert!(!csv.exists(), "no CSV after: {e}");
        e
    };
    let edit = |file: &Path, from: &str, to: &str| {
        let text = std::fs::read_to_string(file).unwrap();
        assert!(text.contains(from), "{} has no `{from}`", file.display());
        std::fs::write(file, text.replace(from, to)).unwrap();
    };

    // metadata.yaml names a storage file that is gone
    std::fs::remove_file(bags.join("split/split_10.mcap")).unwrap();
    let e = track(&bags.join("split"), &[]);
    assert!(e.contains("split/metadata.yaml") && e.contains("split_10.mcap"), "{e}");

    // an unknown storage identifier
    let meta = bags.join("chunks/metadata.yaml");
    edit(&meta, "storage_identifier: mcap", "storage_identifier: hdf5");
    let e = track(&bags.join("chunks"), &[]);
    assert!(e.contains("chunks/metadata.yaml") && e.contains("`hdf5`"), "{e}");
    edit(&meta, "storage_identifier: hdf5", "storage_identifier: mcap");

    // MCAP chunks in a compression we cannot decode (the chunk records'
    // compression field renamed, length kept)
    let mcap = bags.join("chunks/chunks.mcap");
    let mut bytes = std::fs::read(&mcap).unwrap();
    let mut patched = 0;
    for i in 0..bytes.len().saturating_sub(8) {
        if bytes[i..i + 8] == [4, 0, 0, 0, b'z', b's', b't', b'd'] {
            bytes[i + 4..i + 8].copy_from_slice(b"zpaq");
            patched += 1;
        }
    }
    assert!(patched > 0, "the rosbags writer compressed its chunks with zstd");
    std::fs::write(&mcap, bytes).unwrap();
    let e = track(&bags.join("chunks"), &[]);
    assert!(e.contains("chunks.mcap") && e.contains("zpaq"), "{e}");

    // rosbag2 file compression in a format we cannot decode, then a
    // truncated zstd file
    let meta = bags.join("db3z/metadata.yaml");
    edit(&meta, "compression_format: zstd", "compression_format: lz4");
    let e = track(&bags.join("db3z"), &[]);
    assert!(e.contains("db3z/metadata.yaml") && e.contains("`lz4`"), "{e}");
    edit(&meta, "compression_format: lz4", "compression_format: zstd");
    let z = bags.join("db3z/db3z.db3.zstd");
    let bytes = std::fs::read(&z).unwrap();
    std::fs::write(&z, &bytes[..bytes.len() / 2]).unwrap();
    let e = track(&bags.join("db3z"), &[]);
    assert!(e.contains("db3z.db3.zstd") && e.contains("zstd"), "{e}");

    // an image encoding track does not read
    let e = track(&bags.join("yuv"), &[]);
    assert!(e.contains("yuv.db3") && e.contains("`yuv422`"), "{e}");

    // a .db3 without rosbag2's tables, and a .db3 that is no database
    let other = f.path("other.db3");
    let made = Command::new(python()).args(["-c", "import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); c.execute('CREATE TABLE frames(id INTEGER)'); c.commit()", other.to_str().unwrap()]).status().unwrap();
    assert!(made.success());
    let e = track(&other, &[]);
    assert!(e.contains("other.db3") && e.contains("no `topics` table"), "{e}");
    let text = f.path("text.db3");
    std::fs::write(&text, "not a database, only text that is long enough to be read as a header").unwrap();
    let e = track(&text, &[]);
    assert!(e.contains("text.db3") && e.contains("sqlite3"), "{e}");

    // a folder that is not a bag, and a topic the bag does not have
    let e = track(&f.path("seq"), &[]);
    assert!(e.contains("seq") && e.contains("metadata.yaml"), "{e}");
    let e = track(&bags.join("good"), &["--topic", "/nope"]);
    assert!(e.contains("`/nope`") && e.contains("/camera/image_raw (sensor_msgs/msg/Image)"), "{e}");
    // and the untouched bag does track
    ok(&["track", bags.join("good").to_str().unwrap(), "--rig", f.rig.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    assert_eq!(read_csv(&csv).len(), 6);
}
