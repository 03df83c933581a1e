//! The dataset presets: a rig, a motion, and camera effects each.

use nalgebra::Point3;
use pendulum_control::plant::Params;
use pendulum_vision::camera::look_at;
use pendulum_vision::rig::{Rig, EXAMPLE_RIG};

use crate::effects::ImageEffects;
use crate::error::{DatasetError, Result};
use crate::render::{Occluder, RenderConfig};
use crate::trajectory::{Chirp, Sampled, Sines, Steps, Trajectory};

/// Preset names, in the order the CLI lists them.
pub const PRESETS: [&str; 9] = ["clean", "blur", "noisy", "lowlight", "oblique", "far", "occlusion", "stress", "fast"];

/// How the rig moves.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    /// Random smooth sum of sines (seeded).
    Random {
        /// Largest |θ|, rad.
        theta_max_rad: f64,
        /// Largest |x|, m.
        x_max_m: f64,
        /// Frequency band, Hz.
        f_lo_hz: f64,
        /// Frequency band, Hz.
        f_hi_hz: f64,
    },
    /// A chirp sweep of θ.
    Chirp {
        /// Amplitude, rad.
        amplitude_rad: f64,
        /// Start frequency, Hz.
        f0_hz: f64,
        /// End frequency, Hz.
        f1_hz: f64,
    },
    /// Smoothed steps between angles.
    Steps {
        /// Levels, rad.
        levels_rad: Vec<f64>,
    },
    /// The simulator: PD balancing the `paper` plant through impulses.
    Balance,
    /// A steady swing of θ, with the cart moving slowly beside it.
    Swing {
        /// Amplitude, rad.
        amplitude_rad: f64,
        /// Frequency, Hz.
        f_hz: f64,
    },
    /// The simulator: the uncontrolled plant falling from an angle.
    FreeFall {
        /// Initial angle, rad.
        theta0_rad: f64,
    },
}

/// Names accepted by `--motion`.
pub const MOTIONS: [&str; 6] = ["random", "chirp", "steps", "balance", "freefall", "hang"];

impl Motion {
    /// A motion by name with the presets' amplitudes.
    pub fn by_name(name: &str) -> Result<Self> {
        Ok(match name {
            "random" => Motion::Random { theta_max_rad: 0.4, x_max_m: 0.1, f_lo_hz: 0.1, f_hi_hz: 0.6 },
            "chirp" => Motion::Chirp { amplitude_rad: 0.3, f0_hz: 0.1, f1_hz: 2.0 },
            "steps" => Motion::Steps { levels_rad: vec![-0.3, 0.1, 0.35, -0.1, 0.0] },
            "balance" => Motion::Balance,
            "freefall" => Motion::FreeFall { theta0_rad: 0.05 },
            "hang" => Motion::Steps { levels_rad: vec![std::f64::consts::PI] },
            _ => return Err(DatasetError::Invalid(format!("unknown motion `{name}` (expected one of: {})", MOTIONS.join(", ")))),
        })
    }

    /// The trajectory for a seed and a duration.
    pub fn trajectory(&self, seed: u64, duration_s: f64) -> Result<Box<dyn Trajectory>> {
        Ok(match self {
            Motion::Random { theta_max_rad, x_max_m, f_lo_hz, f_hi_hz } => Box::new(Sines::random(seed, 4, *theta_max_rad, *x_max_m, *f_lo_hz, *f_hi_hz)),
            Motion::Chirp { amplitude_rad, f0_hz, f1_hz } => Box::new(Chirp { amplitude_rad: *amplitude_rad, f0_hz: *f0_hz, f1_hz: *f1_hz, duration_s: duration_s.max(1.0) }),
            Motion::Steps { levels_rad } => Box::new(Steps { levels_rad: levels_rad.clone(), period_s: 1.5, ramp_s: 0.4 }),
            Motion::Balance => {
                // impulses every 2 s, alternating, sizes from the seed
                let mut rng = crate::rng::Rng::new(seed, 0xba1);
                let impulses: Vec<(f64, f64)> = (1..((duration_s / 2.0) as usize + 1)).map(|k| (if k % 2 == 0 { -1.0 } else { 1.0 } * rng.range(0.3, 0.8), k as f64 * 2.0)).collect();
                Box::new(Sampled::simulate(Params::paper(), duration_s + 1.0, 0.0873, true, &impulses)?)
            }
            Motion::Swing { amplitude_rad, f_hz } => Box::new(Sines { theta: vec![(*amplitude_rad, *f_hz, 0.3)], x: vec![(0.05, 0.25, 1.0)] }),
            Motion::FreeFall { theta0_rad } => Box::new(Sampled::simulate(Params::paper(), duration_s + 1.0, *theta0_rad, false, &[])?),
        })
    }
}

