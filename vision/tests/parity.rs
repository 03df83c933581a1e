//! Parity of the two detector backends on rendered frames.
//!
//! Reference: the AprilTag C library (our default, ~0.05 px corner error on
//! these frames). OpenCV 4.6's aruco module with DICT_APRILTAG_36h11 and
//! CORNER_REFINE_APRILTAG must find the same tags with the same corner
//! order (after our 180° remap), with no systematic offset (the half-pixel
//! convention is corrected on both), and with a scatter that matches what
//! we measured: aruco's corners are noisier, 0.56 px RMS and 1.65 px worst
//! against AprilTag's on these frames.
//! - MEAN_TOLERANCE_PX 0.25: a convention slip would show as 0.5 px.
//! - RMS_TOLERANCE_PX 0.8 and MAX_TOLERANCE_PX 2.5: the measured scatter
//!   with margin; a wrong corner order would be tens of pixels.
use opencv::prelude::*;
use pendulum_datasets::dataset::render_frame;
use pendulum_datasets::presets::Preset;
use pendulum_datasets::render::Renderer;
use pendulum_datasets::rng::Rng;
use pendulum_vision::detect::{Backend, Detector, DetectorConfig};

const MEAN_TOLERANCE_PX: f64 = 0.25;
const RMS_TOLERANCE_PX: f64 = 0.8;
const MAX_TOLERANCE_PX: f64 = 2.5;

#[test]
fn aruco_matches_apriltag_on_rendered_frames() {
    let preset = Preset::by_name("clean").unwrap();
    let traj = preset.motion.trajectory(5, 2.0).unwrap();
    let r = Renderer::new(&preset.rig, preset.render.clone()).unwrap();
    let mut rng = Rng::new(5, 1);
    let mut april = Detector::new(DetectorConfig::default()).unwrap();
    let mut aruco = Detector::new(DetectorConfig { backend: Backend::Aruco, ..DetectorConfig::default() }).unwrap();
    let mut worst = 0.0f64;
    let mut compared = 0;
    let (mut sx, mut sy, mut s2) = (0.0, 0.0, 0.0);
    for k in (0..60).step_by(6) {
        let (px, _) = render_frame(&r, &preset, traj.as_ref(), k, &mut rng);
        let m = opencv::core::Mat::from_slice(&px).unwrap().reshape(1, 480).unwrap().try_clone().unwrap();
        let a = april.detect(&m, None).unwrap();
        let b = aruco.detect(&m, None).unwrap();
        let mut ids_a: Vec<u32> = a.iter().map(|d| d.id).collect();
        let mut ids_b: Vec<u32> = b.iter().map(|d| d.id).collect();
        ids_a.sort();
        ids_b.sort();
        assert_eq!(ids_a, ids_b, "frame {k}: same tags");
        for da in &a {
            let db = b.iter().find(|d| d.id == da.id).unwrap();
            for (p, q) in da.corners_px.iter().zip(&db.corners_px) {
                worst = worst.max((p - q).norm());
                sx += q.x - p.x;
                sy += q.y - p.y;
                s2 += (p - q).norm_squared();
                compared += 1;
            }
        }
    }
    assert!(compared >= 60, "{compared} corners compared");
    let n = compared as f64;
    let (mx, my, rms) = (sx / n, sy / n, (s2 / n).sqrt());
    assert!(mx.abs() < MEAN_TOLERANCE_PX && my.abs() < MEAN_TOLERANCE_PX, "systematic offset ({mx:.3}, {my:.3}) px");
    assert!(rms < RMS_TOLERANCE_PX, "RMS corner gap {rms:.3} px");
    assert!(worst < MAX_TOLERANCE_PX, "worst corner gap {worst:.3} px");
}
