//! `docs/guide.md` as a newcomer runs it: every `sh` block, in order, in one
//! empty folder, with `pendulum` on the PATH. Each block must succeed (or
//! fail, when its expected output shows an `error:` line), and print every
//! line of the `text` block that follows it, numbers aside.

use std::path::Path;
use std::process::Command;

/// A command block and the output shown after it.
struct Step {
    script: String,
    expected: Vec<String>,
}

fn steps(guide: &str) -> Vec<Step> {
    let mut out: Vec<Step> = Vec::new();
    let mut lines = guide.lines();
    while let Some(line) = lines.next() {
        let kind = match line.trim_end() {
            "```sh" => "sh",
            "```text" => "text",
            _ => continue,
        };
        let body: Vec<String> = lines.by_ref().take_while(|l| l.trim_end() != "```").map(str::to_string).collect();
        match kind {
            "sh" => out.push(Step { script: body.join("\n"), expected: Vec::new() }),
            // a text block after a command is its output; others are drawings
            _ => {
                if let Some(last) = out.last_mut().filter(|s| s.expected.is_empty()) {
                    last.expected = body.into_iter().filter(|l| !l.trim().is_empty()).collect();
                }
            }
        }
    }
    out
}

/// Numbers become `#` and runs of blanks one space: a run's figures differ.
fn normalise(s: &str) -> String {
    let mut out = String::new();
    let mut chars = s.chars().peekable();
    let mut blank = false;
    while let Some(c) = chars.next() {
        let signed = (c == '+' || c == '-') && chars.peek().is_some_and(|d| d.is_ascii_digit());
        if c.is_ascii_digit() || signed {
            while chars.peek().is_some_and(|d| d.is_ascii_digit() || *d == '.') {
                chars.next();
            }
            out.push('#');
            blank = false;
        } else if c.is_whitespace() {
            if !blank {
                out.push(' ');
            }
            blank = true;
        } else {
            out.push(c);
            blank = false;
        }
    }
    out
}

#[test]
fn normalising_hides_numbers_only() {
    assert_eq!(normalise("θ +2.85°  x -0.000 m, 61 fps"), "θ #° x # m, # fps");
    assert_eq!(normalise("tags 0,1,10 missing none"), "tags #,#,# missing none");
    assert_ne!(normalise("check passed"), normalise("check failed"));
}

#[test]
fn the_guide_runs_as_written_from_an_empty_folder_to_a_balance() {
    let guide = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/guide.md")).unwrap();
    let steps = steps(&guide);
    assert!(steps.len() >= 7, "{} command blocks found in docs/guide.md", steps.len());
    assert!(steps.iter().any(|s| s.script.contains("--check") && s.expected.iter().any(|l| l.starts_with("check passed"))), "the walk ends with a check that passes");
    let dir = tempfile::tempdir().unwrap();
    let bin = Path::new(env!("CARGO_BIN_EXE_pendulum")).parent().unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    for (k, step) in steps.iter().enumerate() {
        let out = Command::new("bash").arg("-c").arg(format!("set -e\nexec 2>&1\n{}", step.script)).current_dir(dir.path()).env("PATH", &path).output().unwrap();
        let printed = String::from_utf8_lossy(&out.stdout).to_string();
        let should_fail = step.expected.iter().any(|l| l.starts_with("error:"));
        assert_eq!(out.status.success(), !should_fail, "block {k} ({}) {}:\n{printed}", step.script.lines().next().unwrap_or(""), if should_fail { "should fail" } else { "failed" });
        let got: Vec<String> = printed.lines().map(normalise).collect();
        for want in &step.expected {
            let w = normalise(want);
            assert!(got.iter().any(|g| g.contains(w.trim())), "block {k} ({}): no line like\n  {want}\nin its output:\n{printed}", step.script.lines().next().unwrap_or(""));
        }
    }
    // the rig it ends with holds every calibration
    let rig: toml::Table = toml::from_str(&std::fs::read_to_string(dir.path().join("rig-plant.toml")).unwrap()).unwrap();
    assert!(rig["camera"]["latency_ms"].as_float().unwrap() > 50.0, "{rig:?}");
    assert!(rig.contains_key("plant") && rig.contains_key("gains"), "{rig:?}");
}
