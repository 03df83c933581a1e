//! `pendulum rig print` end to end: the PDF rendered back by poppler's
//! `pdftoppm` (Debian's poppler-utils) at 300 dpi, the tags found by our
//! detector at their stated size, the board by OpenCV at its square size,
//! its black corner square where `calibrate rig` looks for it.
mod common;
use common::*;
use opencv::prelude::*;
use std::path::Path;

const DPI: f64 = 300.0;

/// Renders each page of `pdf` to a grey PNG; their paths, in page order.
fn render(pdf: &Path) -> Vec<std::path::PathBuf> {
    let prefix = pdf.with_extension("");
    let out = std::process::Command::new("pdftoppm")
        .args(["-r", &DPI.to_string(), "-gray", "-png", pdf.to_str().unwrap(), prefix.to_str().unwrap()])
        .output()
        .expect("`pdftoppm` is missing: `make test` installs Debian's poppler-utils");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let dir = pdf.parent().unwrap();
    let stem = prefix.file_name().unwrap().to_str().unwrap().to_string();
    let mut pages: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "png") && p.file_name().unwrap().to_str().unwrap().starts_with(&format!("{stem}-"))).collect();
    pages.sort();
    pages
}

fn grey(path: &Path) -> opencv::core::Mat {
    let m = opencv::imgcodecs::imread(path.to_str().unwrap(), opencv::imgcodecs::IMREAD_GRAYSCALE).unwrap();
    assert!(!m.empty(), "{}", path.display());
    m
}

#[test]
fn printed_tags_and_board_come_back_at_their_stated_size() {
    let dir = tempfile::tempdir().unwrap();
    // a rig unlike the presets: three rod tags of two sizes, two cart tags
    let rig = dir.path().join("rig.toml");
    let mut r = pendulum_vision::rig::Rig::from_toml(pendulum_vision::rig::EXAMPLE_RIG, &rig).unwrap();
    r.pendulum.rod_width = 0.045;
    r.tags = vec![
        pendulum_vision::rig::RodTag { id: 3, size: 0.036, s: 0.15 },
        pendulum_vision::rig::RodTag { id: 17, size: 0.03, s: 0.32 },
        pendulum_vision::rig::RodTag { id: 40, size: 0.036, s: 0.5 },
    ];
    r.cart_tags.truncate(1);
    r.cart_tags[0].id = 11;
    r.cart_tags[0].size = 0.05;
    let mut second = r.cart_tags[0].clone();
    second.id = 12;
    second.dx = 0.08;
    r.cart_tags.push(second);
    r.validate().unwrap();
    std::fs::write(&rig, r.to_toml()).unwrap();
    let pdf = dir.path().join("tags.pdf");
    let said = ok(&["rig", "print", rig.to_str().unwrap(), "-o", pdf.to_str().unwrap(), "--board", "chess:9x6:0.018"]);
    assert!(said.contains("3 rod tags, 2 cart tags") && said.contains("chess:9x6:0.018"), "{said}");
    let pages = render(&pdf);
    assert!(pages.len() >= 2, "{pages:?}");
    // every tag, on the tag pages, at its size within 0.5 %
    let want: std::collections::BTreeMap<u32, f64> = r.tags.iter().map(|t| (t.id, t.size)).chain(r.cart_tags.iter().map(|t| (t.id, t.size))).collect();
    let mut det = pendulum_vision::detect::Detector::new(pendulum_vision::detect::DetectorConfig::default()).unwrap();
    let mut found = std::collections::BTreeMap::new();
    for page in &pages[..pages.len() - 1] {
        for d in det.detect(&grey(page), None).unwrap() {
            let c = d.corners_px;
            let side_px = (0..4).map(|k| (c[k] - c[(k + 1) % 4]).norm()).sum::<f64>() / 4.0;
            found.insert(d.id, side_px / DPI * 0.0254);
            // upright: the detector's top edge (TL → TR) runs along the page's rows, top above bottom
            assert!(c[3].y < c[0].y && (c[2].y - c[3].y).abs() < 2.0, "tag {} is not upright: {c:?}", d.id);
        }
    }
    assert_eq!(found.keys().collect::<Vec<_>>(), want.keys().collect::<Vec<_>>(), "ids found {found:?}");
    for (id, size) in &want {
        let got = found[id];
        eprintln!("MEASURED: tag {id}: {:.3} mm printed for {:.3} mm ({:+.3} %)", got * 1e3, size * 1e3, 100.0 * (got / size - 1.0));
        assert!((got / size - 1.0).abs() < 0.005, "tag {id}: {:.3} mm printed, {:.3} mm stated", got * 1e3, size * 1e3);
    }
    // the board: OpenCV finds it, its squares 18 mm within 0.5 %, and its
    // black corner square marks the first corner at the top left
    let board = grey(pages.last().unwrap());
    let spec = pendulum_calib::camera::Board::parse("chess:9x6:0.018").unwrap();
    let corners = pendulum_calib::camera::detect(&board, &spec).unwrap().expect("the board is found").1;
    let ordered = pendulum_calib::extrinsics::marked_corner_first(&board, 9, 6, &corners).unwrap().expect("a 9x6 board is marked");
    let p = |k: usize| ordered.get(k).unwrap();
    let (first, last) = (p(0), p(53));
    assert!(first.x < last.x && first.y < last.y, "the first corner is the top left: {first:?} {last:?}");
    let pitch_px = ((p(8).x - p(0).x).powi(2) + (p(8).y - p(0).y).powi(2)).sqrt() as f64 / 8.0;
    let square = pitch_px / DPI * 0.0254;
    eprintln!("MEASURED: board squares {:.4} mm for 18 mm ({:+.3} %)", square * 1e3, 100.0 * (square / 0.018 - 1.0));
    assert!((square / 0.018 - 1.0).abs() < 0.005, "squares {:.3} mm", square * 1e3);
}

