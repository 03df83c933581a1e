//! Decoding alone, H.264 to grey frames, side by side in one run: 240
//! rendered 640×480 `occlusion` frames (textured wall, a bar sweeping over
//! the tags) re-encoded by libx264 (OpenCV's writer, B-frames and all) as
//! `.mp4`, read whole by [`VideoSource`] through GStreamer's luma path and
//! through FFmpeg's BGR path (decode, `swscale` to BGR, `cvtColor` back to
//! grey), stamps and time base included. Each iteration opens the file:
//! the pipeline's start is part of the cost. Both decoders use every core,
//! so each is timed twice: wall time, and the process's CPU time (user +
//! system, every thread: `*_cpu`, criterion's "time" being CPU time
//! there), which is what decoding takes from a tracker running beside it.
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use pendulum_datasets::dataset::render_frame;
use pendulum_datasets::presets::Preset;
use pendulum_datasets::render::Renderer;
use pendulum_datasets::rng::Rng;
use pendulum_vision::source::{FrameSource, VideoSource};

const FRAMES: usize = 240;

/// The clip, written into `dir`.
fn clip(dir: &std::path::Path) -> String {
    let preset = Preset::by_name("occlusion").unwrap();
    let traj = preset.motion.trajectory(1, FRAMES as f64 / preset.fps + 1.0).unwrap();
    let r = Renderer::new(&preset.rig, preset.render.clone()).unwrap();
    let mut rng = Rng::new(1, 1);
    let (w, h) = (preset.rig.camera.width as i32, preset.rig.camera.height as i32);
    let path = dir.join("occ.mp4").to_str().unwrap().to_string();
    let cc = videoio::VideoWriter::fourcc('a', 'v', 'c', '1').unwrap();
    let mut writer = videoio::VideoWriter::new(&path, cc, preset.fps, Size::new(w, h), true).unwrap();
    assert!(writer.is_opened().unwrap(), "OpenCV's FFmpeg has no H.264 encoder");
    for k in 0..FRAMES {
        let (px, _) = render_frame(&r, &preset, traj.as_ref(), k, &mut rng);
        let grey = Mat::from_slice(&px).unwrap().reshape(1, h).unwrap().try_clone().unwrap();
        let mut bgr = Mat::default();
        imgproc::cvt_color_def(&grey, &mut bgr, imgproc::COLOR_GRAY2BGR).unwrap();
        writer.write(&bgr).unwrap();
    }
    writer.release().unwrap();
    path
}

fn read_all(mut src: VideoSource) -> usize {
    let mut n = 0;
    while let Some(f) = src.next_frame() {
        black_box(f.unwrap());
        n += 1;
    }
    n
}

/// The process's CPU time so far, user + system, every thread.
fn cpu_time() -> std::time::Duration {
    let mut r: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut r) };
    let tv = |t: libc::timeval| std::time::Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(r.ru_utime) + tv(r.ru_stime)
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let path = clip(dir.path());
    let luma = VideoSource::open_file(&path, None).unwrap();
    assert!(luma.decodes_luma_by_gstreamer(), "GStreamer's path: {:?}", luma.gstreamer_fallback());
    assert_eq!(read_all(luma), FRAMES);
    assert_eq!(read_all(VideoSource::open_file_via_ffmpeg(&path, None).unwrap()), FRAMES);
    let mut g = c.benchmark_group("decode_h264_640x480");
    g.sample_size(10);
    g.throughput(criterion::Throughput::Elements(FRAMES as u64));
    g.bench_function("gstreamer_luma", |b| b.iter(|| read_all(VideoSource::open_file(&path, None).unwrap())));
    g.bench_function("ffmpeg_bgr_then_grey", |b| b.iter(|| read_all(VideoSource::open_file_via_ffmpeg(&path, None).unwrap())));
    let cpu = |b: &mut criterion::Bencher, gst: bool| {
        b.iter_custom(|iters| {
            let start = cpu_time();
            for _ in 0..iters {
                let src = if gst { VideoSource::open_file(&path, None) } else { VideoSource::open_file_via_ffmpeg(&path, None) };
                read_all(src.unwrap());
            }
            cpu_time() - start
        })
    };
    g.bench_function("gstreamer_luma_cpu", |b| cpu(b, true));
    g.bench_function("ffmpeg_bgr_then_grey_cpu", |b| cpu(b, false));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
