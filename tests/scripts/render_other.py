#!/usr/bin/env python3
"""Renders pendulum recordings the way our renderer does not.

The tracker's figures must hold on data made differently from our own
datasets (`pendulum dataset generate`). This renderer shares no code, no
geometry routine and no image model with ours. It is written from
../shared/interfaces.md alone, with numpy and Pillow:

- rays: every pixel is sampled 16 times (a jittered 4x4 grid), each sample
  at its own instant of the exposure (stratified, shuffled per pixel), so
  anti-aliasing and motion blur both come from averaging point samples in
  linear light, as a ray tracer does;
- lens: plumb_bob distortion, undone per sample by fixed-point iteration;
- tags: tag36h11 bitmaps decoded from the AprilTag C library's own code
  table (tag36h11.c) and drawn as its `apriltag_to_image` draws them, on a
  printed panel with an extra white margin;
- scene: a textured, cluttered background, a rod, a cart whose front face
  carries the cart tags, and an occluder that can sweep across the rod;
- sensor: vignetting, 100 Hz light flicker, shot and read noise, the 2.2
  gamma curve of a webcam (written into the rig as `gamma`), 8-bit RGB
  with a colour cast, written as PNG or as Pillow's JPEG;
- shutter: global, or rolling (row r of H exposed at t_mid + (r/H - 0.5)
  readout, the convention interfaces.md states; the rig then says
  `readout_ms`);
- motion: analytic (sums of sines, chirps, constant rates), so θ and ω are
  exact.

Usage: render_other.py OUT_DIR --scenario NAME --tag36h11 PATH/tag36h11.c
                       [--frames N] [--seed N]

It writes OUT_DIR/frames/NNNNN.{png,jpg}, OUT_DIR/gt.csv
(frame,t,theta,omega,x,visible, t at mid-exposure of frame / fps) and
OUT_DIR/rig.toml, the layout `pendulum eval DIR --fps FPS` reads; the fps
is printed on the last line as `fps=...`.
"""

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np
from PIL import Image

SAMPLES = 16  # per pixel: a 4x4 jittered grid
GAMMA = 2.2  # the sensor's transfer curve, v = 255 (L / L_max)^(1 / GAMMA), as webcams encode


# --------------------------------------------------------------- scenarios

def sway(t):
    """A balancing-like sway: two sines in θ, a slow cart motion."""
    a1, f1, p1 = math.radians(6.0), 0.7, 0.4
    a2, f2, p2 = math.radians(2.5), 1.9, 1.3
    th = a1 * np.sin(2 * np.pi * f1 * t + p1) + a2 * np.sin(2 * np.pi * f2 * t + p2)
    om = a1 * 2 * np.pi * f1 * np.cos(2 * np.pi * f1 * t + p1) + a2 * 2 * np.pi * f2 * np.cos(2 * np.pi * f2 * t + p2)
    x = 0.08 * np.sin(2 * np.pi * 0.3 * t) + 0.02 * np.sin(2 * np.pi * 1.1 * t + 0.5)
    return th, om, x


def chirp(t, amp_deg=25.0, f0=0.3, f1=2.5, duration=10.0):
    """θ = A sin(φ), the frequency sweeping f0 → f1 over `duration`."""
    a = math.radians(amp_deg)
    k = (f1 - f0) / duration
    ph = 2 * np.pi * (f0 * t + 0.5 * k * t * t)
    dph = 2 * np.pi * (f0 + k * t)
    th = a * np.sin(ph)
    om = a * dph * np.cos(ph)
    x = 0.05 * np.sin(2 * np.pi * 0.2 * t)
    return th, om, x


def slide(t):
    """θ = 0 while the cart slides at a constant 0.08 m/s."""
    t = np.asarray(t, float)
    return np.zeros_like(t), np.zeros_like(t), -0.2 + 0.08 * t


def turn(t):
    """The rod turning at a constant 4°/s through upright, the cart still."""
    t = np.asarray(t, float)
    w = math.radians(4.0)
    return math.radians(-10.0) + w * t, np.full_like(t, w), np.zeros_like(t)


