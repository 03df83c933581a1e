//! The adaptive blur sampling against the continuous blur.

use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::exposure::Exposure;
use pendulum_datasets::presets::loop_rig;
use pendulum_datasets::render::{RenderConfig, Renderer, SceneState};
use pendulum_datasets::rng::Rng;

use crate::vision_loop::BlurSampling;

/// `n` sub-frames of a 2 ms exposure of a swing at `omega` rad/s with the
/// cart at `v` m/s, at the middles of equal shares.
fn swing_states(omega: f64, v: f64, n: usize) -> Vec<SceneState> {
    (0..n).map(|i| swing_at(omega, v, 0.002 * (i as f64 + 0.5) / n as f64)).collect()
}

fn swing_at(omega: f64, v: f64, t: f64) -> SceneState {
    SceneState { x_m: -0.05 + v * t, theta_rad: 0.1 + omega * t, occluders: vec![] }
}

#[test]
fn adaptive_blur_is_near_the_continuous_blur_and_beats_four_subframes_when_fast() {
    let renderer = Renderer::new(&loop_rig(), RenderConfig::default()).unwrap();
    let mut exposure = Exposure::new(renderer, ImageEffects::default());
    let mut rng = Rng::new(3, 3);
    // still, balancing, a push, a fast swing (≈ 460°/s with the cart at 1.5 m/s)
    let mut counts = Vec::new();
    for (omega, v) in [(0.0, 0.0), (0.3, 0.05), (1.5, 0.4), (8.0, 1.5)] {
        let motion = exposure.renderer().motion_px(&swing_at(omega, v, 0.0), &swing_at(omega, v, 0.002));
        let n = BlurSampling::default().subframes(motion);
        counts.push(n);
        // the continuous blur, as near as 128 sub-frames get
        let dense = exposure.expose(&swing_states(omega, v, 128), &mut rng).to_vec();
        let mut worst = |n: usize| {
            let img = exposure.expose(&swing_states(omega, v, n), &mut rng);
            img.iter().zip(&dense).map(|(a, b)| a.abs_diff(*b)).max().unwrap_or(0)
        };
        let (adaptive, four) = (worst(n), worst(4));
        println!("ω {omega} rad/s, v {v} m/s: {motion:.2} px of motion, {n} sub-frames: {adaptive} grey levels off; 4 sub-frames: {four}");
        // slow: a few grey levels at the worst pixel; fast: no worse than four sub-frames
        let allowed = if motion > 1.0 { four } else { 5 };
        assert!(adaptive <= allowed, "ω {omega}, v {v}: {n} sub-frames are {adaptive} grey levels off the continuous blur, 4 are {four}");
    }
    // one render when still, more as the motion grows, the cap when fast
    assert_eq!(counts[0], 1);
    assert!(counts.windows(2).all(|w| w[0] <= w[1]) && counts[3] == 32, "{counts:?}");
}
