//! The crates' layers: each workspace crate depends only on crates below
//! it, read from `cargo metadata`. Dev-dependencies are left out: a test
//! may render frames with the crate above it. And no report is built by
//! hand with `serde_json::json!` outside tests: every report is a typed
//! struct (`src/report.rs`). And no file in `src/cmd/` is over 150 lines.
//!
//! | layer | crates |
//! |---|---|
//! | 0 | `pendulum-limits`, `pendulum-outputs` |
//! | 1 | `pendulum-control`, `pendulum-vision` |
//! | 2 | `pendulum-calib`, `pendulum-recordings` |
//! | 3 | `pendulum-datasets` |
//! | 4 | `pendulum-sim` |
//! | 5 | `pendulum` (the binary) |

use std::collections::BTreeMap;
use std::process::Command;

const LAYERS: [(&str, u32); 9] = [
    ("pendulum-limits", 0),
    ("pendulum-outputs", 0),
    ("pendulum-control", 1),
    ("pendulum-vision", 1),
    ("pendulum-calib", 2),
    ("pendulum-recordings", 2),
    ("pendulum-datasets", 3),
    ("pendulum-sim", 4),
    ("pendulum", 5),
];

/// (crate, its workspace dependencies that are not dev-dependencies).
fn workspace_dependencies() -> Vec<(String, Vec<String>)> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline", "--manifest-path"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"))
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let packages = meta["packages"].as_array().expect("packages");
    let names: Vec<&str> = packages.iter().filter_map(|p| p["name"].as_str()).collect();
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .expect("dependencies")
                .iter()
                .filter(|d| d["kind"].as_str() != Some("dev"))
                .filter_map(|d| d["name"].as_str())
                .filter(|d| names.contains(d))
                .map(str::to_string)
                .collect();
            (p["name"].as_str().expect("name").to_string(), deps)
        })
        .collect()
}

#[test]
fn every_crate_depends_only_on_crates_below_it() {
    let layer: BTreeMap<&str, u32> = LAYERS.into_iter().collect();
    let crates = workspace_dependencies();
    assert_eq!(crates.len(), LAYERS.len(), "a workspace crate without a layer here, or a layer without its crate: {crates:?}");
    let mut wrong = Vec::new();
    for (name, deps) in &crates {
        let own = *layer.get(name.as_str()).unwrap_or_else(|| panic!("{name} has no layer in tests/layers.rs"));
        for d in deps {
            let theirs = layer[d.as_str()];
            if theirs >= own {
                wrong.push(format!("{name} (layer {own}) depends on {d} (layer {theirs})"));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("; "));
    // the check sees real edges: the binary sits on every other crate
    let (_, bin) = crates.iter().find(|(n, _)| n == "pendulum").expect("the binary's package");
    assert_eq!(bin.len(), LAYERS.len() - 1, "{bin:?}");
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.expect("a folder entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn no_json_macro_outside_tests() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["src", "limits/src", "outputs/src", "control/src", "vision/src", "calib/src", "recordings/src", "datasets/src", "sim/src"] {
        rust_files(&root.join(dir), &mut files);
    }
    assert!(files.len() > 50, "{} source files: the walk missed the tree", files.len());
    let mut found = Vec::new();
    for f in &files {
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.ends_with("tests.rs") {
            continue;
        }
        let text = std::fs::read_to_string(f).expect("a source file");
        // a file's unit tests come last, after its `#[cfg(test)]`
        let code = text.split("#[cfg(test)]").next().unwrap_or("");
        for (i, line) in code.lines().enumerate() {
            if line.contains(concat!("json", "!(")) || line.contains(concat!("json", "!{")) || line.contains(concat!("json", "![")) {
                found.push(format!("{}:{}", f.strip_prefix(root).unwrap_or(f).display(), i + 1));
            }
        }
    }
    assert!(found.is_empty(), "reports built with json! instead of a typed struct: {}", found.join(", "));
}


/// The verbs are thin drivers over the crates: no file in `src/cmd/` is
/// longer than 150 lines (issue #23's goal), its unit tests included.
#[test]
fn every_verb_file_is_at_most_150_lines() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src/cmd"), &mut files);
    assert!(files.len() > 20, "{} verb files: the walk missed the tree", files.len());
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let n = std::fs::read_to_string(f).expect("a source file").lines().count();
            (n > 150).then(|| format!("{} ({n} lines)", f.strip_prefix(root).unwrap_or(f).display()))
        })
        .collect();
    assert!(long.is_empty(), "verb files over 150 lines: {}", long.join(", "));
}
