//! End-to-end: progress bars with their true total on a terminal, and
//! nothing when stderr is not one. The terminal is a real pseudo-terminal.
mod common;
use common::*;
use std::io::Read;
use std::process::{Command, Stdio};

/// Runs `pendulum ARGS…` with stderr on a 160-column pseudo-terminal and
/// returns everything the program drew there.
fn on_a_terminal(args: &[&str]) -> String {
    let pendulum_sim::pty::Pty { mut master, slave, .. } = pendulum_sim::pty::open(Some((40, 160))).expect("openpty");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(args).stdout(Stdio::null()).stderr(Stdio::from(slave)).spawn().expect("spawn pendulum");
    // read until the last slave descriptor closes (EIO on Linux)
    let reader = std::thread::spawn(move || {
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = master.read(&mut buf) {
            if n == 0 {
                break;
            }
            out.extend_from_slice(&buf[..n]);
        }
        String::from_utf8_lossy(&out).to_string()
    });
    child.wait().expect("wait");
    reader.join().unwrap()
}

#[test]
fn long_commands_show_their_true_total_on_a_terminal_only() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let frames = 30;
    let n = frames.to_string();
    let drawn = on_a_terminal(&["dataset", "generate", "--preset", "clean", "--seed", "1", "--frames", &n, "-o", &p("ds.mcap")]);
    let total = format!("/{frames} [");
    assert!(drawn.contains("rendering") && drawn.contains(&total), "{drawn:?}");
    let cases: Vec<(&str, Vec<String>)> = vec![
        ("exporting", vec!["dataset".into(), "export".into(), p("ds.mcap"), "--video".into(), p("v/v.mkv")]),
        ("exporting", vec!["dataset".into(), "export".into(), p("ds.mcap"), "--video".into(), p("seq/frames/%05d.png")]),
        ("tracking", vec!["track".into(), p("ds.mcap"), "--csv".into(), p("t.csv")]),
        ("tracking", vec!["track".into(), p("seq/frames/%05d.png"), "--rig".into(), p("seq/rig.toml"), "--csv".into(), p("t.csv")]),
        ("tracking", vec!["track".into(), p("v/v.mkv"), "--rig".into(), p("v/rig.toml"), "--csv".into(), p("t.csv")]),
        ("eval ds.mcap", vec!["eval".into(), p("ds.mcap")]),
        ("reading the video", vec!["calibrate".into(), "camera".into(), p("v/v.mkv"), "--board".into(), "chess:9x6:0.03".into(), "-o".into(), p("c.yaml")]),
        ("finding the rod tags", vec!["calibrate".into(), "pivot".into(), p("ds.mcap"), "--rig".into(), p("v/rig.toml"), "-o".into(), p("r.toml")]),
    ];
    for (what, args) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let drawn = on_a_terminal(&args);
        assert!(drawn.contains(what) && drawn.contains(&total), "{args:?}: {drawn:?}");
        assert!(!drawn.contains("/0 ["), "{args:?}: a bar without its total: {drawn:?}");
        // the same command with stderr in a pipe: no bar
        let out = pendulum(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains(what) && !err.contains(&total), "{args:?}: a bar off the terminal: {err:?}");
    }
}