def whip(t):
    """Fast swings: ±40° at 1.8 Hz plus a 5.3 Hz ripple (up to ~520°/s)."""
    a1, f1 = math.radians(40.0), 1.8
    a2, f2 = math.radians(2.0), 5.3
    th = a1 * np.sin(2 * np.pi * f1 * t) + a2 * np.sin(2 * np.pi * f2 * t + 0.7)
    om = a1 * 2 * np.pi * f1 * np.cos(2 * np.pi * f1 * t) + a2 * 2 * np.pi * f2 * np.cos(2 * np.pi * f2 * t + 0.7)
    x = 0.03 * np.sin(2 * np.pi * 0.5 * t)
    return th, om, x


# The scene of the rolling-shutter scenarios, whatever their motion.
ROLLING_SCENE = dict(
    size=(640, 480), f=(700.0, 700.0), c=(320.0, 240.0), dist=(0.0, 0.0, 0.0, 0.0, 0.0),
    eye=(0.0, -1.0, 0.25), target=(0.0, 0.0, 0.25), roll_deg=0.0,
    fps=60.0, exposure_ms=2.0, readout_ms=25.0, ext='png', noise=0.5,
    length=0.6, rod_width=0.05, rod_thickness=0.01,
    tags=[(3, 0.04, 0.2), (8, 0.04, 0.45)],
    cart_tags=[(21, 0.03, -0.07, 0.03, -0.06)], occluder=None)

# 640x480, the fast swings in good light with larger tags and a cart tag
# beside the pivot, 3 ms exposures: our `fast` preset's envelope, made here.
WHIP_SCENE = dict(
    size=(640, 480), f=(640.0, 641.0), c=(318.2, 244.9), dist=(-0.07, 0.01, 0.0, 0.0, 0.0),
    eye=(0.02, -1.0, 0.24), target=(0.0, 0.0, 0.24), roll_deg=-1.2,
    fps=120.0, exposure_ms=3.0, motion=whip, ext='png', noise=1.0,
    length=0.6, rod_width=0.065, rod_thickness=0.01,
    tags=[(9, 0.05, 0.2), (14, 0.05, 0.46)],
    cart_tags=[(30, 0.032, -0.075, 0.03, -0.06)], occluder=None)

# Each scenario: camera, lens, rig, motion, exposure and output format.
SCENARIOS = {
    # An off-centre 800x600 camera with barrel distortion, tilted and
    # rolled, at 50 fps, three rod tags, one cart tag, JPEG frames.
    'sway50': dict(
        size=(800, 600), f=(905.0, 902.0), c=(411.3, 288.7), dist=(-0.11, 0.05, 0.0006, -0.0004, 0.0),
        eye=(0.06, -1.2, 0.40), target=(0.0, 0.0, 0.25), roll_deg=2.5,
        fps=50.0, exposure_ms=4.0, motion=sway, ext='jpg', quality=90, noise=1.0,
        length=0.62, rod_width=0.045, rod_thickness=0.012,
        tags=[(7, 0.036, 0.16), (12, 0.036, 0.34), (19, 0.036, 0.52)],
        cart_tags=[(33, 0.03, 0.05, 0.032, -0.055)], occluder=None),
    # A wide 1280x720 camera at 30 fps with a 10 ms exposure: large blur
    # on every swing, PNG frames, an occluder sweeping across the rod.
    'chirp30': dict(
        size=(1280, 720), f=(760.0, 760.0), c=(652.0, 351.0), dist=(-0.21, 0.06, 0.0, 0.0, -0.008),
        eye=(-0.08, -0.85, 0.30), target=(0.0, 0.0, 0.26), roll_deg=-1.5,
        fps=30.0, exposure_ms=10.0, motion=chirp, ext='png', noise=1.5,
        length=0.58, rod_width=0.05, rod_thickness=0.01,
        tags=[(2, 0.04, 0.2), (5, 0.04, 0.46)],
        cart_tags=[(40, 0.035, -0.06, 0.03, -0.06), (41, 0.035, 0.06, 0.03, -0.06)],
        occluder=dict(t0=3.0, t1=4.5, y=-0.30, width=0.07, z=(0.05, 0.75), x=(-0.45, 0.45))),
    # The fast swings at 120 fps.
    'whip120': dict(WHIP_SCENE),
    # The same scene and swings at 60 fps: twice the motion between frames
    # (up to ~8.7° at the ripple's peaks), the same 3 ms exposure.
    'whip60': dict(WHIP_SCENE, fps=60.0),
    # whip60 varied one thing at a time, to tell where its fast frames' θ
    # errors come from (issue #24): no blur at all, half the blur (1.5 ms,
    # about a tag cell at the top tag's fastest), and other tag ids (other
    # bit patterns beside the black border).
    'whip60sharp': dict(WHIP_SCENE, fps=60.0, exposure_ms=0.0),
    'whip60half': dict(WHIP_SCENE, fps=60.0, exposure_ms=1.5),
    'whip60ids': dict(WHIP_SCENE, fps=60.0, tags=[(5, 0.05, 0.2), (22, 0.05, 0.46)]),
    # 640x480 at 100 fps, fast whip swings, 2.5 ms exposure, dim and noisy.
    'whip100': dict(
        size=(640, 480), f=(610.0, 612.0), c=(322.5, 236.0), dist=(-0.05, 0.0, 0.0, 0.0, 0.0),
        eye=(0.0, -0.95, 0.22), target=(0.0, 0.0, 0.25), roll_deg=0.8,
        fps=100.0, exposure_ms=2.5, motion=whip, ext='png', noise=3.0, gain=0.55,
        length=0.6, rod_width=0.055, rod_thickness=0.01,
        tags=[(0, 0.042, 0.22), (1, 0.042, 0.47)],
        cart_tags=[], occluder=None),
    # A rolling shutter, as the convention states it: row r is exposed at
    # t_mid + (r/H - 0.5) readout. 640x480 at 60 fps, the camera 1 m from
    # the rig, rod tags at s = 0.20 and 0.45 m (175 rows apart), a 25 ms
    # readout; the cart sliding at a constant speed, or the rod turning.
    'slide60': dict(ROLLING_SCENE, motion=slide),
    'turn60': dict(ROLLING_SCENE, motion=turn),
}