/// Occluders over time.
#[derive(Debug, Clone, PartialEq)]
pub enum OccluderSchedule {
    /// No occluders.
    None,
    /// A bar sweeping across the view along X, back and forth.
    Sweep {
        /// The bar at its centre position.
        bar: Occluder,
        /// Sweep half-width, m.
        amplitude_m: f64,
        /// Period, s.
        period_s: f64,
    },
}

impl OccluderSchedule {
    /// Occluders at time t.
    pub fn at(&self, t_s: f64) -> Vec<Occluder> {
        match self {
            OccluderSchedule::None => vec![],
            OccluderSchedule::Sweep { bar, amplitude_m, period_s } => {
                let mut o = *bar;
                o.x_m += amplitude_m * (std::f64::consts::TAU * t_s / period_s).sin();
                vec![o]
            }
        }
    }
}

/// Everything that defines a dataset.
#[derive(Debug, Clone)]
pub struct Preset {
    /// Name.
    pub name: &'static str,
    /// The rig.
    pub rig: Rig,
    /// Renderer settings.
    pub render: RenderConfig,
    /// Camera effects.
    pub effects: ImageEffects,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Motion.
    pub motion: Motion,
    /// Occluders.
    pub occluders: OccluderSchedule,
}

fn base_rig() -> Rig {
    // the example rig is valid by construction
    Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap_or_else(|e| panic!("built-in rig: {e}"))
}

fn camera_at(rig: &mut Rig, eye: Point3<f64>, target: Point3<f64>) {
    let (r, t) = look_at(eye, target);
    rig.camera.rvec = r;
    rig.camera.tvec = t;
}

impl Preset {
    /// A preset by name.
    pub fn by_name(name: &str) -> Result<Self> {
        let mut p = Preset {
            name: "clean",
            rig: base_rig(),
            render: RenderConfig::default(),
            effects: ImageEffects::default(),
            fps: 60.0,
            motion: Motion::by_name("random")?,
            occluders: OccluderSchedule::None,
        };
        match name {
            "clean" => {}
            "blur" => {
                p.name = "blur";
                p.effects.exposure_s = 0.012;
                p.effects.blur_subframes = 12;
                p.motion = Motion::Random { theta_max_rad: 0.45, x_max_m: 0.12, f_lo_hz: 0.4, f_hi_hz: 1.2 };
            }
            "noisy" => {
                p.name = "noisy";
                p.effects.full_well_e = 2000.0;
                p.effects.read_noise = 6.0;
            }
            "lowlight" => {
                p.name = "lowlight";
                p.effects.gain = 0.3;
                p.effects.full_well_e = 800.0;
                p.effects.read_noise = 3.0;
                p.effects.exposure_s = 0.008;
                p.effects.blur_subframes = 4;
                p.effects.gamma = 1.4;
            }
            "oblique" => {
                p.name = "oblique";
                camera_at(&mut p.rig, Point3::new(0.42, -0.85, 0.62), Point3::new(0.0, 0.0, 0.22));
                p.rig.camera.dist = [-0.22, 0.06, 0.0006, -0.0004, 0.0];
            }
            "far" => {
                p.name = "far";
                camera_at(&mut p.rig, Point3::new(0.0, -2.0, 0.25), Point3::new(0.0, 0.0, 0.25));
            }
            "occlusion" => {
                p.name = "occlusion";
                p.occluders = OccluderSchedule::Sweep {
                    bar: Occluder { y_m: -0.2, x_m: 0.0, z_m: 0.3, width_m: 0.28, height_m: 1.0 },
                    amplitude_m: 0.5,
                    period_s: 3.0,
                };
            }
            "stress" => {
                p.name = "stress";
                camera_at(&mut p.rig, Point3::new(-0.25, -1.1, 0.45), Point3::new(0.0, 0.0, 0.25));
                p.rig.camera.dist = [-0.12, 0.03, 0.0, 0.0, 0.0];
                p.effects = ImageEffects {
                    exposure_s: 0.008,
                    blur_subframes: 8,
                    rolling_shutter_row_s: 20e-6,
                    vignetting: 0.3,
                    gain: 0.7,
                    full_well_e: 1500.0,
                    read_noise: 4.0,
                    gamma: 1.2,
                    jpeg_quality: Some(85),
                };
                p.motion = Motion::Balance;
                p.occluders = OccluderSchedule::Sweep {
                    bar: Occluder { y_m: -0.25, x_m: 0.0, z_m: 0.3, width_m: 0.12, height_m: 1.0 },
                    amplitude_m: 0.6,
                    period_s: 5.0,
                };
            }
            "fast" => {
                // ±45° at 2 Hz (up to 565°/s), 120 fps, 3 ms exposures: blur of several px
                p.name = "fast";
                p.fps = 120.0;
                p.effects.exposure_s = 0.003;
                p.effects.blur_subframes = 16;
                p.motion = Motion::Swing { amplitude_rad: std::f64::consts::FRAC_PI_4, f_hz: 2.0 };
            }
            _ => return Err(DatasetError::Invalid(format!("unknown preset `{name}` (expected one of: {})", PRESETS.join(", ")))),
        }
        p.effects.validate()?;
        p.describe_camera()?;
        Ok(p)
    }

