//! Where to look and what is there: the crops around the predicted tags
//! (or the whole frame), detection, edge tracking, refinement and
//! deblurring, and a gamma-encoded camera's pixels read in linear light.

use super::*;

/// A gamma-encoded camera's pixel values in linear light, 255·(v/255)^gamma:
/// exact, and rounded to 8 bits.
pub(super) struct LinearLight {
    pub(super) exact: [f64; 256],
    pub(super) rounded: [u8; 256],
}

impl LinearLight {
    pub(super) fn new(gamma: f64) -> Self {
        let exact: [f64; 256] = std::array::from_fn(|v| 255.0 * (v as f64 / 255.0).powf(gamma));
        let rounded = exact.map(|l| l.round().clamp(0.0, 255.0) as u8);
        Self { exact, rounded }
    }
}


impl Tracker {
    /// The x at which the rig's `dx` places cart tag `i` when the pivot is
    /// at `x`: its offset (learned so far, else 0) away.
    pub(super) fn cart_tag_x(&self, i: usize, x: f64) -> f64 {
        x - self.cart_offsets[i].estimate().map_or(0.0, |o| o.offset_m)
    }

    /// Crops around each predicted tag (printed area plus padding), merged
    /// where they overlap, clipped to the image.
    pub(super) fn rois(&self, theta: f64, x: f64, padding: f64) -> (Vec<Rect>, f64) {
        let mut smallest = f64::INFINITY;
        for t in &self.rig.tags {
            let c: Vec<_> = self.rig.rod_tag_corners(t, theta, x).iter().filter_map(|w| self.cam.project(w)).collect();
            if c.len() == 4 {
                smallest = smallest.min((c[1] - c[0]).norm().min((c[3] - c[0]).norm()));
            }
        }
        let margin = TAG36H11_TOTAL_CELLS as f64 / TAG36H11_BLACK_CELLS as f64;
        let mut quads: Vec<[Point2<f64>; 4]> = Vec::new();
        let mut push = |world: [nalgebra::Point3<f64>; 4]| {
            let px: Vec<_> = world.iter().filter_map(|w| self.cam.project(w)).collect();
            if px.len() == 4 {
                quads.push([px[0], px[1], px[2], px[3]]);
            }
        };
        for t in &self.rig.tags {
            push(self.rig.rod_tag_corners(&crate::rig::RodTag { size: t.size * margin, ..t.clone() }, theta, x));
        }
        // each cart tag is its offset away from where the rig puts it relative to the pivot
        for (i, t) in self.rig.cart_tags.iter().enumerate() {
            push(self.rig.cart_tag_corners(&crate::rig::CartTag { size: t.size * margin, ..t.clone() }, self.cart_tag_x(i, x)));
        }
        let (w, h) = (self.cam.width as f64, self.cam.height as f64);
        let mut boxes: Vec<[f64; 4]> = quads
            .iter()
            .map(|q| {
                let (x0, x1) = q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
                let (y0, y1) = q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
                let pad = padding * (x1 - x0).max(y1 - y0) + 2.0;
                [(x0 - pad).max(0.0), (y0 - pad).max(0.0), (x1 + pad).min(w), (y1 + pad).min(h)]
            })
            .filter(|b| b[2] > b[0] && b[3] > b[1])
            .collect();
        // merge overlapping boxes until none overlap
        let mut merged = true;
        while merged {
            merged = false;
            'outer: for i in 0..boxes.len() {
                for j in i + 1..boxes.len() {
                    let (a, b) = (boxes[i], boxes[j]);
                    if a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3] {
                        boxes[i] = [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])];
                        boxes.remove(j);
                        merged = true;
                        break 'outer;
                    }
                }
            }
        }
        (boxes.iter().map(|b| Rect::new(b[0] as i32, b[1] as i32, (b[2] - b[0]).ceil() as i32, (b[3] - b[1]).ceil() as i32)).collect(), smallest)
    }

    /// The rig's tags in the frame, and whether the whole frame was
    /// searched. Tags followed by their edges when they can be
    /// ([`Tracker::edge_tracked`]); otherwise the detector's
    /// ([`Tracker::detected`]), their corners then refined by their edges.
    pub(super) fn detect(&mut self, frame: &Frame, prediction: Option<(f64, f64)>) -> Result<(Vec<TagDetection>, bool)> {
        if self.cfg.roi && self.misses == 0 {
            if let Some(dets) = self.edge_tracked(frame) {
                self.edge_tracked_count += 1;
                return Ok((dets, false));
            }
        }
        let (dets, full_frame) = self.detected(frame, prediction)?;
        Ok((self.refined(frame, dets), full_frame))
    }

    /// The detector's tags, and whether the whole frame was searched.
    /// Crops around the predicted tags first; while they do not give every
    /// rod tag, the crops widen frame by frame and the whole frame
    /// (decimated) is searched on the first such frame and then every
    /// `lost_search_every` frames, so hidden tags cost a bounded time.
    pub(super) fn detected(&mut self, frame: &Frame, prediction: Option<(f64, f64)>) -> Result<(Vec<TagDetection>, bool)> {
        let expected = self.rig.tags.len();
        let rod_tags = |dets: &[TagDetection], rig: &Rig| dets.iter().filter(|d| rig.tags.iter().any(|t| t.id == d.id)).count();
        let mut in_crops = Vec::new();
        let every = self.cfg.lost_search_every.max(1);
        // a frame whose full-frame search is due skips the widened crops:
        // the decimated whole frame holds all they would find
        let full_due = self.locked && self.misses > 0 && self.misses % every == 0;
        if self.cfg.roi && !full_due {
            if let Some((theta, x)) = prediction {
                let widen = (self.cfg.roi_widen_step * self.misses as f64).min(self.cfg.roi_widen_max);
                let (rois, smallest_px) = self.rois(theta, x, self.cfg.roi_padding + widen);
                if !rois.is_empty() {
                    let decimate = if smallest_px < self.cfg.roi_decimate_min_px {
                        1.0
                    } else if self.misses > 0 && self.locked {
                        self.cfg.lost_search_decimate
                    } else {
                        self.cfg.roi_decimate
                    };
                    self.detector.set_decimation(decimate.max(self.cfg.detector.decimate));
                    let dets = self.detector.detect_rois(&frame.gray, &rois);
                    self.detector.set_decimation(self.cfg.detector.decimate);
                    let mut dets = filter_detections(dets?, &self.ids);
                    if rod_tags(&dets, &self.rig) < expected {
                        let found = self.deblurred(frame, &dets)?;
                        dets.extend(found);
                    }
                    // every rod tag predicted inside the image must be found
                    if rod_tags(&dets, &self.rig) == expected {
                        self.misses = 0;
                        return Ok((dets, false));
                    }
                    in_crops = dets;
                }
            }
        }
        self.misses += 1;
        if self.locked && (self.misses - 1) % every != 0 {
            return Ok((in_crops, false));
        }
        self.full_frame_count += 1;
        // the first whole-frame search of a loss is at the detector's own
        // decimation: the likeliest loss of a locked tracker is a push,
        // whose blur a decimated search misses; the later ones, while the
        // tags stay hidden, are decimated
        let decimate = if self.locked && self.misses > 1 { self.cfg.lost_search_decimate.max(self.cfg.detector.decimate) } else { self.cfg.detector.decimate };
        self.detector.set_decimation(decimate);
        let dets = self.detector.detect(&frame.gray, None);
        self.detector.set_decimation(self.cfg.detector.decimate);
        let dets = filter_detections(dets?, &self.ids);
        if rod_tags(&dets, &self.rig) == expected {
            self.misses = 0;
        }
        // the decimated search may miss a tag the crops found
        Ok((if rod_tags(&in_crops, &self.rig) > rod_tags(&dets, &self.rig) { in_crops } else { dets }, true))
    }

    /// Every tag in view tracked from its predicted corners
    /// ([`crate::refine::track_tag`]), or None when edge tracking is off,
    /// there is no prediction, the θ filter has not yet had the two
    /// measurements that give a speed, a rod tag is not wholly in view, a
    /// tag's predicted blur exceeds [`RefineConfig::max_blur_cells`], or any
    /// tag in view fails.
    /// A prediction too far off needs no check of its own: the edge search
    /// then finds nothing, or the bitmap check fails.
    pub(super) fn edge_tracked(&self, frame: &Frame) -> Option<Vec<TagDetection>> {
        let cfg = self.cfg.edge_tracking.as_ref()?;
        if frame.t_s - self.last_measurement_s > self.cfg.max_coast_s {
            return None;
        }
        // one measurement gives no speed, so neither the tags' positions nor
        // their blur can be predicted from it
        if self.theta_causal.updates() < 2 {
            return None;
        }
        let Prediction { theta_rad: theta, omega_rad_s: omega, x_m: x, v_m_s: v } = self.predict(frame.t_s)?;
        let img = GrayView::new(&frame.gray)?.with_table(self.linear.as_ref().map(|l| &l.exact));
        let exposure_s = self.cfg.exposure_s.unwrap_or(self.rig.camera.exposure_ms * 1e-3);
        let project = |w: [nalgebra::Point3<f64>; 4]| -> Option<[Point2<f64>; 4]> {
            let mut c = [Point2::origin(); 4];
            for (p, q) in c.iter_mut().zip(&w) {
                *p = self.cam.project(q)?;
            }
            Some(c)
        };
        let (iw, ih) = (f64::from(frame.gray.cols()), f64::from(frame.gray.rows()));
        let n_rod = self.rig.tags.len();
        let mut out = Vec::with_capacity(self.ids.len());
        for (k, bits) in self.bitmaps.iter().enumerate() {
            let corners_at = |theta: f64, x: f64| {
                if k < n_rod {
                    project(self.rig.rod_tag_corners(&self.rig.tags[k], theta, x))
                } else {
                    project(self.rig.cart_tag_corners(&self.rig.cart_tags[k - n_rod], self.cart_tag_x(k - n_rod, x)))
                }
            };
            let now = corners_at(theta, x);
            // the printed tag (white margin and all) wholly in view
            let in_view = now.is_some_and(|c| {
                let m = 0.25 * (0..4).map(|e| (c[(e + 1) % 4] - c[e]).norm()).sum::<f64>() / TAG36H11_BLACK_CELLS as f64 + 1.0;
                c.iter().all(|p| p.x >= m && p.y >= m && p.x <= iw - 1.0 - m && p.y <= ih - 1.0 - m)
            });
            let Some(now) = now.filter(|_| in_view) else {
                if k < n_rod {
                    return None;
                }
                continue;
            };
            let max_blur = cfg.max_blur_cells * (now[1] - now[0]).norm().min((now[3] - now[0]).norm()) / TAG36H11_BLACK_CELLS as f64;
            let moved = |c: [Point2<f64>; 4]| now.iter().zip(&c).map(|(a, b)| (b - a).norm()).fold(0.0, f64::max);
            if exposure_s > 0.0 {
                if !(moved(corners_at(theta + omega * exposure_s, x + v * exposure_s)?) <= max_blur) {
                    return None;
                }
            }
            out.push(track_tag(&img, &now, bits, cfg)?);
        }
        Some(out)
    }

    /// The detector's tags with their corners refined by their edges
    /// ([`crate::refine::track_tag`] from the detector's corners): each tag
    /// that passes the checks; the others (a step too wide: blurred) keep
    /// the detector's corners.
    pub(super) fn refined(&self, frame: &Frame, dets: Vec<TagDetection>) -> Vec<TagDetection> {
        let (Some(cfg), Some(img)) = (&self.cfg.edge_tracking, GrayView::new(&frame.gray)) else { return dets };
        let img = img.with_table(self.linear.as_ref().map(|l| &l.exact));
        dets.into_iter()
            .map(|d| {
                let bits = self.ids.iter().position(|&id| id == d.id).map(|k| &self.bitmaps[k]);
                bits.and_then(|b| track_tag(&img, &d.corners_px, b, cfg)).unwrap_or(d)
            })
            .collect()
    }

    /// The rod tags missing from `found` whose predicted motion over the
    /// exposure smears them by `deblur_min_px` or more, each looked for in
    /// its own crop with that blur undone (the line centred on the tag's
    /// mid-exposure position, so its corners are the frame's).
    pub(super) fn deblurred(&mut self, frame: &Frame, found: &[TagDetection]) -> Result<Vec<TagDetection>> {
        let exposure_s = self.cfg.exposure_s.unwrap_or(self.rig.camera.exposure_ms * 1e-3);
        let Some(Prediction { theta_rad: theta, omega_rad_s: omega, x_m: x, v_m_s: v }) = self.predict(frame.t_s).filter(|_| exposure_s > 0.0) else {
            return Ok(Vec::new());
        };
        let margin = TAG36H11_TOTAL_CELLS as f64 / TAG36H11_BLACK_CELLS as f64;
        let (w, h) = (frame.gray.cols(), frame.gray.rows());
        let mut out = Vec::new();
        for t in self.rig.tags.iter().filter(|t| !found.iter().any(|d| d.id == t.id)) {
            let project = |theta: f64, x: f64| -> Option<Vec<Point2<f64>>> {
                let c: Vec<_> = self.rig.rod_tag_corners(&crate::rig::RodTag { size: t.size * margin, ..t.clone() }, theta, x).iter().filter_map(|p| self.cam.project(p)).collect();
                (c.len() == 4).then_some(c)
            };
            let (Some(now), Some(later)) = (project(theta, x), project(theta + omega * exposure_s, x + v * exposure_s)) else { continue };
            let centre = |c: &[Point2<f64>]| c.iter().fold(nalgebra::Vector2::zeros(), |a, p| a + p.coords) / 4.0;
            let blur = centre(&later) - centre(&now);
            let (x0, x1) = now.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
            let (y0, y1) = now.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
            // too little to matter, or more than twice the tag's size (a wild
            // prediction: nothing of the tag would be left to restore)
            if !(blur.norm() >= self.cfg.deblur_min_px && blur.norm() <= 2.0 * (x1 - x0).max(y1 - y0)) {
                continue;
            }
            let pad = blur.norm() + 4.0;
            let (bx0, by0) = (((x0 - pad).floor() as i32).max(0), ((y0 - pad).floor() as i32).max(0));
            let (bx1, by1) = (((x1 + pad).ceil() as i32).min(w), ((y1 + pad).ceil() as i32).min(h));
            // a crop the image edge cut to less than the blur holds too little of the tag
            if bx1 - bx0 < 16 || by1 - by0 < 16 || f64::from((bx1 - bx0).max(by1 - by0)) < blur.norm() {
                continue;
            }
            // the crop copied out, in linear light for a gamma-encoded camera
            let view = Mat::roi(&frame.gray, Rect::new(bx0, by0, bx1 - bx0, by1 - by0))?;
            let crop = match &self.linear {
                None => view.try_clone()?,
                Some(l) => {
                    let mut mapped = Mat::default();
                    opencv::core::lut(&view, &Mat::from_slice(&l.rounded)?, &mut mapped)?;
                    mapped
                }
            };
            let sharp = crate::deblur::wiener_motion(&crop, blur.x, blur.y)?;
            // the restored crop is in linear light already: the detector reads it as it is
            let table = self.detector.table();
            self.detector.set_table(None);
            let found = self.detector.detect(&sharp, None);
            self.detector.set_table(table);
            // one detection of this tag, a plausible quad, or none
            for mut d in filter_detections(found?, &[t.id]) {
                for c in d.corners_px.iter_mut() {
                    *c = Point2::new(c.x + bx0 as f64, c.y + by0 as f64);
                }
                out.push(d);
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod gamma_tests {
    use super::*;

    #[test]
    pub(super) fn the_tables_map_encoded_values_to_linear_light() {
        let l = LinearLight::new(2.2);
        assert_eq!((l.rounded[0], l.rounded[255]), (0, 255));
        // 255·(128/255)^2.2 = 55.98; mid-grey in linear light is encoded as 186
        assert!((l.exact[128] - 55.98).abs() < 0.01, "{}", l.exact[128]);
        assert_eq!((l.rounded[128], l.rounded[186]), (56, 127));
        assert!(l.exact.windows(2).all(|w| w[1] > w[0]), "the map is increasing");
    }

    #[test]
    pub(super) fn only_a_gamma_encoded_camera_is_read_through_them() {
        let rig = Rig::from_toml(crate::rig::EXAMPLE_RIG, std::path::Path::new("r.toml")).unwrap();
        let linear = Tracker::new(&rig, TrackerConfig::default()).unwrap();
        assert!(linear.linear.is_none() && linear.detector.table().is_none());
        let mut encoded_rig = rig.clone();
        encoded_rig.camera.gamma = 2.2;
        let encoded = Tracker::new(&encoded_rig, TrackerConfig::default()).unwrap();
        assert_eq!(encoded.detector.table(), Some(LinearLight::new(2.2).rounded));
        // edges are read through the exact table
        let img = Mat::new_rows_cols_with_default(4, 4, opencv::core::CV_8UC1, opencv::core::Scalar::all(186.0)).unwrap();
        let view = GrayView::new(&img).unwrap().with_table(encoded.linear.as_ref().map(|l| &l.exact));
        assert!((view.sample(1.5, 1.5).unwrap() - 127.4).abs() < 0.1);
        assert_eq!(GrayView::new(&img).unwrap().sample(1.5, 1.5), Some(186.0));
    }
}

