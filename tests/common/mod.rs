//! Helpers shared by the end-to-end tests: run the real binary.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// Runs `pendulum ARGS…` and returns its output.
pub fn pendulum(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pendulum")).args(args).output().expect("spawn pendulum")
}

/// Runs and asserts success, returning stdout.
pub fn ok(args: &[&str]) -> String {
    let out = pendulum(args);
    assert!(out.status.success(), "pendulum {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Runs and asserts a clean failure: non-zero exit, one line on stderr, no panic.
/// Returns that line.
pub fn fails(args: &[&str]) -> String {
    let out = pendulum(args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "pendulum {args:?} should fail");
    assert!(!err.contains("panicked"), "pendulum {args:?} panicked: {err}");
    assert_eq!(out.status.code().map(|c| c >= 1 && c < 100), Some(true), "exit code {:?}", out.status);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line of error, got: {err}");
    lines[0].to_string()
}

/// Names of the entries of a folder (to check no partial file was left).
pub fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
    v.sort();
    v
}

/// Reads every message of an MCAP file: (topic, schema name, schema encoding, message encoding, log_time, data).
pub fn mcap_messages(path: &Path) -> Vec<(String, String, String, String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().expect("every channel has a schema");
            (m.channel.topic.clone(), schema.name.clone(), schema.encoding.clone(), m.channel.message_encoding.clone(), m.log_time, m.data.to_vec())
        })
        .collect()
}

/// Checks each `/cart/command` of a recording whose cart `motors` NXT
/// motors drive from a `volts` battery: a command the drive cannot deliver
/// at its hold velocity records, as `delivered`, what full power gives
/// there (what the loop's observer was told); no other records one. Returns
/// how many were beyond the drive.
pub fn commands_beyond_the_drive(mcap: &Path, volts: f64, motors: f64) -> usize {
    let most = |volts: f64, v: f64| motors * 0.317 * (volts - 0.468 * v / 0.028) / (6.69 * 0.028);
    let mut beyond = 0;
    for (.., data) in mcap_messages(mcap).iter().filter(|m| m.0 == "/cart/command") {
        let c: serde_json::Value = serde_json::from_slice(data).unwrap();
        if !c["stop"].is_null() {
            continue;
        }
        let force = c["force"].as_f64().unwrap();
        // no velocity before the first estimate, and no force
        let Some(v) = c["hold_velocity"].as_f64() else {
            assert!(force == 0.0 && c["delivered"].is_null(), "{c}");
            continue;
        };
        let (lo, hi) = (most(-volts, v), most(volts, v));
        match c["delivered"].as_f64() {
            Some(d) => {
                beyond += 1;
                let want = if force > hi { hi } else { lo };
                assert!(!(lo..=hi).contains(&force) && (d - want).abs() < 0.01, "{c}: {d} N delivered, full power's {want} N");
            }
            None => assert!((lo - 1e-6..=hi + 1e-6).contains(&force), "{c}: beyond the drive's [{lo}, {hi}] N, and no delivered force"),
        }
    }
    beyond
}
