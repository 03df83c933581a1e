//! Dataset frames: each rendered frame (blur and rolling shutter included)
//! with its ground truth and the visibility of its tags. [`crate::write`]
//! streams them into dataset files, which `pendulum-recordings`' `dataset`
//! module reads back.

use nalgebra::Point3;
use pendulum_vision::rig::Rig;
use pendulum_vision::tags::{TAG36H11_BLACK_CELLS, TAG36H11_TOTAL_CELLS};

use crate::presets::Preset;
use crate::render::{Occluder, Renderer, SceneState, Shutter};
use crate::rng::Rng;
use crate::trajectory::Trajectory;

/// Ground truth of one frame, as a dataset file stores it.
pub use pendulum_recordings::dataset::FrameTruth;

/// Samples per side of a tag's printed area when testing visibility.
const VISIBILITY_GRID: usize = 9;

fn covered(rig: &Rig, cam_centre: Point3<f64>, p: &Point3<f64>, st: &SceneState, occluders: &[Occluder]) -> bool {
    // the cart face (toward the camera from the rod plane) and the occluders
    let mut planes: Vec<(f64, f64, f64, f64, f64)> = occluders.iter().map(|o| (o.y_m, o.x_m, o.z_m, o.width_m, o.height_m)).collect();
    planes.push((-rig.cart_front_dy(), st.x_m, -rig.cart.drop, rig.cart.width, rig.cart.height));
    planes.iter().any(|&(y, cx, cz, w, h)| {
        let lambda = (y - cam_centre.y) / (p.y - cam_centre.y);
        if !(lambda > 0.0 && lambda < 1.0) {
            return false;
        }
        let q = cam_centre + (p - cam_centre) * lambda;
        (q.x - cx).abs() <= 0.5 * w && (q.z - cz).abs() <= 0.5 * h
    })
}

/// Whether every rod tag's printed area (black square plus its one-cell
/// margin) is inside the image and uncovered, at this state.
pub fn tags_visible(rig: &Rig, st: &SceneState) -> bool {
    let cam = rig.camera_model();
    let centre = cam.centre_world();
    let margin = TAG36H11_TOTAL_CELLS as f64 / TAG36H11_BLACK_CELLS as f64;
    rig.tags.iter().all(|tag| {
        let big = pendulum_vision::rig::RodTag { size: tag.size * margin, ..tag.clone() };
        let c = rig.rod_tag_corners(&big, st.theta_rad, st.x_m);
        (0..VISIBILITY_GRID).all(|i| {
            (0..VISIBILITY_GRID).all(|j| {
                let (a, b) = (i as f64 / (VISIBILITY_GRID - 1) as f64, j as f64 / (VISIBILITY_GRID - 1) as f64);
                let p = c[0] + (c[1] - c[0]) * a + (c[3] - c[0]) * b;
                cam.project(&p).is_some_and(|px| cam.in_image(&px)) && !covered(rig, centre, &p, st, &st.occluders)
            })
        })
    })
}

fn scene(traj: &dyn Trajectory, preset: &Preset, t: f64) -> SceneState {
    let s = traj.state(t);
    SceneState { x_m: s.x_m, theta_rad: s.theta_rad, occluders: preset.occluders.at(t) }
}

/// Mid-exposure time of frame k, s.
pub fn frame_time(preset: &Preset, k: usize) -> f64 {
    k as f64 / preset.fps + 0.5 * preset.effects.exposure_s
}

