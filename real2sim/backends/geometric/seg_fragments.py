"""Merge rule of the segmentation: components of the pixel graph that touch in 3D where their
colours agree are fragments of one surface (split by an occluder or a thin crease) and join.
Points are (N, 3) float64, metres, world frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from real2sim.backends.geometric.config import SegmentationConfig

__all__ = ["merge_fragments", "same_surface_colour"]


def same_surface_colour(ca, cb, ra, rb, cfg: SegmentationConfig) -> bool:
    """Whether two colour samples are one surface's: (3,) weighted Lab medians ``ca``, ``cb``
    within ``merge_color``, or (3,) mean RGB ``ra``, ``rb`` of one chromaticity (rgb / sum,
    within ``merge_chroma``) at intensities within a factor ``merge_shading`` (diffuse shading
    scales a colour's intensity, not its chromaticity; black and white differ by far more)."""
    if np.linalg.norm(ca - cb) <= cfg.merge_color:
        return True
    if cfg.merge_chroma <= 0:
        return False
    ia, ib = float(ra.sum()), float(rb.sum())
    if min(ia, ib) < 30 or max(ia, ib) > cfg.merge_shading * min(ia, ib):
        return False
    return float(np.linalg.norm(ra / ia - rb / ib)) <= cfg.merge_chroma


def merge_fragments(
    comp: np.ndarray,
    pts: np.ndarray,
    lab: np.ndarray,
    cfg: SegmentationConfig,
    rgb: np.ndarray | None = None,
) -> np.ndarray:
    """Union components that touch in 3D (< merge_distance) where their colours agree
    (``same_surface_colour``): the colours of the two components' points within
    ``merge_distance`` of each other (the colours on both sides of the contact, not the
    components' overall colours, which blur together in low-saturation real images).

    Args:
        comp: (N,) component id per point; pts: (N, 3) [m]; lab: (N, 3) float32 Lab;
        rgb: (N, 3) uint8 or None (no chromaticity test).

    Returns:
        (N,) component ids, each union named by one of its members.
    """
    counts = np.bincount(comp)
    big = np.nonzero(counts >= max(10, cfg.min_pixels // 3))[0]
    if len(big) < 2:
        return comp
    w = np.array([cfg.merge_lightness, 1.0, 1.0])
    rgb = np.zeros_like(lab) if rgb is None else rgb.astype(np.float64)
    trees, colors, rgbs, boxes = {}, {}, {}, {}
    for k in big:
        m = comp == k
        p, c, q = pts[m], lab[m], rgb[m]
        if len(p) > 3000:
            step = len(p) // 3000 + 1
            p, c, q = p[::step], c[::step], q[::step]
        trees[k] = cKDTree(p)
        colors[k] = c * w
        rgbs[k] = q
        boxes[k] = (p.min(axis=0) - cfg.merge_distance, p.max(axis=0) + cfg.merge_distance)
    parent = {k: k for k in big}

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i, a in enumerate(big):
        for b in big[i + 1 :]:
            if (boxes[a][0] > boxes[b][1]).any() or (boxes[b][0] > boxes[a][1]).any():
                continue
            near = trees[a].query_ball_tree(trees[b], cfg.merge_distance)
            ia = [j for j, lst in enumerate(near) if lst]
            if not ia:
                continue
            ib = np.unique(np.concatenate([near[j] for j in ia]).astype(np.int64))
            ca = np.median(colors[a][ia], axis=0)
            cb = np.median(colors[b][ib], axis=0)
            ra, rb = rgbs[a][ia].mean(axis=0), rgbs[b][ib].mean(axis=0)
            if same_surface_colour(ca, cb, ra, rb, cfg):
                parent[find(b)] = find(a)
    remap = np.arange(len(counts))
    for k in big:
        remap[k] = find(k)
    return remap[comp]
