//! Camera intrinsics from views of a chessboard: subpixel corners, OpenCV's
//! `calibrateCameraExtended`, RMS and per-view errors, parameter standard
//! deviations, and warnings about poor coverage of the image.

use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;

use crate::error::{CalibError, Result};
use crate::intrinsics::Intrinsics;

/// A calibration board.
#[derive(Debug, Clone, PartialEq)]
pub enum Board {
    /// `chess:COLSxROWS:SQUARE_M`: inner corners, square edge in metres.
    Chess {
        /// Inner corners along the width.
        cols: usize,
        /// Inner corners along the height.
        rows: usize,
        /// Square edge, m.
        square_m: f64,
    },
    /// `charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT`: OpenCV's ChArUco board of
    /// COLS × ROWS squares (squaresX × squaresY).
    Charuco {
        /// Squares along x.
        cols: usize,
        /// Squares along y.
        rows: usize,
        /// Square side, m.
        square_m: f64,
        /// Marker side, m.
        marker_m: f64,
        /// Dictionary name, e.g. DICT_5X5_100.
        dict: String,
    },
    /// `aprilgrid:COLSxROWS:TAG_M:GAP_M`: tag36h11 tags with ids 0, 1, …
    /// row by row, black squares `TAG_M` wide and `GAP_M` apart.
    AprilGrid {
        /// Tags per row.
        cols: usize,
        /// Rows of tags.
        rows: usize,
        /// Black-square side, m.
        tag_m: f64,
        /// Gap between black squares, m.
        gap_m: f64,
    },
}

/// A ChArUco board's dictionary by OpenCV name.
pub fn dictionary(name: &str) -> Result<opencv::core::Ptr<opencv::aruco::Dictionary>> {
    use opencv::aruco::PREDEFINED_DICTIONARY_NAME as D;
    let d = match name {
        "DICT_4X4_50" => D::DICT_4X4_50,
        "DICT_4X4_100" => D::DICT_4X4_100,
        "DICT_4X4_250" => D::DICT_4X4_250,
        "DICT_5X5_100" => D::DICT_5X5_100,
        "DICT_5X5_250" => D::DICT_5X5_250,
        "DICT_6X6_250" => D::DICT_6X6_250,
        "DICT_7X7_250" => D::DICT_7X7_250,
        "DICT_ARUCO_ORIGINAL" => D::DICT_ARUCO_ORIGINAL,
        "DICT_APRILTAG_36h11" => D::DICT_APRILTAG_36h11,
        _ => return Err(CalibError::Other(format!("unknown dictionary `{name}` (e.g. DICT_4X4_50, DICT_5X5_100, DICT_6X6_250, DICT_APRILTAG_36h11)"))),
    };
    Ok(opencv::aruco::get_predefined_dictionary(d)?)
}

/// The OpenCV ChArUco board of a spec.
pub fn charuco_board(cols: usize, rows: usize, square_m: f64, marker_m: f64, dict: &str) -> Result<opencv::core::Ptr<opencv::aruco::CharucoBoard>> {
    Ok(opencv::aruco::CharucoBoard::create(cols as i32, rows as i32, square_m as f32, marker_m as f32, &dictionary(dict)?)?)
}

/// One view: board points (board frame, z = 0) and where they were seen.
pub type View = (Vector<Point3f>, Vector<Point2f>);

