#!/usr/bin/env python3
"""The simple baseline of issue #11, from independent tools, beside our track.

θ: the AprilTag 3 detector (pupil-apriltags, decimate 1, edge refinement)
finds the rod tags; the centres of the two found farthest apart along the
rod are back-projected through the rig's camera (plumb_bob undone) onto the
rod plane y = -rod_thickness/2, and θ is the direction of the line through
them. A frame with fewer than two rod tags has no baseline θ.
ω: a Savitzky–Golay derivative (a local quadratic fitted by least squares
over a window of frames, evaluated at the frame's time; frames without θ
are left out of the window). The windows 5, 7, ..., 21 are all tried and
each reported; the best is the baseline's figure.

Usage: baseline.py DIR --fps FPS [--track OURS.csv] [--json]
DIR is the layout `render_other.py` and `pendulum dataset export` write:
frames/NNNNN.{png,jpg}, gt.csv, rig.toml. With --track (a `pendulum track`
CSV of the same frames), ours and the baseline are also compared on the
frames where both have a measurement and the tags were visible.
"""

import argparse
import csv
import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np
from PIL import Image
from pupil_apriltags import Detector

WINDOWS = range(5, 23, 2)


def rot_from_rvec(rv):
    rv = np.asarray(rv, float)
    ang = np.linalg.norm(rv)
    if ang < 1e-15:
        return np.eye(3)
    k = rv / ang
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx


def undistort(xd, yd, dist, iters=30):
    k1, k2, p1, p2, k3 = dist
    x, y = xd, yd
    for _ in range(iters):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x = (xd - (2 * p1 * x * y + p2 * (r2 + 2 * x * x))) / radial
        y = (yd - (p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)) / radial
    return x, y


def baseline_theta(dirpath, rig):
    cam = rig['camera']
    rot = rot_from_rvec(cam['rvec'])
    tvec = np.asarray(cam['tvec'], float)
    eye = -rot.T @ tvec
    y_plane = -rig['pendulum']['rod_thickness'] / 2
    s_of = {t['id']: t['s'] for t in rig['tags']}
    det = Detector(families='tag36h11', nthreads=1, quad_decimate=1.0, refine_edges=1)
    frames = sorted(p for p in (Path(dirpath) / 'frames').iterdir() if p.suffix.lower() in ('.png', '.jpg', '.jpeg'))
    out = []
    for p in frames:
        grey = np.asarray(Image.open(p).convert('L'))
        pts = {}
        for d in det.detect(grey):
            if d.tag_id in s_of and d.tag_id not in pts:
                xn, yn = undistort((d.center[0] - cam['cx']) / cam['fx'], (d.center[1] - cam['cy']) / cam['fy'], cam['dist'])
                ray = rot.T @ np.array([xn, yn, 1.0])
                lam = (y_plane - eye[1]) / ray[1]
                pts[d.tag_id] = eye + lam * ray
        if len(pts) < 2:
            out.append(math.nan)
            continue
        ids = sorted(pts, key=lambda i: s_of[i])
        near, far = pts[ids[0]], pts[ids[-1]]
        out.append(math.atan2(far[0] - near[0], far[2] - near[2]))
    return np.array(out)


def savgol_omega(t, th, window):
    """The slope at each frame of a quadratic fitted over `window` frames."""
    half = window // 2
    om = np.full(len(th), math.nan)
    for i in range(len(th)):
        if not math.isfinite(th[i]):
            continue
        lo, hi = max(0, i - half), min(len(th), i + half + 1)
        tt, yy = t[lo:hi], th[lo:hi]
        ok = np.isfinite(yy)
        if ok.sum() < 4:
            continue
        c = np.polyfit(tt[ok] - t[i], yy[ok], 2)
        om[i] = c[1]
    return om


def rms(e):
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if len(e) else math.nan


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('dir')
    ap.add_argument('--fps', type=float, required=True)
    ap.add_argument('--track')
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args()
    d = Path(args.dir)
    rig = tomllib.loads((d / 'rig.toml').read_text())
    with open(d / 'gt.csv', newline='') as f:
        gt = list(csv.DictReader(f))
    g_th = np.array([float(r['theta']) for r in gt])
    g_om = np.array([float(r['omega']) for r in gt])
    vis = np.array([r['visible'] == '1' for r in gt])
    t = np.arange(len(gt)) / args.fps
    th = baseline_theta(d, rig)
    if len(th) != len(gt):
        sys.exit(f'{d}: {len(th)} frames but {len(gt)} rows in gt.csv')
    valid = np.isfinite(th) & vis
    oms = {w: savgol_omega(t, th, w) for w in WINDOWS}
    om_rms = {w: rms(np.where(valid, oms[w] - g_om, math.nan)) for w in WINDOWS}
    best = min(om_rms, key=lambda w: om_rms[w] if math.isfinite(om_rms[w]) else math.inf)
    deg = math.degrees
    report = {
        'frames': len(gt), 'visible': int(vis.sum()), 'baseline_valid': int(valid.sum()),
        'baseline_theta_rms_deg': deg(rms(np.where(valid, th - g_th, math.nan))),
        'baseline_theta_bias_deg': deg(float(np.mean((th - g_th)[valid]))) if valid.any() else math.nan,
        'baseline_omega_rms_deg_s': {str(w): deg(v) for w, v in om_rms.items()},
        'baseline_best_window': best,
        'baseline_best_omega_rms_deg_s': deg(om_rms[best]),
    }
    if args.track:
        with open(args.track, newline='') as f:
            ours = list(csv.DictReader(f))
        if len(ours) != len(gt):
            sys.exit(f'{args.track}: {len(ours)} rows but {len(gt)} in gt.csv')
        o_th = np.array([float(r['theta']) for r in ours])
        o_om = np.array([float(r['omega']) for r in ours])
        o_ok = np.array([r['valid'] == '1' for r in ours]) & vis
        both = o_ok & valid
        report.update({
            'ours_valid': int(o_ok.sum()), 'common': int(both.sum()),
            'ours_theta_rms_deg': deg(rms(np.where(o_ok, o_th - g_th, math.nan))),
            'common_ours_theta_rms_deg': deg(rms(np.where(both, o_th - g_th, math.nan))),
            'common_baseline_theta_rms_deg': deg(rms(np.where(both, th - g_th, math.nan))),
            # ω on the common frames where the baseline's window had enough θ
            'common_ours_omega_rms_deg_s': deg(rms(np.where(both & np.isfinite(oms[best]), o_om - g_om, math.nan))),
            'common_baseline_omega_rms_deg_s': deg(rms(np.where(both & np.isfinite(oms[best]), oms[best] - g_om, math.nan))),
        })
    if args.json:
        # a figure with no frames behind it is null, not NaN (which JSON lacks)
        def finite(v):
            if isinstance(v, dict):
                return {k: finite(x) for k, x in v.items()}
            return None if isinstance(v, float) and not math.isfinite(v) else v
        print(json.dumps(finite(report), allow_nan=False))
    else:
        for k, v in report.items():
            print(f'{k}: {v}')


if __name__ == '__main__':
    main()