# ------------------------------------------------------------------- tags

def tag36h11_bitmaps(c_source):
    """id -> 10x10 bitmap (1 = white), as apriltag_to_image draws it."""
    text = Path(c_source).read_text()
    codes = [int(h, 16) for h in re.findall(r'0x([0-9a-fA-F]+)UL', text.split('codedata[', 1)[1].split('};', 1)[0])]
    bx = {int(i): int(v) for i, v in re.findall(r'bit_x\[(\d+)\]\s*=\s*(\d+);', text)}
    by = {int(i): int(v) for i, v in re.findall(r'bit_y\[(\d+)\]\s*=\s*(\d+);', text)}
    nbits = int(re.search(r'nbits\s*=\s*(\d+);', text).group(1))
    width_at_border = int(re.search(r'width_at_border\s*=\s*(\d+);', text).group(1))
    total = int(re.search(r'total_width\s*=\s*(\d+);', text).group(1))
    if len(codes) != 587 or nbits != 36 or len(bx) != 36 or total != 10 or width_at_border != 8:
        sys.exit(f'{c_source}: not the tag36h11 family this renderer knows')

    def bitmap(idx):
        code = codes[idx]
        im = np.zeros((total, total), np.uint8)
        wb = width_at_border + 2
        ws = (total - wb) // 2
        for i in range(wb - 1):  # the white ring, drawn as apriltag_to_image does
            im[ws, ws + i] = 1
            im[ws + i, total - 1 - ws] = 1
            im[total - 1 - ws, ws + i + 1] = 1
            im[ws + 1 + i, ws] = 1
        bs = (total - width_at_border) // 2
        for i in range(nbits):
            if code & (1 << (nbits - i - 1)):
                im[by[i] + bs, bx[i] + bs] = 1
        return im
    return bitmap


# ----------------------------------------------------------------- camera

def rodrigues(rot):
    """Rotation matrix -> rotation vector."""
    c = max(-1.0, min(1.0, (np.trace(rot) - 1) / 2))
    ang = math.acos(c)
    if ang < 1e-12:
        return np.zeros(3)
    w = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if math.pi - ang < 1e-6:
        # near 180°: the axis from the symmetric part
        b = (rot + np.eye(3)) / 2
        axis = np.sqrt(np.maximum(np.diag(b), 0))
        axis *= np.sign(w + (w == 0))
        return axis / np.linalg.norm(axis) * ang
    return w / (2 * math.sin(ang)) * ang


