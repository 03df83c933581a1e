//! The rig file (interfaces.md §2): camera, pendulum, rod tags, cart tags.
//!
//! Unknown keys are an error that names the key and its line. Tables the
//! project adds (`[cart]`) are optional with defaults.

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::CameraModel;
use crate::error::{Result, VisionError};
use crate::tags::{TAG36H11_BLACK_CELLS, TAG36H11_TOTAL_CELLS};

/// Codes in the tag36h11 family: valid ids are 0..587.
const TAG36H11_CODES: u32 = 587;

/// `[camera]`: intrinsics (or a calibration file) and world→camera extrinsics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Image width, px.
    #[serde(default)]
    pub width: u32,
    /// Image height, px.
    #[serde(default)]
    pub height: u32,
    /// Focal length x, px.
    #[serde(default)]
    pub fx: f64,
    /// Focal length y, px.
    #[serde(default)]
    pub fy: f64,
    /// Principal point x, px.
    #[serde(default)]
    pub cx: f64,
    /// Principal point y, px.
    #[serde(default)]
    pub cy: f64,
    /// plumb_bob k1 k2 p1 p2 k3.
    #[serde(default)]
    pub dist: [f64; 5],
    /// World→camera rotation (Rodrigues).
    pub rvec: [f64; 3],
    /// World→camera translation, m.
    pub tvec: [f64; 3],
    /// OpenCV FileStorage or ROS camera_info YAML with the intrinsics,
    /// relative to the rig file. When set, the intrinsics keys above are
    /// ignored and read from it (by the calib crate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<String>,
    /// From the middle of the exposure to the frame's arrival in the
    /// program, ms (≥ 0). The observer predicts every frame over this
    /// delay; `pendulum calibrate latency` measures it. Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub latency_ms: f64,
    /// Exposure time, ms (≥ 0). Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub exposure_ms: f64,
    /// Rolling-shutter readout, top row to bottom row, ms (≥ 0); 0 is a
    /// global shutter. The frame's time is then its middle row's, and the
    /// tracker moves every corner to it (`rolling::deskew`). Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub readout_ms: f64,
    /// The camera's transfer curve: a pixel value v (0–255) is
    /// 255·(L/L_max)^(1/gamma) of the light L it received. Most webcams and
    /// video files are gamma-encoded, about 2.2 (sRGB, BT.709); 1 is a
    /// linear camera (our renderer's). The tracker undoes it before it
    /// looks at the edges, because motion blur and defocus average light,
    /// not pixel values. Default 1.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub gamma: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn one() -> f64 {
    1.0
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

/// The range of `[camera] gamma`.
pub const GAMMA_RANGE: std::ops::RangeInclusive<f64> = 0.2..=5.0;

/// `[pendulum]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendulumSpec {
    /// Pivot to tip, m.
    pub length: f64,
    /// Width along r(θ), m.
    pub rod_width: f64,
    /// Thickness along Y, m; rod tags sit at y = −rod_thickness/2.
    pub rod_thickness: f64,
}

/// `[[tags]]`: a tag on the rod's front face.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RodTag {
    /// tag36h11 id.
    pub id: u32,
    /// Edge of the black square, m.
    pub size: f64,
    /// Distance of the tag centre from the pivot along u, m.
    pub s: f64,
}

/// `[[cart_tags]]`: a tag on the cart's front face, centre at (x + dx, −dy, dz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartTag {
    /// tag36h11 id.
    pub id: u32,
    /// Edge of the black square, m.
    pub size: f64,
    /// Offset along +X from the pivot, m.
    pub dx: f64,
    /// Distance toward the camera (−Y), m.
    pub dy: f64,
    /// Offset along +Z from the pivot, m.
    pub dz: f64,
}