#[test]
fn rig_print_refuses_what_it_cannot_print() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig.toml");
    std::fs::write(&rig, pendulum_vision::rig::EXAMPLE_RIG).unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let e = fails(&["rig", "print", rig.to_str().unwrap(), "-o", &p("t.png")]);
    assert!(e.contains("-o") && e.contains(".pdf"), "{e}");
    let e = fails(&["rig", "print", rig.to_str().unwrap(), "-o", &p("t.pdf"), "--board", "chess:9x6:0.05"]);
    assert!(e.contains("500 x 350 mm") && e.contains("smaller squares"), "{e}");
    assert!(!Path::new(&p("t.pdf")).exists());
    let e = fails(&["rig", "print", rig.to_str().unwrap(), "-o", &p("t.pdf"), "--paper", "a3"]);
    assert!(e.contains("--paper"), "{e}");
    // the SVG: millimetres at true scale
    ok(&["rig", "print", rig.to_str().unwrap(), "-o", &p("t.svg")]);
    let svg = std::fs::read_to_string(p("t.svg")).unwrap();
    assert!(svg.starts_with("<?xml") && svg.contains("width=\"210mm\"") && svg.contains("viewBox=\"0 0 210 ") && svg.matches("<rect").count() > 20, "{}", &svg[..300]);
}

#[test]
fn rig_init_writes_the_rig_it_was_told_with_each_calibrated_key_marked() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let args = |out: &str, distance: &str| -> Vec<String> {
        ["rig", "init", "-o", out, "--rod-length", "0.6", "--rod-width", "0.05", "--tag", "0:0.04:0.2", "--tag", "1:0.04:0.45", "--cart-tag", "10:0.04:0.0:0.03:-0.06", "--camera-distance", distance].iter().map(|s| s.to_string()).collect()
    };
    let a = args(&p("rig.toml"), "1.6");
    let said = ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(said.contains("2 rod tags, 1 cart tag") && said.contains("rig print"), "{said}");
    let text = std::fs::read_to_string(p("rig.toml")).unwrap();
    // the measurements, as the hand-written fixture states the same rig
    let got = pendulum_vision::rig::Rig::load(Path::new(&p("rig.toml"))).unwrap();
    let fixture = pendulum_vision::rig::Rig::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig_hanging.toml"))).unwrap();
    assert_eq!((got.tags.clone(), got.cart_tags.clone(), got.pendulum.clone()), (fixture.tags.clone(), fixture.cart_tags.clone(), fixture.pendulum.clone()));
    assert_eq!((got.camera.fx, got.camera.tvec, got.camera.latency_ms), (457.0, [0.0, 0.0, 1.6], 0.0));
    // every key a calibration rewrites says which
    for (key, by) in [("fx = ", "calibrate camera"), ("rvec = ", "calibrate rig"), ("tvec = ", "calibrate pivot"), ("latency_ms = ", "calibrate latency"), ("dx = ", "calibrate pivot"), ("dz = ", "calibrate pivot")] {
        let line = text.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no {key}in {text}"));
        assert!(line.contains(by), "{line}");
    }
    // the simulated camera renders it, and live --check sees every tag
    let check = pendulum(&["live", "--camera", "sim", "--cart", "sim", "--rig", &p("rig.toml"), "--latency-ms", "40", "--check", "--duration", "2"]);
    let said = String::from_utf8_lossy(&check.stdout).to_string() + &String::from_utf8_lossy(&check.stderr);
    assert!(check.status.success() && said.contains("check passed"), "{said}");
    // too close: the hanging rod's far tag is out of view, and it says so
    let a = args(&p("close.toml"), "0.6");
    let out = pendulum(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success() && String::from_utf8_lossy(&out.stderr).contains("would not see rod tag 1"), "{}", String::from_utf8_lossy(&out.stderr));
    // what cannot be a rig is refused, and nothing written
    let e = fails(&["rig", "init", "-o", &p("bad.toml"), "--rod-length", "0.6", "--rod-width", "0.03", "--tag", "0:0.04:0.2", "--camera-distance", "1.6"]);
    assert!(e.contains("tag 0 lies off the rod"), "{e}");
    let e = fails(&["rig", "init", "-o", &p("bad.toml"), "--rod-length", "0.6", "--rod-width", "0.05", "--tag", "0:0.04", "--camera-distance", "1.6"]);
    assert!(e.contains("--tag takes ID:SIZE:S"), "{e}");
    let bad = p("bad.toml");
    for (flag, v) in [("--rod-length", "nan"), ("--rod-length", "-1"), ("--rod-width", "0")] {
        let mut a = vec!["rig", "init", "-o", bad.as_str(), "--rod-length", "0.6", "--rod-width", "0.05", "--tag", "0:0.04:0.2", "--camera-distance", "1.6"];
        let k = a.iter().position(|x| *x == flag).unwrap();
        a[k + 1] = v;
        let e = fails(&a);
        assert!(e.contains(&format!("{flag} must be a length in m")), "{flag} {v}: {e}");
    }
    assert!(!Path::new(&p("bad.toml")).exists());
}