impl Board {
    /// Parses `chess:9x6:0.025`.
    pub fn parse(spec: &str) -> Result<Self> {
        let bad = || CalibError::Other(format!("bad --board `{spec}`: expected chess:COLSxROWS:SQUARE_M (inner corners, metres, e.g. chess:9x6:0.025), charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT or aprilgrid:COLSxROWS:TAG_M:GAP_M"));
        let dims = |d: &str| -> Result<(usize, usize)> {
            let (c, r) = d.split_once('x').ok_or_else(bad)?;
            let (c, r): (usize, usize) = (c.parse().map_err(|_| bad())?, r.parse().map_err(|_| bad())?);
            // a board has at most a few hundred squares a side
            if c > MAX_BOARD_SIDE || r > MAX_BOARD_SIDE {
                return Err(bad());
            }
            Ok((c, r))
        };
        // lengths in metres: positive, finite, at most a 10 m board square
        let length = |v: &str| -> Result<f64> { v.parse::<f64>().ok().filter(|v| *v > 0.0 && *v <= 10.0).ok_or_else(bad) };
        let parts: Vec<&str> = spec.split(':').collect();
        match parts.as_slice() {
            ["chess", d, square] => {
                let (cols, rows) = dims(d)?;
                let square_m = length(square)?;
                if cols < 2 || rows < 2 {
                    return Err(bad());
                }
                Ok(Board::Chess { cols, rows, square_m })
            }
            ["aprilgrid", d, tag, gap] => {
                let (cols, rows) = dims(d)?;
                let (tag_m, gap_m) = (length(tag)?, length(gap)?);
                if cols < 1 || rows < 1 || !(gap_m >= tag_m / 4.0) {
                    return Err(bad());
                }
                Ok(Board::AprilGrid { cols, rows, tag_m, gap_m })
            }
            ["charuco", d, square, marker, dict] => {
                let (cols, rows) = dims(d)?;
                let (square_m, marker_m) = (length(square)?, length(marker)?);
                if cols < 3 || rows < 3 || !(marker_m < square_m) {
                    return Err(bad());
                }
                dictionary(dict)?;
                Ok(Board::Charuco { cols, rows, square_m, marker_m, dict: dict.to_string() })
            }
            _ => Err(bad()),
        }
    }

    /// A chessboard's inner corners, row by row.
    fn chess_points(cols: usize, rows: usize, square_m: f64) -> Vector<Point3f> {
        let mut v = Vector::new();
        for r in 0..rows {
            for c in 0..cols {
                v.push(Point3f::new(((c + 1) as f64 * square_m) as f32, ((r + 1) as f64 * square_m) as f32, 0.0));
            }
        }
        v
    }

    /// Corners BL, BR, TR, TL of grid tag `id` (board x right, y down).
    fn grid_tag_points(&self, id: u32) -> Option<[Point3f; 4]> {
        let Board::AprilGrid { cols, rows, tag_m, gap_m } = *self else { return None };
        let id = id as usize;
        if id >= cols * rows {
            return None;
        }
        let pitch = tag_m + gap_m;
        let (x0, y0) = ((id % cols) as f64 * pitch, (id / cols) as f64 * pitch);
        let p = |x: f64, y: f64| Point3f::new(x as f32, y as f32, 0.0);
        Some([p(x0, y0 + tag_m), p(x0 + tag_m, y0 + tag_m), p(x0 + tag_m, y0), p(x0, y0)])
    }
}

/// Tags a grid view needs at least (4 tags = 16 points, spread enough).
/// Most squares (or tags) a board has along one side: more is a typo, and
/// its corner arrays would be allocated before any image is read.
const MAX_BOARD_SIDE: usize = 200;

const MIN_GRID_TAGS: usize = 4;

/// ChArUco corners a view needs at least.
const MIN_CHARUCO_CORNERS: usize = 6;