/// `[cart]` (optional): the cart's front face as a rectangle in y = −front_dy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartSpec {
    /// Width along X, m. Default 0.20.
    #[serde(default = "default_cart_width")]
    pub width: f64,
    /// Height along Z, m. Default 0.10.
    #[serde(default = "default_cart_height")]
    pub height: f64,
    /// Centre of the face below the pivot (along −Z), m. Default 0.06.
    #[serde(default = "default_cart_drop")]
    pub drop: f64,
    /// Distance of the face toward the camera, m; default: the first cart
    /// tag's dy, else 0.03.
    #[serde(default)]
    pub front_dy: Option<f64>,
}

fn default_cart_width() -> f64 {
    0.20
}
fn default_cart_height() -> f64 {
    0.10
}
fn default_cart_drop() -> f64 {
    0.06
}

impl Default for CartSpec {
    fn default() -> Self {
        Self { width: default_cart_width(), height: default_cart_height(), drop: default_cart_drop(), front_dy: None }
    }
}

/// The cart-pole's physics, the rig's optional `[plant]` table (and the
/// `--params` file's keys): `M`, `m`, `l`, `I`, `b`, `g` as `model --json`
/// prints them, the optional pivot friction and track, and the drive. The
/// drive's keys are optional; each one left out is the LEGO NXT pair's
/// (the control crate's `MotorModel::nxt_pair`). Values are checked where
/// they are used (the control crate's `Params::validate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct PlantSpec {
    /// Cart mass, kg.
    pub M: f64,
    /// Pendulum mass, kg.
    pub m: f64,
    /// Pivot to the pendulum's centre of mass, m.
    pub l: f64,
    /// Pendulum inertia about its centre of mass, kg·m².
    pub I: f64,
    /// Viscous cart friction, N·s/m.
    pub b: f64,
    /// Gravity, m/s² (default 9.81).
    #[serde(default = "default_gravity")]
    pub g: f64,
    /// Viscous pivot friction, N·m·s/rad (default 0).
    #[serde(default)]
    pub pivot_friction: f64,
    /// Dry (Coulomb) friction of the cart and its drive train, N (default 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub coulomb: f64,
    /// Static friction, N: the force that starts the cart from rest, 0 or
    /// at least `coulomb` (default 0: none above the sliding friction).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub stiction: f64,
    /// Half the track's length, m (default: unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_half_length: Option<f64>,
    /// Driven wheel radius, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_radius: Option<f64>,
    /// Motor torque constant Kt, N·m/A.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_kt: Option<f64>,
    /// Motor back-EMF constant Ke, V·s/rad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_ke: Option<f64>,
    /// Motor armature resistance, Ω.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_r: Option<f64>,
    /// Motor turns per wheel turn.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gear_ratio: Option<f64>,
    /// Motors driving the cart together.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motors: Option<f64>,
}

fn default_gravity() -> f64 {
    9.81
}

/// A whole rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    /// Camera.
    pub camera: CameraSpec,
    /// Pendulum rod.
    pub pendulum: PendulumSpec,
    /// Rod tags.
    #[serde(default)]
    pub tags: Vec<RodTag>,
    /// Cart tags.
    #[serde(default)]
    pub cart_tags: Vec<CartTag>,
    /// Cart body (optional).
    #[serde(default)]
    pub cart: CartSpec,
    /// The cart-pole's physics (optional; verbs that simulate or control
    /// fall back to the paper's, and say so).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantSpec>,
    /// Controller gains designed for that plant (optional; `calibrate
    /// plant` writes them, every controller reads them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains: Option<GainsSpec>,
}

/// The rig's optional `[gains]` table: the balancing loop
/// `F = kp·θ + kd·ω (+ ki·∫θ) + kp·kx·x + kp·kv·v` that `calibrate plant`
/// designs for the `[plant]` (the fuzzy controllers are rescaled to kp and
/// kd). Checked where used (the control crate's `PositionLoop::validate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsSpec {
    /// Angle gain, N/rad.
    pub kp: f64,
    /// Angular-velocity gain, N·s/rad.
    pub kd: f64,
    /// The PID's integral gain, N/(rad·s).
    pub ki: f64,
    /// The position loop's lean per metre of cart offset, rad/m.
    pub kx: f64,
    /// Its lean per m/s of cart velocity, rad·s/m.
    pub kv: f64,
    /// The closed-loop poles the gains were placed at, s⁻¹ (a record).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poles: Option<Vec<f64>>,
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|b| *b == b'\n').count() + 1
}

