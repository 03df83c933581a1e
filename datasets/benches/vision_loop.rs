//! The camera in the simulated loop: `VisionSensor` (the camera of the
//! `clean` preset's rig at 60 fps, 2 ms exposure, 4 blur sub-frames, the
//! causal tracker) fed a swinging trajectory at the 1 kHz physics rate.
//! One iteration is one simulated second, so criterion's `elem/s` is
//! simulated seconds per wall second on one core. `_reference` draws the
//! same frames with `RenderPath::Reference` (every sub-frame rendered whole).
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pendulum_control::plant::State;
use pendulum_control::sensor::Sensor;
use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::exposure::RenderPath;
use pendulum_datasets::vision_loop::{loop_rig, CameraTiming, VisionSensor};

/// A swing of a few degrees with the cart moving, as when balancing through a disturbance.
fn state_at(t: f64) -> State {
    let tau = std::f64::consts::TAU;
    State {
        x_m: 0.1 * (tau * 0.3 * t).sin(),
        v_m_s: 0.1 * tau * 0.3 * (tau * 0.3 * t).cos(),
        theta_rad: 0.15 * (tau * 0.5 * t).sin() + 0.03 * (tau * 1.7 * t).sin(),
        omega_rad_s: 0.15 * tau * 0.5 * (tau * 0.5 * t).cos() + 0.03 * tau * 1.7 * (tau * 1.7 * t).cos(),
    }
}

fn run_one_second(sensor: &mut VisionSensor, step: &mut usize, readings: &mut Vec<pendulum_control::observer::SensorReading>) {
    for _ in 0..1000 {
        let t = *step as f64 * 1e-3;
        let s = state_at(t);
        sensor.observe(t, &s);
        sensor.poll(t, &s, readings);
        *step += 1;
    }
}

fn vision_loop(c: &mut Criterion) {
    let mut g = c.benchmark_group("vision_loop");
    g.throughput(Throughput::Elements(1));
    g.sample_size(10);
    for (name, path) in [("sim_second_60fps", RenderPath::Patched), ("sim_second_60fps_reference", RenderPath::Reference)] {
        let mut sensor = VisionSensor::new(&loop_rig(), ImageEffects::default(), CameraTiming::default(), 1, false).unwrap();
        sensor.set_render_path(path);
        let (mut step, mut readings) = (0usize, Vec::new());
        g.bench_function(name, |b| {
            b.iter(|| {
                readings.clear();
                run_one_second(&mut sensor, &mut step, &mut readings);
                black_box(readings.len())
            })
        });
        assert!(sensor.stats().frames_valid > 0, "the tracker measured nothing: {:?}", sensor.stats());
    }
    g.finish();
}

criterion_group!(benches, vision_loop);
criterion_main!(benches);
