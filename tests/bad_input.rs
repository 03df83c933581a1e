//! End-to-end: bad input to every verb, by class (issue #13): a crash, lost
//! data, a partial file, a hang, nonsense accepted, an unclear message.
//! Every case runs the real binary in a folder of its own and asserts a
//! non-zero exit, one short stderr line naming the file or flag, and a
//! folder byte for byte as it was: no input changed, no output (partial or
//! whole) and no temporary left. Hangs are values that must be refused when
//! the flags are checked, before any work. `tests/outputs.rs` covers the
//! overwrite and interrupt cases of the first fix; these extend them.
mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

/// Longest accepted error line, characters: a message that quotes a 10 MB
/// cell or a 200 kB rule must quote only a piece of it.
const MAX_LINE_CHARS: usize = 400;

/// Every file under `dir` (relative path → bytes), folders as empty entries.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Option<Vec<u8>>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(dir).unwrap().to_path_buf();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            if meta.is_dir() {
                out.insert(rel, None);
                stack.push(p);
            } else if meta.file_type().is_symlink() {
                out.insert(rel, Some(std::fs::read_link(&p).unwrap().to_string_lossy().as_bytes().to_vec()));
            } else {
                out.insert(rel, Some(std::fs::read(&p).unwrap()));
            }
        }
    }
    out
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dest = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dest);
        } else {
            std::fs::copy(&p, &dest).unwrap();
        }
    }
}

fn write(path: &Path, bytes: impl AsRef<[u8]>) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, bytes).unwrap();
}