/// Largest camera image side a rig may name, px: an 8K sensor's width.
/// Renderers and detectors allocate whole frames from it before any file is
/// read, so a typo of 4000000000 must fail here, not abort on allocation.
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;

impl Rig {
    /// Parses rig TOML; `path` is for messages and for resolving `calibration`.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let rig: Rig = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| format!("line {}: ", line_of(text, s.start))).unwrap_or_default();
            VisionError::RigSyntax { path: path.to_path_buf(), message: format!("{line}{}", e.message().trim()) }
        })?;
        if rig.camera.calibration.is_none() {
            rig.validate()?;
        }
        Ok(rig)
    }

    /// Reads a rig file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|error| VisionError::Io { path: path.to_path_buf(), error })?;
        Self::from_toml(&text, path)
    }

    /// Writes the rig as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The `calibration` file, resolved against the rig file's folder.
    pub fn calibration_path(&self, rig_path: &Path) -> Option<PathBuf> {
        self.camera.calibration.as_ref().map(|c| rig_path.parent().unwrap_or(Path::new(".")).join(c))
    }

    /// Checks sizes (an image of at most [`MAX_IMAGE_SIDE_PX`] a side),
    /// intrinsics and that every tag lies on the rod or cart.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(VisionError::BadRig(m));
        let c = &self.camera;
        if c.width == 0 || c.height == 0 || c.width > MAX_IMAGE_SIDE_PX || c.height > MAX_IMAGE_SIDE_PX {
            return bad(format!("camera image size must be 1 to {MAX_IMAGE_SIDE_PX} px a side, got {}x{}", c.width, c.height));
        }
        if !(c.fx > 0.0 && c.fy > 0.0 && c.fx.is_finite() && c.fy.is_finite()) {
            return bad(format!("camera fx and fy must be > 0, got {} and {}", c.fx, c.fy));
        }
        if ![c.cx, c.cy].iter().chain(&c.dist).chain(&c.rvec).chain(&c.tvec).all(|v| v.is_finite()) {
            return bad("camera values must be finite".into());
        }
        for (key, v) in [("latency_ms", c.latency_ms), ("exposure_ms", c.exposure_ms), ("readout_ms", c.readout_ms)] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(format!("camera {key} must be a finite number ≥ 0, got {v}"));
            }
        }
        if !GAMMA_RANGE.contains(&c.gamma) {
            return bad(format!("camera gamma must be in [{}, {}], got {}", GAMMA_RANGE.start(), GAMMA_RANGE.end(), c.gamma));
        }
        let p = &self.pendulum;
        if ![p.length, p.rod_width, p.rod_thickness].iter().all(|v| v.is_finite()) {
            return bad(format!("pendulum length, rod_width and rod_thickness must be finite, got {}, {} and {}", p.length, p.rod_width, p.rod_thickness));
        }
        if !(p.length > 0.0 && p.rod_width > 0.0 && p.rod_thickness >= 0.0) {
            return bad(format!("pendulum length and rod_width must be > 0, got {} and {}", p.length, p.rod_width));
        }
        let mut ids = std::collections::HashSet::new();
        for t in &self.tags {
            if !ids.insert(t.id) {
                return bad(format!("tag id {} is used twice", t.id));
            }
            if !(t.size > 0.0 && t.size.is_finite() && t.s.is_finite()) {
                return bad(format!("tag {} must have a finite size > 0 and a finite s, got size {} and s {}", t.id, t.size, t.s));
            }
            if t.id >= TAG36H11_CODES {
                return bad(format!("tag id {} is outside tag36h11 (ids 0..{})", t.id, TAG36H11_CODES - 1));
            }
            let half_printed = 0.5 * t.size * TAG36H11_TOTAL_CELLS as f64 / TAG36H11_BLACK_CELLS as f64;
            if t.s - half_printed < -1e-9 || t.s + half_printed > p.length + 1e-9 || 2.0 * half_printed > p.rod_width + 1e-9 {
                return bad(format!(
                    "tag {} lies off the rod: its printed area (size {} m with a one-cell margin) spans s = {:.4}..{:.4} m and {:.4} m across, but the rod is {} m long and {} m wide",
                    t.id,
                    t.size,
                    t.s - half_printed,
                    t.s + half_printed,
                    2.0 * half_printed,
                    p.length,
                    p.rod_width
                ));
            }
        }
        for t in &self.cart_tags {
            if !ids.insert(t.id) {
                return bad(format!("tag id {} is used twice", t.id));
            }
            if !(t.size > 0.0 && t.size.is_finite() && [t.dx, t.dy, t.dz].iter().all(|v| v.is_finite())) {
                return bad(format!("cart tag {} must have a finite size > 0 and finite dx, dy, dz, got size {}, dx {}, dy {}, dz {}", t.id, t.size, t.dx, t.dy, t.dz));
            }
            if t.id >= TAG36H11_CODES {
                return bad(format!("cart tag id {} is outside tag36h11 (ids 0..{})", t.id, TAG36H11_CODES - 1));
            }
        }
        if self.tags.is_empty() && self.cart_tags.is_empty() {
            return bad("the rig has no tags".into());
        }
        let k = &self.cart;
        if !(k.width > 0.0 && k.width.is_finite() && k.height > 0.0 && k.height.is_finite() && k.drop.is_finite() && k.front_dy.is_none_or(|d| d.is_finite())) {
            return bad(format!("[cart] width and height must be finite and > 0, drop and front_dy finite, got width {}, height {}, drop {}, front_dy {:?}", k.width, k.height, k.drop, k.front_dy));
        }
        Ok(())
    }

    /// The camera model (intrinsics from this file).
    pub fn camera_model(&self) -> CameraModel {
        let c = &self.camera;
        CameraModel::new(c.width, c.height, [c.fx, c.fy, c.cx, c.cy], c.dist, c.rvec, c.tvec)
    }

    /// Distance of the cart's front face toward the camera, m.
    pub fn cart_front_dy(&self) -> f64 {
        self.cart.front_dy.or(self.cart_tags.first().map(|t| t.dy)).unwrap_or(0.03)
    }

    /// World positions of a rod tag's black-square corners at angle θ and
    /// cart x, in the detector's order BL, BR, TR, TL (interfaces.md §1).
    pub fn rod_tag_corners(&self, tag: &RodTag, theta_rad: f64, x_m: f64) -> [Point3<f64>; 4] {
        let u = Vector3::new(theta_rad.sin(), 0.0, theta_rad.cos());
        let r = Vector3::new(theta_rad.cos(), 0.0, -theta_rad.sin());
        let centre = Point3::new(x_m, -0.5 * self.pendulum.rod_thickness, 0.0) + tag.s * u;
        let h = 0.5 * tag.size;
        [centre - h * r - h * u, centre + h * r - h * u, centre + h * r + h * u, centre - h * r + h * u]
    }

    /// World positions of a cart tag's corners at cart x, order BL, BR, TR, TL.
    pub fn cart_tag_corners(&self, tag: &CartTag, x_m: f64) -> [Point3<f64>; 4] {
        let c = Point3::new(x_m + tag.dx, -tag.dy, tag.dz);
        let h = 0.5 * tag.size;
        let (ex, ez) = (Vector3::x(), Vector3::z());
        [c - h * ex - h * ez, c + h * ex - h * ez, c + h * ex + h * ez, c - h * ex + h * ez]
    }
}

