//! The camera in the simulated loop: `VisionSensor` (the camera of the
//! `clean` preset's rig at 60 fps, 2 ms exposure, the causal tracker) fed a
//! swinging trajectory at the 1 kHz physics rate. One iteration is one
//! simulated second, so criterion's `elem/s` is simulated seconds per wall
//! second on one core.
//! - `sim_second_60fps`: the default blur sampling (a sub-frame per tenth of a
//!   pixel of image motion, as `sim --sensor vision` renders);
//! - `_4_subframes`: always 4 blur sub-frames;
//! - `_4_subframes_reference`: the same frames with `RenderPath::Reference`
//!   (every sub-frame rendered whole);
//! - `closed_loop_10s`: what `sim --sensor vision --controller pd` runs, the
//!   whole loop (plant, camera, encoder, observer, PD) balancing for 10 s
//!   through a 0.5 N·s push at 5 s; `elem/s` is simulated seconds per wall
//!   second here too.
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pendulum_control::controller::{PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
use pendulum_control::observer::ObserverConfig;
use pendulum_control::plant::{Params, Plant, State};
use pendulum_control::sensor::{Both, CartEncoder, Sensor};
use pendulum_control::sim::{sim_safety, simulate, Disturbance, DisturbanceKind, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_control::session::LoopSession;
use pendulum_control::step::StepConfig;
use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::exposure::RenderPath;
use pendulum_datasets::presets::loop_rig;
use pendulum_sim::vision_loop::{BlurSampling, CameraTiming, VisionSensor};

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
    let runs = [
        ("sim_second_60fps", BlurSampling::default(), RenderPath::Patched),
        ("sim_second_60fps_4_subframes", BlurSampling::Fixed(4), RenderPath::Patched),
        ("sim_second_60fps_4_subframes_reference", BlurSampling::Fixed(4), RenderPath::Reference),
    ];
    for (name, blur, path) in runs {
        let mut sensor = VisionSensor::new(&loop_rig(), ImageEffects::default(), CameraTiming { blur, ..CameraTiming::default() }, 1, false).unwrap();
        sensor.set_render_path(path);
        let (mut step, mut readings) = (0usize, Vec::new());
        g.bench_function(name, |b| {
            b.iter(|| {
                readings.clear();
                run_one_second(&mut sensor, &mut step, &mut readings);
                black_box(readings.len())
            })
        });
        // (a run the filter skipped exposed nothing)
        let st = sensor.stats();
        if st.frames > 0 {
            assert!(st.frames_valid > 0, "the tracker measured nothing: {st:?}");
            println!("{name}: {:.2} blur sub-frames per frame", st.subframes as f64 / st.frames as f64);
        }
    }
    g.throughput(Throughput::Elements(10));
    let plant = Plant::new(Params::paper()).unwrap();
    let cfg = SimConfig { duration_s: 10.0, disturbances: vec![Disturbance { kind: DisturbanceKind::Impulse { n_s: 0.5 }, at_s: 5.0 }], ..SimConfig::default() };
    let step_cfg = StepConfig { observer: ObserverConfig::default(), safety: sim_safety(DEFAULT_TRACK_HALF_LENGTH_M), ..StepConfig::default() };
    g.bench_function("closed_loop_10s", |b| {
        b.iter(|| {
            let controller = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
            let mut step = LoopSession::new(plant, Box::new(controller), &step_cfg, 0.0).unwrap();
            let camera = VisionSensor::new(&loop_rig(), ImageEffects::default(), CameraTiming::default(), 1, false).unwrap();
            let mut sensor = Both(camera, CartEncoder::default());
            let mut samples = Vec::new();
            simulate(&plant, &cfg, Some((&mut sensor, &mut step)), &mut samples).unwrap();
            assert!(step.stopped().is_none(), "the loop fell: {:?} after {} samples, {:?}", step.stopped(), samples.len(), sensor.0.stats());
            black_box(samples.len())
        })
    });
    g.finish();
}

criterion_group!(benches, vision_loop);
criterion_main!(benches);