/// An MCAP whose first chunk claims 2⁶² bytes (the 8 EB allocation of #13).
fn huge_chunk(mcap: &[u8]) -> Vec<u8> {
    let mut b = mcap.to_vec();
    let at = (8..b.len() - 9)
        .find(|&i| {
            let len = u64::from_le_bytes(b[i + 1..i + 9].try_into().unwrap());
            b[i] == 0x06 && len > 0 && len < mcap.len() as u64
        })
        .expect("a chunk record");
    b[at + 1..at + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
    b
}

/// The inputs every case draws on, made once: a 3-frame dataset and its
/// video export, damaged copies, engines, CSVs, calibration files.
fn fixtures() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let d = |n: &str| dir.path().join(n);
        let s = |n: &str| d(n).to_str().unwrap().to_string();
        ok(&["dataset", "generate", "--preset", "clean", "--frames", "3", "-o", &s("ds.mcap")]);
        ok(&["dataset", "export", &s("ds.mcap"), "--video", &s("v/clean.mkv")]);
        let mcap = std::fs::read(d("ds.mcap")).unwrap();
        write(&d("cut.mcap"), &mcap[..mcap.len() / 2]);
        write(&d("bigchunk.mcap"), huge_chunk(&mcap));
        let mkv = std::fs::read(d("v/clean.mkv")).unwrap();
        write(&d("noframes.mkv"), &mkv[..3000.min(mkv.len() / 4)]);
        let engine = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("control/engines/fuzzy.fll")).unwrap();
        let head = &engine[..engine.find("  rule:").unwrap()];
        write(&d("e.fll"), &engine);
        write(&d("norules.fll"), head);
        write(&d("trinan.fll"), engine.replacen("term: Z Triangle -3 0 3", "term: Z Triangle nan 0 6", 1));
        write(&d("bigres.fll"), engine.replace("Centroid 200", "Centroid 100000000000"));
        write(&d("paren.fll"), format!("{head}  rule: if {}angle is Z{} then force is Z\n", "(".repeat(100_000), ")".repeat(100_000)));
        write(&d("in.csv"), "angle,angular_velocity\n1,2\n");
        write(&d("huge.csv"), format!("angle,angular_velocity\n1,{}\n", "a".repeat(10_000_000)));
        write(&d("params.toml"), "M = 0.5\nm = 0.2\nb = 0.1\nI = 0.006\nl = 0.3\ng = 9.8\n");
        write(&d("nan.toml"), "M = nan\nm = 0.2\nb = 0.1\nI = 0.006\nl = 0.3\ng = 9.8\n");
        let intr = pendulum_calib::intrinsics::Intrinsics { width: 640, height: 480, k: [700.0, 700.0, 320.0, 240.0], dist: [0.0; 5] };
        let cam = pendulum_calib::intrinsics::opencv_yaml(&intr).unwrap();
        write(&d("cam.yaml"), &cam);
        write(&d("camcut.yaml"), &cam[..150]);
        write(&d("camneg.yaml"), cam.replace("image_width: 640", "image_width: -320"));
        let grey = opencv::core::Mat::new_rows_cols_with_default(480, 640, opencv::core::CV_8UC1, opencv::core::Scalar::all(128.0)).unwrap();
        for name in ["imgs/view0.png", "board.png"] {
            std::fs::create_dir_all(d(name).parent().unwrap()).unwrap();
            assert!(opencv::imgcodecs::imwrite(&s(name), &grey, &opencv::core::Vector::new()).unwrap());
        }
        // cut short: a PNG among a folder's images, a board picture, and a
        // calibration cut inside its matrix
        let png = std::fs::read(d("board.png")).unwrap();
        std::fs::create_dir_all(d("imgscut")).unwrap();
        write(&d("imgscut/view0.png"), &png);
        write(&d("imgscut/view1.png"), &png[..png.len() / 2]);
        write(&d("boardcut.png"), &png[..png.len() / 2]);
        write(&d("cammat.yaml"), &cam[..cam.find("camera_matrix: !!opencv-matrix").unwrap() + "camera_matrix: !!opencv-matrix\n".len()]);
        ok(&["dataset", "export", &s("ds.mcap"), "--video", &s("cutseq/frames/%05d.png")]);
        let second = std::fs::read(d("cutseq/frames/00001.png")).unwrap();
        write(&d("cutseq/frames/00001.png"), &second[..second.len() / 3]);
        let rig = std::fs::read_to_string(d("v/rig.toml")).unwrap();
        let s0 = rig.lines().find(|l| l.starts_with("s = ")).unwrap();
        write(&d("rig_snan.toml"), rig.replacen(s0, "s = nan", 1));
        write(&d("rig_huge.toml"), rig.replacen("width = 640", "width = 4000000000", 1).replacen("height = 480", "height = 4000000000", 1));
        write(&d("rig_gamma0.toml"), rig.replacen("[camera]", "[camera]\ngamma = 0", 1));
        dir
    })
    .path()
}

/// A fresh copy of the fixtures, plus a folder `nodir` does not exist in it.
fn work() -> tempfile::TempDir {
    let w = tempfile::tempdir().unwrap();
    copy_dir(fixtures(), w.path());
    w
}

/// Runs `args` in `dir` (paths relative to it) and asserts a clean refusal
/// whose one line contains `want`, with `dir` left exactly as it was.
fn refused(dir: &Path, args: &[&str], want: &str) {
    let before = snapshot(dir);
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(args).current_dir(dir).stdin(Stdio::null()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "{args:?} should fail");
    assert!(!err.contains("panicked") && !err.contains("RUST_BACKTRACE"), "{args:?} panicked: {err}");
    assert_eq!(out.status.code().map(|c| (1..100).contains(&c)), Some(true), "{args:?}: exit {:?} (a signal?)", out.status);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: expected one line, got {err:?}");
    assert!(lines[0].starts_with("error: "), "{args:?}: {}", lines[0]);
    assert!(lines[0].chars().count() <= MAX_LINE_CHARS, "{args:?}: a {}-character line", lines[0].chars().count());
    assert!(lines[0].contains(want), "{args:?}: `{want}` not in: {}", lines[0]);
    let after = snapshot(dir);
    let changed: Vec<_> = after.iter().filter(|(k, v)| before.get(*k) != Some(v)).map(|(k, _)| k).chain(before.keys().filter(|k| !after.contains_key(*k))).collect();
    assert!(changed.is_empty(), "{args:?} changed, added or removed {changed:?}");
}

