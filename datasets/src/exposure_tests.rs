//! The patched exposure against the reference: blur sub-frames rendered
//! whole by `render_full`, averaged over the whole image, effects on every pixel.

use super::effects::ImageEffects;
use super::exposure::Exposure;
use super::render::{Occluder, RenderConfig, Renderer, SceneState};
use super::rng::Rng;
use super::vision_loop::loop_rig;

/// Four sub-frames across a 2 ms exposure of a fast swing (blur of a few px).
fn exposure_states(k: usize, occluded: bool) -> Vec<SceneState> {
    (0..4)
        .map(|i| {
            let t = k as f64 / 60.0 + 0.002 * (i as f64 + 0.5) / 4.0;
            let occluders = if occluded { vec![Occluder { y_m: -0.3, x_m: -0.05 + 0.3 * t, z_m: 0.2, width_m: 0.05, height_m: 0.12 }] } else { vec![] };
            SceneState { x_m: 0.12 * (3.0 * t).sin(), theta_rad: 0.25 * (7.0 * t).sin() + 2.0 * t.cos() * 0.05, occluders }
        })
        .collect()
}

#[test]
fn patched_exposures_match_the_reference_to_one_grey_level() {
    let noisy = ImageEffects { full_well_e: 2000.0, read_noise: 4.0, ..ImageEffects::default() };
    let shaded = ImageEffects { vignetting: 0.3, gain: 0.8, gamma: 2.2, ..ImageEffects::default() };
    for (name, effects) in [("clean", ImageEffects::default()), ("vignetting, gain, gamma", shaded), ("noise", noisy)] {
        let renderer = Renderer::new(&loop_rig(), RenderConfig::default()).unwrap();
        let still = crate::render::to_u8(renderer.background());
        let mut exposure = Exposure::new(renderer, effects.clone());
        for k in 0..6 {
            let states = exposure_states(k * 7, k % 3 == 2);
            let (mut rng_fast, mut rng_ref) = (Rng::new(9, k as u64), Rng::new(9, k as u64));
            let fast = exposure.expose(&states, &mut rng_fast).to_vec();
            let reference = exposure.expose_reference(&states, &mut rng_ref);
            let worst = fast.iter().zip(&reference).map(|(a, b)| a.abs_diff(*b)).max().unwrap_or(0);
            assert!(worst <= 1, "{name}, frame {k}: {worst} grey levels apart");
            // the same draws, in the same order: the next draw agrees too
            assert_eq!(rng_fast.next_u64(), rng_ref.next_u64(), "{name}, frame {k}: noise draws diverged");
            if effects == ImageEffects::default() {
                let moved = reference.iter().zip(&still).filter(|(a, b)| a.abs_diff(**b) > 10).count();
                assert!(moved > 1000, "frame {k}: only {moved} pixels show the rig");
            }
        }
    }
}

#[test]
fn the_blur_is_the_average_of_the_subframes() {
    // a blurred frame is not any one sub-frame: averaging is exercised
    let renderer = Renderer::new(&loop_rig(), RenderConfig::default()).unwrap();
    let mut exposure = Exposure::new(renderer, ImageEffects::default());
    let states = exposure_states(11, false);
    let mut rng = Rng::new(1, 1);
    let blurred = exposure.expose(&states, &mut rng).to_vec();
    for st in &states {
        let single = exposure.expose(std::slice::from_ref(st), &mut rng).to_vec();
        let differ = blurred.iter().zip(&single).filter(|(a, b)| a.abs_diff(**b) > 2).count();
        assert!(differ > 20, "the blurred frame equals a sub-frame ({differ} pixels differ)");
    }
}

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
    use super::vision_loop::BlurSampling;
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