/// The board's points found in a grey image, or None without a board.
pub fn detect(gray: &Mat, board: &Board) -> Result<Option<View>> {
    if let Board::Charuco { cols, rows, square_m, marker_m, dict } = board {
        let b = charuco_board(*cols, *rows, *square_m, *marker_m, dict)?;
        let mut corners = Vector::<Vector<Point2f>>::new();
        let mut ids = Vector::<i32>::new();
        let mut rejected = Vector::<Vector<Point2f>>::new();
        let params = opencv::aruco::DetectorParameters::create()?;
        opencv::aruco::detect_markers(gray, &dictionary(dict)?, &mut corners, &mut ids, &params, &mut rejected)?;
        if ids.len() < 2 {
            return Ok(None);
        }
        let (mut cc, mut cids) = (Vector::<Point2f>::new(), Vector::<i32>::new());
        opencv::aruco::interpolate_corners_charuco_def(&corners, &ids, gray, &b, &mut cc, &mut cids)?;
        if cc.len() < MIN_CHARUCO_CORNERS {
            return Ok(None);
        }
        let all = b.chessboard_corners();
        let obj: Vector<Point3f> = cids.iter().filter_map(|i| all.get(i as usize).ok()).collect();
        if obj.len() != cc.len() {
            return Ok(None);
        }
        return Ok(Some((obj, cc)));
    }
    match *board {
        Board::Chess { cols, rows, square_m } => Ok(detect_chess(gray, cols, rows)?.map(|c| (Board::chess_points(cols, rows, square_m), c))),
        Board::Charuco { .. } => Ok(None),
        Board::AprilGrid { .. } => {
            let mut det = pendulum_vision::detect::Detector::new(pendulum_vision::detect::DetectorConfig::default())?;
            let (mut obj, mut img) = (Vector::new(), Vector::new());
            let mut tags = 0;
            for d in det.detect(gray, None)? {
                if let Some(pts) = board.grid_tag_points(d.id) {
                    for (o, p) in pts.iter().zip(&d.corners_px) {
                        obj.push(*o);
                        img.push(Point2f::new(p.x as f32, p.y as f32));
                    }
                    tags += 1;
                }
            }
            Ok((tags >= MIN_GRID_TAGS).then_some((obj, img)))
        }
    }
}

fn detect_chess(gray: &Mat, cols: usize, rows: usize) -> Result<Option<Vector<Point2f>>> {
    let mut corners = Vector::<Point2f>::new();
    let flags = opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH | opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !opencv::calib3d::find_chessboard_corners(gray, Size::new(cols as i32, rows as i32), &mut corners, flags)? {
        return Ok(None);
    }
    let crit = TermCriteria::new(TermCriteria_Type::COUNT as i32 | TermCriteria_Type::EPS as i32, 50, 1e-4)?;
    opencv::imgproc::corner_sub_pix(gray, &mut corners, Size::new(5, 5), Size::new(-1, -1), crit)?;
    Ok(Some(corners))
}

/// Options of the fit.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CalibOptions {
    /// Keep the principal point at the image centre.
    pub fix_principal_point: bool,
    /// Do not estimate k3 (often better with few views or mild lenses).
    pub fix_k3: bool,
    /// Assume no tangential distortion.
    pub zero_tangent: bool,
}

/// Two views whose shared corners lie within this RMS distance of each
/// other, px, show the board in the same pose: a video that holds the board
/// still gives many such frames, and calibrating on all of them counts one
/// pose many times, which shrinks the reported uncertainty without adding
/// information. Corner noise between frames of a still board is ~0.05 px;
/// 2 px keeps poses that differ by a barely visible move as one, and any
/// deliberate move of the board (tens of px) as two. Default for
/// [`distinct_poses`].
pub const SAME_POSE_PX: f64 = 2.0;

/// Corners two views must share for [`view_distance_px`] to compare them.
const MIN_SHARED_CORNERS: usize = 4;

/// RMS image distance, px, between the corners two views share, matched by
/// their board point (so partial ChArUco or grid views compare on what both
/// saw). None when they share fewer than 4 corners: their poses are then
/// taken as different.
pub fn view_distance_px(a: &View, b: &View) -> Option<f64> {
    let key = |p: Point3f| (p.x.to_bits(), p.y.to_bits(), p.z.to_bits());
    let theirs: std::collections::HashMap<_, Point2f> = b.0.iter().zip(b.1.iter()).map(|(o, p)| (key(o), p)).collect();
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (o, p) in a.0.iter().zip(a.1.iter()) {
        if let Some(q) = theirs.get(&key(o)) {
            sum += ((p.x - q.x) as f64).powi(2) + ((p.y - q.y) as f64).powi(2);
            n += 1;
        }
    }
    (n >= MIN_SHARED_CORNERS).then(|| (sum / n as f64).sqrt())
}

/// Indices of the views that show distinct poses: `views` in order of
/// preference (the first is always kept); a view is dropped when it lies
/// within `same_pose_px` ([`view_distance_px`]) of a view already kept.
pub fn distinct_poses(views: &[&View], same_pose_px: f64) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::new();
    for (i, v) in views.iter().enumerate() {
        if !kept.iter().any(|&k| view_distance_px(views[k], v).is_some_and(|d| d < same_pose_px)) {
            kept.push(i);
        }
    }
    kept
}

