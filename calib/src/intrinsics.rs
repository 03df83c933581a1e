//! Camera intrinsics files: OpenCV FileStorage YAML (`camera_matrix`,
//! `distortion_coefficients`, `image_width`, `image_height`) and ROS
//! camera_info YAML, both read and written.

use std::path::Path;

use opencv::core::{FileNode, FileStorage, FileStorage_Mode, Mat};
use opencv::prelude::*;
use pendulum_vision::rig::CameraSpec;

use crate::error::{CalibError, Result};

/// Pinhole intrinsics with plumb_bob distortion.
#[derive(Debug, Clone, PartialEq)]
pub struct Intrinsics {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// fx, fy, cx, cy, px.
    pub k: [f64; 4],
    /// k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
}

impl Intrinsics {
    /// Copies these intrinsics into a rig's camera table.
    pub fn apply_to(&self, c: &mut CameraSpec) {
        c.width = self.width;
        c.height = self.height;
        [c.fx, c.fy, c.cx, c.cy] = self.k;
        c.dist = self.dist;
    }

    /// Checks the image size (1 to 100,000 px a side), the focal lengths
    /// (finite, > 0), the principal point and the distortion (finite).
    /// `what` names the source in the error (a file name).
    pub fn validate(&self, what: &str) -> Result<()> {
        let out = |field, value, allowed| Err(CalibError::OutOfRange(pendulum_limits::OutOfRange::new(what.to_string(), field, value, allowed)));
        for (field, v) in [("image_width", self.width), ("image_height", self.height)] {
            if !(1..=MAX_IMAGE_SIDE_PX).contains(&v) {
                return out(field, v as f64, "[1, 100000] px");
            }
        }
        for (field, v) in [("fx", self.k[0]), ("fy", self.k[1])] {
            if !(v > 0.0 && v.is_finite()) {
                return out(field, v, "(0, ∞) px, finite");
            }
        }
        for (field, v) in [("cx", self.k[2]), ("cy", self.k[3])] {
            if !v.is_finite() {
                return out(field, v, "finite px");
            }
        }
        for (field, v) in ["k1", "k2", "p1", "p2", "k3"].into_iter().zip(self.dist) {
            if !v.is_finite() {
                return out(field, v, "finite");
            }
        }
        Ok(())
    }

    /// The intrinsics of a rig's camera table.
    pub fn from_camera(c: &CameraSpec) -> Self {
        Self { width: c.width, height: c.height, k: [c.fx, c.fy, c.cx, c.cy], dist: c.dist }
    }
}

/// Largest image side accepted, px (a 100-megapixel sensor is 12,000 wide):
/// a negative width read as unsigned would otherwise become 4,294,966,976.
pub const MAX_IMAGE_SIDE_PX: u32 = 100_000;

fn bad(path: &Path, m: impl Into<String>) -> CalibError {
    CalibError::BadFile { path: path.to_path_buf(), message: m.into() }
}

/// Numbers of a matrix node: an `!!opencv-matrix` or a ROS `{rows, cols, data}` map.
fn numbers(path: &Path, node: &FileNode, name: &str) -> Result<Vec<f64>> {
    if node.empty()? {
        return Err(bad(path, format!("no `{name}`")));
    }
    let data = node.get("data")?;
    if !data.empty()? && data.is_seq()? {
        let mut v = Vec::new();
        for i in 0..data.size()? {
            v.push(data.at(i as i32)?.real()?);
        }
        return Ok(v);
    }
    let m: Mat = node.mat()?;
    let mut f = Mat::default();
    m.convert_to(&mut f, opencv::core::CV_64F, 1.0, 0.0)?;
    Ok(f.data_typed::<f64>()?.to_vec())
}

/// Reads OpenCV FileStorage or ROS camera_info YAML.
pub fn read_yaml(path: &Path) -> Result<Intrinsics> {
    // OpenCV's own complaint about a node (a file cut short inside a matrix
    // fails `isMap()`) names no file: it gets this one's name
    read_yaml_nodes(path).map_err(|e| match e {
        CalibError::OpenCv(e) => bad(path, format!("not a complete YAML calibration (OpenCV: {})", e.message.lines().next().unwrap_or("").trim())),
        e => e,
    })
}