/// Renders frame k (blur and rolling shutter included) and its truth.
pub fn render_frame(renderer: &Renderer, preset: &Preset, traj: &dyn Trajectory, k: usize, rng: &mut Rng) -> (Vec<u8>, FrameTruth) {
    let fx = &preset.effects;
    let (w, h) = (renderer.width(), renderer.height());
    let t_mid = frame_time(preset, k);
    let n = fx.blur_subframes.max(1);
    let mut acc = vec![0.0f32; w * h];
    let mut buf = Vec::new();
    let mut times = Vec::new();
    for i in 0..n {
        let dt = if n == 1 { 0.0 } else { ((i as f64 + 0.5) / n as f64 - 0.5) * fx.exposure_s };
        let t = t_mid + dt;
        times.push(t);
        if fx.rolling_shutter_row_s > 0.0 {
            let row_time = |j: usize| t + (j as f64 - 0.5 * h as f64) * fx.rolling_shutter_row_s;
            renderer.render_into(&mut buf, Shutter::Rolling(&|j| scene(traj, preset, row_time(j))));
        } else {
            renderer.render_into(&mut buf, Shutter::Global(&scene(traj, preset, t)));
        }
        acc.iter_mut().zip(&buf).for_each(|(a, b)| *a += b);
    }
    let inv = 1.0 / n as f32;
    acc.iter_mut().for_each(|a| *a *= inv);
    let pixels = fx.apply(&acc, w, h, rng);
    // visible over the whole exposure (and every row's time with a rolling shutter)
    let half_rows = 0.5 * h as f64 * fx.rolling_shutter_row_s;
    let checks = [t_mid - 0.5 * fx.exposure_s - half_rows, t_mid, t_mid + 0.5 * fx.exposure_s + half_rows];
    let visible = checks.iter().all(|&t| tags_visible(&preset.rig, &scene(traj, preset, t)));
    (pixels, FrameTruth { frame: k, t_s: t_mid, state: traj.state(t_mid), visible })
}

#[cfg(test)]
mod rolling_tests {
    use super::*;
    use pendulum_control::plant::State;

    /// The cart sliding at a constant speed with the rod upright.
    struct Slide(f64);

    impl Trajectory for Slide {
        fn state(&self, t_s: f64) -> State {
            State { x_m: -0.1 + self.0 * t_s, v_m_s: self.0, ..State::default() }
        }
    }

    /// The rod turning at a constant rate, the cart still.
    struct Turn(f64);

    impl Trajectory for Turn {
        fn state(&self, t_s: f64) -> State {
            State { theta_rad: -0.1 + self.0 * t_s, omega_rad_s: self.0, ..State::default() }
        }
    }

    /// The renderer's rolling shutter against the convention: row r of H
    /// is exposed at t_mid + (r/H − 0.5)·readout. Each row of a rolling
    /// frame (a 25 ms readout; the cart at 0.08 m/s, or the rod turning at
    /// 1 rad/s) is that row of a global-shutter frame rendered at that
    /// row's time, and differs from the frame at t_mid where the rod's
    /// edges cross it.
    #[test]
    fn each_row_is_drawn_at_its_own_time_as_the_convention_says() {
        rows_at_their_own_time(&Slide(0.08));
        rows_at_their_own_time(&Turn(1.0));
    }

    fn rows_at_their_own_time(traj: &dyn Trajectory) {
        let mut preset = Preset::by_name("clean").unwrap();
        let readout = 0.025;
        preset.effects = crate::effects::ImageEffects { exposure_s: 0.0, blur_subframes: 1, rolling_shutter_row_s: readout / 480.0, ..crate::effects::ImageEffects::default() };
        let renderer = Renderer::new(&preset.rig, preset.render.clone()).unwrap();
        let (px, truth) = render_frame(&renderer, &preset, traj, 30, &mut Rng::new(1, 2));
        let w = renderer.width();
        let mut global = Vec::new();
        // rows of the upper and lower rod tags, the middle row, the rod below them
        for row in [100usize, 240, 275, 350] {
            let t = truth.t_s + (row as f64 / 480.0 - 0.5) * readout;
            let s = traj.state(t);
            renderer.render_into(&mut global, Shutter::Global(&SceneState { x_m: s.x_m, theta_rad: s.theta_rad, occluders: vec![] }));
            let want: Vec<u8> = global[row * w..(row + 1) * w].iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
            assert_eq!(&px[row * w..(row + 1) * w], &want[..], "row {row} is not the scene at t_mid {:+.2} ms", (t - truth.t_s) * 1e3);
            if row != 240 {
                let s = traj.state(truth.t_s);
                renderer.render_into(&mut global, Shutter::Global(&SceneState { x_m: s.x_m, theta_rad: s.theta_rad, occluders: vec![] }));
                let at_mid: Vec<u8> = global[row * w..(row + 1) * w].iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
                assert_ne!(&px[row * w..(row + 1) * w], &at_mid[..], "row {row} looks as it does at t_mid");
            }
        }
    }
}