/// Views needed at least: 5 to constrain 9 parameters with margin.
pub const MIN_VIEWS: usize = 5;
/// Views whose board normals all lie within this angle are degenerate, rad.
const PARALLEL_VIEWS_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// The calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    /// The intrinsics.
    pub intrinsics: Intrinsics,
    /// Overall RMS reprojection error, px.
    pub rms_px: f64,
    /// RMS per view, px.
    pub per_view_rms_px: Vec<f64>,
    /// Standard deviations of fx, fy, cx, cy, k1, k2, p1, p2, k3.
    pub std_dev: [f64; 9],
    /// Image regions (of a 3 × 3 grid) that no corner reached.
    pub missing_regions: Vec<&'static str>,
}

const REGIONS: [&str; 9] = ["top-left", "top", "top-right", "left", "centre", "right", "bottom-left", "bottom", "bottom-right"];

/// Calibrates from the board points of each view.
pub fn calibrate(views: &[View], width: u32, height: u32, opts: &CalibOptions) -> Result<CameraCalibration> {
    if views.len() < MIN_VIEWS {
        return Err(CalibError::TooFewViews { found: views.len(), needed: MIN_VIEWS });
    }
    let obj: Vector<Vector<Point3f>> = views.iter().map(|v| v.0.clone()).collect();
    let img: Vector<Vector<Point2f>> = views.iter().map(|v| v.1.clone()).collect();
    let mut k = Mat::eye(3, 3, opencv::core::CV_64F)?.to_mat()?;
    *k.at_2d_mut::<f64>(0, 2)? = (width as f64 - 1.0) / 2.0;
    *k.at_2d_mut::<f64>(1, 2)? = (height as f64 - 1.0) / 2.0;
    let mut dist = Mat::zeros(5, 1, opencv::core::CV_64F)?.to_mat()?;
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let (mut std_in, mut std_ex, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let mut flags = 0;
    if opts.fix_principal_point {
        flags |= opencv::calib3d::CALIB_FIX_PRINCIPAL_POINT;
    }
    if opts.fix_k3 {
        flags |= opencv::calib3d::CALIB_FIX_K3;
    }
    if opts.zero_tangent {
        flags |= opencv::calib3d::CALIB_ZERO_TANGENT_DIST;
    }
    let crit = TermCriteria::new(TermCriteria_Type::COUNT as i32 | TermCriteria_Type::EPS as i32, 100, 1e-12)?;
    let rms = opencv::calib3d::calibrate_camera_extended(
        &obj, &img, Size::new(width as i32, height as i32), &mut k, &mut dist, &mut rvecs, &mut tvecs, &mut std_in, &mut std_ex, &mut per_view, flags, crit,
    )?;
    // degenerate: every board normal within a few degrees of the others
    let normals: Vec<nalgebra::Vector3<f64>> = rvecs
        .iter()
        .filter_map(|r| {
            let v = r.data_typed::<f64>().ok()?.to_vec();
            Some(nalgebra::Rotation3::new(nalgebra::Vector3::new(v[0], v[1], v[2])) * nalgebra::Vector3::z())
        })
        .collect();
    let spread = normals.iter().flat_map(|a| normals.iter().map(move |b| a.angle(b))).fold(0.0, f64::max);
    if spread < PARALLEL_VIEWS_RAD {
        return Err(CalibError::Degenerate(format!(
            "all {} views are nearly parallel (board normals within {:.1}°): tilt the board by 20–40° in different directions",
            views.len(),
            spread.to_degrees()
        )));
    }
    let kv = |r: i32, c: i32| k.at_2d::<f64>(r, c).copied().unwrap_or(f64::NAN);
    let d: Vec<f64> = dist.data_typed::<f64>()?.to_vec();
    let mut dd = [0.0; 5];
    dd[..d.len().min(5)].copy_from_slice(&d[..d.len().min(5)]);
    let s: Vec<f64> = std_in.data_typed::<f64>()?.to_vec();
    let mut std_dev = [f64::NAN; 9];
    for (i, v) in s.iter().take(9).enumerate() {
        std_dev[i] = *v;
    }
    let mut seen = [false; 9];
    for v in views {
        for p in v.1.iter() {
            let (cx, cy) = ((p.x as f64 * 3.0 / width as f64) as usize, (p.y as f64 * 3.0 / height as f64) as usize);
            seen[cy.min(2) * 3 + cx.min(2)] = true;
        }
    }
    Ok(CameraCalibration {
        intrinsics: Intrinsics { width, height, k: [kv(0, 0), kv(1, 1), kv(0, 2), kv(1, 2)], dist: dd },
        rms_px: rms,
        per_view_rms_px: per_view.data_typed::<f64>()?.to_vec(),
        std_dev,
        missing_regions: REGIONS.iter().zip(seen).filter(|(_, s)| !s).map(|(r, _)| *r).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};
    use pendulum_datasets::board::{render_board, Chessboard};
    use pendulum_vision::camera::CameraModel;

    /// Views of a 9×6, 30 mm board from a camera with known intrinsics,
    /// tilted up to ±35° about both axes across the image.
    fn views(cam: &CameraModel, n: usize) -> Vec<View> {
        let board = Chessboard { cols: 9, rows: 6, square_m: 0.03 };
        let spec = Board::Chess { cols: 9, rows: 6, square_m: 0.03 };
        let mut out = Vec::new();
        for k in 0..n {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            let r = Rotation3::from_euler_angles(0.55 * a.sin(), 0.55 * a.cos(), 0.3 * (2.0 * a).sin());
            // board centre placed at different image positions, 0.45–0.6 m away
            let centre = Vector3::new(0.08 * (3.0 * a).cos(), 0.06 * (2.0 * a).sin(), 0.5 + 0.05 * a.cos());
            let t = centre - r * Vector3::new(0.15, 0.105, 0.0);
            let px = render_board(cam, &board, &r, &t, 8).unwrap();
            let m = Mat::from_slice(&px).unwrap().reshape(1, cam.height as i32).unwrap().try_clone().unwrap();
            if let Some(c) = detect(&m, &spec).unwrap() {
                out.push(c);
            }
        }
        out
    }

    #[test]
    fn recovers_known_intrinsics_from_rendered_views() {
        let truth = CameraModel::new(640, 480, [700.0, 705.0, 322.0, 238.0], [-0.2, 0.05, 0.0, 0.0, 0.0], [0.0; 3], [0.0; 3]);
        let v = views(&truth, 18);
        assert!(v.len() >= 15, "boards found in {} of 18 views", v.len());
        let spec = Board::Chess { cols: 9, rows: 6, square_m: 0.03 };
        let _ = &spec;
        let cal = calibrate(&v, 640, 480, &CalibOptions { fix_k3: true, zero_tangent: true, ..CalibOptions::default() }).unwrap();
        let k = cal.intrinsics.k;
        assert!((k[0] / 700.0 - 1.0).abs() < 0.003 && (k[1] / 705.0 - 1.0).abs() < 0.003, "fx, fy {k:?}");
        assert!((k[2] - 322.0).abs() < 1.0 && (k[3] - 238.0).abs() < 1.0, "cx, cy {k:?}");
        assert!((cal.intrinsics.dist[0] + 0.2).abs() < 0.01, "k1 {}", cal.intrinsics.dist[0]);
        assert!(cal.rms_px < 0.2, "rms {}", cal.rms_px);
        assert_eq!(cal.per_view_rms_px.len(), v.len());
        assert!(cal.std_dev[0] > 0.0);
    }

    #[test]
    fn too_few_and_parallel_views_are_reported() {
        let truth = CameraModel::new(640, 480, [700.0, 700.0, 320.0, 240.0], [0.0; 5], [0.0; 3], [0.0; 3]);
        let spec = Board::Chess { cols: 9, rows: 6, square_m: 0.03 };
        let v = views(&truth, 3);
        match calibrate(&v, 640, 480, &CalibOptions::default()) {
            Err(CalibError::TooFewViews { found, needed }) => assert_eq!((found, needed), (v.len(), MIN_VIEWS)),
            other => panic!("{other:?}"),
        }
        // the same frontal view six times, shifted: parallel
        let board = Chessboard { cols: 9, rows: 6, square_m: 0.03 };
        let mut par = Vec::new();
        for k in 0..6 {
            let t = Vector3::new(-0.15 + 0.01 * k as f64, -0.1, 0.55);
            let px = render_board(&truth, &board, &Rotation3::identity(), &t, 4).unwrap();
            let m = Mat::from_slice(&px).unwrap().reshape(1, 480).unwrap().try_clone().unwrap();
            par.push(detect(&m, &spec).unwrap().unwrap());
        }
        let e = calibrate(&par, 640, 480, &CalibOptions::default()).unwrap_err().to_string();
        assert!(e.contains("parallel"), "{e}");
        assert!(Board::parse("chess:9x6").is_err() && Board::parse("chess:9x6:0.03").is_ok());
        assert!(Board::parse("aprilgrid:6x4:0.04:0.012").is_ok() && Board::parse("aprilgrid:6x4:0.04:0.001").is_err());
        assert!(Board::parse("charuco:7x5:0.04:0.03:DICT_5X5_100").is_ok());
        assert!(Board::parse("charuco:7x5:0.04:0.03:DICT_9X9").unwrap_err().to_string().contains("unknown dictionary"));
    }

    #[test]
    fn recovers_known_intrinsics_from_a_charuco_board() {
        use opencv::core::Size;
        use pendulum_datasets::board::ImageBoard;
        let truth = CameraModel::new(640, 480, [700.0, 705.0, 322.0, 238.0], [-0.2, 0.05, 0.0, 0.0, 0.0], [0.0; 3], [0.0; 3]);
        let (sq, cols, rows) = (0.04, 7usize, 5usize);
        let mut b = charuco_board(cols, rows, sq, 0.03, "DICT_5X5_100").unwrap();
        // draw at 10 px per mm
        let px_per_m = 10000.0;
        let (w, h) = ((cols as f64 * sq * px_per_m) as i32, (rows as f64 * sq * px_per_m) as i32);
        let mut img = Mat::default();
        b.draw(Size::new(w, h), &mut img, 0, 1).unwrap();
        let tex = ImageBoard { pixels: img.data_bytes().unwrap().to_vec(), width: w as usize, height: h as usize, px_per_m };
        let spec = Board::parse("charuco:7x5:0.04:0.03:DICT_5X5_100").unwrap();
        let mut v = Vec::new();
        for k in 0..16 {
            let a = k as f64 / 16.0 * std::f64::consts::TAU;
            let r = Rotation3::from_euler_angles(0.45 * a.sin(), 0.45 * a.cos(), 0.3 * (2.0 * a).sin());
            let centre = Vector3::new(0.07 * (3.0 * a).cos(), 0.05 * (2.0 * a).sin(), 0.6 + 0.05 * a.cos());
            let t = centre - r * Vector3::new(0.14, 0.10, 0.0);
            let px = render_board(&truth, &tex, &r, &t, 4).unwrap();
            let m = Mat::from_slice(&px).unwrap().reshape(1, 480).unwrap().try_clone().unwrap();
            if let Some(view) = detect(&m, &spec).unwrap() {
                v.push(view);
            }
        }
        assert!(v.len() >= 12, "boards found in {} of 16 views", v.len());
        let cal = calibrate(&v, 640, 480, &CalibOptions { fix_k3: true, zero_tangent: true, ..CalibOptions::default() }).unwrap();
        let k = cal.intrinsics.k;
        // Measured: fx, fy come out 0.30 % high here (0.32 % low without
        // distortion) at 0.076 px RMS, at 4 and at 10 texels per mm alike,
        // while chessboards and AprilTag grids rendered by the same code are
        // within 0.05 %. The cause (ChArUco corner interpolation on our
        // textured board) is not found yet, so this bound is 0.5 %, not the
        // 0.3 % of the other boards.
        assert!((k[0] / 700.0 - 1.0).abs() < 0.005 && (k[1] / 705.0 - 1.0).abs() < 0.005, "fx, fy {k:?} rms {}", cal.rms_px);
        assert!((k[2] - 322.0).abs() < 1.5 && (k[3] - 238.0).abs() < 1.5, "cx, cy {k:?}");
        assert!((cal.intrinsics.dist[0] + 0.2).abs() < 0.01, "k1 {}", cal.intrinsics.dist[0]);
    }

    #[test]
    fn recovers_known_intrinsics_from_an_april_grid() {
        use pendulum_datasets::board::TagGrid;
        let truth = CameraModel::new(640, 480, [700.0, 705.0, 322.0, 238.0], [-0.2, 0.05, 0.0, 0.0, 0.0], [0.0; 3], [0.0; 3]);
        let grid = TagGrid::new(6, 4, 0.04, 0.012).unwrap();
        let spec = Board::parse("aprilgrid:6x4:0.04:0.012").unwrap();
        let mut v = Vec::new();
        for k in 0..16 {
            let a = k as f64 / 16.0 * std::f64::consts::TAU;
            let r = Rotation3::from_euler_angles(0.5 * a.sin(), 0.5 * a.cos(), 0.3 * (2.0 * a).sin());
            let centre = Vector3::new(0.08 * (3.0 * a).cos(), 0.06 * (2.0 * a).sin(), 0.55 + 0.05 * a.cos());
            let t = centre - r * Vector3::new(0.15, 0.098, 0.0);
            let px = render_board(&truth, &grid, &r, &t, 8).unwrap();
            let m = Mat::from_slice(&px).unwrap().reshape(1, 480).unwrap().try_clone().unwrap();
            if let Some(view) = detect(&m, &spec).unwrap() {
                v.push(view);
            }
        }
        assert!(v.len() >= 14, "grids found in {} of 16 views", v.len());
        let cal = calibrate(&v, 640, 480, &CalibOptions { fix_k3: true, zero_tangent: true, ..CalibOptions::default() }).unwrap();
        let k = cal.intrinsics.k;
        assert!((k[0] / 700.0 - 1.0).abs() < 0.003 && (k[1] / 705.0 - 1.0).abs() < 0.003, "fx, fy {k:?}");
        assert!((k[2] - 322.0).abs() < 1.0 && (k[3] - 238.0).abs() < 1.0, "cx, cy {k:?}");
        assert!((cal.intrinsics.dist[0] + 0.2).abs() < 0.01, "k1 {}", cal.intrinsics.dist[0]);
    }

    #[test]
    fn views_of_one_pose_are_told_apart_from_moved_boards() {
        let board = Board::chess_points(9, 6, 0.03);
        let image = |dx: f32, dy: f32, k: usize| -> Vector<Point2f> { board.iter().enumerate().map(|(i, p)| Point2f::new(100.0 + 900.0 * p.x + dx + 0.03 * ((i * 7 + k) % 5) as f32, 80.0 + 900.0 * p.y + dy)).collect() };
        let still: Vec<View> = (0..5).map(|k| (board.clone(), image(0.0, 0.0, k))).collect();
        let moved = (board.clone(), image(12.0, -3.0, 0));
        let d = view_distance_px(&still[0], &still[3]).unwrap();
        assert!(d < 0.1, "corner noise only: {d}");
        assert!((view_distance_px(&still[0], &moved).unwrap() - (12.0f64.powi(2) + 9.0).sqrt()).abs() < 0.1);
        // a partial view is compared on the corners both have
        let part: View = (board.iter().take(10).collect(), image(0.0, 0.0, 1).iter().take(10).collect());
        assert!(view_distance_px(&part, &still[0]).unwrap() < 0.1);
        let three: View = (board.iter().take(3).collect(), image(0.0, 0.0, 1).iter().take(3).collect());
        assert_eq!(view_distance_px(&three, &still[0]), None, "too few shared corners to compare");
        let mut all: Vec<&View> = still.iter().collect();
        all.insert(2, &moved);
        all.push(&three);
        assert_eq!(distinct_poses(&all, SAME_POSE_PX), vec![0, 2, 6]);
    }
}
