//! End-to-end: every JSON message of every verb's recording matches its
//! channel's own JSON schema (interfaces.md §5), as an independent
//! validator reads it: the `jsonschema` package from PyPI (JSON Schema
//! 2020-12, in the environment `make pyenv` builds under target/pyenv),
//! through tests/scripts/validate_schemas.py. The schemas are derived
//! from the message types (schemars); this checks that what the verbs
//! write is what those schemas say, and that a schema names every field.
mod common;
use common::*;
use std::path::Path;

#[test]
fn every_verb_s_recording_matches_its_schemas() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    // a simulated run with a push, the encoder slipping (faults), the
    // camera's frames; a live run through the NXT driver over Bluetooth
    // (battery, encoder, the stop); a dataset and a track of it
    ok(&["sim", "--sensor", "vision", "--duration", "3", "--disturbance", "impulse:0.3@1", "--encoder-slip", "1:2:0.5", "--mcap", &d("sim.mcap")]);
    ok(&["sim", "--sensor", "angle-sensor", "--duration", "1", "--mcap", &d("angle.mcap")]);
    ok(&["live", "--camera", "sim", "--cart", "nxt:sim?link=bluetooth&battery=7.8", "--duration", "2", "--mcap", &d("live.mcap")]);
    ok(&["dataset", "generate", "--preset", "occlusion", "--frames", "20", "-o", &d("ds.mcap")]);
    ok(&["track", &d("ds.mcap"), "--csv", &d("t.csv"), "--mcap", &d("track.mcap")]);
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/pyenv/bin/python");
    assert!(python.exists(), "{} is missing: run `make pyenv`, which installs the jsonschema validator this test uses", python.display());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/validate_schemas.py");
    let files: Vec<String> = ["sim", "angle", "live", "ds", "track"].iter().map(|n| d(&format!("{n}.mcap"))).collect();
    let out = std::process::Command::new(&python).arg(&script).args(&files).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    // every file was read, and the topics that matter were in them
    assert_eq!(text.lines().count(), files.len(), "{text}");
    for topic in ["/pendulum/fault", "/pendulum/innovation", "/cart/battery", "/cart/encoder", "/pendulum/angle_sensor", "/pendulum/state", "/cart/command", "/pendulum/truth", "/pendulum/estimate"] {
        assert!(text.contains(&format!("{topic} ")), "{topic} never validated: {text}");
    }
}