fn cases(cases: &[(&[&str], &str)]) {
    let w = work();
    std::os::unix::fs::symlink("ds.mcap", w.path().join("link.mcap")).unwrap();
    std::fs::hard_link(w.path().join("in.csv"), w.path().join("hard.csv")).unwrap();
    for (args, want) in cases {
        refused(w.path(), args, want);
    }
}

#[test]
fn track() {
    cases(&[
        // crash
        (&["track", "bigchunk.mcap", "--csv", "t.csv"], "bigchunk.mcap"),
        (&["track", "ds.mcap", "--csv", "t.csv", "--decimate", "1000"], "--decimate"),
        // lost data
        (&["track", "ds.mcap", "--csv", "t.csv", "--mcap", "link.mcap"], "refusing to overwrite"),
        (&["track", "v/clean.mkv", "--rig", "v/rig.toml", "--csv", "t.csv", "--annotate", "v/clean.mkv"], "refusing to overwrite"),
        // partial: a later output that cannot be written leaves no earlier one
        (&["track", "ds.mcap", "--csv", "t.csv", "--mcap", "v"], "v: it is a folder"),
        (&["track", "ds.mcap", "--csv", "t.csv", "--annotate", "nodir/a.mkv"], "nodir"),
        (&["track", "ds.mcap", "--csv", "t.csv", "--annotate", "a.txt"], "--annotate"),
        // hang
        (&["track", "ds.mcap", "--csv", "t.csv", "--decimate", "inf"], "--decimate"),
        // nonsense
        (&["track", "ds.mcap", "--csv", "t.csv", "--q-theta", "nan"], "--q-theta"),
        (&["track", "ds.mcap", "--csv", "t.csv", "--exposure-ms=-1"], "--exposure-ms"),
        (&["track", "ds.mcap", "--csv", "t.csv", "--sigma", "nan"], "--sigma"),
        (&["track", "v/clean.mkv", "--rig", "rig_snan.toml", "--csv", "t.csv"], "rig_snan.toml: invalid rig"),
        (&["track", "v/clean.mkv", "--rig", "rig_gamma0.toml", "--csv", "t.csv"], "rig_gamma0.toml: invalid rig: camera gamma must be in [0.2, 5], got 0"),
        // unclear
        (&["track", "v/%05q.png", "--rig", "v/rig.toml", "--csv", "t.csv"], "%05q.png"),
        (&["track", "cut.mcap", "--csv", "t.csv"], "cut.mcap"),
    ]);
}

