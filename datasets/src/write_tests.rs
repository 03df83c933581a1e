//! Dataset tests: detection on every preset, determinism, MCAP round trip.

use std::collections::HashMap;

use apriltag::{DetectorBuilder, Family, Image};
use opencv::prelude::*;

use pendulum_recordings::dataset::DatasetReader;
use pendulum_recordings::messages::{JsonMessage, Truth, IMAGE_TOPIC};

use crate::presets::{Preset, PRESETS};
use crate::write::generate;

/// The AprilTag library reports corners +0.5 px off OpenCV's pixel-centre
/// convention (measured on these clean frames: +0.499, +0.503 px mean over
/// 192 corners); subtract before comparing.
const APRILTAG_PIXEL_OFFSET: f64 = 0.5;

fn detect(mat: &opencv::core::Mat) -> Vec<(usize, [[f64; 2]; 4])> {
    let (w, h) = (mat.cols() as usize, mat.rows() as usize);
    let mut img = Image::zeros_with_alignment(w, h, 96).unwrap();
    let stride = img.stride();
    let src = mat.data_bytes().unwrap();
    let dst = img.as_slice_mut();
    for r in 0..h {
        dst[r * stride..r * stride + w].copy_from_slice(&src[r * w..(r + 1) * w]);
    }
    let mut det = DetectorBuilder::new().add_family_bits(Family::tag_36h11(), 1).build().unwrap();
    det.set_decimation(1.0);
    det.set_refine_edges(true);
    det.detect(&img).iter().map(|d| (d.id(), d.corners())).collect()
}

#[test]
fn every_preset_renders_detectable_tags() {
    let dir = tempfile::tempdir().unwrap();
    for name in PRESETS {
        let preset = Preset::by_name(name).unwrap();
        let path = dir.path().join(format!("{name}.mcap"));
        let frames = 24;
        let s = generate(&preset, 7, frames, &path, &mut |_| {}).unwrap();
        assert_eq!(s.frames, frames);
        let mut reader = DatasetReader::open(&path).unwrap();
        assert_eq!(reader.rig, preset.rig);
        let (mut visible, mut found, mut corner_err, mut max_err) = (0, 0, Vec::new(), 0.0f64);
        let cam = reader.rig.camera_model();
        while let Some(f) = reader.next_frame() {
            let f = f.unwrap();
            let truth = f.truth.expect("every frame has truth");
            let dets = detect(&f.image);
            if !truth.visible {
                continue;
            }
            visible += 1;
            let by_id: HashMap<usize, [[f64; 2]; 4]> = dets.into_iter().collect();
            let tags = reader.rig.tags.clone();
            if tags.iter().all(|t| by_id.contains_key(&(t.id as usize))) {
                found += 1;
            }
            if name == "clean" {
                for t in &tags {
                    let Some(c) = by_id.get(&(t.id as usize)) else { continue };
                    let world = reader.rig.rod_tag_corners(t, truth.state.theta_rad, truth.state.x_m);
                    for (p, w) in c.iter().zip(&world) {
                        let q = cam.project(w).unwrap();
                        let e = ((p[0] - APRILTAG_PIXEL_OFFSET - q.x).powi(2) + (p[1] - APRILTAG_PIXEL_OFFSET - q.y).powi(2)).sqrt();
                        corner_err.push(e);
                        max_err = max_err.max(e);
                    }
                }
            }
        }
        assert!(visible > 0, "{name}: some frames are visible");
        // measured: every rod tag is found in every visible frame of every
        // preset at seed 7 (the AprilTag library, decimate 1), but `fast`:
        // near its peak speed (565°/s, blur of ~10 px) the whole-frame
        // detector loses a tag in 11 of 24 frames (the tracker's crops find
        // them all: `eval` reports its detection rate)
        if name == "fast" {
            assert!(2 * found >= visible, "{name}: all rod tags found in {found} of {visible} visible frames");
        } else {
            assert_eq!(found, visible, "{name}: all rod tags found in {found} of {visible} visible frames");
        }
        if name == "clean" {
            assert!(max_err <= 0.3, "clean corner error max {max_err:.3} px");
        }
    }
}

