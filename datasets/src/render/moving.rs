//! The fast path of a global-shutter frame: only the pixels near what moves
//! (the rod, the cart face, occluders) are drawn, as runs over the cached
//! background image.
//!
//! It makes the same decisions as [`Renderer::render_full`], sample for
//! sample, with less work:
//! - Each moving object covers, per row of pixel corners, a column span: the
//!   hull of its outline (projected densely through the full camera model)
//!   grown by 2 px. A corner outside every span sees the background; a pixel
//!   whose corners are all outside sees only the background.
//! - A corner is classified against only the objects whose span holds it, in
//!   the reference's order (occluders, cart, rail, rod), through per-frame
//!   affine maps from its ray slopes to each object's plane coordinates.
//! - An edge pixel (corners in different regions) interpolates each object's
//!   plane coordinates bilinearly from its four corners, which is what the
//!   reference does with the ray slopes (the maps are affine). So every
//!   sample's coordinates lie in the convex hull of the corners': an object
//!   whose corners all lie beyond one of its sides misses every sample, one
//!   whose corners all lie inside it holds every sample. When one object
//!   holds the whole pixel with nothing in front, and the tag cells the
//!   corners span share one colour, the pixel is that shade; otherwise the
//!   samples are classified against the objects that remain.

use super::{Renderer, SceneState, TagPlacement, REGION_CART, REGION_OCCLUDER, REGION_RAIL, REGION_ROD};
use pendulum_vision::tags::TAG36H11_TOTAL_CELLS;

/// Grow every outline by this much, px (≥ a pixel's diagonal reach plus
/// the chord error of the densely projected outline).
const MARGIN_PX: f64 = 2.0;
/// Outline points per edge of a moving quad.
const OUTLINE_POINTS: usize = 32;

/// The pixels one global-shutter frame redraws over the cached background:
/// runs of consecutive pixels of one row, and their values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Patch {
    /// Runs in row-major order, non-overlapping.
    pub runs: Vec<Run>,
    /// The runs' pixel values (0..1), run after run.
    pub values: Vec<f32>,
    /// False when an outline left the camera's front half-space: then the
    /// runs cover the whole image.
    pub bounded: bool,
}

impl Patch {
    /// Writes the patch's pixels into a `width`-wide image.
    pub fn write_into(&self, image: &mut [f32], width: usize) {
        for r in &self.runs {
            let at = r.row * width + r.col;
            image[at..at + r.len].copy_from_slice(&self.values[r.offset..r.offset + r.len]);
        }
    }
}

/// Consecutive pixels `col..col + len` of image row `row`, whose values are
/// `values[offset..offset + len]` of their [`Patch`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Run {
    /// Image row.
    pub row: usize,
    /// First column.
    pub col: usize,
    /// Pixel count.
    pub len: usize,
    /// Index of the first value in [`Patch::values`].
    pub offset: usize,
}

/// Ray slopes (a, b) → an object's plane coordinates (p, q), affine.
#[derive(Debug, Clone, Copy)]
struct PlaneMap {
    p: [f64; 3],
    q: [f64; 3],
}

impl PlaneMap {
    #[inline]
    fn at(&self, s: [f64; 2]) -> (f64, f64) {
        (self.p[0] + self.p[1] * s[0] + self.p[2] * s[1], self.q[0] + self.q[1] * s[0] + self.q[2] * s[1])
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Occluder,
    Cart,
    Rod,
}

/// A moving object of one frame.
struct Moving<'r> {
    kind: Kind,
    map: PlaneMap,
    /// Inside: p ∈ [rect0, rect1] and q ∈ [rect2, rect3].
    rect: [f64; 4],
    region: u32,
    shade: f32,
    tags: &'r [TagPlacement],
    /// Region index of the first tag (rod tags 0.., cart tags 128..).
    tag_index: u32,
    /// Per row of corners: the corner columns lo..=hi it may cover (empty when lo > hi).
    spans: Vec<(i64, i64)>,
}

impl Moving<'_> {
    #[inline]
    fn holds(&self, p: f64, q: f64) -> bool {
        p >= self.rect[0] && p <= self.rect[1] && q >= self.rect[2] && q <= self.rect[3]
    }

    #[inline]
    fn in_span(&self, row: usize, col: usize) -> bool {
        let (lo, hi) = self.spans[row];
        (lo..=hi).contains(&(col as i64))
    }
}