#[test]
fn sim_sweep_compare_model_demo() {
    cases(&[
        // crash
        (&["sim", "--duration", "1e12", "--csv", "t.csv"], "--duration"),
        // lost data
        (&["sim", "--params", "params.toml", "--json", "params.toml"], "refusing to overwrite"),
        (&["sim", "--controller", "fuzzy", "--engine", "e.fll", "--csv", "e.fll"], "refusing to overwrite"),
        // partial: the CSV is not left behind when the plot or JSON cannot be written
        (&["sim", "--duration", "1", "--csv", "t.csv", "--plot", "nodir/p.svg"], "nodir"),
        (&["sim", "--duration", "1", "--csv", "t.csv", "--json", "v"], "v: it is a folder"),
        // hang
        (&["sim", "--dt", "1e-12", "--csv", "t.csv"], "--dt"),
        (&["sweep", "--fps", "inf"], "--fps"),
        (&["sweep", "--duration", "1e12"], "--duration"),
        // unclear: the error names the flag as the user typed it (issue #24)
        (&["sweep", "--latency-ms", "nan"], "--latency-ms must be"),
        (&["sweep", "--transfer-ms", "500"], "--transfer-ms must be"),
        (&["compare", "--duration", "1e12"], "--duration"),
        // a push of NaN N·s, or at an infinite time: named by the flag typed
        (&["sim", "--disturbance", "impulse:nan@1", "--csv", "t.csv"], "bad --disturbance `impulse:nan@1`"),
        (&["live", "--camera", "sim", "--cart", "sim", "--sim-disturbance", "step:1@inf"], "bad --sim-disturbance `step:1@inf`"),
        // one transfer limit for every verb, the observer's (issue #23)
        (&["sweep", "--transfer-ms", "401"], "[0, 400] ms"),
        (&["compare", "--transfer-ms", "401"], "--transfer-ms must be in [0, 400] ms"),
        (&["compare", "--drop-rate", "1"], "--drop-rate must be in [0, 1), got 1"),
        (&["sim", "--sensor", "vision", "--transfer-ms", "401", "--json", "s.json"], "[0, 400] ms"),
        // nonsense
        (&["sim", "--theta0", "1e300", "--csv", "t.csv"], "--theta0"),
        (&["sim", "--sensor", "vision", "--transfer-ms", "inf", "--json", "s.json"], "--transfer-ms"),
        (&["sim", "--controller", "fuzzy", "--engine", "norules.fll", "--csv", "t.csv"], "no rules"),
        (&["model", "--params", "nan.toml"], "nan.toml"),
        (&["sim", "--sensor", "vision", "--encoder-slip", "3:2", "--json", "s.json"], "--encoder-slip"),
        (&["sim", "--sensor", "vision", "--encoder-slip", "3:-2:0.5", "--json", "s.json"], "--encoder-slip"),
        (&["sim", "--encoder-slip", "3:2:0.5", "--json", "s.json"], "--sensor vision"),
        (&["sim", "--gate-sigma", "0", "--json", "s.json"], "--gate-sigma"),
        // a config's own check, told as the flag typed (issue #23's one OutOfRange)
        (&["sim", "--gain-walk", "nan", "--json", "s.json"], "error: --gain-walk = NaN is outside [0, ∞)"),
        (&["sim", "--encoder-walk", "inf", "--json", "s.json"], "error: --encoder-walk = inf is outside [0, ∞)"),
        // unclear: a folder that cannot exist fails at once, not after the run
        (&["demo", "--out", "e.fll/out"], "e.fll/out"),
    ]);
}

#[test]
fn fuzzy() {
    cases(&[
        // crash
        (&["fuzzy", "eval", "bigres.fll", "--inputs", "in.csv", "--csv", "o.csv"], "Centroid resolution"),
        (&["fuzzy", "plot", "bigres.fll", "-o", "p.svg"], "bigres.fll"),
        (&["fuzzy", "eval", "paren.fll", "--inputs", "in.csv", "--csv", "o.csv"], "nested deeper"),
        // lost data
        (&["fuzzy", "eval", "e.fll", "--inputs", "in.csv", "--csv", "hard.csv"], "refusing to overwrite"),
        (&["fuzzy", "export", "e.fll", "-o", "e.fll"], "refusing to overwrite"),
        // nonsense
        (&["fuzzy", "eval", "norules.fll", "--inputs", "in.csv", "--csv", "o.csv"], "no rules"),
        (&["fuzzy", "eval", "trinan.fll", "--inputs", "in.csv", "--csv", "o.csv"], "NaN parameter"),
        // unclear: a 10 MB cell is quoted in part
        (&["fuzzy", "eval", "e.fll", "--inputs", "huge.csv", "--csv", "o.csv"], "huge.csv:2"),
        // partial
        (&["fuzzy", "eval", "e.fll", "--inputs", "in.csv", "--csv", "nodir/o.csv"], "nodir"),
    ]);
}

