"""Mask-free instance segmentation of the non-environment points.

Pixels are nodes of the image grid; neighbours are joined when their 3D points are close
(depth-discontinuity cue) and, where depth changes at all, when their colours agree (colour
cue). Connected components are the instances; fragments of one object split by an occluder are
merged back when they touch in 3D and share colour. No 2D masks, no known object count.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from real2sim.backends.geometric.config import SegmentationConfig

__all__ = ["SegmentationConfig", "crease_pixels", "segment_instances", "surface_normals"]

_DEFAULT = SegmentationConfig()


def surface_normals(
    points: np.ndarray, valid: np.ndarray, camera: np.ndarray, step: int = 3
) -> np.ndarray:
    """Normals of a point map by central differences over ``step`` pixels.

    Args:
        points: (H, W, 3) float64 metres; valid: (H, W) bool; camera: (3,) camera centre, same
            frame. Returns (H, W, 3) unit normals facing the camera (0 where undefined).
    """
    p = points
    dx = np.zeros_like(p)
    dy = np.zeros_like(p)
    dx[:, step:-step] = p[:, 2 * step :] - p[:, : -2 * step]
    dy[step:-step] = p[2 * step :] - p[: -2 * step]
    n = np.cross(dx, dy)
    ok = np.zeros(valid.shape, bool)
    ok[step:-step, step:-step] = (
        valid[2 * step :, step:-step]
        & valid[: -2 * step, step:-step]
        & valid[step:-step, 2 * step :]
        & valid[step:-step, : -2 * step]
        & valid[step:-step, step:-step]
    )
    norm = np.linalg.norm(n, axis=-1)
    ok &= norm > 1e-12
    n[ok] /= norm[ok][:, None]
    n[~ok] = 0
    flip = np.einsum("hwc,hwc->hw", n, camera - p) < 0
    n[flip] *= -1
    return n


def crease_pixels(
    points: np.ndarray, normals: np.ndarray, valid: np.ndarray, cfg: SegmentationConfig
) -> np.ndarray:
    """(H, W) bool: pixels in a concave crease (see SegmentationConfig.crease)."""
    s = cfg.crease_step
    conc = np.zeros(valid.shape)
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        c = [slice(None), slice(None)]
        a[axis], b[axis], c[axis] = slice(2 * s, None), slice(None, -2 * s), slice(s, -s)
        dn = normals[tuple(a)] - normals[tuple(b)]
        dp = points[tuple(a)] - points[tuple(b)]
        length = np.linalg.norm(dp, axis=-1)
        ok = (np.linalg.norm(normals[tuple(a)], axis=-1) > 0) & (
            np.linalg.norm(normals[tuple(b)], axis=-1) > 0
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            # (n_b - n_a) . d / |d|: negative where the surface folds towards the camera's side
            k = np.where(ok & (length > 0), np.einsum("hwc,hwc->hw", dn, dp) / length, 0.0)
        view = conc[tuple(c)]
        np.minimum(view, k, out=view)
    return valid & (conc < -cfg.crease)


def segment_instances(
    candidate: np.ndarray,
    depth: np.ndarray,
    rgb: np.ndarray,
    points_world: np.ndarray,
    cfg: SegmentationConfig = _DEFAULT,
    camera: np.ndarray | None = None,
) -> np.ndarray:
    """Label object pixels.

    Args:
        candidate: (H, W) bool, pixels that are neither environment nor invalid.
        depth: (H, W) float32 metres.
        rgb: (H, W, 3) uint8.
        points_world: (H, W, 3) float64, metres, world frame.
        camera: (3,) camera centre, world frame; enables the crease cue.

    Returns:
        (H, W) int32 labels: 0 = none, 1..M instances ordered by decreasing pixel count.
    """
    h, w = depth.shape
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    all_candidate = candidate
    if camera is not None and cfg.crease > 0:
        normals = surface_normals(points_world, depth > 0, camera, cfg.crease_step)
        candidate = candidate & ~crease_pixels(points_world, normals, depth > 0, cfg)
    idx = np.full((h, w), -1, np.int64)
    ys, xs = np.nonzero(candidate)
    idx[ys, xs] = np.arange(len(ys))
    rows, cols = [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y0, y1 = 0, h - dy
        x0, x1 = max(0, -dx), w - max(0, dx)
        a = idx[y0:y1, x0:x1]
        b = idx[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
        both = (a >= 0) & (b >= 0)
        za = depth[y0:y1, x0:x1][both]
        zb = depth[y0 + dy : y1 + dy, x0 + dx : x1 + dx][both]
        jump = np.abs(za - zb)
        thr = cfg.depth_jump_abs + cfg.depth_jump_rel * np.minimum(za, zb)
        dcol = np.linalg.norm(
            lab[y0:y1, x0:x1][both] - lab[y0 + dy : y1 + dy, x0 + dx : x1 + dx][both], axis=-1
        )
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
    return _reattach(labels, all_candidate, points_world, cfg.reattach_distance)


def _reattach(
    labels: np.ndarray, candidate: np.ndarray, points: np.ndarray, max_dist: float
) -> np.ndarray:
    """Give unlabelled candidate pixels the label of the nearest labelled point within max_dist."""
    todo = candidate & (labels == 0)
    done = labels > 0
    if not todo.any() or not done.any():
        return labels
    tree = cKDTree(points[done])
    lab_done = labels[done]
    ty, tx = np.nonzero(todo)
    dist, nn = tree.query(points[ty, tx], k=1, distance_upper_bound=max_dist)
    ok = np.isfinite(dist)
    out = labels.copy()
    out[ty[ok], tx[ok]] = lab_done[nn[ok]]
    return out


def _merge_fragments(
    comp: np.ndarray, pts: np.ndarray, lab: np.ndarray, cfg: SegmentationConfig
) -> np.ndarray:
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
        for b in big[i + 1 :]:
            if np.linalg.norm(colors[a] - colors[b]) > cfg.merge_color:
                continue
            if trees[a].count_neighbors(trees[b], cfg.merge_distance) > 0:
                parent[find(b)] = find(a)
    remap = np.arange(len(counts))
    for k in big:
        remap[k] = find(k)
    return remap[comp]