/// What an axis-aligned rectangle covers of a pixel, from the bounding box
/// of its corners' coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cover {
    None,
    All,
    Part,
}

fn cover(bb: [f64; 4], rect: [f64; 4]) -> Cover {
    if bb[1] < rect[0] || bb[0] > rect[1] || bb[3] < rect[2] || bb[2] > rect[3] {
        Cover::None
    } else if bb[0] >= rect[0] && bb[1] <= rect[1] && bb[2] >= rect[2] && bb[3] <= rect[3] {
        Cover::All
    } else {
        Cover::Part
    }
}

/// Bounding box (p_min, p_max, q_min, q_max) of four corners' coordinates.
fn bbox(c: &[(f64, f64); 4]) -> [f64; 4] {
    let mut b = [c[0].0, c[0].0, c[0].1, c[0].1];
    for &(p, q) in &c[1..] {
        b = [b[0].min(p), b[1].max(p), b[2].min(q), b[3].max(q)];
    }
    b
}

/// A coordinate bilinear over the pixel: v(fx, fy) = c0 + c1·fx + c2·fy + c3·fx·fy,
/// from its values at the corners (00, 10, 01, 11).
#[derive(Debug, Clone, Copy)]
struct Bilinear([f64; 4]);

impl Bilinear {
    fn new(v: [f64; 4]) -> Self {
        Self([v[0], v[1] - v[0], v[2] - v[0], v[0] - v[1] - v[2] + v[3]])
    }
    /// `self − t` (`up`) or `t − self`: a constraint that holds where it is ≥ 0.
    fn minus(self, t: f64, up: bool) -> Self {
        let c = self.0;
        if up {
            Self([c[0] - t, c[1], c[2], c[3]])
        } else {
            Self([t - c[0], -c[1], -c[2], -c[3]])
        }
    }
    #[inline]
    fn at(&self, fx: f64, fy: f64, fxy: f64) -> f64 {
        self.0[0] + self.0[1] * fx + self.0[2] * fy + self.0[3] * fxy
    }
}

/// The supersampling offsets as arrays, for the sample loops.
pub(super) struct Samples {
    fx: Vec<f64>,
    fy: Vec<f64>,
    fxy: Vec<f64>,
}

impl Samples {
    pub(super) fn new(offsets: &[(f64, f64)]) -> Self {
        Self {
            fx: offsets.iter().map(|o| o.0).collect(),
            fy: offsets.iter().map(|o| o.1).collect(),
            fxy: offsets.iter().map(|o| o.0 * o.1).collect(),
        }
    }
}

/// Most 64-sample words a pixel's samples fill (32² samples).
const MAX_WORDS: usize = 16;

impl Samples {
    fn len(&self) -> usize {
        self.fx.len()
    }

    /// Sample `64·w + l` is bit `l` of word `w`: set where `g` ≥ 0.
    fn mask(&self, g: &Bilinear, words: &mut [u64]) {
        let chunks = self.fx.chunks(64).zip(self.fy.chunks(64)).zip(self.fxy.chunks(64));
        for (word, ((fx, fy), fxy)) in words.iter_mut().zip(chunks) {
            *word = if let (Ok(fx), Ok(fy), Ok(fxy)) = (<&[f64; 64]>::try_from(fx), <&[f64; 64]>::try_from(fy), <&[f64; 64]>::try_from(fxy)) {
                // values first, then their signs: both loops vectorise
                let mut v = [0.0f64; 64];
                for l in 0..64 {
                    v[l] = g.at(fx[l], fy[l], fxy[l]);
                }
                v.iter().enumerate().fold(0, |m, (l, v)| m | (((*v >= 0.0) as u64) << l))
            } else {
                (0..fx.len()).fold(0, |m, l| m | (((g.at(fx[l], fy[l], fxy[l]) >= 0.0) as u64) << l))
            };
        }
    }

    /// The sum of `w` over the samples of word `word` whose bits `mask` sets.
    fn sum_where(&self, word: usize, mask: u64, w: &Bilinear) -> f64 {
        let (mut m, mut sum) = (mask, 0.0);
        while m != 0 {
            let k = 64 * word + m.trailing_zeros() as usize;
            sum += w.at(self.fx[k], self.fy[k], self.fxy[k]);
            m &= m - 1;
        }
        sum
    }
}

