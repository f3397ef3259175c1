"""Mask-free instance segmentation of the non-environment points.

Pixels are nodes of the image grid; neighbours are joined when their 3D points are close
(depth-discontinuity cue) and, where depth changes at all, when their colours agree (colour
cue). Connected components are the instances; fragments of one object split by an occluder are
merged back when they touch in 3D and share colour. No 2D masks, no known object count.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class SegmentationConfig:
    """Attributes:
        depth_jump_rel: neighbours split when |dz| > depth_jump_abs + depth_jump_rel * z.
        depth_jump_abs: [m].
        color_split: Lab distance above which a neighbour pair with some depth change
            (> 1/3 of the jump threshold) is split.
        flying_rel: a pixel is a flying pixel when it differs from its 5x5 median depth by more
            than flying_abs + flying_rel * z.
        flying_abs: [m].
        min_pixels: smaller components are dropped.
        min_size: components whose 3D extent is below this [m] are dropped.
        merge_distance: fragments closer than this in 3D [m] ...
        merge_color: ... with mean Lab colours closer than this are merged.
    """

    depth_jump_rel: float = 0.015
    depth_jump_abs: float = 0.006
    color_split: float = 28.0
    flying_rel: float = 0.02
    flying_abs: float = 0.01
    min_pixels: int = 60
    min_size: float = 0.015
    merge_distance: float = 0.006
    merge_color: float = 18.0


def flying_pixels(depth: np.ndarray, cfg: SegmentationConfig = SegmentationConfig()) -> np.ndarray:
    """(H, W) float32 metres -> (H, W) bool, pixels at depth edges that float between surfaces."""
    d = depth.astype(np.float32)
    med = cv2.medianBlur(d, 5)
    valid = d > 0
    return valid & (np.abs(d - med) > cfg.flying_abs + cfg.flying_rel * d)


def segment_instances(candidate: np.ndarray, depth: np.ndarray, rgb: np.ndarray,
                      points_world: np.ndarray,
                      cfg: SegmentationConfig = SegmentationConfig()) -> np.ndarray:
    """Label object pixels.

    Args:
        candidate: (H, W) bool, pixels that are neither environment nor invalid.
        depth: (H, W) float32 metres.
        rgb: (H, W, 3) uint8.
        points_world: (H, W, 3) float64, metres, world frame.

    Returns:
        (H, W) int32 labels: 0 = none, 1..M instances ordered by decreasing pixel count.
    """
    h, w = depth.shape
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    idx = np.full((h, w), -1, np.int64)
    ys, xs = np.nonzero(candidate)
    idx[ys, xs] = np.arange(len(ys))
    rows, cols = [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y0, y1 = 0, h - dy
        x0, x1 = max(0, -dx), w - max(0, dx)
        a = idx[y0:y1, x0:x1]
        b = idx[y0 + dy:y1 + dy, x0 + dx:x1 + dx]
        both = (a >= 0) & (b >= 0)
        za = depth[y0:y1, x0:x1][both]
        zb = depth[y0 + dy:y1 + dy, x0 + dx:x1 + dx][both]
        jump = np.abs(za - zb)
        thr = cfg.depth_jump_abs + cfg.depth_jump_rel * np.minimum(za, zb)
        dcol = np.linalg.norm(lab[y0:y1, x0:x1][both] - lab[y0 + dy:y1 + dy, x0 + dx:x1 + dx][both],
                              axis=-1)
        keep = (jump < thr) & ~((dcol > cfg.color_split) & (jump > thr / 3))
        rows.append(a[both][keep])
        cols.append(b[both][keep])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    n = len(ys)
    if n == 0:
        return np.zeros((h, w), np.int32)
    g = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    comp = _merge_fragments(comp, points_world[ys, xs], lab[ys, xs], cfg)
    # filter and order by size
    labels = np.zeros((h, w), np.int32)
    counts = np.bincount(comp)
    order = np.argsort(-counts, kind="stable")
    next_id = 1
    pts = points_world[ys, xs]
    for k in order:
        if counts[k] < cfg.min_pixels:
            break
        m = comp == k
        ext = np.percentile(pts[m], 95, axis=0) - np.percentile(pts[m], 5, axis=0)
        if ext.max() < cfg.min_size:
            continue
        labels[ys[m], xs[m]] = next_id
        next_id += 1
    return labels


def _merge_fragments(comp: np.ndarray, pts: np.ndarray, lab: np.ndarray,
                     cfg: SegmentationConfig) -> np.ndarray:
    """Union components that touch in 3D (< merge_distance) and share mean colour."""
    counts = np.bincount(comp)
    big = np.nonzero(counts >= max(10, cfg.min_pixels // 3))[0]
    if len(big) < 2:
        return comp
    trees, colors = {}, {}
    for k in big:
        m = comp == k
        p = pts[m]
        if len(p) > 3000:
            p = p[:: len(p) // 3000 + 1]
        trees[k] = cKDTree(p)
        colors[k] = np.median(lab[m], axis=0)
    parent = {k: k for k in big}

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i, a in enumerate(big):
        for b in big[i + 1:]:
            if np.linalg.norm(colors[a] - colors[b]) > cfg.merge_color:
                continue
            if trees[a].count_neighbors(trees[b], cfg.merge_distance) > 0:
                parent[find(b)] = find(a)
    remap = np.arange(len(counts))
    for k in big:
        remap[k] = find(k)
    return remap[comp]
