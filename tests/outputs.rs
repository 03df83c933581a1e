//! End-to-end: an output never overwrites an input (by any path, symlink or
//! hard link), and an interrupted run leaves no temporary behind.
mod common;
use common::*;
use std::path::Path;
use std::process::{Command, Stdio};

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

#[test]
fn an_output_that_names_an_input_is_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    ok(&["dataset", "generate", "--preset", "clean", "--frames", "3", "-o", &d("ds.mcap")]);
    ok(&["dataset", "export", &d("ds.mcap"), "--video", &d("v/clean.mkv")]);
    let engine = "control/engines/fuzzy.fll";
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join(engine), d("e.fll")).unwrap();
    write(&dir.path().join("in.csv"), "angle,angular_velocity\n1,2\n");
    std::os::unix::fs::symlink(d("v/clean.mkv"), d("link.mkv")).unwrap();
    std::fs::hard_link(d("e.fll"), d("hard.fll")).unwrap();
    let before: Vec<(String, Vec<u8>)> = ["ds.mcap", "v/clean.mkv", "v/rig.toml", "e.fll", "in.csv"].iter().map(|n| (n.to_string(), std::fs::read(d(n)).unwrap())).collect();
    let cases: Vec<Vec<String>> = vec![
        vec!["track".into(), d("v/clean.mkv"), "--rig".into(), d("v/rig.toml"), "--csv".into(), d("v/clean.mkv")],
        vec!["track".into(), d("v/clean.mkv"), "--rig".into(), d("v/rig.toml"), "--csv".into(), d("v/rig.toml")],
        vec!["track".into(), d("v/clean.mkv"), "--rig".into(), d("v/rig.toml"), "--csv".into(), d("t.csv"), "--annotate".into(), d("link.mkv")],
        vec!["track".into(), d("ds.mcap"), "--csv".into(), d("t.csv"), "--mcap".into(), d("ds.mcap")],
        vec!["fuzzy".into(), "eval".into(), d("e.fll"), "--inputs".into(), d("in.csv"), "--csv".into(), d("in.csv")],
        vec!["fuzzy".into(), "eval".into(), d("e.fll"), "--inputs".into(), d("in.csv"), "--csv".into(), d("hard.fll")],
        vec!["fuzzy".into(), "export".into(), d("e.fll"), "-o".into(), d("e.fll")],
        vec!["sim".into(), "--controller".into(), "fuzzy".into(), "--engine".into(), d("e.fll"), "--csv".into(), d("e.fll")],
        vec!["sim".into(), "--csv".into(), d("same.csv"), "--json".into(), d("same.csv")],
        vec!["live".into(), "--camera".into(), "sim".into(), "--cart".into(), "sim".into(), "--rig".into(), d("v/rig.toml"), "--mcap".into(), d("v/rig.toml")],
        vec!["dataset".into(), "export".into(), d("ds.mcap"), "--video".into(), d("ds.mcap")],
        vec!["dataset".into(), "preview".into(), d("ds.mcap"), "-o".into(), d("ds.mcap")],
        vec!["calibrate".into(), "latency".into(), d("ds.mcap"), "--rig".into(), d("v/rig.toml"), "-o".into(), d("ds.mcap")],
    ];
    for args in &cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let e = fails(&a);
        assert!(e.contains("refusing to overwrite") || e.contains("is also the"), "{a:?}: {e}");
    }
    for (name, bytes) in before {
        assert_eq!(std::fs::read(d(&name)).unwrap(), bytes, "{name} unchanged");
    }
    assert!(!Path::new(&d("t.csv")).exists() && !Path::new(&d("same.csv")).exists(), "no output written");
}

#[test]
fn an_interrupted_run_leaves_no_temporary_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let out = dir.path().join("big.mcap");
        let child = Command::new(env!("CARGO_BIN_EXE_pendulum"))
            .args(["dataset", "generate", "--preset", "clean", "--frames", "20000", "-o", out.to_str().unwrap()])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // until the temporary shows up
        for _ in 0..100 {
            if entries(dir.path()).iter().any(|n| n.starts_with(".pendulum-")) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        assert!(entries(dir.path()).iter().any(|n| n.starts_with(".pendulum-")), "the run had started");
        unsafe { libc::kill(child.id() as i32, signal) };
        let o = child.wait_with_output().unwrap();
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("interrupted"), "{err}");
        assert!(entries(dir.path()).is_empty(), "signal {signal}: left {:?}", entries(dir.path()));
    }
}

#[test]
fn tracker_flags_out_of_range_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    ok(&["dataset", "generate", "--preset", "clean", "--frames", "3", "-o", &d("ds.mcap")]);
    for (flag, value) in [("--decimate", "1000"), ("--decimate", "inf"), ("--decimate", "nan"), ("--sigma", "nan"), ("--q-theta", "nan"), ("--q-theta", "-1"), ("--exposure-ms", "nan"), ("--threads", "0")] {
        let e = fails(&["track", &d("ds.mcap"), "--csv", &d("t.csv"), flag, value]);
        assert!(e.contains(flag), "{flag} {value}: {e}");
        let e = fails(&["eval", &d("ds.mcap"), flag, value]);
        assert!(e.contains(flag) || flag == "--exposure-ms", "eval {flag} {value}: {e}");
    }
    assert!(!Path::new(&d("t.csv")).exists());
}

#[test]
fn nonsense_rigs_and_truncated_videos_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    ok(&["dataset", "generate", "--preset", "clean", "--frames", "30", "-o", &d("ds.mcap")]);
    ok(&["dataset", "export", &d("ds.mcap"), "--video", &d("v/clean.mkv")]);
    let rig = std::fs::read_to_string(d("v/rig.toml")).unwrap();
    let v: toml::Value = toml::from_str(&rig).unwrap();
    let s0 = v["tags"][0]["s"].as_float().unwrap();
    let id0 = v["tags"][0]["id"].as_integer().unwrap();
    // one bad value at a time, each named in the one-line error
    let bad: Vec<(String, &str)> = vec![
        (rig.replacen(&format!("s = {s0}"), "s = nan", 1), "finite"),
        (rig.replacen(&format!("id = {id0}"), "id = 9999", 1), "outside tag36h11"),
        (rig.replacen("length = ", "length = inf #", 1), "finite"),
    ];
    for (k, (text, want)) in bad.iter().enumerate() {
        assert_ne!(text, &rig, "case {k} changed the rig");
        let path = d(&format!("bad{k}.toml"));
        std::fs::write(&path, text).unwrap();
        let e = fails(&["track", &d("v/clean.mkv"), "--rig", &path, "--csv", &d("t.csv")]);
        assert!(e.contains(want), "case {k}: {e}");
    }
    // a video cut short: every frame it still holds, and a warning that counts the rest
    let bytes = std::fs::read(d("v/clean.mkv")).unwrap();
    std::fs::write(d("cut.mkv"), &bytes[..bytes.len() / 2]).unwrap();
    let out = pendulum(&["track", &d("cut.mkv"), "--rig", &d("v/rig.toml"), "--csv", &d("t.csv")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("of the 30 frames its container announces") && err.contains("truncated"), "{err}");
    assert_eq!(err.matches("truncated").count(), 1, "said once: {err}");
}