/// Bit planes of how many of `masks` set each bit (at most 15 masks).
fn count_planes(masks: impl Iterator<Item = u64>) -> [u64; 4] {
    let mut p = [0u64; 4];
    for m in masks {
        // ripple-carry add of one bit per lane
        let mut carry = m;
        for plane in &mut p {
            let next = *plane & carry;
            *plane ^= carry;
            carry = next;
        }
    }
    p
}

/// The bits where the count held in `planes` equals `j`.
fn count_is(planes: &[u64; 4], j: usize) -> u64 {
    planes.iter().enumerate().fold(!0, |a, (b, p)| a & if (j >> b) & 1 == 1 { *p } else { !*p })
}

/// Most constraints [`Renderer::single_layer`] classifies samples by.
const MAX_CONSTRAINTS: usize = 8;

/// An object as an edge pixel sees it.
struct Layer<'f, 'r> {
    /// None: the rail (coordinates: the cart plane's).
    obj: Option<&'f Moving<'r>>,
    /// The object's plane coordinates at the pixel's corners, and their bounding box.
    c: [(f64, f64); 4],
    bb: [f64; 4],
    p: Bilinear,
    q: Bilinear,
    /// The object holds every sample of the pixel.
    all: bool,
}

/// The constraints of a [`Renderer::single_layer`] pixel, in order: the
/// object's sides (`n_rect`), the tag's sides (`n_square`), the tag's column
/// boundaries (`n_col`), then its row boundaries.
struct Classes<'a> {
    cons: &'a [Bilinear],
    n_rect: usize,
    n_square: usize,
    n_col: usize,
    /// The tag's bitmap and the (row, column) of the cell where no boundary is crossed.
    tag: Option<(&'a pendulum_vision::tags::TagBitmap, (usize, usize))>,
    shade: f32,
    wall: Bilinear,
}

/// Per-frame state of the fast path.
pub(super) struct MovingFrame<'r> {
    objects: Vec<Moving<'r>>,
    /// The cart plane's map (for the rail).
    cart_map: PlaneMap,
    rail: [f64; 2],
    bounded: bool,
}

impl Renderer {
    fn plane_map(&self, y: f64, x0: f64, z0: f64) -> PlaneMap {
        let k = y - self.centre[1];
        PlaneMap { p: [self.centre[0] - x0, k, 0.0], q: [self.centre[2] - z0, 0.0, k] }
    }

    /// The outlines of the moving objects of `st`, in world coordinates, in
    /// the order of [`MovingFrame::objects`]: the occluders, the cart face,
    /// the rod face.
    fn outline_quads(&self, st: &SceneState) -> Vec<[[f64; 3]; 4]> {
        let p = &self.rig.pendulum;
        let c = &self.rig.cart;
        let rect3 = |x: f64, y: f64, z: f64, w: f64, h: f64| {
            [[x - 0.5 * w, y, z - 0.5 * h], [x + 0.5 * w, y, z - 0.5 * h], [x + 0.5 * w, y, z + 0.5 * h], [x - 0.5 * w, y, z + 0.5 * h]]
        };
        let mut quads: Vec<_> = st.occluders.iter().map(|o| rect3(o.x_m, o.y_m, o.z_m, o.width_m, o.height_m)).collect();
        quads.push(rect3(st.x_m, -self.rig.cart_front_dy(), -c.drop, c.width, c.height));
        let (sin, cos) = st.theta_rad.sin_cos();
        let (u, r) = ([sin, 0.0, cos], [cos, 0.0, -sin]);
        let (hw, rod_y) = (0.5 * p.rod_width, -0.5 * p.rod_thickness);
        let at = |a: f64, b: f64| [st.x_m + a * r[0] + b * u[0], rod_y, a * r[2] + b * u[2]];
        quads.push([at(-hw, 0.0), at(hw, 0.0), at(hw, p.length), at(-hw, p.length)]);
        quads
    }

