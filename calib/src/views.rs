//! Which views of a board to calibrate from: sharp ones, one per pose,
//! spread over the image.

use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;

use crate::camera::{distinct_poses, View, SAME_POSE_PX};
use crate::Result;

/// Sharpness of a view: the variance of its Laplacian.
pub fn sharpness(m: &Mat) -> Result<f64> {
    let mut lap = Mat::default();
    opencv::imgproc::laplacian(m, &mut lap, opencv::core::CV_64F, 1, 1.0, 0.0, opencv::core::BORDER_DEFAULT)?;
    let (mut mean, mut std) = (Mat::default(), Mat::default());
    opencv::core::mean_std_dev(&lap, &mut mean, &mut std, &opencv::core::no_array())?;
    Ok(std.at::<f64>(0).map(|s| s * s).unwrap_or(0.0))
}

/// A candidate view: its name (a file, a frame), the board's corners and
/// the image's [`sharpness`].
#[derive(Debug, Clone)]
pub struct Candidate {
    /// What the view is called in messages.
    pub name: String,
    /// The board's points and their image corners.
    pub view: View,
    /// The image's sharpness.
    pub sharpness: f64,
}

/// What view selection kept and dropped.
#[derive(Debug, Clone)]
pub struct Picked {
    /// The views kept (name, view), in input order.
    pub views: Vec<(String, View)>,
    /// Dropped as blurry.
    pub blurry: usize,
    /// Dropped as a pose already seen.
    pub same_pose: usize,
}

/// From candidate views with a board: drops the blurry ones (sharpness under
/// half the median; only with `drop_blurry`), then the views of a pose
/// already seen (the sharpest view of each pose stays: a board held still
/// for many frames is one view, not many), and keeps up to `max` of the
/// rest spread over the image: greedy farthest-point selection on the
/// board's centre and apparent size.
pub fn pick_views(mut views: Vec<Candidate>, max: usize, w: u32, h: u32, drop_blurry: bool) -> Picked {
    if views.is_empty() {
        return Picked { views: Vec::new(), blurry: 0, same_pose: 0 };
    }
    let before = views.len();
    if drop_blurry {
        let mut sharp: Vec<f64> = views.iter().map(|v| v.sharpness).collect();
        sharp.sort_by(f64::total_cmp);
        let median = sharp[sharp.len() / 2];
        views.retain(|v| v.sharpness >= 0.5 * median);
    }
    let blurry = before - views.len();
    // the sharpest first, so that each pose keeps its sharpest view; then
    // back in input order
    let mut order: Vec<usize> = (0..views.len()).collect();
    order.sort_by(|&a, &b| views[b].sharpness.total_cmp(&views[a].sharpness));
    let by_sharpness: Vec<&View> = order.iter().map(|&i| &views[i].view).collect();
    let mut keep: Vec<usize> = distinct_poses(&by_sharpness, SAME_POSE_PX).into_iter().map(|k| order[k]).collect();
    keep.sort();
    let same_pose = views.len() - keep.len();
    let views: Vec<Candidate> = keep.into_iter().map(|i| views[i].clone()).collect();
    let feature = |c: &Vector<Point2f>| {
        let n = c.len().max(1) as f64;
        let (mx, my) = c.iter().fold((0.0, 0.0), |a, p| (a.0 + p.x as f64 / n, a.1 + p.y as f64 / n));
        let spread = c.iter().map(|p| ((p.x as f64 - mx).powi(2) + (p.y as f64 - my).powi(2)).sqrt()).sum::<f64>() / n;
        [mx / w as f64, my / h as f64, spread / w as f64]
    };
    let feats: Vec<[f64; 3]> = views.iter().map(|v| feature(&v.view.1)).collect();
    let mut chosen = vec![0usize];
    while chosen.len() < max.min(views.len()) {
        let next = (0..views.len())
            .filter(|i| !chosen.contains(i))
            .max_by(|&a, &b| {
                let d = |i: usize| chosen.iter().map(|&j| (0..3).map(|k| (feats[i][k] - feats[j][k]).powi(2)).sum::<f64>()).fold(f64::INFINITY, f64::min);
                d(a).total_cmp(&d(b))
            });
        match next {
            Some(i) => chosen.push(i),
            None => break,
        }
    }
    chosen.sort();
    Picked { views: chosen.into_iter().map(|i| (views[i].name.clone(), views[i].view.clone())).collect(), blurry, same_pose }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::Point3f;

    /// A 3×2 grid of corners 40 px apart, its top-left corner at (x, y).
    fn view(x: f32, y: f32) -> View {
        let obj: Vector<Point3f> = (0..6).map(|i| Point3f::new((i % 3) as f32 * 0.03, (i / 3) as f32 * 0.03, 0.0)).collect();
        let img: Vector<Point2f> = (0..6).map(|i| Point2f::new(x + (i % 3) as f32 * 40.0, y + (i / 3) as f32 * 40.0)).collect();
        (obj, img)
    }

    fn candidate(name: &str, x: f32, sharpness: f64) -> Candidate {
        Candidate { name: name.into(), view: view(x, 100.0), sharpness }
    }

    #[test]
    fn blurry_views_and_repeated_poses_are_dropped_and_the_sharpest_of_a_pose_kept() {
        let all = vec![candidate("a", 50.0, 10.0), candidate("b", 50.0, 12.0), candidate("c", 300.0, 11.0), candidate("d", 500.0, 2.0)];
        let picked = pick_views(all.clone(), usize::MAX, 640, 480, true);
        let names: Vec<&str> = picked.views.iter().map(|v| v.0.as_str()).collect();
        assert_eq!((names, picked.blurry, picked.same_pose), (vec!["b", "c"], 1, 1));
        // a folder's views keep the blurry one
        let picked = pick_views(all, usize::MAX, 640, 480, false);
        assert_eq!((picked.views.len(), picked.blurry, picked.same_pose), (3, 0, 1));
    }

    #[test]
    fn at_most_max_views_are_kept_spread_over_the_image() {
        let all: Vec<Candidate> = (0..5).map(|k| candidate(&format!("v{k}"), 20.0 + 100.0 * k as f32, 10.0)).collect();
        let picked = pick_views(all, 2, 640, 480, false);
        let names: Vec<&str> = picked.views.iter().map(|v| v.0.as_str()).collect();
        // the first, then the one farthest from it
        assert_eq!(names, vec!["v0", "v4"]);
        assert!(pick_views(Vec::new(), 3, 640, 480, true).views.is_empty());
    }
}