def look_at(eye, target, roll_deg):
    """World->camera rotation (OpenCV camera axes) and translation."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = math.radians(roll_deg)
    x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
    rot = np.stack([x, y, z])
    return rot, -rot @ eye


def undistort(xd, yd, dist, iters=20):
    """Distorted normalised coordinates -> ideal ones (plumb_bob)."""
    k1, k2, p1, p2, k3 = dist
    x, y = xd.copy(), yd.copy()
    for _ in range(iters):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xd - dx) / radial
        y = (yd - dy) / radial
    return x, y


def project(pts, rot, tvec, f, c, dist):
    """World points (N,3) -> pixels (N,2), plumb_bob."""
    pc = pts @ rot.T + tvec
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([f[0] * xd + c[0], f[1] * yd + c[1]], axis=1)


# ------------------------------------------------------------------ scene

def background(w, h, rng):
    """Linear-light clutter: smooth noise, posters, stripes and dots."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    bg = np.full((h, w), 0.35)
    for _ in range(6):  # smooth blotches
        fx, fy = rng.uniform(0.002, 0.02, 2)
        bg += 0.05 * np.sin(2 * np.pi * (fx * xx + rng.uniform())) * np.sin(2 * np.pi * (fy * yy + rng.uniform()))
    for _ in range(25):  # posters with hard edges
        x0, y0 = rng.uniform(0, w), rng.uniform(0, h)
        sw, sh = rng.uniform(10, w / 5), rng.uniform(10, h / 5)
        m = (np.abs(xx - x0) < sw / 2) & (np.abs(yy - y0) < sh / 2)
        bg[m] = rng.uniform(0.03, 0.9)
    for _ in range(3):  # striped patches: edges a detector will look at
        x0, y0, s = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(40, 120)
        m = (np.abs(xx - x0) < s) & (np.abs(yy - y0) < s / 2)
        stripes = (np.floor((xx + yy) / rng.uniform(4, 12)) % 2) * 0.8 + 0.05
        bg[m] = stripes[m]
    for _ in range(60):  # dark dots
        x0, y0, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(2, 9)
        bg[(xx - x0) ** 2 + (yy - y0) ** 2 < r * r] = 0.05
    bg += rng.normal(0, 0.01, bg.shape)  # fine texture
    return np.clip(bg, 0.02, 0.95)


def occluder_x(occ, t):
    """The occluder's centre along X at t, within its sweep."""
    return occ['x'][0] + (occ['x'][1] - occ['x'][0]) * (t - occ['t0']) / (occ['t1'] - occ['t0'])


