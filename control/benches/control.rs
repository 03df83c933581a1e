//! Simulated seconds per wall second of a 1 kHz PD loop on the `paper`
//! preset, through the whole control step (observer, controller, safety).
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pendulum_control::controller::{PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
use pendulum_control::plant::{Params, Plant, State};
use pendulum_control::sensor::IdealSensor;
use pendulum_control::sim::{sim_safety, simulate, Sample, SampleSink, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
use pendulum_control::session::LoopSession;
use pendulum_control::step::StepConfig;

struct Discard;
impl SampleSink for Discard {
    fn push(&mut self, _: &Sample) -> pendulum_control::Result<()> {
        Ok(())
    }
}

fn pd_loop(c: &mut Criterion) {
    let plant = Plant::new(Params::paper()).unwrap();
    let cfg = SimConfig { duration_s: 1.0, control_rate_hz: 1000.0, initial: State::at_angle(0.05), ..SimConfig::default() };
    let mut g = c.benchmark_group("sim");
    // one element = one simulated second: criterion's elements/s is then the real-time factor
    g.throughput(Throughput::Elements(1));
    g.bench_function("pd_1khz_one_simulated_second", |b| {
        b.iter(|| {
            let pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
            let step_cfg = StepConfig { safety: sim_safety(DEFAULT_TRACK_HALF_LENGTH_M), ..StepConfig::default() };
            let mut step = LoopSession::new(plant, Box::new(pd), &step_cfg, 0.0).unwrap();
            simulate(&plant, &cfg, Some((&mut IdealSensor, &mut step)), &mut Discard).unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, pd_loop);
criterion_main!(benches);