/// The example rig of interfaces.md §2 (a front view at 1 m).
pub const EXAMPLE_RIG: &str = r#"[camera]
width = 640
height = 480
fx = 700.0
fy = 700.0
cx = 320.0
cy = 240.0
dist = [0.0, 0.0, 0.0, 0.0, 0.0]
rvec = [1.5707963, 0.0, 0.0]
tvec = [0.0, 0.25, 1.0]

[pendulum]
length = 0.60
rod_width = 0.05
rod_thickness = 0.01

[[tags]]
id = 0
size = 0.04
s = 0.20

[[tags]]
id = 1
size = 0.04
s = 0.45

[[cart_tags]]
id = 10
size = 0.04
dx = 0.0
dy = 0.03
dz = -0.06
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn example_rig_parses_and_validates() {
        let rig = Rig::from_toml(EXAMPLE_RIG, Path::new("rig.toml")).unwrap();
        assert_eq!(rig.tags.len(), 2);
        assert_eq!(rig.cart, CartSpec::default());
        assert_eq!(rig.cart_front_dy(), 0.03);
        let back = Rig::from_toml(&rig.to_toml(), Path::new("rig.toml")).unwrap();
        assert_eq!(back, rig);
    }

    #[test]
    fn unknown_keys_are_named_with_their_line() {
        let e = Rig::from_toml(&EXAMPLE_RIG.replace("rod_width", "rod_widht"), Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("rod_widht") && e.contains("line 14"), "{e}");
    }

    #[test]
    fn tags_off_the_rod_and_zero_images_are_rejected() {
        let e = Rig::from_toml(&EXAMPLE_RIG.replace("s = 0.45", "s = 0.59"), Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("tag 1 lies off the rod"), "{e}");
        let e = Rig::from_toml(&EXAMPLE_RIG.replace("width = 640", "width = 0"), Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("1 to 8192 px"), "{e}");
        let e = Rig::from_toml(&EXAMPLE_RIG.replace("height = 480", "height = 4000000000"), Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("640x4000000000"), "{e}");
    }

    #[test]
    fn gamma_is_optional_kept_and_checked() {
        let plain = Rig::from_toml(EXAMPLE_RIG, Path::new("r.toml")).unwrap();
        assert_eq!(plain.camera.gamma, 1.0);
        assert!(!plain.to_toml().contains("gamma"), "a linear camera's rig stays as interfaces.md writes it");
        let encoded = Rig::from_toml(&EXAMPLE_RIG.replace("[camera]", "[camera]\ngamma = 2.2"), Path::new("r.toml")).unwrap();
        assert_eq!(encoded.camera.gamma, 2.2);
        assert_eq!(Rig::from_toml(&encoded.to_toml(), Path::new("r.toml")).unwrap(), encoded);
        for bad in ["0", "-1", "nan", "6"] {
            let e = Rig::from_toml(&EXAMPLE_RIG.replace("[camera]", &format!("[camera]\ngamma = {bad}")), Path::new("r.toml")).unwrap_err().to_string();
            assert!(e.contains("camera gamma must be in [0.2, 5]"), "{bad}: {e}");
        }
    }

    #[test]
    fn rod_corners_follow_the_convention() {
        let rig = Rig::from_toml(EXAMPLE_RIG, Path::new("r.toml")).unwrap();
        let c = rig.rod_tag_corners(&rig.tags[0], 0.0, 0.0);
        // upright: BL is left (−X) and low (−Z) of TR; all at y = −t/2
        assert!(c[0].x < c[2].x && c[0].z < c[2].z);
        assert!(c.iter().all(|p| (p.y + 0.005).abs() < 1e-12));
        let t = rig.rod_tag_corners(&rig.tags[0], 0.3, 0.1);
        let centre = (t[0].coords + t[2].coords) / 2.0;
        assert!((centre.x - (0.1 + 0.2 * 0.3f64.sin())).abs() < 1e-12);
    }
}