#[test]
fn a_spreadsheet_s_csv_reads_as_a_plain_one() {
    let w = work();
    // a byte-order mark; and quoted names with CRLF line ends, as a
    // spreadsheet saves them
    write(&w.path().join("bom.csv"), b"\xef\xbb\xbfangle,angular_velocity\n1,2\n");
    write(&w.path().join("quoted.csv"), b"\"angle\",\"angular_velocity\"\r\n\"1\",2\r\n");
    let p = |n: &str| w.path().join(n).to_str().unwrap().to_string();
    ok(&["fuzzy", "eval", &p("e.fll"), "--inputs", &p("in.csv"), "--csv", &p("b.csv")]);
    for (input, out) in [("bom.csv", "a.csv"), ("quoted.csv", "q.csv")] {
        ok(&["fuzzy", "eval", &p("e.fll"), "--inputs", &p(input), "--csv", &p(out)]);
        assert_eq!(std::fs::read_to_string(p(out)).unwrap(), std::fs::read_to_string(p("b.csv")).unwrap(), "{input}");
    }
}

#[test]
fn calibrate() {
    cases(&[
        // crash
        (&["calibrate", "camera", "noframes.mkv", "--board", "chess:9x6:0.03", "-o", "k.yaml"], "noframes.mkv"),
        (&["calibrate", "pivot", "bigchunk.mcap", "--rig", "v/rig.toml", "-o", "r.toml"], "bigchunk.mcap"),
        // lost data: an image of the folder, the intrinsics, the recording
        (&["calibrate", "camera", "imgs", "--board", "chess:9x6:0.03", "-o", "imgs/view0.png"], "refusing to overwrite"),
        (&["calibrate", "rig", "board.png", "--calib", "cam.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "0,0.5", "-o", "cam.yaml"], "refusing to overwrite"),
        (&["calibrate", "pivot", "ds.mcap", "--rig", "v/rig.toml", "-o", "link.mcap"], "refusing to overwrite"),
        // the rig a calibration reads is an input too: the result goes to a new file
        (&["calibrate", "pivot", "ds.mcap", "--rig", "v/rig.toml", "-o", "v/rig.toml"], "refusing to overwrite"),
        (&["calibrate", "latency", "ds.mcap", "--rig", "v/rig.toml", "-o", "v/./rig.toml"], "refusing to overwrite"),
        (&["calibrate", "rig", "board.png", "--calib", "cam.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "0,0.5", "-o", "v/rig.toml"], "refusing to overwrite"),
        // partial: k.yaml is not written when the ROS file cannot be
        (&["calibrate", "camera", "imgs", "--board", "chess:9x6:0.03", "-o", "k.yaml", "--ros", "nodir/r.yaml"], "nodir"),
        (&["calibrate", "camera", "imgs", "--board", "chess:9x6:0.03", "-o", "k.yaml", "--ros", "v"], "v: it is a folder"),
        (&["calibrate", "rig", "board.png", "--calib", "cam.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "0,0.5", "-o", "nodir/r.toml"], "nodir"),
        // nonsense
        (&["calibrate", "rig", "board.png", "--calib", "camneg.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "0,0.5", "-o", "r.toml"], "image_width"),
        (&["calibrate", "rig", "board.png", "--calib", "cam.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "nan,0.5", "-o", "r.toml"], "--board-origin"),
        (&["calibrate", "camera", "imgs", "--board", "chess:9x6:inf", "-o", "k.yaml"], "--board"),
        // unclear: OpenCV's parser report in one line, naming the file
        (&["calibrate", "rig", "board.png", "--calib", "camcut.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "0,0.5", "-o", "r.toml"], "camcut.yaml"),
        // a file cut inside its matrix: OpenCV's node assertion, with the file's name
        (&["calibrate", "rig", "board.png", "--calib", "cammat.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "0,0.5", "-o", "r.toml"], "cammat.yaml: not a complete YAML calibration"),
        // a PNG cut short: our line (with libpng's words in it), not libpng's own before it
        (&["calibrate", "camera", "imgscut", "--board", "chess:9x6:0.03", "-o", "k.yaml"], "imgscut/view1.png: not an image OpenCV can read (libpng error"),
        (&["calibrate", "rig", "boardcut.png", "--calib", "cam.yaml", "--rig-template", "v/rig.toml", "--board", "chess:9x6:0.03", "--board-origin", "0,0.5", "-o", "r.toml"], "boardcut.png: not an image OpenCV can read"),
        (&["calibrate", "camera", "boardcut.png", "--board", "chess:9x6:0.03", "-o", "k.yaml"], "boardcut.png: a PNG cut short"),
    ]);
}

#[test]
fn an_image_sequence_with_a_frame_cut_short_ends_there_with_a_warning_naming_it() {
    let w = work();
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(["track", "cutseq/frames/%05d.png", "--rig", "cutseq/rig.toml", "--csv", "t.csv"]).current_dir(w.path()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("warning: cutseq/frames/00001.png: a PNG cut short") && err.contains("ends there, after 1 frame"), "{err}");
    assert!(!err.contains("libpng"), "libpng's own line is kept off: {err}");
    let csv = std::fs::read_to_string(w.path().join("t.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2, "the frame before it, and no more: {csv}");
}

#[test]
fn dataset_and_eval() {
    cases(&[
        // crash
        (&["eval", "bigchunk.mcap"], "bigchunk.mcap"),
        (&["eval", "ds.mcap", "--decimate", "inf"], "--decimate"),
        (&["dataset", "generate", "--preset", "clean", "--frames", "3", "--rig", "rig_huge.toml", "-o", "g.mcap"], "8192 px"),
        // lost data
        (&["dataset", "export", "ds.mcap", "--video", "link.mcap"], "refusing to overwrite"),
        (&["dataset", "preview", "ds.mcap", "-o", "link.mcap"], "refusing to overwrite"),
        (&["eval", "ds.mcap", "--plot", "link.mcap"], "refusing to overwrite"),
        // partial
        (&["dataset", "generate", "--preset", "clean", "--frames", "3", "-o", "nodir/g.mcap"], "nodir"),
        (&["eval", "ds.mcap", "--plot", "nodir/p.svg"], "nodir"),
        (&["dataset", "preview", "ds.mcap", "-o", "v"], "v: it is a folder"),
        // hang
        (&["dataset", "generate", "--preset", "clean", "--fps", "1e-9", "-o", "g.mcap"], "--fps"),
        // unclear
        (&["dataset", "export", "ds.mcap", "--video", "seq/%05q.png"], "%05d"),
        (&["dataset", "preview", "cut.mcap", "-o", "s.png"], "cut.mcap"),
        (&["eval", "cut.mcap"], "cut.mcap"),
    ]);
}

#[test]
fn live_refuses_before_any_motion() {
    let sim = ["live", "--camera", "sim", "--cart", "sim", "--duration", "1"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> { sim.iter().copied().chain(extra.iter().copied()).collect() };
    let list: Vec<(Vec<&str>, &str)> = vec![
        // lost data
        (with(&["--rig", "v/rig.toml", "--mcap", "v/rig.toml"]), "refusing to overwrite"),
        // partial: checked before the motors run
        (with(&["--csv", "nodir/l.csv"]), "nodir"),
        (with(&["--mcap", "m.mcap", "--csv", "v"]), "v: it is a folder"),
        // hang
        (with(&["--watchdog-ms", "inf"]), "--watchdog-ms"),
        // nonsense: safety stops cannot be switched off
        (with(&["--theta-limit-deg", "inf"]), "--theta-limit-deg"),
        (with(&["--track-limit-m", "inf"]), "--track-limit-m"),
        (with(&["--duration", "nan"]), "--duration"),
        (with(&["--actuator-delay-ms", "600"]), "--actuator-delay-ms must be shorter than the observer's 500 ms history, got 600"),
        // a dither with no gain to learn from it, or out of range
        (with(&["--dither", "0.3"]), "--dither is the force the actuator gain is learnt from: it needs --gain-walk"),
        (with(&["--dither", "-1", "--gain-walk", "0.001"]), "error: --dither = -1 is outside [0, 2] N"),
        (with(&["--dither", "5", "--gain-walk", "0.001"]), "error: --dither = 5 is outside [0, 2] N"),
        (with(&["--dither", "0.3", "--gain-walk", "0.001", "--dither-hold-ms", "0"]), "--dither-hold-ms = 0"),
        // a video file is no camera: refused with the command line, with the pipeline that plays it
        (vec!["live", "--camera", "v/clean.mkv", "--rig", "v/rig.toml"], "is not a camera"),
        // the simulated camera's own check, told as the flag typed, in its units
        (with(&["--sim-drop-rate", "1"]), "error: --sim-drop-rate = 1 is outside [0, 1)"),
        (with(&["--sim-exposure-ms", "50"]), "error: --sim-exposure-ms = 50 gives `exposure_s` = 0.05, outside [0, the frame interval] s"),
        (with(&["--rig", "rig_snan.toml"]), "rig_snan.toml: invalid rig"),
        // crash: a rig's image size allocated before any frame
        (with(&["--rig", "rig_huge.toml"]), "rig_huge.toml"),
    ];
    let w = work();
    for (args, want) in &list {
        refused(w.path(), args, want);
    }
}

/// Starts `args` in `dir`, waits for its first temporary, sends `signal`,
/// and asserts it exits non-zero leaving `dir` as it was.
fn interrupted(dir: &Path, args: &[&str], signal: i32) {
    let before = snapshot(dir);
    let child = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(args).current_dir(dir).stdin(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let temporary = |d: &Path| snapshot(d).keys().any(|k| k.file_name().is_some_and(|n| n.to_string_lossy().starts_with(".pendulum-")));
    // bounded wait for the temporary (60 s: a loaded CI machine once took
    // more than 10 s to get there); no assertion on how long it takes
    for _ in 0..2400 {
        if temporary(dir) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(25));
    }
    assert!(temporary(dir), "{args:?}: the run had started");
    unsafe { libc::kill(child.id() as i32, signal) };
    let o = child.wait_with_output().unwrap();
    assert!(!o.status.success(), "{args:?}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("interrupted"));
    assert_eq!(snapshot(dir), before, "{args:?} after signal {signal}");
}

#[test]
fn sigterm_and_sigint_remove_the_video_temporaries() {
    let w = tempfile::tempdir().unwrap();
    let p = |n: &str| w.path().join(n).to_str().unwrap().to_string();
    ok(&["dataset", "generate", "--preset", "clean", "--frames", "300", "-o", &p("long.mcap")]);
    for signal in [libc::SIGTERM, libc::SIGINT] {
        interrupted(w.path(), &["track", "long.mcap", "--csv", "t.csv", "--no-roi", "--annotate", "a.mkv", "--mcap", "m.mcap"], signal);
        interrupted(w.path(), &["dataset", "export", "long.mcap", "--video", "out/x.mkv"], signal);
    }
}

/// A reader that stops reading (`pendulum model --json | head -c 1`) ends the
/// run quietly: exit 0, nothing on stderr, no panic (issue #24). The pipe
/// is closed before the child writes a byte.
#[test]
fn a_closed_stdout_ends_the_run_quietly() {
    use std::process::{Command, Stdio};
    for args in [&["model", "--json"][..], &["model"][..], &["fuzzy", "export", "--help"][..]] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success() && !err.contains("panicked") && !err.contains("Broken pipe"), "{args:?}: {:?} {err}", out.status);
    }
}
