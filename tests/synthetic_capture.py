"""Analytic RGB-D captures for tests: a table plane with axis-aligned boxes, ray-cast in numpy.

No renderer involved, so loader and backend tests do not depend on the rendering stack.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from real2sim.camera import intrinsics_matrix, look_at

DEFAULT_BOXES = (  # (centre xyz, size xyz) metres, world frame; resting on the table z = 0
    ((0.00, 0.00, 0.04), (0.08, 0.06, 0.08)),
    ((0.12, 0.10, 0.03), (0.05, 0.05, 0.06)),
    ((-0.10, 0.12, 0.05), (0.06, 0.04, 0.10)),
)
COLORS = ((200, 40, 40), (40, 160, 60), (40, 60, 200))


def render_boxes(
    width=160,
    height=120,
    boxes=DEFAULT_BOXES,
    eye=(-0.45, 0.0, 0.40),
    target=(0.0, 0.05, 0.0),
    table_half=0.35,
):
    """Ray-cast a table (z = 0, |x|,|y| < table_half) and boxes.

    Returns:
        rgb (H, W, 3) uint8, depth (H, W) float32 metres (0 = no hit), K (3, 3),
        T_wc (4, 4), instance (H, W) int (0 = table/none, k = box k-1).
    """
    f = 0.9 * width
    K = intrinsics_matrix(f, f, width / 2 - 0.5, height / 2 - 0.5)
    T_wc = look_at(np.array(eye), np.array(target))
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    dirs_c = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    dirs = dirs_c @ T_wc[:3, :3].T
    o = T_wc[:3, 3]
    t_best = np.full((height, width), np.inf)
    inst = np.zeros((height, width), int)
    # table top
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / dirs[..., 2]
    hit = o + t[..., None] * dirs
    ok = (t > 0) & (np.abs(hit[..., 0]) < table_half) & (np.abs(hit[..., 1]) < table_half)
    t_best[ok] = t[ok]
    for k, (c, s) in enumerate(boxes):
        lo, hi = np.array(c) - np.array(s) / 2, np.array(c) + np.array(s) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - o) / dirs
            t2 = (hi - o) / dirs
        tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
        ok = (tmax >= tmin) & (tmin > 0) & (tmin < t_best)
        t_best[ok] = tmin[ok]
        inst[ok] = k + 1
    depth = np.where(np.isfinite(t_best), t_best * dirs_c[..., 2], 0).astype(np.float32)
    rgb = np.full((height, width, 3), 170, np.uint8)
    rgb[np.isfinite(t_best)] = (150, 120, 90)
    for k in range(len(boxes)):
        rgb[inst == k + 1] = COLORS[k % len(COLORS)]
    return rgb, depth, K, T_wc, inst


def write_capture(folder: Path, with_pose: bool = True, depth_format: str = "png", **kw) -> Path:
    """Write a capture in the RGB-D folder format; returns the folder."""
    rgb, depth, K, T_wc, _ = render_boxes(**kw)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "color.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cam = {
        "fx": K[0, 0],
        "fy": K[1, 1],
        "cx": K[0, 2],
        "cy": K[1, 2],
        "width": rgb.shape[1],
        "height": rgb.shape[0],
        "depth_scale": 0.0001,
    }
    if depth_format == "png":
        cv2.imwrite(str(folder / "depth.png"), np.round(depth / 0.0001).astype(np.uint16))
    else:
        np.save(folder / "depth.npy", depth)
    if with_pose:
        cam["T_wc"] = T_wc.tolist()
        cam["B"] = {"center": [0.0, 0.0, 0.4], "size": [1.0, 1.0, 1.0]}
    (folder / "camera.json").write_text(json.dumps(cam))
    return folder
