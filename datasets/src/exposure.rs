//! One camera frame from the states across its exposure: the blur
//! sub-frames rendered and averaged, then the camera effects, in 8 bits.
//!
//! [`Exposure::expose`] works only where something moves. Every sub-frame
//! is the cached background outside its [`Patch`], so outside the union of
//! the sub-frames' patches the average is the background's, and with
//! noise-free effects so is the output: it is computed once. Inside the
//! union, each pixel is averaged in the same order and with the same
//! arithmetic as [`Exposure::expose_reference`], which renders every
//! sub-frame whole with [`Renderer::render_full`].

use crate::effects::ImageEffects;
use crate::render::{Patch, Renderer, SceneState};
use crate::rng::Rng;

/// Which renderer draws the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RenderPath {
    /// Only what moves, over the cached background (the default).
    #[default]
    Patched,
    /// Every pixel of every sub-frame ([`Renderer::render_full`]): the
    /// reference, about ten times slower.
    Reference,
}

/// The background's share of a frame of `n` sub-frames.
struct StillFrame {
    subframes: usize,
    /// Σ background / n over n sub-frames, as the average computes it.
    average: Vec<f32>,
    /// Its 8-bit output, when the effects are noise-free.
    pixels: Option<Vec<u8>>,
}

/// Renders camera frames of one rig with one set of effects.
pub struct Exposure {
    renderer: Renderer,
    effects: ImageEffects,
    /// The still frames of each sub-frame count met so far.
    stills: Vec<StillFrame>,
    patches: Vec<Patch>,
    /// A sub-frame: the background with the current patch written over it.
    subframe: Vec<f32>,
    /// Per image row, the union (lo, hi) of the sub-frames' patches.
    union: Vec<(usize, usize)>,
    /// The average over the union, row after row.
    average: Vec<f32>,
    pixels: Vec<u8>,
}

impl std::fmt::Debug for Exposure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Exposure").field("renderer", &self.renderer).field("effects", &self.effects).finish()
    }
}

impl Exposure {
    /// Frames of `renderer`'s rig through `effects` (validated by the caller).
    pub fn new(renderer: Renderer, effects: ImageEffects) -> Self {
        let subframe = renderer.background().to_vec();
        Self { renderer, effects, stills: Vec::new(), patches: Vec::new(), subframe, union: Vec::new(), average: Vec::new(), pixels: Vec::new() }
    }

    /// The renderer.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The 8-bit frame (row-major) that sees `states` in turn across its
    /// exposure (one per blur sub-frame, at least one). `rng` draws the
    /// noise.
    pub fn expose(&mut self, states: &[SceneState], rng: &mut Rng) -> &[u8] {
        let n = states.len().max(1);
        self.patches.resize_with(n, Patch::default);
        for (st, patch) in states.iter().zip(&mut self.patches) {
            self.renderer.render_patch(st, patch);
        }
        self.compose(n, rng)
    }

    /// [`Exposure::expose`] through a rolling shutter: sub-frame i of `n`
    /// sees `scene_at(i, r)` on image row r (its rows drawn in bands of
    /// `band` rows, each at its middle row's state).
    pub fn expose_rolling(&mut self, n: usize, scene_at: &dyn Fn(usize, f64) -> SceneState, band: usize, rng: &mut Rng) -> &[u8] {
        let n = n.max(1);
        self.patches.resize_with(n, Patch::default);
        for (i, patch) in self.patches.iter_mut().enumerate().take(n) {
            self.renderer.render_patch_rolling(&|r| scene_at(i, r), band, patch);
        }
        self.compose(n, rng)
    }

    /// The frame of the first `n` patches averaged over the still frame.
    fn compose(&mut self, n: usize, rng: &mut Rng) -> &[u8] {
        let (w, h) = (self.renderer.width(), self.renderer.height());
        let at = match self.stills.iter().position(|s| s.subframes == n) {
            Some(at) => at,
            None => {
                self.stills.push(self.still_frame(n));
                self.stills.len() - 1
            }
        };
        let still = &self.stills[at];
        // per row, the union of the patches (each has at most one run per row)
        self.union.clear();
        self.union.resize(h, (usize::MAX, 0));
        for r in self.patches.iter().flat_map(|p| &p.runs) {
            let u = &mut self.union[r.row];
            *u = (u.0.min(r.col), u.1.max(r.col + r.len - 1));
        }
        self.average.clear();
        let len: usize = self.union.iter().filter(|u| u.0 <= u.1).map(|u| u.1 - u.0 + 1).sum();
        self.average.resize(len, 0.0);
        let n_f = n as f32;
        let background = self.renderer.background();
        for patch in &self.patches {
            patch.write_into(&mut self.subframe, w);
            let mut at = 0;
            for (row, u) in self.union.iter().enumerate().filter(|(_, u)| u.0 <= u.1) {
                let src = &self.subframe[row * w + u.0..=row * w + u.1];
                for (a, b) in self.average[at..at + src.len()].iter_mut().zip(src) {
                    *a += b / n_f;
                }
                at += src.len();
            }
            for r in &patch.runs {
                let k = r.row * w + r.col;
                self.subframe[k..k + r.len].copy_from_slice(&background[k..k + r.len]);
            }
        }
        self.pixels.clear();
        match &still.pixels {
            Some(px) => {
                self.pixels.extend_from_slice(px);
                let mut at = 0;
                for (row, u) in self.union.iter().enumerate().filter(|(_, u)| u.0 <= u.1) {
                    let (k, len) = (row * w + u.0, u.1 - u.0 + 1);
                    self.effects.apply_span(&self.average[at..at + len], k, w, h, &mut self.pixels[k..k + len]);
                    at += len;
                }
            }
            None => {
                // noise draws run over the whole image in order
                let mut img = still.average.clone();
                let mut at = 0;
                for (row, u) in self.union.iter().enumerate().filter(|(_, u)| u.0 <= u.1) {
                    let (k, len) = (row * w + u.0, u.1 - u.0 + 1);
                    img[k..k + len].copy_from_slice(&self.average[at..at + len]);
                    at += len;
                }
                self.pixels = self.effects.apply(&img, w, h, rng);
            }
        }
        &self.pixels
    }

    /// [`Exposure::expose`] the slow way: every sub-frame rendered whole by
    /// [`Renderer::render_full`] and averaged over the whole image.
    pub fn expose_reference(&self, states: &[SceneState], rng: &mut Rng) -> Vec<u8> {
        let (w, h) = (self.renderer.width(), self.renderer.height());
        let n = states.len().max(1) as f32;
        let mut acc = vec![0.0f32; w * h];
        for st in states {
            let full = self.renderer.render_full(st);
            acc.iter_mut().zip(&full).for_each(|(a, b)| *a += b / n);
        }
        self.effects.apply(&acc, w, h, rng)
    }

    fn still_frame(&self, n: usize) -> StillFrame {
        let background = self.renderer.background();
        let mut average = vec![0.0f32; background.len()];
        for _ in 0..n {
            average.iter_mut().zip(background).for_each(|(a, b)| *a += b / n as f32);
        }
        let pixels = self.effects.is_deterministic().then(|| {
            let mut px = vec![0u8; average.len()];
            self.effects.apply_span(&average, 0, self.renderer.width(), self.renderer.height(), &mut px);
            px
        });
        StillFrame { subframes: n, average, pixels }
    }
}