    /// Makes the rig say what the rendered camera does: its rolling
    /// shutter's readout, top row to bottom, and its transfer curve (as
    /// written: 1.4, not 1.399999976 from f32). Called again when another
    /// rig replaces the preset's (`dataset generate --rig`); checks the rig.
    pub fn describe_camera(&mut self) -> Result<()> {
        self.rig.camera.readout_ms = self.effects.rolling_shutter_row_s * f64::from(self.rig.camera.height) * 1e3;
        self.rig.camera.gamma = (f64::from(self.effects.gamma) * 1e6).round() / 1e6;
        self.rig.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rig_says_the_rendered_cameras_gamma_and_readout_even_a_replaced_one() {
        let lowlight = Preset::by_name("lowlight").unwrap();
        assert_eq!(lowlight.rig.camera.gamma, 1.4);
        assert_eq!(Preset::by_name("clean").unwrap().rig.camera.gamma, 1.0);
        let stress = Preset::by_name("stress").unwrap();
        assert!(stress.rig.camera.readout_ms > 0.0 && stress.rig.camera.gamma == 1.2);
        // another rig (`dataset generate --rig`) that claims a webcam's gamma
        // and a rolling shutter: what is rendered is lowlight's camera
        let mut p = lowlight.clone();
        p.rig.camera.gamma = 2.2;
        p.rig.camera.readout_ms = 9.0;
        p.describe_camera().unwrap();
        assert_eq!((p.rig.camera.gamma, p.rig.camera.readout_ms), (1.4, 0.0));
    }
}

/// The rig of the closed-loop demo: the interfaces.md example rig seen
/// through a webcam's wide lens from further back, so that the camera sees
/// the cart over ±0.9 m of the simulated 1 m track.
pub fn loop_rig() -> Rig {
    let mut rig = Preset::by_name("clean").map(|p| p.rig).unwrap_or_else(|e| panic!("built-in preset: {e}"));
    rig.camera.fx = LOOP_FOCAL_PX;
    rig.camera.fy = LOOP_FOCAL_PX;
    rig.camera.tvec[2] = LOOP_CAMERA_DISTANCE_M;
    rig
}

/// The loop rig's focal length, px: a 70° horizontal field of view at 640
/// px, as a typical USB webcam's (e.g. 70–78°). The example rig's 700 px
/// (49°) at 1 m loses the cart at ±0.43 m.
pub const LOOP_FOCAL_PX: f64 = 457.0;

/// The loop rig's camera distance from the rod's plane, m: at 70° it sees
/// ±0.91 m there, and the rod's 4 cm tags are 14 px wide.
pub const LOOP_CAMERA_DISTANCE_M: f64 = 1.3;