#[test]
fn occlusion_preset_marks_hidden_frames() {
    let dir = tempfile::tempdir().unwrap();
    let preset = Preset::by_name("occlusion").unwrap();
    let path = dir.path().join("o.mcap");
    let s = generate(&preset, 3, 180, &path, &mut |_| {}).unwrap();
    assert!(s.visible_frames < s.frames && s.visible_frames > 0, "{s:?}");
    // frames marked hidden really hide a tag from the detector in most cases
    let mut reader = DatasetReader::open(&path).unwrap();
    let mut hidden_and_all_found = 0;
    let mut hidden = 0;
    while let Some(f) = reader.next_frame() {
        let f = f.unwrap();
        if !f.truth.unwrap().visible {
            hidden += 1;
            let ids: Vec<usize> = detect(&f.image).iter().map(|d| d.0).collect();
            if ids.contains(&0) && ids.contains(&1) {
                hidden_and_all_found += 1;
            }
        }
    }
    // a tag only partly covered can still decode; most hidden frames must not
    assert!(hidden_and_all_found * 2 < hidden, "{hidden_and_all_found} of {hidden}");
}

#[test]
fn same_seed_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let preset = Preset::by_name("stress").unwrap();
    let (a, b, c) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"), dir.path().join("c.mcap"));
    generate(&preset, 11, 6, &a, &mut |_| {}).unwrap();
    generate(&preset, 11, 6, &b, &mut |_| {}).unwrap();
    generate(&preset, 12, 6, &c, &mut |_| {}).unwrap();
    let (ba, bb, bc) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap(), std::fs::read(c).unwrap());
    assert_eq!(ba, bb);
    assert_ne!(ba, bc);
}

#[test]
fn mcap_round_trip_through_the_mcap_crate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.mcap");
    let preset = Preset::by_name("clean").unwrap();
    generate(&preset, 1, 10, &path, &mut |_| {}).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut topics: HashMap<String, (String, String, usize)> = HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let s = m.channel.schema.as_ref().unwrap();
        let e = topics.entry(m.channel.topic.clone()).or_insert((s.name.clone(), s.encoding.clone(), 0));
        e.2 += 1;
    }
    assert_eq!(topics[IMAGE_TOPIC], ("foxglove.RawImage".into(), "protobuf".into(), 10));
    assert_eq!(topics[Truth::TOPIC.topic].0, "pendulum.Truth");
    assert_eq!(topics[Truth::TOPIC.topic].2, 10);
    assert_eq!(topics["/pendulum/angle_sensor"].1, "jsonschema");
    assert!(topics["/pendulum/gyro"].2 > topics["/pendulum/angle_sensor"].2, "the gyro runs faster");
    assert!(topics.contains_key("/cart/encoder"));
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let att: Vec<_> = summary.attachment_indexes.iter().map(|a| a.name.clone()).collect();
    assert_eq!(att, vec!["rig.toml".to_string()]);
}

#[test]
fn unknown_preset_is_an_error() {
    let e = Preset::by_name("sunny").unwrap_err().to_string();
    assert!(e.contains("sunny") && e.contains("clean"), "{e}");
}

/// A truth message that is not JSON: one error naming the file, the topic
/// and the message's log time, with serde_json's reason kept as its source.
#[test]
fn a_corrupt_truth_message_names_the_file_and_topic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let preset = Preset::by_name("clean").unwrap();
    let mut rec = pendulum_recordings::recorder::Recorder::create(&path).unwrap();
    rec.attach(pendulum_recordings::dataset::RIG_ATTACHMENT, "application/toml", preset.rig.to_toml().as_bytes()).unwrap();
    rec.write_foxglove(IMAGE_TOPIC, 5_000_000, &pendulum_recordings::image_msg::mono8_message(5_000_000, vec![0; 64 * 48], 64, 48)).unwrap();
    rec.add_json_topic(&Truth::TOPIC).unwrap();
    rec.write_bytes(Truth::TOPIC.topic, 5_000_000, b"\x00garbage").unwrap();
    rec.finish().unwrap();
    let mut reader = DatasetReader::open(&path).unwrap();
    let e = reader.next_frame().unwrap().err().expect("the corrupt truth is an error");
    assert_eq!(e.to_string(), format!("{}: a /pendulum/truth message at 5000000 ns is not a valid pendulum.Truth", path.display()));
    let source = std::error::Error::source(&e).expect("serde_json's error is the source");
    assert!(source.is::<serde_json::Error>(), "{source:?}");
}