    /// How far, in pixels, any corner of a moving object's outline moves in
    /// the image from `a` to `b` (the scenes must hold the same occluders).
    /// Infinite when a corner leaves the camera's front half-space.
    pub fn motion_px(&self, a: &SceneState, b: &SceneState) -> f64 {
        let cam = self.rig.camera_model();
        let project = |q: &[f64; 3]| cam.project(&nalgebra::Point3::new(q[0], q[1], q[2]));
        let mut most = 0.0f64;
        for (qa, qb) in self.outline_quads(a).iter().zip(&self.outline_quads(b)) {
            for (ca, cb) in qa.iter().zip(qb) {
                match (project(ca), project(cb)) {
                    (Some(pa), Some(pb)) => most = most.max((pa - pb).norm()),
                    _ => return f64::INFINITY,
                }
            }
        }
        most
    }

    pub(super) fn moving_frame(&self, st: &SceneState) -> MovingFrame<'_> {
        let p = &self.rig.pendulum;
        let c = &self.rig.cart;
        let cart_y = -self.rig.cart_front_dy();
        let rod_y = -0.5 * p.rod_thickness;
        let (sin, cos) = st.theta_rad.sin_cos();
        let mut objects = Vec::with_capacity(st.occluders.len() + 2);
        for (k, o) in st.occluders.iter().enumerate() {
            objects.push(Moving {
                kind: Kind::Occluder,
                map: self.plane_map(o.y_m, o.x_m, o.z_m),
                rect: [-0.5 * o.width_m, 0.5 * o.width_m, -0.5 * o.height_m, 0.5 * o.height_m],
                region: REGION_OCCLUDER + k as u32,
                shade: self.cfg.occluder_shade,
                tags: &[],
                tag_index: 0,
                spans: Vec::new(),
            });
        }
        let cart_map = self.plane_map(cart_y, st.x_m, 0.0);
        objects.push(Moving {
            kind: Kind::Cart,
            map: cart_map,
            rect: [-0.5 * c.width, 0.5 * c.width, -c.drop - 0.5 * c.height, -c.drop + 0.5 * c.height],
            region: REGION_CART,
            shade: self.cfg.cart_shade,
            tags: &self.cart_tags,
            tag_index: 128,
            spans: Vec::new(),
        });
        // rod plane: dx = x − x_m, r = dx·cos − z·sin, s = dx·sin + z·cos
        let k = rod_y - self.centre[1];
        let (dx0, z0) = (self.centre[0] - st.x_m, self.centre[2]);
        let rod_map = PlaneMap { p: [dx0 * cos - z0 * sin, k * cos, -k * sin], q: [dx0 * sin + z0 * cos, k * sin, k * cos] };
        objects.push(Moving {
            kind: Kind::Rod,
            map: rod_map,
            rect: [-0.5 * p.rod_width, 0.5 * p.rod_width, 0.0, p.length],
            region: REGION_ROD,
            shade: self.cfg.rod_shade,
            tags: &self.rod_tags,
            tag_index: 0,
            spans: Vec::new(),
        });
        let rail_top = -c.drop - 0.5 * c.height - 0.005;
        let mut bounded = true;
        for (o, q) in objects.iter_mut().zip(&self.outline_quads(st)) {
            match self.outline_spans(q) {
                Some(s) => o.spans = s,
                None => bounded = false,
            }
        }
        if !bounded {
            for o in &mut objects {
                o.spans = vec![(0, self.width as i64); self.height + 1];
            }
        }
        MovingFrame { objects, cart_map, rail: [rail_top - 0.02, rail_top], bounded }
    }

    /// Per row of corners, the corner columns within [`MARGIN_PX`] of the
    /// quad's projected outline or between its outline's crossings of that
    /// row. None when the outline leaves the camera's front half-space.
    fn outline_spans(&self, q: &[[f64; 3]; 4]) -> Option<Vec<(i64, i64)>> {
        let cam = self.rig.camera_model();
        let mut pts = Vec::with_capacity(4 * OUTLINE_POINTS + 1);
        for e in 0..4 {
            let (a, b) = (q[e], q[(e + 1) % 4]);
            for k in 0..OUTLINE_POINTS {
                let t = k as f64 / OUTLINE_POINTS as f64;
                let p = nalgebra::Point3::new(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t);
                pts.push(cam.project(&p)?);
            }
        }
        pts.push(pts[0]);
        let (w, h) = (self.width as i64, self.height as i64);
        let mut spans = vec![(i64::MAX, i64::MIN); self.height + 1];
        for s in pts.windows(2) {
            let (x0, x1) = (s[0].x.min(s[1].x) - MARGIN_PX, s[0].x.max(s[1].x) + MARGIN_PX);
            let (y0, y1) = (s[0].y.min(s[1].y) - MARGIN_PX, s[0].y.max(s[1].y) + MARGIN_PX);
            // corner (i, j) sits at pixel position (i − ½, j − ½)
            let (j0, j1) = (((y0 + 0.5).ceil() as i64).max(0), ((y1 + 0.5).floor() as i64).min(h));
            // off-image columns clamp to the border: the span still reaches it
            let (i0, i1) = (((x0 + 0.5).ceil() as i64).clamp(0, w), ((x1 + 0.5).floor() as i64).clamp(0, w));
            for j in j0..=j1 {
                let sp = &mut spans[j as usize];
                *sp = (sp.0.min(i0), sp.1.max(i1));
            }
        }
        Some(spans)
    }

    /// Draws the pixels of a global-shutter frame that the moving objects
    /// may touch into `patch` (the rest is [`Renderer::background`]): the
    /// same values as [`Renderer::render_full`], to rounding.
    pub fn render_patch(&self, st: &SceneState, patch: &mut Patch) {
        let f = self.moving_frame(st);
        patch.runs.clear();
        patch.values.clear();
        patch.bounded = f.bounded;
        self.patch_rows(&f, st, 0..self.height, patch);
    }

    /// [`Renderer::render_patch`] through a rolling shutter: the rows of
    /// each band of `band` rows drawn at the state `scene_at(r)` gives for
    /// the band's middle row r (so a row sits at most half a band from
    /// its own time).
    pub fn render_patch_rolling(&self, scene_at: &dyn Fn(f64) -> SceneState, band: usize, patch: &mut Patch) {
        patch.runs.clear();
        patch.values.clear();
        patch.bounded = true;
        let band = band.max(1);
        for start in (0..self.height).step_by(band) {
            let end = (start + band).min(self.height);
            let st = scene_at(0.5 * (start + end - 1) as f64);
            let f = self.moving_frame(&st);
            patch.bounded &= f.bounded;
            self.patch_rows(&f, &st, start..end, patch);
        }
    }

    /// Appends the runs of `rows` that the moving objects of `f` may touch.
    fn patch_rows(&self, f: &MovingFrame<'_>, st: &SceneState, rows: std::ops::Range<usize>, patch: &mut Patch) {
        let w = self.width;
        let stride = w + 1;
        // corner columns each corner row needs classified
        let corner_span = |row: usize| {
            f.objects.iter().fold((i64::MAX, i64::MIN), |a, o| (a.0.min(o.spans[row].0), a.1.max(o.spans[row].1)))
        };
        let mut top: Vec<(u32, f32)> = vec![(0, 0.0); stride];
        let mut bottom: Vec<(u32, f32)> = vec![(0, 0.0); stride];
        let mut top_row = usize::MAX;
        let mut top_range = (0usize, 0usize);
        let mut reference = None;
        let mut layers = Vec::with_capacity(8);
        for j in rows {
            let (a, b) = (corner_span(j), corner_span(j + 1));
            let lo = a.0.min(b.0);
            let hi = a.1.max(b.1);
            if lo > hi {
                continue;
            }
            // pixel i uses corners i and i + 1
            let (p0, p1) = ((lo - 1).max(0) as usize, (hi as usize).min(w - 1));
            let need = (p0, p1 + 1);
            if top_row == j && top_range.0 <= need.0 && top_range.1 >= need.1 {
                std::mem::swap(&mut top, &mut bottom);
            } else {
                self.moving_corner_row(f, j, need, &mut top);
            }
            self.moving_corner_row(f, j + 1, need, &mut bottom);
            top_row = j + 1;
            top_range = need;
            patch.runs.push(Run { row: j, col: p0, len: p1 - p0 + 1, offset: patch.values.len() });
            for i in p0..=p1 {
                let (c00, c10, c01, c11) = (top[i], top[i + 1], bottom[i], bottom[i + 1]);
                let v = if c00.0 == c10.0 && c00.0 == c01.0 && c00.0 == c11.0 {
                    0.25 * (c00.1 + c10.1 + c01.1 + c11.1)
                } else {
                    self.edge_pixel(f, i, j, &mut reference, st, &mut layers)
                };
                patch.values.push(v);
            }
        }
    }

    /// Classifies the corners `need` of one row: the background, then each
    /// object over its span from the back to the front, so the front-most
    /// hit stays (as the reference's first hit).
    fn moving_corner_row(&self, f: &MovingFrame<'_>, row: usize, need: (usize, usize), out: &mut [(u32, f32)]) {
        let base = row * (self.width + 1);
        out[need.0..=need.1].copy_from_slice(&self.background[base + need.0..=base + need.1]);
        for o in f.objects.iter().rev() {
            let (lo, hi) = o.spans[row];
            let (lo, hi) = (lo.max(need.0 as i64), hi.min(need.1 as i64));
            if lo > hi {
                continue;
            }
            for i in lo as usize..=hi as usize {
                let k = base + i;
                let s = self.slopes[k];
                let (p, q) = o.map.at(s);
                // NaN slopes fail `holds`; the rail is in front of the rod
                if !o.holds(p, q) || (o.kind == Kind::Rod && self.background[k].0 == REGION_RAIL) {
                    continue;
                }
                out[i] = o
                    .tags
                    .iter()
                    .enumerate()
                    .find_map(|(n, t)| self.tag_lookup(t, p, q, o.tag_index + n as u32))
                    .unwrap_or((o.region, o.shade));
            }
        }
    }

    /// A pixel whose corners see different regions.
    fn edge_pixel<'f, 'r>(&self, f: &'f MovingFrame<'r>, i: usize, j: usize, reference: &mut Option<super::Frame<'f>>, st: &'f SceneState, layers: &mut Vec<Layer<'f, 'r>>) -> f32 {
        let stride = self.width + 1;
        let k = j * stride + i;
        let ks = [k, k + 1, k + stride, k + stride + 1];
        let slopes = ks.map(|k| self.slopes[k]);
        if slopes.iter().any(|s| s[0].is_nan()) {
            // rays that miss the +Y half-space: the reference's own sampling
            let fr = reference.get_or_insert_with(|| self.frame(st));
            let (top, bottom) = (self.reference_corners(j, fr), self.reference_corners(j + 1, fr));
            return self.pixel(i, j, &top, &bottom, |a, b, wall| self.classify(a, b, fr, Some(wall)));
        }
        let corners = |m: &PlaneMap| slopes.map(|s| m.at(s));
        let rail_rect = [f64::NEG_INFINITY, f64::INFINITY, f.rail[0], f.rail[1]];
        // the objects that may show in this pixel, front first, up to the first that holds it whole
        layers.clear();
        let mut rail_done = !self.cfg.track_rail;
        let candidates = f.objects.iter().filter(|o| o.in_span(j, i)).map(Some).chain(std::iter::once(None));
        'layers: for o in candidates {
            // the rail lies between the cart and the rod
            let rail = (!rail_done && o.is_none_or(|o| o.kind == Kind::Rod)).then_some((None, rail_rect));
            rail_done |= rail.is_some();
            for (obj, rect) in rail.into_iter().chain(o.map(|o| (Some(o), o.rect))) {
                let c = corners(obj.map_or(&f.cart_map, |o: &Moving<'_>| &o.map));
                let bb = bbox(&c);
                let cov = cover(bb, rect);
                if cov != Cover::None {
                    layers.push(Layer { obj, c, bb, p: Bilinear::new(c.map(|c| c.0)), q: Bilinear::new(c.map(|c| c.1)), all: cov == Cover::All });
                }
                if cov == Cover::All {
                    break 'layers;
                }
            }
        }
        match layers.as_slice() {
            // nothing that moves reaches a sample: the cached background pixel
            [] => return self.background_image[j * self.width + i],
            [l] if l.obj.is_none() => return self.background_image[j * self.width + i],
            [l] => {
                if let Some(v) = self.single_layer(l, &ks) {
                    return v;
                }
            }
            _ => {}
        }
        let w = ks.map(|k| self.wall[k]);
        let mut acc = 0.0;
        for &(fx, fy) in &self.offsets {
            let fxy = fx * fy;
            acc += 'sample: {
                for l in layers.iter() {
                    let q = l.q.at(fx, fy, fxy);
                    let Some(o) = l.obj else {
                        if l.all || (q >= f.rail[0] && q <= f.rail[1]) {
                            break 'sample 0.25;
                        }
                        continue;
                    };
                    let p = l.p.at(fx, fy, fxy);
                    if l.all || o.holds(p, q) {
                        break 'sample self.object_shade(o, p, q);
                    }
                }
                // the wall texture is smooth: interpolated like the reference's
                let (fxs, fys) = (fx as f32, fy as f32);
                let wt = w[0] + (w[1] - w[0]) * fxs;
                let wb = w[2] + (w[3] - w[2]) * fxs;
                wt + (wb - wt) * fys
            };
        }
        acc * (1.0 / self.offsets.len() as f32)
    }

    /// The shade of an object at its plane coordinates (its tags first).
    #[inline]
    fn object_shade(&self, o: &Moving<'_>, p: f64, q: f64) -> f32 {
        for (n, t) in o.tags.iter().enumerate() {
            if let Some(hit) = self.tag_lookup(t, p, q, o.tag_index + n as u32) {
                return hit.1;
            }
        }
        o.shade
    }

    /// A pixel where one object is the only moving thing any sample can
    /// see. Each sample's shade follows from the signs of a few bilinear
    /// constraints: the object's sides that cross the pixel, and the tag's
    /// sides and cell boundaries that do (see [`Renderer::sample_sum`]). None
    /// when the pixel needs the general path (two tags, too many constraints).
    fn single_layer(&self, l: &Layer<'_, '_>, ks: &[usize; 4]) -> Option<f32> {
        let o = l.obj?;
        let (c, bb) = (l.c, l.bb);
        let mut cons = [Bilinear([0.0; 4]); MAX_CONSTRAINTS];
        let mut m = 0;
        let mut push = |b: Bilinear, m: &mut usize| -> Option<()> {
            *cons.get_mut(*m)? = b;
            *m += 1;
            Some(())
        };
        // the object's sides that some corner lies beyond
        let (p, q) = (l.p, l.q);
        for (b, lo, hi, vmin, vmax) in [(p, o.rect[0], o.rect[1], bb[0], bb[1]), (q, o.rect[2], o.rect[3], bb[2], bb[3])] {
            if vmin < lo {
                push(b.minus(lo, true), &mut m)?;
            }
            if vmax > hi {
                push(b.minus(hi, false), &mut m)?;
            }
        }
        let n_rect = m;
        let mut tag = None;
        for (n, t) in o.tags.iter().enumerate() {
            let tc = c.map(|(p, q)| (p - t.a0, q - t.b0));
            let half = 0.5 * TAG36H11_TOTAL_CELLS as f64 * t.cell_m;
            let tb = bbox(&tc);
            if cover(tb, [-half, half, -half, half]) == Cover::None {
                continue;
            }
            if tag.is_some() {
                return None;
            }
            tag = Some((n, t, tc, tb, half));
        }
        let (mut n_square, mut n_col, mut first_cell) = (0, 0, (0, 0));
        if let Some((_, t, tc, tb, half)) = tag {
            let (da, db) = (Bilinear::new(tc.map(|c| c.0)), Bilinear::new(tc.map(|c| c.1)));
            for (b, vmin, vmax) in [(da, tb[0], tb[1]), (db, tb[2], tb[3])] {
                if vmin < -half {
                    push(b.minus(-half, true), &mut m)?;
                }
                if vmax > half {
                    push(b.minus(half, false), &mut m)?;
                }
            }
            n_square = m - n_rect;
            // cell boundaries crossed: col = ⌊u⌋, row = ⌊v⌋ as in `tag_lookup`
            let last = TAG36H11_TOTAL_CELLS - 1;
            let col = |da: f64| (((da + half) / t.cell_m) as usize).min(last);
            let row = |db: f64| (((half - db) / t.cell_m) as usize).min(last);
            let (c0, c1) = (col(tb[0].max(-half)), col(tb[1].min(half)));
            let (r0, r1) = (row(tb[3].min(half)), row(tb[2].max(-half)));
            let u = Bilinear::new(tc.map(|c| (c.0 + half) / t.cell_m));
            let v = Bilinear::new(tc.map(|c| (half - c.1) / t.cell_m));
            for cc in c0 + 1..=c1 {
                push(u.minus(cc as f64, true), &mut m)?;
            }
            n_col = c1 - c0;
            for rr in r0 + 1..=r1 {
                push(v.minus(rr as f64, true), &mut m)?;
            }
            first_cell = (r0, c0);
        }
        // one shade for every sample when no side of the object crosses the
        // pixel and the cells it spans (and the object, if the tag's side
        // crosses) share one
        if n_rect == 0 {
            let uniform = match tag {
                None => Some(o.shade),
                Some((_, tg, ..)) => {
                    let n_row = m - n_rect - n_square - n_col;
                    let shade = |r: usize, c: usize| if tg.bitmap.white(first_cell.0 + r, first_cell.1 + c) { self.cfg.tag_white } else { self.cfg.tag_black };
                    let first = shade(0, 0);
                    let same = (0..=n_row).all(|r| (0..=n_col).all(|c| shade(r, c) == first));
                    (same && (n_square == 0 || first == o.shade)).then_some(first)
                }
            };
            if uniform.is_some() {
                return uniform;
            }
        }
        let w = Bilinear::new(ks.map(|k| self.wall[k] as f64));
        let classes = Classes { cons: &cons[..m], n_rect, n_square, n_col, tag: tag.map(|(_, t, ..)| (&t.bitmap, first_cell)), shade: o.shade, wall: w };
        let n = self.samples.len();
        let v = if n <= 64 { self.sample_sum::<1>(&classes) } else { self.sample_sum::<MAX_WORDS>(&classes) };
        Some((v / n as f64) as f32)
    }

    /// The sum of the samples' shades of a [`Renderer::single_layer`]
    /// pixel, from the constraints' sign masks: outside the object a sample
    /// sees the wall (its shade interpolated bilinearly from the corners, as
    /// the reference does); inside, the tag cell that its counts of crossed
    /// column and row boundaries name, or the object's own shade. `W` words
    /// of 64 samples must hold them all.
    fn sample_sum<const W: usize>(&self, k: &Classes<'_>) -> f64 {
        let s = &self.samples;
        let n = s.len();
        let words = n.div_ceil(64);
        let mut masks = [[0u64; W]; MAX_CONSTRAINTS];
        for (g, mk) in k.cons.iter().zip(&mut masks) {
            s.mask(g, &mut mk[..words]);
        }
        let (m, from) = (k.cons.len(), k.n_rect + k.n_square);
        let mut v = 0.0;
        for word in 0..words {
            let valid = if 64 * (word + 1) <= n { !0 } else { (1u64 << (n % 64)) - 1 };
            let inside = masks[..k.n_rect].iter().fold(valid, |a, mk| a & mk[word]);
            let (white, black, plain) = match k.tag {
                Some((bitmap, first)) => {
                    let square = masks[k.n_rect..from].iter().fold(inside, |a, mk| a & mk[word]);
                    let cols = count_planes(masks[from..from + k.n_col].iter().map(|mk| mk[word]));
                    let rows = count_planes(masks[from + k.n_col..m].iter().map(|mk| mk[word]));
                    let mut white = 0;
                    for r in 0..=m - from - k.n_col {
                        for c in 0..=k.n_col {
                            if bitmap.white(first.0 + r, first.1 + c) {
                                white |= count_is(&rows, r) & count_is(&cols, c);
                            }
                        }
                    }
                    (square & white, square & !white, inside & !square)
                }
                None => (0, 0, inside),
            };
            let count = |b: u64| b.count_ones() as f64;
            v += count(white) * self.cfg.tag_white as f64 + count(black) * self.cfg.tag_black as f64 + count(plain) * k.shade as f64;
            let wall = valid & !inside;
            if wall != 0 {
                v += s.sum_where(word, wall, &k.wall);
            }
        }
        v
    }

    /// One row of corners classified by the reference.
    fn reference_corners(&self, row: usize, f: &super::Frame<'_>) -> Vec<(u32, f32)> {
        let stride = self.width + 1;
        (0..stride)
            .map(|i| {
                let k = row * stride + i;
                self.classify(self.slopes[k][0], self.slopes[k][1], f, Some(self.wall[k]))
            })
            .collect()
    }
}