class Scene:
    def __init__(self, sc, bitmap, rng):
        self.sc = sc
        self.w, self.h = sc['size']
        self.f, self.c, self.dist = sc['f'], sc['c'], sc['dist']
        self.rot, self.tvec = look_at(sc['eye'], sc['target'], sc['roll_deg'])
        self.eye = -self.rot.T @ self.tvec
        self.bg = background(self.w, self.h, rng)
        self.bitmaps = {i: bitmap(i) for i, _, _ in sc['tags']}
        self.bitmaps.update({i: bitmap(i) for i, *_ in sc['cart_tags']})
        # vignetting, in linear light
        yy, xx = np.mgrid[0:self.h, 0:self.w]
        r2 = ((xx - self.w / 2) ** 2 + (yy - self.h / 2) ** 2) / (self.w / 2) ** 2
        self.vignette = 1.0 - 0.25 * r2
        # the sample pattern: 4x4 jittered offsets per pixel, ideal rays
        # per sample, the exposure strata shuffled per pixel
        gx, gy = np.meshgrid(np.arange(4), np.arange(4))
        self.offsets = np.stack([gx.ravel(), gy.ravel()], 1)  # (16,2) cells
        self.jitter = rng.uniform(0, 1, (self.h, self.w, SAMPLES, 2)).astype(np.float32)
        self.strata = np.argsort(rng.uniform(size=(self.h, self.w, SAMPLES)), axis=2).astype(np.int8)
        # the camera is still: each sample's ideal ray is found once
        self.xn = np.empty((self.h, self.w, SAMPLES), np.float32)
        self.yn = np.empty_like(self.xn)
        for y0 in range(0, self.h, 64):
            y1 = min(self.h, y0 + 64)
            yy, xx = np.mgrid[y0:y1, 0:self.w].astype(np.float64)
            j = self.jitter[y0:y1].astype(np.float64)
            # OpenCV's pixel convention: pixel (i, j) is centred on (i, j)
            u = xx[..., None] - 0.5 + (self.offsets[:, 0] + j[..., 0]) / 4.0
            v = yy[..., None] - 0.5 + (self.offsets[:, 1] + j[..., 1]) / 4.0
            self.xn[y0:y1], self.yn[y0:y1] = undistort((u - self.c[0]) / self.f[0], (v - self.c[1]) / self.f[1], self.dist)

    def rays(self, x0, x1, y0, y1):
        """Ideal normalised ray coordinates of the ROI's samples (H,W,S)."""
        return self.xn[y0:y1, x0:x1].astype(np.float64), self.yn[y0:y1, x0:x1].astype(np.float64)

    def rod_axes(self, t, motion):
        """The cart's x, u(θ), r(θ) and the rod plane's pivot point at t."""
        th, _, x = motion(np.array(t))
        th, x = float(th), float(x)
        u = np.array([math.sin(th), 0, math.cos(th)])
        r = np.array([math.cos(th), 0, -math.sin(th)])
        return x, u, r, np.array([x, -self.sc['rod_thickness'] / 2, 0])

    def rois(self, t0, t1, motion):
        """Boxes covering the pixels the moving parts touch during [t0, t1]:
        four along the rod, one round the cart, one round the occluder."""
        sc = self.sc
        half = max(sc['rod_width'], max(s for _, s, _ in sc['tags']) * 11 / 8) / 2
        edges = np.linspace(-0.03, sc['length'], 5)
        groups = [[] for _ in range(6)]
        for t in np.linspace(t0, t1, 5):
            x, u, r, piv = self.rod_axes(t, motion)
            for k in range(4):
                for s in edges[k:k + 2]:
                    for a in (-half, half):
                        groups[k].append(piv + s * u + a * r)
            for cx in (x - 0.12, x + 0.12):
                for cz in (-0.12, 0.0):
                    groups[4].append([cx, -0.04, cz])
            occ = sc.get('occluder')
            if occ and occ['t0'] <= t <= occ['t1']:
                ox = occluder_x(occ, t)
                for cx in (ox - occ['width'] / 2, ox + occ['width'] / 2):
                    for cz in occ['z']:
                        groups[5].append([cx, occ['y'], cz])
        boxes = []
        for g in groups:
            if not g:
                continue
            px = project(np.array(g, float), self.rot, self.tvec, self.f, self.c, self.dist)
            x0 = int(max(0, math.floor(px[:, 0].min()) - 3))
            x1 = int(min(self.w, math.ceil(px[:, 0].max()) + 4))
            y0 = int(max(0, math.floor(px[:, 1].min()) - 3))
            y1 = int(min(self.h, math.ceil(px[:, 1].max()) + 4))
            if x1 > x0 and y1 > y0:
                boxes.append((x0, x1, y0, y1))
        return boxes

    def radiance(self, xn, yn, ts, motion, bg):
        """Linear radiance of each sample at its own time."""
        sc = self.sc
        d = np.stack([xn, yn, np.ones_like(xn)], -1) @ self.rot  # R^T d_c
        o = self.eye
        out = np.broadcast_to(bg[..., None], xn.shape).copy()
        th, _, x = motion(ts)
        sin, cos = np.sin(th), np.cos(th)

        def hit(y_plane):
            lam = (y_plane - o[1]) / d[..., 1]
            return o[0] + lam * d[..., 0], o[2] + lam * d[..., 2], lam > 0

        def panel(a, b, size, bm, inside_mask):
            """Writes a tag panel: the 10x10 bitmap plus half a cell of white."""
            cell = size / 8
            col = a / cell + 5
            row = 5 - b / cell
            m = inside_mask & (col > -0.5) & (col < 10.5) & (row > -0.5) & (row < 10.5)
            ci = np.clip(np.floor(col[m]).astype(int), 0, 9)
            ri = np.clip(np.floor(row[m]).astype(int), 0, 9)
            inner = (col[m] >= 0) & (col[m] < 10) & (row[m] >= 0) & (row[m] < 10)
            val = np.where(inner & (bm[ri, ci] == 0), 0.035, 0.86)
            out[m] = val

        # rod and its tags, plane y = -t/2
        px, pz, ok = hit(-sc['rod_thickness'] / 2)
        rx, rz = px - x, pz
        a = rx * cos - rz * sin      # along r(θ)
        s = rx * sin + rz * cos      # along u(θ)
        rod = ok & (np.abs(a) <= sc['rod_width'] / 2) & (s >= -0.02) & (s <= sc['length'])
        out[rod] = 0.45 + 0.1 * np.clip(a[rod] / sc['rod_width'], -0.5, 0.5)
        for tid, size, s_k in sc['tags']:
            panel(a, s - s_k, size, self.bitmaps[tid], ok)
        # cart front face at y = -dy (of the first cart tag, else 3 cm)
        dy = sc['cart_tags'][0][3] if sc['cart_tags'] else 0.03
        px, pz, ok = hit(-dy)
        cart = ok & (np.abs(px - x) <= 0.11) & (pz <= -0.012) & (pz >= -0.11)
        out[cart] = 0.2
        for tid, size, dx, _, dz in sc['cart_tags']:
            panel(px - x - dx, pz - dz, size, self.bitmaps[tid], ok)
        occ = sc.get('occluder')
        if occ:
            span = occ['t1'] - occ['t0']
            ox = occ['x'][0] + (occ['x'][1] - occ['x'][0]) * np.clip((ts - occ['t0']) / span, 0, 1)
            live = (ts >= occ['t0']) & (ts <= occ['t1'])
            px, pz, ok = hit(occ['y'])
            m = ok & live & (np.abs(px - ox) <= occ['width'] / 2) & (pz >= occ['z'][0]) & (pz <= occ['z'][1])
            out[m] = 0.6
        return out

    def visible(self, t0, t1, motion):
        """Every rod tag's printed area (10 cells) in view and uncovered."""
        sc = self.sc
        occ = sc.get('occluder')
        for t in np.linspace(t0, t1, 5):
            x, u, r, piv = self.rod_axes(t, motion)
            for _, size, s_k in sc['tags']:
                g = np.linspace(-5, 5, 5) * size / 8
                pts = np.array([piv + (s_k + b) * u + a * r for a in g for b in g])
                px = project(pts, self.rot, self.tvec, self.f, self.c, self.dist)
                if (px < -0.5).any() or (px[:, 0] > self.w - 0.5).any() or (px[:, 1] > self.h - 0.5).any():
                    return False
                if occ and occ['t0'] <= t <= occ['t1']:
                    ox = occluder_x(occ, t)
                    # the rays from the eye through these points, at the occluder's plane
                    lam = (occ['y'] - self.eye[1]) / (pts[:, 1] - self.eye[1])
                    hx = self.eye[0] + lam * (pts[:, 0] - self.eye[0])
                    hz = self.eye[2] + lam * (pts[:, 2] - self.eye[2])
                    if ((np.abs(hx - ox) <= occ['width'] / 2) & (hz >= occ['z'][0]) & (hz <= occ['z'][1])).any():
                        return False
        return True


