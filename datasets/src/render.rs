//! The synthetic renderer: what the camera sees of the rig at a state.
//!
//! Geometry first. Every sample is a ray through the full plumb_bob model
//! (undistorted once per rig and stored per pixel corner), intersected with
//! the scene's planes, nearest first: occluders, the cart's front face
//! (y = −front_dy), the rod's front face (y = −rod_thickness/2), the
//! background wall. Pixel centres follow OpenCV (integer = centre).
//!
//! Anti-aliasing is adaptive supersampling: each pixel's four corners are
//! classified; when they all see the same surface region the pixel takes
//! their mean, otherwise it is sampled `supersample²` times at stratified
//! points (see [`sample_offsets`]) whose rays are interpolated bilinearly from
//! the corners (the ray field is smooth at the scale of a pixel). A feature smaller than a pixel
//! that touches none of its corners is missed; tag cells at our presets'
//! distances are ≥ 1.5 px.

use nalgebra::Point2;
use pendulum_vision::rig::Rig;
use pendulum_vision::tags::{tag36h11, TagBitmap, TAG36H11_BLACK_CELLS, TAG36H11_TOTAL_CELLS};

use crate::error::{DatasetError, Result};

mod moving;
pub use moving::{Patch, Run};

/// An opaque rectangle in a plane y = const (toward the camera is −Y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occluder {
    /// Plane, m (must be < the cart face's y to be in front of it).
    pub y_m: f64,
    /// Centre along X, m.
    pub x_m: f64,
    /// Centre along Z, m.
    pub z_m: f64,
    /// Width along X, m.
    pub width_m: f64,
    /// Height along Z, m.
    pub height_m: f64,
}

/// What changes from frame to frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneState {
    /// Cart (pivot) position, m.
    pub x_m: f64,
    /// Rod angle, rad.
    pub theta_rad: f64,
    /// Occluders in view.
    pub occluders: Vec<Occluder>,
}

/// How the exposure of each row relates to the state.
#[derive(Clone, Copy)]
pub enum Shutter<'a> {
    /// Every row sees the same state.
    Global(&'a SceneState),
    /// Row j sees `f(j)` (rolling shutter).
    Rolling(&'a dyn Fn(usize) -> SceneState),
}

/// Surface shades and sampling, 0 = black, 1 = white.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderConfig {
    /// Edge pixels take supersample² stratified samples. More is more exact
    /// (an edge's coverage is resolved to about 1/supersample² px) and
    /// slower, on edge pixels only. Default 8 (64 samples).
    pub supersample: usize,
    /// Rod face shade (light). Default 0.78.
    pub rod_shade: f32,
    /// Cart face shade. Default 0.45.
    pub cart_shade: f32,
    /// Tag black. Default 0.06.
    pub tag_black: f32,
    /// Tag white (the margin and white cells). Default 0.96.
    pub tag_white: f32,
    /// Occluder shade. Default 0.15.
    pub occluder_shade: f32,
    /// Background wall plane, m behind the pivot (+Y). Default 0.4.
    pub wall_y_m: f64,
    /// Seed of the wall's texture phases. Default 0.
    pub texture_seed: u64,
    /// Draw a rail below the cart. Default true.
    pub track_rail: bool,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            supersample: 8,
            rod_shade: 0.78,
            cart_shade: 0.45,
            tag_black: 0.06,
            tag_white: 0.96,
            occluder_shade: 0.15,
            wall_y_m: 0.4,
            texture_seed: 0,
            track_rail: true,
        }
    }
}

impl RenderConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if self.supersample == 0 || self.supersample > 32 {
            return Err(DatasetError::Invalid(format!("supersample must be 1..=32, got {}", self.supersample)));
        }
        Ok(())
    }
}

/// Per-frame constants of [`Renderer::classify`].
struct Frame<'a> {
    st: &'a SceneState,
    sin: f64,
    cos: f64,
    cart_y: f64,
    rod_y: f64,
    boxes: Vec<[f64; 4]>,
}

const REGION_WALL: u32 = 0;
const REGION_ROD: u32 = 1;
const REGION_CART: u32 = 2;
const REGION_RAIL: u32 = 3;
const REGION_OCCLUDER: u32 = 4;
const REGION_TAG: u32 = 1 << 16;

struct TagPlacement {
    bitmap: TagBitmap,
    cell_m: f64,
    /// Rod tags: distance s along the rod. Cart tags: (dx, dz) on the face.
    a0: f64,
    b0: f64,
}

