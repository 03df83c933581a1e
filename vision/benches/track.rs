//! Frame-to-estimate time on rendered 640×480 `clean` frames, one core:
//! ROI tracking against full-frame AprilTag (decimate 1 and 2) and OpenCV
//! aruco, in the same run. Decoding is not included (frames are in memory).
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use opencv::core::Mat;
use opencv::prelude::*;
use pendulum_datasets::dataset::render_frame;
use pendulum_datasets::presets::Preset;
use pendulum_datasets::render::Renderer;
use pendulum_datasets::rng::Rng;
use pendulum_vision::detect::{Backend, Detector, DetectorConfig};
use pendulum_vision::fit::{fit, FitConfig};
use pendulum_vision::source::Frame;
use pendulum_vision::tracker::{Tracker, TrackerConfig};

fn frames(n: usize) -> (Preset, Vec<Frame>) {
    let preset = Preset::by_name("clean").unwrap();
    let traj = preset.motion.trajectory(1, n as f64 / preset.fps + 1.0).unwrap();
    let r = Renderer::new(&preset.rig, preset.render.clone()).unwrap();
    let mut rng = Rng::new(1, 1);
    let frames = (0..n)
        .map(|k| {
            let (px, truth) = render_frame(&r, &preset, traj.as_ref(), k, &mut rng);
            let m = Mat::from_slice(&px).unwrap().reshape(1, 480).unwrap().try_clone().unwrap();
            Frame { index: k, t_s: truth.t_s, gray: m }
        })
        .collect();
    (preset, frames)
}

fn bench(c: &mut Criterion) {
    let (preset, frames) = frames(120);
    let mut g = c.benchmark_group("track_640x480");
    // steady state: each sample tracks frames 1..N with a tracker that
    // already locked on frame 0 (outside the timing); per-frame time is the
    // sample time over N − 1 (criterion's throughput line)
    g.throughput(criterion::Throughput::Elements(frames.len() as u64 - 1));
    // causal (what live mode runs), then with the 30-frame smoother that
    // recorded input gets (its window re-filtered on every frame), then
    // causal with the detector's crops on every frame (no edge tracking)
    let smoothed = TrackerConfig::default().smoother_lag;
    for (name, lag, edges) in [("roi_tracking_frame_to_estimate", 0, true), ("roi_tracking_smoothed", smoothed, true), ("roi_tracking_detector_every_frame", 0, false)] {
        let edge_tracking = if edges { TrackerConfig::default().edge_tracking } else { None };
        g.bench_function(name, |b| {
            b.iter_batched(
                || {
                    let mut t = Tracker::new(&preset.rig, TrackerConfig { smoother_lag: lag, edge_tracking: edge_tracking.clone(), ..TrackerConfig::default() }).unwrap();
                    t.process(&frames[0]).unwrap();
                    t
                },
                |mut t| {
                    for f in &frames[1..] {
                        black_box(t.process(f).unwrap());
                    }
                    t
                },
                criterion::BatchSize::LargeInput,
            )
        });
    }
    // causal again, for a camera that encodes its frames with a 2.2 gamma
    // (the rig says so): the same frames so encoded, which the tracker maps
    // back to linear light before it looks at them
    let encode: Vec<u8> = (0..=255u32).map(|v| (255.0 * (f64::from(v) / 255.0).powf(1.0 / 2.2)).round() as u8).collect();
    let encode = Mat::from_slice(&encode).unwrap().try_clone().unwrap();
    let encoded: Vec<Frame> = frames
        .iter()
        .map(|f| {
            let mut out = Mat::default();
            opencv::core::lut(&f.gray, &encode, &mut out).unwrap();
            Frame { index: f.index, t_s: f.t_s, gray: out }
        })
        .collect();
    let mut rig = preset.rig.clone();
    rig.camera.gamma = 2.2;
    g.bench_function("roi_tracking_frame_to_estimate_gamma", |b| {
        b.iter_batched(
            || {
                let mut t = Tracker::new(&rig, TrackerConfig { smoother_lag: 0, ..TrackerConfig::default() }).unwrap();
                t.process(&encoded[0]).unwrap();
                t
            },
            |mut t| {
                for f in &encoded[1..] {
                    black_box(t.process(f).unwrap());
                }
                t
            },
            criterion::BatchSize::LargeInput,
        )
    });
    g.throughput(criterion::Throughput::Elements(1));
    for (name, backend, decimate) in [("full_frame_apriltag_decimate1", Backend::AprilTag, 1.0), ("full_frame_apriltag_decimate2", Backend::AprilTag, 2.0), ("full_frame_opencv_aruco", Backend::Aruco, 1.0)] {
        let mut det = Detector::new(DetectorConfig { backend, decimate, ..DetectorConfig::default() }).unwrap();
        let cam = preset.rig.camera_model();
        let mut k = 0usize;
        g.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                let f = &frames[k % frames.len()];
                let dets = det.detect(&f.gray, None).unwrap();
                black_box(fit(&preset.rig, &cam, &dets, None, &FitConfig::default()).ok())
            })
        });
    }
    let cam = preset.rig.camera_model();
    let mut det = Detector::new(DetectorConfig::default()).unwrap();
    let dets = det.detect(&frames[0].gray, None).unwrap();
    g.bench_function("fit_only", |b| b.iter(|| black_box(fit(&preset.rig, &cam, &dets, Some((0.2, 0.0)), &FitConfig::default()).ok())));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
