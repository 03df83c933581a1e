//! Clean 640×480 render of the interfaces.md example rig (two rod tags, one
//! cart tag), global shutter, no blur: frames per second on one core.
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pendulum_datasets::render::{RenderConfig, Renderer, SceneState, Shutter};
use pendulum_vision::rig::{Rig, EXAMPLE_RIG};

fn render(c: &mut Criterion) {
    let rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap();
    let r = Renderer::new(&rig, RenderConfig::default()).unwrap();
    let mut out = Vec::new();
    let mut g = c.benchmark_group("render");
    g.throughput(Throughput::Elements(1));
    let mut k = 0u32;
    g.bench_function("clean_640x480", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let st = SceneState { x_m: 0.05 * (k as f64 * 0.01).sin(), theta_rad: 0.2 * (k as f64 * 0.013).sin(), occluders: vec![] };
            r.render_into(&mut out, Shutter::Global(black_box(&st)));
            black_box(out[1000])
        })
    });
    g.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