/// A renderer bound to one rig (its camera fixed).
pub struct Renderer {
    rig: Rig,
    cfg: RenderConfig,
    width: usize,
    height: usize,
    centre: [f64; 3],
    /// Per pixel corner ((W+1)·(H+1)): ray slopes dX/dY, dZ/dY; NaN when
    /// the ray does not travel toward +Y.
    slopes: Vec<[f64; 2]>,
    /// Per pixel corner: the wall's shade there.
    wall: Vec<f32>,
    /// Per pixel corner: what is seen when no moving object is in front
    /// (wall or rail).
    background: Vec<(u32, f32)>,
    /// The image with no moving object (`width × height`): a global-shutter
    /// frame starts from it and redraws only the pixels the moving boxes touch.
    background_image: Vec<f32>,
    rod_tags: Vec<TagPlacement>,
    cart_tags: Vec<TagPlacement>,
    /// Sample offsets inside a pixel for edge pixels.
    offsets: Vec<(f64, f64)>,
    /// The same offsets as arrays.
    samples: moving::Samples,
}

/// `n²` sample offsets in [0, 1)² stratified along both axes: x takes all
/// n² strata (so an axis-aligned edge is resolved to 1/n² px, not 1/n) and y
/// is the base-2 radical inverse of the index (a Hammersley set).
pub fn sample_offsets(n: usize) -> Vec<(f64, f64)> {
    let count = n * n;
    (0..count)
        .map(|k| {
            let mut bits = k as u64;
            let (mut inv, mut f) = (0.0, 0.5);
            while bits > 0 {
                if bits & 1 == 1 {
                    inv += f;
                }
                f *= 0.5;
                bits >>= 1;
            }
            ((k as f64 + 0.5) / count as f64, inv + 0.5 / count as f64)
        })
        .collect()
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer").field("width", &self.width).field("height", &self.height).finish()
    }
}

fn placement(id: u32, size: f64, a0: f64, b0: f64) -> Result<TagPlacement> {
    let bitmap = tag36h11(id)?;
    Ok(TagPlacement { bitmap, cell_m: size / TAG36H11_BLACK_CELLS as f64, a0, b0 })
}

impl Renderer {
    /// Validates the rig and precomputes the rays of every pixel corner.
    pub fn new(rig: &Rig, cfg: RenderConfig) -> Result<Self> {
        rig.validate()?;
        cfg.validate()?;
        let cam = rig.camera_model();
        let (w, h) = (rig.camera.width as usize, rig.camera.height as usize);
        let c = cam.centre_world();
        let mut slopes = Vec::with_capacity((w + 1) * (h + 1));
        for j in 0..=h {
            for i in 0..=w {
                let (_, d) = cam.ray_world(Point2::new(i as f64 - 0.5, j as f64 - 0.5));
                slopes.push(if d.y > 1e-9 { [d.x / d.y, d.z / d.y] } else { [f64::NAN, f64::NAN] });
            }
        }
        let centre = [c.x, c.y, c.z];
        let mut r = Self {
            rig: rig.clone(),
            cfg: cfg.clone(),
            width: w,
            height: h,
            centre,
            slopes,
            wall: Vec::new(),
            background: Vec::new(),
            background_image: Vec::new(),
            rod_tags: rig.tags.iter().map(|t| placement(t.id, t.size, 0.0, t.s)).collect::<Result<_>>()?,
            cart_tags: rig.cart_tags.iter().map(|t| placement(t.id, t.size, t.dx, t.dz)).collect::<Result<_>>()?,
            offsets: sample_offsets(cfg.supersample),
            samples: moving::Samples::new(&sample_offsets(cfg.supersample)),
        };
        r.wall = r.slopes.iter().map(|s| r.wall_shade(s[0], s[1])).collect();
        r.background = r.slopes.iter().zip(&r.wall).map(|(s, w)| r.classify_static(s[0], s[1], *w)).collect();
        let stride = w + 1;
        let mut image = vec![0.0f32; w * h];
        for j in 0..h {
            let (top, bottom) = (&r.background[j * stride..(j + 1) * stride], &r.background[(j + 1) * stride..(j + 2) * stride]);
            for i in 0..w {
                image[j * w + i] = r.pixel(i, j, top, bottom, |a, b, wall| r.classify_static(a, b, wall));
            }
        }
        r.background_image = image;
        Ok(r)
    }

