//! The crates' layers: each workspace crate depends only on crates below
//! it, read from `cargo metadata`. Dev-dependencies are left out: a test
//! may render frames with the crate above it.
//!
//! | layer | crates |
//! |---|---|
//! | 0 | `pendulum-outputs`, `pendulum-control`, `pendulum-vision` |
//! | 1 | `pendulum-calib`, `pendulum-recordings` |
//! | 2 | `pendulum-datasets` |
//! | 3 | `pendulum-sim` |
//! | 4 | `pendulum` (the binary) |

use std::collections::BTreeMap;
use std::process::Command;

const LAYERS: [(&str, u32); 8] = [
    ("pendulum-outputs", 0),
    ("pendulum-control", 0),
    ("pendulum-vision", 0),
    ("pendulum-calib", 1),
    ("pendulum-recordings", 1),
    ("pendulum-datasets", 2),
    ("pendulum-sim", 3),
    ("pendulum", 4),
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