fn read_yaml_nodes(path: &Path) -> Result<Intrinsics> {
    if !path.exists() {
        return Err(bad(path, "no such file"));
    }
    let text = std::fs::read_to_string(path).map_err(|e| bad(path, e.to_string()))?;
    // OpenCV needs its YAML header; ROS files have none
    let owned;
    let source = if text.trim_start().starts_with("%YAML") { &text } else {
        owned = format!("%YAML:1.0\n---\n{text}");
        &owned
    };
    let fs = FileStorage::new(source, FileStorage_Mode::READ as i32 | FileStorage_Mode::MEMORY as i32, "").map_err(|e| bad(path, format!("not a YAML calibration: {e}")))?;
    let k = numbers(path, &fs.get("camera_matrix")?, "camera_matrix")?;
    if k.len() != 9 {
        return Err(bad(path, format!("camera_matrix has {} values, expected 9", k.len())));
    }
    let d = numbers(path, &fs.get("distortion_coefficients")?, "distortion_coefficients")?;
    if d.len() < 4 || d.len() > 5 {
        return Err(bad(path, format!("distortion_coefficients has {} values, expected 5 (k1 k2 p1 p2 k3)", d.len())));
    }
    let int = |name: &'static str| -> Result<u32> {
        let n = fs.get(name)?;
        if n.empty()? {
            return Err(bad(path, format!("no `{name}`")));
        }
        let v = n.to_i32()?;
        u32::try_from(v).map_err(|_| CalibError::OutOfRange(pendulum_limits::OutOfRange::new(path.display().to_string(), name, v as f64, "[1, 100000] px")))
    };
    let mut dist = [0.0; 5];
    dist[..d.len()].copy_from_slice(&d);
    let c = Intrinsics { width: int("image_width")?, height: int("image_height")?, k: [k[0], k[4], k[2], k[5]], dist };
    c.validate(&path.display().to_string())?;
    Ok(c)
}

/// OpenCV FileStorage YAML text, written by OpenCV's own `FileStorage`
/// (what `cv::FileStorage` and [`read_yaml`] read).
pub fn opencv_yaml(c: &Intrinsics) -> Result<String> {
    let [fx, fy, cx, cy] = c.k;
    let k = Mat::from_slice_2d(&[[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])?;
    let dist = Mat::from_slice_2d(&[c.dist])?;
    let size = |what: &str, v: u32| i32::try_from(v).map_err(|_| CalibError::Other(format!("{what} {v} px does not fit a FileStorage integer")));
    // in memory, the name only tells the format
    let mut fs = FileStorage::new(".yaml", FileStorage_Mode::WRITE as i32 | FileStorage_Mode::MEMORY as i32, "")?;
    fs.write_i32("image_width", size("image_width", c.width)?)?;
    fs.write_i32("image_height", size("image_height", c.height)?)?;
    fs.write_mat("camera_matrix", &k)?;
    fs.write_mat("distortion_coefficients", &dist)?;
    Ok(fs.release_and_get_string()?)
}

/// ROS camera_info YAML text (plumb_bob).
pub fn ros_yaml(c: &Intrinsics, camera_name: &str) -> String {
    let [fx, fy, cx, cy] = c.k;
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:.10e}")).collect::<Vec<_>>().join(", ");
    format!(
        "image_width: {}\nimage_height: {}\ncamera_name: {camera_name}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{}]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: [{}]\n",
        c.width,
        c.height,
        list(&[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]),
        list(&c.dist),
        list(&[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_formats_round_trip() {
        let c = Intrinsics { width: 640, height: 480, k: [701.5, 699.25, 321.125, 239.5], dist: [-0.21, 0.05, 0.001, -0.0007, 0.002] };
        let dir = tempfile::tempdir().unwrap();
        for (name, text) in [("cv.yaml", opencv_yaml(&c).unwrap()), ("ros.yaml", ros_yaml(&c, "cam"))] {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            let back = read_yaml(&p).unwrap();
            assert_eq!(back.width, 640);
            for (a, b) in back.k.iter().chain(&back.dist).zip(c.k.iter().chain(&c.dist)) {
                assert!((a - b).abs() < 1e-9, "{name}: {a} vs {b}");
            }
        }
        let p = dir.path().join("bad.yaml");
        std::fs::write(&p, "image_width: 640\n").unwrap();
        assert!(read_yaml(&p).unwrap_err().to_string().contains("camera_matrix"));
    }

    #[test]
    fn the_opencv_file_is_opencv_s_own() {
        let c = Intrinsics { width: 640, height: 480, k: [701.5, 699.25, 321.125, 239.5], dist: [-0.21, 0.05, 0.001, -0.0007, 0.002] };
        let text = opencv_yaml(&c).unwrap();
        assert!(text.starts_with("%YAML:1.0\n---\n"), "{text}");
        for key in ["image_width: 640", "image_height: 480", "camera_matrix: !!opencv-matrix", "distortion_coefficients: !!opencv-matrix", "dt: d"] {
            assert!(text.contains(key), "{key} in {text}");
        }
    }

    #[test]
    fn nonsense_intrinsics_name_their_field() {
        let dir = tempfile::tempdir().unwrap();
        let good = Intrinsics { width: 640, height: 480, k: [700.0, 700.0, 320.0, 240.0], dist: [0.0; 5] };
        let p = dir.path().join("neg.yaml");
        std::fs::write(&p, opencv_yaml(&good).unwrap().replace("image_width: 640", "image_width: -320")).unwrap();
        let e = read_yaml(&p).unwrap_err().to_string();
        assert!(e.contains("`image_width` = -320") && e.contains("neg.yaml"), "{e}");
        let mut nan = good.clone();
        nan.k[0] = f64::NAN;
        assert!(nan.validate("x").unwrap_err().to_string().contains("`fx` = NaN"));
        let mut wide = good;
        wide.width = 4_294_966_976;
        assert!(wide.validate("x").is_err());
    }
}
