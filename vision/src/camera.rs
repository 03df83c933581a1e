//! The OpenCV pinhole camera with plumb_bob distortion, in nalgebra.
//!
//! Pixel coordinates follow OpenCV: integer (u, v) is the centre of pixel
//! (u, v); the pixel covers [u − ½, u + ½]. `X_c = R(rvec)·X_w + tvec`.

use nalgebra::{Matrix3, Point2, Point3, Rotation3, Vector2, Vector3};

/// Intrinsics, distortion and world→camera extrinsics.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// fx, fy, cx, cy in px.
    pub k: [f64; 4],
    /// k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    /// World→camera rotation.
    pub r_cam_world: Rotation3<f64>,
    /// World→camera translation, m.
    pub t_cam_world: Vector3<f64>,
}

/// Fixed-point iterations of the undistortion (OpenCV uses 5 by default;
/// 30 converges to ~1e-12 px for the distortions we render).
const UNDISTORT_ITERATIONS: usize = 30;

impl CameraModel {
    /// A camera from rig values (rvec is Rodrigues).
    pub fn new(width: u32, height: u32, k: [f64; 4], dist: [f64; 5], rvec: [f64; 3], tvec: [f64; 3]) -> Self {
        Self { width, height, k, dist, r_cam_world: Rotation3::new(Vector3::from(rvec)), t_cam_world: Vector3::from(tvec) }
    }

    /// The 3×3 camera matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        let [fx, fy, cx, cy] = self.k;
        Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
    }

    /// Camera centre in the world frame.
    pub fn centre_world(&self) -> Point3<f64> {
        Point3::from(-(self.r_cam_world.inverse() * self.t_cam_world))
    }

    /// Applies the distortion to normalised coordinates.
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)
    }

    /// Normalised, undistorted coordinates of a pixel (inverse of projection).
    pub fn undistort_pixel(&self, px: Point2<f64>) -> Vector2<f64> {
        let [fx, fy, cx, cy] = self.k;
        let d = Vector2::new((px.x - cx) / fx, (px.y - cy) / fy);
        if self.dist.iter().all(|c| *c == 0.0) {
            return d;
        }
        // Newton on distort(p) = d, started from d (converges in a few steps)
        let mut p = d;
        for _ in 0..UNDISTORT_ITERATIONS {
            let f = self.distort(p) - d;
            if f.norm() < 1e-15 {
                break;
            }
            let h = 1e-7;
            let jx = (self.distort(p + Vector2::new(h, 0.0)) - self.distort(p - Vector2::new(h, 0.0))) / (2.0 * h);
            let jy = (self.distort(p + Vector2::new(0.0, h)) - self.distort(p - Vector2::new(0.0, h))) / (2.0 * h);
            let j = nalgebra::Matrix2::from_columns(&[jx, jy]);
            match j.try_inverse() {
                Some(inv) => p -= inv * f,
                None => break,
            }
        }
        p
    }

    /// Projects a world point to pixels; None behind the camera.
    pub fn project(&self, p_world: &Point3<f64>) -> Option<Point2<f64>> {
        let pc = self.r_cam_world * p_world.coords + self.t_cam_world;
        if pc.z <= 0.0 {
            return None;
        }
        let d = self.distort(Vector2::new(pc.x / pc.z, pc.y / pc.z));
        let [fx, fy, cx, cy] = self.k;
        Some(Point2::new(fx * d.x + cx, fy * d.y + cy))
    }

    /// The world-frame ray (origin, unit direction) through a pixel.
    pub fn ray_world(&self, px: Point2<f64>) -> (Point3<f64>, Vector3<f64>) {
        let n = self.undistort_pixel(px);
        let dir_cam = Vector3::new(n.x, n.y, 1.0).normalize();
        (self.centre_world(), self.r_cam_world.inverse() * dir_cam)
    }

    /// Whether a pixel position lies inside the image area (pixel edges
    /// at −½ and width − ½).
    pub fn in_image(&self, p: &Point2<f64>) -> bool {
        p.x >= -0.5 && p.y >= -0.5 && p.x <= self.width as f64 - 0.5 && p.y <= self.height as f64 - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> CameraModel {
        CameraModel::new(640, 480, [700.0, 710.0, 320.0, 240.0], [-0.25, 0.08, 0.001, -0.0005, 0.0], [1.4, 0.2, -0.1], [0.05, 0.25, 1.0])
    }

    #[test]
    fn undistort_inverts_projection() {
        let c = cam();
        for (x, y) in [(0.0, 0.0), (0.1, -0.05), (-0.2, 0.3)] {
            let p = Point3::new(x, -0.005, y);
            let px = c.project(&p).unwrap();
            let (o, d) = c.ray_world(px);
            // the ray passes through the point
            let t = (p - o).dot(&d);
            assert!(((o + t * d) - p).norm() < 1e-9, "{px}");
        }
    }

    #[test]
    fn matches_opencv_project_points() {
        use opencv::core::{Mat, Point3d, Vector};
        use opencv::prelude::*;
        let c = cam();
        let pts: Vec<Point3<f64>> = (0..20).map(|i| Point3::new(-0.2 + 0.02 * i as f64, -0.005, 0.1 + 0.015 * i as f64)).collect();
        let obj: Vector<Point3d> = pts.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
        let rvec = Mat::from_slice(&[1.4f64, 0.2, -0.1]).unwrap().try_clone().unwrap();
        let tvec = Mat::from_slice(&[0.05f64, 0.25, 1.0]).unwrap().try_clone().unwrap();
        let k = Mat::from_slice_2d(&[[700.0f64, 0.0, 320.0], [0.0, 710.0, 240.0], [0.0, 0.0, 1.0]]).unwrap();
        let dist = Mat::from_slice(&c.dist).unwrap().try_clone().unwrap();
        let mut img = Vector::<opencv::core::Point2d>::new();
        opencv::calib3d::project_points_def(&obj, &rvec, &tvec, &k, &dist, &mut img).unwrap();
        for (p, q) in pts.iter().zip(img.iter()) {
            let ours = c.project(p).unwrap();
            assert!((ours.x - q.x).abs() < 1e-9 && (ours.y - q.y).abs() < 1e-9, "{ours} vs {q:?}");
        }
    }
}

/// World→camera (rvec, tvec) of a camera at `eye` looking at `target`,
/// with image-up as close to world +Z as possible (OpenCV frame: x right,
/// y down, z forward).
pub fn look_at(eye: Point3<f64>, target: Point3<f64>) -> ([f64; 3], [f64; 3]) {
    let z = (target - eye).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    // rows of R are the camera axes in world coordinates
    let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let rot = Rotation3::from_matrix_unchecked(r);
    let t = -(rot * eye.coords);
    let v = rot.scaled_axis();
    ([v.x, v.y, v.z], [t.x, t.y, t.z])
}

#[cfg(test)]
mod look_at_tests {
    use super::*;

    #[test]
    fn look_at_reproduces_the_example_rig() {
        // the example rig: rvec (π/2, 0, 0), tvec (0, 0.25, 1) puts the camera
        // at (0, −1, 0.25) looking along +Y
        let (rv, tv) = look_at(Point3::new(0.0, -1.0, 0.25), Point3::new(0.0, 0.0, 0.25));
        assert!((rv[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-9 && rv[1].abs() < 1e-9 && rv[2].abs() < 1e-9, "{rv:?}");
        assert!((tv[1] - 0.25).abs() < 1e-9 && (tv[2] - 1.0).abs() < 1e-9, "{tv:?}");
    }
}
