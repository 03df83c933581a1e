//! The patched exposure against the reference: blur sub-frames rendered
//! whole by `render_full`, averaged over the whole image, effects on every pixel.

use super::effects::ImageEffects;
use super::exposure::Exposure;
use super::render::{Occluder, RenderConfig, Renderer, SceneState};
use super::rng::Rng;
use super::presets::loop_rig;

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