    /// The image with no moving object (`width × height`, 0..1): a
    /// global-shutter frame is this with a [`Patch`] written over it.
    pub fn background(&self) -> &[f32] {
        &self.background_image
    }

    /// Image width, px.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Image height, px.
    pub fn height(&self) -> usize {
        self.height
    }

    #[inline]
    fn plane_hit(&self, a: f64, b: f64, y: f64) -> (f64, f64) {
        let k = y - self.centre[1];
        (self.centre[0] + k * a, self.centre[2] + k * b)
    }

    fn wall_shade(&self, a: f64, b: f64) -> f32 {
        if a.is_nan() {
            return 0.3;
        }
        let (x, z) = self.plane_hit(a, b, self.cfg.wall_y_m);
        let s = self.cfg.texture_seed as f64;
        let p1 = (s * 1.618).fract() * 6.283;
        let p2 = (s * 2.718).fract() * 6.283;
        let v = 0.40 + 0.10 * (9.0 * x + 2.0 * z + p1).sin() * (7.0 * z - 3.0 * x + p2).sin() + 0.05 * (23.0 * x + 19.0 * z + p2).sin();
        v as f32
    }

    #[inline]
    fn tag_lookup(&self, t: &TagPlacement, a: f64, b: f64, index: u32) -> Option<(u32, f32)> {
        let half = 0.5 * TAG36H11_TOTAL_CELLS as f64 * t.cell_m;
        let (da, db) = (a - t.a0, b - t.b0);
        if da.abs() > half || db.abs() > half {
            return None;
        }
        let n = TAG36H11_TOTAL_CELLS;
        let col = (((da + half) / t.cell_m) as usize).min(n - 1);
        let row = (((half - db) / t.cell_m) as usize).min(n - 1);
        let white = t.bitmap.white(row, col);
        let shade = if white { self.cfg.tag_white } else { self.cfg.tag_black };
        Some((REGION_TAG + index * 256 + (row * n + col) as u32, shade))
    }