def rig_toml(sc, rot, tvec):
    w, h = sc['size']
    rv = rodrigues(rot)
    lines = [
        '# written by tests/scripts/render_other.py (the independent renderer)',
        '[camera]', f'width = {w}', f'height = {h}',
        f'fx = {sc["f"][0]!r}', f'fy = {sc["f"][1]!r}', f'cx = {sc["c"][0]!r}', f'cy = {sc["c"][1]!r}',
        'dist = [' + ', '.join(repr(float(v)) for v in sc['dist']) + ']',
        'rvec = [' + ', '.join(repr(float(v)) for v in rv) + ']',
        'tvec = [' + ', '.join(repr(float(v)) for v in tvec) + ']',
        f'exposure_ms = {sc["exposure_ms"]!r}', f'gamma = {GAMMA!r}']
    if sc.get('readout_ms'):
        lines += [f'readout_ms = {sc["readout_ms"]!r}']
    lines += ['',
        '[pendulum]', f'length = {sc["length"]!r}', f'rod_width = {sc["rod_width"]!r}',
        f'rod_thickness = {sc["rod_thickness"]!r}', '']
    for tid, size, s in sc['tags']:
        lines += ['[[tags]]', f'id = {tid}', f'size = {size!r}', f's = {s!r}', '']
    for tid, size, dx, dy, dz in sc['cart_tags']:
        lines += ['[[cart_tags]]', f'id = {tid}', f'size = {size!r}', f'dx = {dx!r}', f'dy = {dy!r}', f'dz = {dz!r}', '']
    return '\n'.join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('out')
    ap.add_argument('--scenario', required=True, choices=sorted(SCENARIOS))
    ap.add_argument('--tag36h11', required=True, help="the AprilTag library's tag36h11.c")
    ap.add_argument('--frames', type=int, default=300)
    ap.add_argument('--seed', type=int, default=1)
    args = ap.parse_args()
    sc = SCENARIOS[args.scenario]
    rng = np.random.default_rng(args.seed)
    scene = Scene(sc, tag36h11_bitmaps(args.tag36h11), rng)
    out = Path(args.out)
    (out / 'frames').mkdir(parents=True, exist_ok=True)
    fps, exp = sc['fps'], sc['exposure_ms'] * 1e-3
    motion = sc['motion']
    gain, noise = sc.get('gain', 1.0), sc['noise']
    readout = sc.get('readout_ms', 0.0) * 1e-3
    h = sc['size'][1]
    # each row's offset from the frame's mid-exposure time (0 for a global shutter)
    row_offset = (np.arange(h, dtype=np.float64) / h - 0.5) * readout
    rows = ['frame,t,theta,omega,x,visible']
    for i in range(args.frames):
        t0 = i / fps
        lin = scene.bg.copy()
        for x0, x1, y0, y1 in scene.rois(t0 - readout / 2, t0 + exp + readout / 2, motion):
            xn, yn = scene.rays(x0, x1, y0, y1)
            strata = scene.strata[y0:y1, x0:x1].astype(np.float64)
            # each sample's instant: its stratum of the exposure, jittered
            # (where boxes overlap, the last box's samples are kept)
            ts = t0 + exp * (strata + rng.uniform(0, 1, strata.shape)) / SAMPLES + row_offset[y0:y1, None, None]
            lin[y0:y1, x0:x1] = scene.radiance(xn, yn, ts, motion, scene.bg[y0:y1, x0:x1]).mean(axis=2)
        flicker = 1.0 + 0.015 * math.sin(2 * math.pi * 100.0 * (t0 + exp / 2))
        sig = lin * scene.vignette * flicker * gain
        # shot noise (∝ √signal) and read noise, in 8-bit units of the full scale
        e = sig * 255.0
        e = e + rng.normal(0, 1, e.shape) * np.sqrt(0.25 * noise * noise * e + noise * noise)
        v = 255.0 * np.clip(e / 255.0, 0, 1) ** (1 / GAMMA)
        rgb = np.clip(np.stack([v * 1.02, v * 0.98, v * 1.05], -1) + 0.5, 0, 255).astype(np.uint8)
        img = Image.fromarray(rgb, 'RGB')
        path = out / 'frames' / f'{i:05d}.{sc["ext"]}'
        if sc['ext'] == 'jpg':
            img.save(path, quality=sc['quality'], subsampling=2)
        else:
            img.save(path)
        tm = t0 + exp / 2
        th, om, x = motion(np.array(tm))
        vis = int(scene.visible(t0 - readout / 2, t0 + exp + readout / 2, motion))
        rows.append(f'{i},{tm!r},{float(th)!r},{float(om)!r},{float(x)!r},{vis}')
        if (i + 1) % 50 == 0:
            print(f'{args.scenario}: {i + 1}/{args.frames} frames', file=sys.stderr)
    (out / 'gt.csv').write_text('\n'.join(rows) + '\n')
    (out / 'rig.toml').write_text(rig_toml(sc, scene.rot, scene.tvec))
    print(f'fps={fps!r}')


if __name__ == '__main__':
    main()