    fn frame<'a>(&self, st: &'a SceneState) -> Frame<'a> {
        let (sin, cos) = st.theta_rad.sin_cos();
        let mut f = Frame { st, sin, cos, cart_y: -self.rig.cart_front_dy(), rod_y: -0.5 * self.rig.pendulum.rod_thickness, boxes: Vec::new() };
        f.boxes = self.moving_boxes(st);
        f
    }

    /// Pixel bounding boxes (x0, y0, x1, y1) of everything that moves: the
    /// rod, the cart face and occluders, from their outlines projected
    /// densely through the full camera model, grown by 2 px. `None` when an
    /// outline leaves the camera's front half-space (then nothing is skipped).
    fn moving_boxes(&self, st: &SceneState) -> Vec<[f64; 4]> {
        let cam = self.rig.camera_model();
        let (sin, cos) = st.theta_rad.sin_cos();
        let p = &self.rig.pendulum;
        let c = &self.rig.cart;
        let u = nalgebra::Vector3::new(sin, 0.0, cos);
        let r = nalgebra::Vector3::new(cos, 0.0, -sin);
        let pivot = nalgebra::Point3::new(st.x_m, -0.5 * p.rod_thickness, 0.0);
        let hw = 0.5 * p.rod_width;
        let mut quads = vec![[pivot - hw * r, pivot + hw * r, pivot + hw * r + p.length * u, pivot - hw * r + p.length * u]];
        let cy = -self.rig.cart_front_dy();
        let rect = |x: f64, y: f64, z: f64, w: f64, h: f64| {
            [nalgebra::Point3::new(x - 0.5 * w, y, z - 0.5 * h), nalgebra::Point3::new(x + 0.5 * w, y, z - 0.5 * h), nalgebra::Point3::new(x + 0.5 * w, y, z + 0.5 * h), nalgebra::Point3::new(x - 0.5 * w, y, z + 0.5 * h)]
        };
        quads.push(rect(st.x_m, cy, -c.drop, c.width, c.height));
        for o in &st.occluders {
            quads.push(rect(o.x_m, o.y_m, o.z_m, o.width_m, o.height_m));
        }
        let mut boxes = Vec::new();
        for q in quads {
            let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
            for e in 0..4 {
                let (a, z) = (q[e], q[(e + 1) % 4]);
                for k in 0..=16 {
                    let Some(px) = cam.project(&(a + (z - a) * (k as f64 / 16.0))) else {
                        return vec![[f64::NEG_INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::INFINITY]];
                    };
                    b = [b[0].min(px.x), b[1].min(px.y), b[2].max(px.x), b[3].max(px.y)];
                }
            }
            boxes.push([b[0] - 2.0, b[1] - 2.0, b[2] + 2.0, b[3] + 2.0]);
        }
        boxes
    }

    /// What a ray sees with no moving object: the rail or the wall.
    fn classify_static(&self, a: f64, b: f64, wall: f32) -> (u32, f32) {
        if a.is_nan() {
            return (REGION_WALL, 0.3);
        }
        if self.cfg.track_rail {
            let cart = &self.rig.cart;
            let (_, z) = self.plane_hit(a, b, -self.rig.cart_front_dy());
            let rail_top = -cart.drop - 0.5 * cart.height - 0.005;
            if z <= rail_top && z >= rail_top - 0.02 {
                return (REGION_RAIL, 0.25);
            }
        }
        (REGION_WALL, wall)
    }

    /// Region id and shade seen along the ray with slopes (a, b).
    #[inline]
    fn classify(&self, a: f64, b: f64, f: &Frame<'_>, wall: Option<f32>) -> (u32, f32) {
        if a.is_nan() {
            return (REGION_WALL, 0.3);
        }
        let st = f.st;
        for (k, o) in st.occluders.iter().enumerate() {
            let (x, z) = self.plane_hit(a, b, o.y_m);
            if (x - o.x_m).abs() <= 0.5 * o.width_m && (z - o.z_m).abs() <= 0.5 * o.height_m {
                return (REGION_OCCLUDER + k as u32, self.cfg.occluder_shade);
            }
        }
        let cart = &self.rig.cart;
        let (x, z) = self.plane_hit(a, b, f.cart_y);
        let dx = x - st.x_m;
        if dx.abs() <= 0.5 * cart.width && (z + cart.drop).abs() <= 0.5 * cart.height {
            for (k, t) in self.cart_tags.iter().enumerate() {
                if let Some(hit) = self.tag_lookup(t, dx, z, 128 + k as u32) {
                    return hit;
                }
            }
            return (REGION_CART, self.cfg.cart_shade);
        }
        if self.cfg.track_rail {
            let rail_top = -cart.drop - 0.5 * cart.height - 0.005;
            if z <= rail_top && z >= rail_top - 0.02 {
                return (REGION_RAIL, 0.25);
            }
        }
        let p = &self.rig.pendulum;
        let (x, z) = self.plane_hit(a, b, f.rod_y);
        let (sin, cos) = (f.sin, f.cos);
        let dx = x - st.x_m;
        let s = dx * sin + z * cos;
        let r = dx * cos - z * sin;
        if s >= 0.0 && s <= p.length && r.abs() <= 0.5 * p.rod_width {
            for (k, t) in self.rod_tags.iter().enumerate() {
                if let Some(hit) = self.tag_lookup(t, r, s, k as u32) {
                    return hit;
                }
            }
            return (REGION_ROD, self.cfg.rod_shade);
        }
        (REGION_WALL, wall.unwrap_or_else(|| self.wall_shade(a, b)))
    }

    fn classify_row(&self, row: &mut [(u32, f32)], corner_row: usize, st: &Frame<'_>) {
        let stride = self.width + 1;
        let base = corner_row * stride;
        row.copy_from_slice(&self.background[base..base + stride]);
        // corner (i, j) sits at pixel position (i − ½, j − ½)
        let y = corner_row as f64 - 0.5;
        for b in &st.boxes {
            if y < b[1] || y > b[3] {
                continue;
            }
            let i0 = (b[0] + 0.5).floor().max(0.0) as usize;
            let i1 = ((b[2] + 0.5).ceil().max(0.0) as usize).min(stride - 1);
            for i in i0..=i1 {
                let k = base + i;
                row[i] = self.classify(self.slopes[k][0], self.slopes[k][1], st, Some(self.wall[k]));
            }
        }
    }

    /// One pixel from its four corners' classes: their mean when they
    /// agree, else the mean of the supersamples classified by `classify`.
    #[inline]
    fn pixel(&self, i: usize, j: usize, top: &[(u32, f32)], bottom: &[(u32, f32)], classify: impl Fn(f64, f64, f32) -> (u32, f32)) -> f32 {
        let stride = self.width + 1;
        let (c00, c10, c01, c11) = (top[i], top[i + 1], bottom[i], bottom[i + 1]);
        if c00.0 == c10.0 && c00.0 == c01.0 && c00.0 == c11.0 {
            return 0.25 * (c00.1 + c10.1 + c01.1 + c11.1);
        }
        let k = j * stride + i;
        let (s00, s10, s01, s11) = (self.slopes[k], self.slopes[k + 1], self.slopes[k + stride], self.slopes[k + stride + 1]);
        let (w00, w10, w01, w11) = (self.wall[k], self.wall[k + 1], self.wall[k + stride], self.wall[k + stride + 1]);
        let mut acc = 0.0;
        for &(fx, fy) in &self.offsets {
            let lerp = |q: usize| {
                let top = s00[q] + (s10[q] - s00[q]) * fx;
                let bot = s01[q] + (s11[q] - s01[q]) * fx;
                top + (bot - top) * fy
            };
            // the wall texture is smooth: interpolate it like the rays
            let (fxs, fys) = (fx as f32, fy as f32);
            let wt = w00 + (w10 - w00) * fxs;
            let wb = w01 + (w11 - w01) * fxs;
            acc += classify(lerp(0), lerp(1), wt + (wb - wt) * fys).1;
        }
        acc * (1.0 / self.offsets.len() as f32)
    }

    /// Renders into `out` (row-major, `width × height`, 0..1). With
    /// [`Shutter::Rolling`] each image row is drawn at its own state. A
    /// global-shutter frame copies the cached background and redraws only
    /// the pixels near the moving objects ([`Renderer::render_patch`]).
    pub fn render_into(&self, out: &mut Vec<f32>, shutter: Shutter<'_>) {
        let (w, h) = (self.width, self.height);
        let stride = w + 1;
        let mut top: Vec<(u32, f32)> = vec![(0, 0.0); stride];
        let mut bottom: Vec<(u32, f32)> = vec![(0, 0.0); stride];
        out.clear();
        if let Shutter::Global(st) = shutter {
            out.extend_from_slice(&self.background_image);
            let mut patch = Patch::default();
            self.render_patch(st, &mut patch);
            patch.write_into(out, w);
            return;
        }
        out.resize(w * h, 0.0);
        let mut row_state;
        let mut row_frame;
        for j in 0..h {
            let st: &Frame<'_> = match shutter {
                Shutter::Rolling(f) => {
                    row_state = f(j);
                    row_frame = self.frame(&row_state);
                    &row_frame
                }
                Shutter::Global(_) => unreachable!("handled above"),
            };
            self.classify_row(&mut top, j, st);
            self.classify_row(&mut bottom, j + 1, st);
            for i in 0..w {
                out[j * w + i] = self.pixel(i, j, &top, &bottom, |x, y, wall| self.classify(x, y, st, Some(wall)));
            }
        }
    }

    /// Renders every pixel of a global-shutter frame, with no cached
    /// background: the reference the fast path is tested against.
    pub fn render_full(&self, st: &SceneState) -> Vec<f32> {
        let (w, h) = (self.width, self.height);
        let stride = w + 1;
        let f = self.frame(st);
        let mut top: Vec<(u32, f32)> = vec![(0, 0.0); stride];
        let mut bottom: Vec<(u32, f32)> = vec![(0, 0.0); stride];
        let mut out = vec![0.0; w * h];
        for j in 0..h {
            for (i, c) in top.iter_mut().enumerate() {
                let k = j * stride + i;
                *c = self.classify(self.slopes[k][0], self.slopes[k][1], &f, Some(self.wall[k]));
            }
            for (i, c) in bottom.iter_mut().enumerate() {
                let k = (j + 1) * stride + i;
                *c = self.classify(self.slopes[k][0], self.slopes[k][1], &f, Some(self.wall[k]));
            }
            for i in 0..w {
                out[j * w + i] = self.pixel(i, j, &top, &bottom, |x, y, wall| self.classify(x, y, &f, Some(wall)));
            }
        }
        out
    }

    /// Renders a global-shutter frame.
    pub fn render(&self, st: &SceneState) -> Vec<f32> {
        let mut out = Vec::new();
        self.render_into(&mut out, Shutter::Global(st));
        out
    }
}

/// Converts a 0..1 image to 8-bit with rounding and clamping.
pub fn to_u8(img: &[f32]) -> Vec<u8> {
    img.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect()
}
